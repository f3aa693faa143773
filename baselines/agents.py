"""The one agent interface every controller, planner and trained policy offers.

An agent has Stable-Baselines3's call::

    action, state = agent.predict(observation, state=None, episode_start=None, deterministic=True)

and a ``reset(env, info)`` called once at the start of each episode, right after
``env.reset``. One evaluation loop (:func:`trav_env.training.evaluation.evaluate`) runs them all.

Privileged agents (planners and model-based controllers) read the episode from the
environment's **documented public API** on ``env.unwrapped``, never from private
attributes:

- ``scenario`` (the :class:`~trav_env.scenarios.Scenario`: terrain, map, start, goal),
- ``spline`` (the :class:`~trav_env.spline.BSplineSurface` of the map),
- ``limits`` (:class:`~trav_env.robot.RobotLimits`), ``config`` (merged config dict),
- ``dt`` (control period, s), ``final_time`` (tf, s), ``time`` (elapsed, s),
- ``state`` (a copy of ``(x, y, theta)``),
- ``physics_settings()`` (the episode's record of :func:`trav_env.physics.advance`),
- ``control_from_action(action)`` and ``action_from_control(control)`` (the env's rescaling
  between the normalised action in ``[-1, 1]^2`` and ``(u1, u2)`` in m/s and rad/s).

A privileged agent therefore acts on ``env.unwrapped.state`` and ignores the observation;
an RL policy acts on the observation only (:class:`PolicyAgent`).
"""

from __future__ import annotations

import abc
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from trav_env.plans import PlanResult

__all__ = ["Agent", "PolicyAgent", "PredictsLikeSB3", "PrivilegedAgent"]


class PredictsLikeSB3(Protocol):
    """Anything with SB3's ``predict`` (a trained ``BaseAlgorithm`` or a policy)."""

    def predict(
        self,
        observation: Any,
        state: tuple[NDArray[Any], ...] | None = None,
        episode_start: NDArray[Any] | None = None,
        deterministic: bool = False,
    ) -> tuple[NDArray[Any], tuple[NDArray[Any], ...] | None]: ...


class Agent(abc.ABC):
    """Base class of every agent.

    Attributes:
        name: a short label used in tables and plots.
        reference_label: what :attr:`reference_path` is, for plot legends.
    """

    name: str = "agent"
    reference_label: str = "reference path"

    def reset(self, env: gym.Env, info: dict[str, Any]) -> None:  # noqa: B027 (optional hook)
        """Called once per episode after ``env.reset``; ``info`` is what ``reset`` returned."""

    @abc.abstractmethod
    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: NDArray[Any] | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """The action for ``observation`` (in the env's action space) and the recurrent state."""

    @property
    def plan(self) -> PlanResult | None:
        """The trajectory plan of the episode, if the agent made one."""
        return None

    @property
    def reference_path(self) -> NDArray[np.float64] | None:
        """A reference path ``(K, 2)`` in metres to draw with the rollout (plan or waypoints)."""
        return None if self.plan is None else self.plan.X[:, :2]

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


class PrivilegedAgent(Agent):
    """An agent that acts on the true state through ``env.unwrapped`` (see the module doc).

    Subclasses implement :meth:`control` (``(u1, u2)`` in m/s and rad/s from the state and
    elapsed time); :meth:`predict` turns it into a normalised action with the env's own
    ``action_from_control``.
    """

    def __init__(self) -> None:
        self._env: Any = None

    @property
    def env(self) -> Any:
        """The unwrapped environment of the current episode."""
        if self._env is None:
            raise RuntimeError(f"{type(self).__name__}.reset(env, info) must be called first")
        return self._env

    def reset(self, env: gym.Env, info: dict[str, Any]) -> None:
        self._env = env.unwrapped

    @abc.abstractmethod
    def control(self, state: NDArray[np.float64], time: float) -> NDArray[np.float64]:
        """``(u1, u2)`` in m/s and rad/s to apply over the next control period."""

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: NDArray[Any] | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        env = self.env
        control = self.control(np.asarray(env.state, dtype=float), float(env.time))
        return np.asarray(env.action_from_control(control), dtype=np.float32), state


class PolicyAgent(Agent):
    """Wraps anything with SB3's ``predict`` (a trained model) as an :class:`Agent`.

    Recurrent state is carried by the caller as in SB3; ``reset`` has nothing to do.
    """

    def __init__(self, model: PredictsLikeSB3, name: str = "policy") -> None:
        if not callable(getattr(model, "predict", None)):
            raise ValueError(f"model must have a predict() method, got {type(model).__name__}")
        self.model = model
        self.name = name

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: NDArray[Any] | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        action, state = self.model.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )
        return np.asarray(action, dtype=np.float32), state
