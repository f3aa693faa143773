"""A safety filter: each action of any agent driven ahead on the map before the env drives it.

:class:`SafetyFilter` wraps an :class:`~trav_env.baselines.agents.Agent`. Before each step
it drives the agent's action over the next control period with the env's own physics
(:func:`trav_env.physics.advance`, the speed limit (9) and the certified event search) on
what the robot knows: the **map**, interpolated bilinearly, not the true terrain. An action
is *unsafe* when that period enters ``T > tau1 - margin`` on the map or leaves the bounds.
An unsafe action is replaced by the nearest safe one (in the normalised action space)
among slower speeds and other turn rates; when none is safe the robot turns in place
(``u1 = 0``, the agent's turn rate), which never moves it. Because the car can always
stop, checking one period ahead is enough for the map's NTA never to be entered.

Where the robot already stands above ``tau1 - margin`` on the map, the threshold of the
check is raised to the traversability there (never above ``tau1``), so that actions
leading out of the band stay allowed.

The filter reads the episode through the env's public API (``state``, ``scenario.map``,
``physics_settings()``, ``control_from_action``, ``dt``): it is a privileged agent, like
the expert, and knows what the expert knows (the map and the robot's model; not a
steering bias).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from trav_env.baselines.agents import Agent
from trav_env.compiled_terrain import CompiledTerrain, terrain_value_and_gradient
from trav_env.maps import TraversabilityMap
from trav_env.physics import EVENT_NTA, EVENT_OUT_OF_BOUNDS, PERIOD, PHYSICS, advance
from trav_env.plans import PlanResult

__all__ = ["DEFAULT_MARGIN", "SafetyFilter"]

#: the default ``margin`` of :class:`SafetyFilter`
DEFAULT_MARGIN = 0.01

_NO_TRACE = np.zeros((0, 5))
_EVENT, _TAU1 = PERIOD.at.event, PHYSICS.at.tau1


class SafetyFilter(Agent):
    """``agent``'s actions, each replaced by the nearest safe one when it is unsafe (module
    doc).

    Args:
        agent: the agent whose actions are filtered.
        margin: traversability margin below ``tau1`` that the map's interpolation must keep,
            in ``[0, tau1)`` (the map's values are samples of the terrain: between the nodes
            the terrain can rise above the interpolation).
        turn_rates: number of turn rates, evenly spaced over ``[-omega_max, omega_max]``,
            that replace an unsafe action's (with its own), at least 2.
        speed_fractions: fractions of the action's speed tried, each in ``(0, 1]``.

    Attributes:
        interventions: actions replaced in the current episode.
        steps: actions filtered in the current episode.
    """

    reference_label = "reference path"

    def __init__(
        self,
        agent: Agent,
        margin: float = DEFAULT_MARGIN,
        turn_rates: int = 9,
        speed_fractions: tuple[float, ...] = (1.0, 0.75, 0.5, 0.25),
    ) -> None:
        if not isinstance(agent, Agent):
            raise ValueError(f"agent must be an Agent, got {type(agent).__name__}")
        if isinstance(margin, bool) or not (isinstance(margin, int | float) and margin >= 0):
            raise ValueError(f"margin must be a number >= 0, got {margin!r}")
        if not math.isfinite(margin):
            raise ValueError(f"margin must be finite, got {margin!r}")
        if isinstance(turn_rates, bool) or not isinstance(turn_rates, int) or turn_rates < 2:
            raise ValueError(f"turn_rates must be an integer >= 2, got {turn_rates!r}")
        fractions = tuple(speed_fractions)
        if not fractions or not all(
            isinstance(f, int | float) and not isinstance(f, bool) and 0 < f <= 1 for f in fractions
        ):
            raise ValueError(f"speed_fractions must be numbers in (0, 1], got {speed_fractions!r}")
        self.agent = agent
        self.name = f"{agent.name}+filter"
        self.margin = float(margin)
        self._turns = np.linspace(-1.0, 1.0, turn_rates)
        self._fractions = fractions
        self._env: Any = None
        self._map: TraversabilityMap | None = None
        self._terrain: CompiledTerrain | None = None
        self._settings = np.zeros(PHYSICS.size)
        self._out = np.zeros(PERIOD.size)
        self._tau1 = 1.0
        self.interventions = 0
        self.steps = 0

    # ------------------------------------------------------------------ the Agent API

    def reset(self, env: gym.Env, info: dict[str, Any]) -> None:
        self.agent.reset(env, info)
        unwrapped: Any = env.unwrapped
        self._env = unwrapped
        tau1 = float(unwrapped.limits.tau1)
        if not self.margin < tau1:
            raise ValueError(f"margin must be below tau1 = {tau1}, got {self.margin!r}")
        traversability_map = unwrapped.scenario.map
        if traversability_map is not self._map:  # maps are immutable
            self._map = traversability_map
            self._terrain = CompiledTerrain.raster(
                traversability_map.values, traversability_map.x, traversability_map.y
            )
        self._settings = np.ascontiguousarray(unwrapped.physics_settings(), dtype=float)
        self._tau1 = tau1
        self.interventions = self.steps = 0

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: NDArray[Any] | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        if self._env is None:
            raise RuntimeError("SafetyFilter.reset(env, info) must be called first")
        action, state = self.agent.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )
        action = np.asarray(action, dtype=np.float32)
        self.steps += 1
        x, y, theta = (float(v) for v in self._env.state)
        self._settings[_TAU1] = self._threshold(x, y)
        if self._is_safe(action, x, y, theta):
            return action, state
        self.interventions += 1
        for candidate in self._candidates(action):
            if self._is_safe(candidate, x, y, theta):
                return candidate, state
        return np.array([-1.0, np.clip(action[1], -1.0, 1.0)], dtype=np.float32), state

    @property
    def plan(self) -> PlanResult | None:
        return self.agent.plan

    @property
    def reference_path(self) -> NDArray[np.float64] | None:
        return self.agent.reference_path

    def seed(self, seed: int) -> None:
        """Seeds the wrapped agent, if it draws random numbers."""
        if hasattr(self.agent, "seed"):
            self.agent.seed(seed)

    # ------------------------------------------------------------------ internals

    def _threshold(self, x: float, y: float) -> float:
        """``tau1 - margin``, raised to the map's traversability at ``(x, y)`` (at most
        ``tau1``) where the robot already stands above it."""
        t = self._terrain
        assert t is not None
        here = terrain_value_and_gradient(t.params, t.values, t.x, t.y, x, y)[0]
        return min(self._tau1, max(self._tau1 - self.margin, here))

    def _is_safe(self, action: NDArray[np.float32], x: float, y: float, theta: float) -> bool:
        """Whether the period under ``action`` from ``(x, y, theta)`` stays, on the map,
        below the threshold and inside the bounds."""
        t = self._terrain
        assert t is not None
        u1, u2 = self._env.control_from_action(action)
        advance(t.params, t.values, t.x, t.y, self._settings, x, y, theta, u1, u2,
                self._env.dt, self._out, _NO_TRACE)  # fmt: skip
        return int(self._out[_EVENT]) not in (EVENT_NTA, EVENT_OUT_OF_BOUNDS)

    def _candidates(self, action: NDArray[np.float32]) -> list[NDArray[np.float32]]:
        """Slower speeds and other turn rates than ``action``'s, nearest first."""
        speed = (float(np.clip(action[0], -1.0, 1.0)) + 1.0) / 2.0  # in [0, 1]
        turns = np.append(self._turns, np.clip(action[1], -1.0, 1.0))
        candidates = np.array(
            [(2.0 * f * speed - 1.0, turn) for f in self._fractions for turn in turns],
            dtype=np.float32,
        )
        order = np.argsort(np.hypot(*(candidates - np.clip(action, -1.0, 1.0)).T), kind="stable")
        return list(candidates[order])
