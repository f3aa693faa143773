"""The bottom of the tables: a straight-to-goal heuristic and a random agent."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from trav_env.baselines.agents import Agent, PrivilegedAgent
from trav_env.dynamics import wrap_angle

__all__ = ["RandomAgent", "StraightToGoalAgent"]


class StraightToGoalAgent(PrivilegedAgent):
    """Turns toward the goal and drives at the speed limit, blind to the NTA.

    ``u2 = clip(heading_gain * alpha, +-omega_max)`` with ``alpha`` the bearing of the goal
    in the body frame (rad); ``u1 = min(v_max(T~), arrival_gain * distance) * max(cos alpha, 0)``
    with ``v_max`` the speed limit of eq. (9) on the spline at the robot (m/s), so it slows
    down to turn and to stop on the goal.

    Args:
        heading_gain: proportional turn gain, 1/s.
        arrival_gain: speed per metre of distance left near the goal, 1/s.
    """

    name = "straight"

    def __init__(self, heading_gain: float = 3.0, arrival_gain: float = 1.5) -> None:
        super().__init__()
        for label, value in (("heading_gain", heading_gain), ("arrival_gain", arrival_gain)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be a positive finite number, got {value!r}")
        self.heading_gain = float(heading_gain)
        self.arrival_gain = float(arrival_gain)

    def control(self, state: NDArray[np.float64], time: float) -> NDArray[np.float64]:
        env = self.env
        goal = env.scenario.goal
        dx, dy = goal[0] - state[0], goal[1] - state[1]
        alpha = float(wrap_angle(math.atan2(dy, dx) - state[2]))
        limit = env.limits.speed_limit(env.spline.value_at(state[0], state[1]))
        speed = min(limit, self.arrival_gain * math.hypot(dx, dy)) * max(math.cos(alpha), 0.0)
        omega_max = env.limits.omega_max
        omega = float(np.clip(self.heading_gain * alpha, -omega_max, omega_max))
        return np.array([speed, omega])


class RandomAgent(Agent):
    """Uniform random actions in the env's action space, from its own seeded generator.

    Args:
        seed: seed of the generator (``None``: fresh entropy). The same seed gives the same
            action sequence.
    """

    name = "random"

    def __init__(self, seed: int | None = 0) -> None:
        self.rng = np.random.default_rng(seed)
        self._space: gym.spaces.Box | None = None

    def seed(self, seed: int | None) -> None:
        """Restart the generator from ``seed`` (an evaluation seeds each episode by its
        index, so an episode's actions do not depend on the episodes before it)."""
        self.rng = np.random.default_rng(seed)

    def reset(self, env: gym.Env, info: dict[str, Any]) -> None:
        space = env.action_space
        if not isinstance(space, gym.spaces.Box):
            raise ValueError(f"RandomAgent needs a Box action space, got {space!r}")
        self._space = space

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: NDArray[Any] | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        if self._space is None:
            raise RuntimeError("RandomAgent.reset(env, info) must be called first")
        low, high = self._space.low, self._space.high
        action = self.rng.uniform(low, high).astype(self._space.dtype)
        return action, state
