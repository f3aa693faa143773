"""A safety filter: each action of any agent driven ahead on the map before the env drives it.

:class:`SafetyFilter` wraps an :class:`~trav_env.baselines.agents.Agent`. Before each step
it drives the agent's action over the next control period with the env's own physics
(:func:`trav_env.physics.advance`, the speed limit (9) and the certified event search) on
what the robot knows: the **map**, not the true terrain. The filter reads the map through
:func:`map_view`: the map's interpolating cubic B-spline
(:class:`~trav_env.spline.BSplineSurface`, ``fit="interpolate"``), sampled on a grid
:data:`VIEW_UPSAMPLING` times finer and interpolated bilinearly between those samples.
Between the nodes a smooth terrain follows a cubic interpolation much more closely than the
map's bilinear one (which is biased low under every crest), so a small margin covers the
difference. An action is *unsafe* when that period enters ``T > tau1 - margin`` on the view
or comes within ``bounds_margin`` metres of the bounds. An unsafe action is replaced by the
nearest safe one (in the normalised action space) among slower speeds and other turn rates;
when none is safe the robot turns in place (``u1 = 0``, the agent's turn rate), which never
moves it. Because the car can always stop, checking one period ahead keeps it from climbing
into the view's ``T > tau1 - margin`` as the filter's model drives: the speed limit read on
the view, the commanded turn rate. The env scores NTA on the true terrain (``T > tau1``),
and its period can differ from the filter's: where the true terrain rises above the view by
more than ``margin``, where the speed limit on the true terrain differs from the view's (the
positions by millimetres, which ``bounds_margin`` covers at the bounds), or under a steering
bias the filter does not know of.

Where the robot already stands above ``tau1 - margin`` on the view, the threshold of the
check is raised to the traversability there, and where it stands within ``bounds_margin``
of the bounds, the check's bounds are widened to its position: actions that neither climb
nor move further out stay allowed.

The filter reads the episode through the env's public API (``state``, ``scenario.map``,
``physics_settings()``, ``control_from_action``, ``dt``): it is a privileged agent, like
the expert, and knows what the expert knows (the map and the robot's model).
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from trav_env.baselines.agents import Agent
from trav_env.compiled_terrain import CompiledTerrain, terrain_value_and_gradient
from trav_env.maps import MAX_GRID_NODES, TraversabilityMap
from trav_env.physics import EVENT_NTA, EVENT_OUT_OF_BOUNDS, PERIOD, PHYSICS, advance
from trav_env.plans import PlanResult
from trav_env.spline import BSplineSurface

__all__ = [
    "DEFAULT_BOUNDS_MARGIN",
    "DEFAULT_MARGIN",
    "VIEW_UPSAMPLING",
    "SafetyFilter",
    "map_view",
    "safe_suffix",
]

#: the default ``margin`` of :class:`SafetyFilter`
DEFAULT_MARGIN = 0.005
#: the default ``bounds_margin`` of :class:`SafetyFilter`, metres
DEFAULT_BOUNDS_MARGIN = 0.05
#: samples per map cell and axis of :func:`map_view`'s raster
VIEW_UPSAMPLING = 4

_NO_TRACE = np.zeros((0, 5))
_EVENT, _TAU1 = PERIOD.at.event, PHYSICS.at.tau1
_BOUNDS = [PHYSICS.at.x_min, PHYSICS.at.x_max, PHYSICS.at.y_min, PHYSICS.at.y_max]  # (an index)


def safe_suffix(margin: float) -> str:
    """What a filter of ``margin`` adds to its agent's name: ``+safe`` at the default
    margin, else ``+safe@MARGIN`` (``scvx+safe@0.02``)."""
    return "+safe" if margin == DEFAULT_MARGIN else f"+safe@{margin!r}"


def map_view(traversability_map: TraversabilityMap) -> CompiledTerrain:
    """The map as :class:`SafetyFilter` reads it: its interpolating cubic B-spline, clipped
    to ``[0, 1]`` and sampled :data:`VIEW_UPSAMPLING` times per cell and axis, as a raster
    terrain (bilinear between the samples). It equals the map at the nodes; about 1.5 ms
    for the default 76 x 76 grid. Fewer samples are taken where the refined grid would
    exceed :data:`~trav_env.maps.MAX_GRID_NODES` nodes, and a map of fewer than 4 nodes
    along an axis (too few for the cubic) is read bilinearly."""
    m = traversability_map
    nx, ny = m.shape
    if min(nx, ny) < 4:
        return CompiledTerrain.raster(m.values, m.x, m.y)
    upsampling = next(
        k
        for k in range(VIEW_UPSAMPLING, 0, -1)
        if (k * (nx - 1) + 1) * (k * (ny - 1) + 1) <= MAX_GRID_NODES or k == 1
    )
    surface = BSplineSurface.from_map(m, fit="interpolate")
    values, x, y = surface.sample(upsampling)
    np.clip(values, 0.0, 1.0, out=values)
    return CompiledTerrain.raster(values, x, y)


def _number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


class SafetyFilter(Agent):
    """``agent``'s actions, each replaced by the nearest safe one when it is unsafe (module
    doc).

    Args:
        agent: the agent whose actions are filtered.
        margin: traversability margin below ``tau1`` that :func:`map_view` must keep, in
            ``[0, tau1)`` (the map's values are samples of the terrain: between the nodes
            the terrain can rise above any interpolation of them).
        bounds_margin: distance to keep from the bounds, metres, ``>= 0``.
        turn_rates: number of turn rates, evenly spaced over ``[-omega_max, omega_max]``,
            that replace an unsafe action's (with its own), at least 2.
        speed_fractions: fractions of the action's speed tried, each in ``(0, 1]``.

    Attributes:
        interventions: actions replaced in the current episode.
        steps: actions filtered in the current episode.
    """

    def __init__(
        self,
        agent: Agent,
        margin: float = DEFAULT_MARGIN,
        bounds_margin: float = DEFAULT_BOUNDS_MARGIN,
        turn_rates: int = 9,
        speed_fractions: tuple[float, ...] = (1.0, 0.75, 0.5, 0.25),
    ) -> None:
        if not isinstance(agent, Agent):
            raise ValueError(f"agent must be an Agent, got {type(agent).__name__}")
        for name, value in (("margin", margin), ("bounds_margin", bounds_margin)):
            if not (_number(value) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        integral = isinstance(turn_rates, numbers.Integral) and not isinstance(turn_rates, bool)
        if not (integral and turn_rates >= 2):
            raise ValueError(f"turn_rates must be an integer >= 2, got {turn_rates!r}")
        fractions = tuple(speed_fractions)
        if not fractions or not all(_number(f) and 0 < f <= 1 for f in fractions):
            raise ValueError(f"speed_fractions must be numbers in (0, 1], got {speed_fractions!r}")
        self.agent = agent
        self.margin = float(margin)
        self.name = agent.name + safe_suffix(self.margin)
        self.reference_label = agent.reference_label
        self.bounds_margin = float(bounds_margin)
        self._turns = np.linspace(-1.0, 1.0, int(turn_rates))
        self._fractions = tuple(float(f) for f in fractions)
        self._env: Any = None
        self._map: TraversabilityMap | None = None
        self._terrain: CompiledTerrain | None = None
        self._settings = np.zeros(PHYSICS.size)
        self._out = np.zeros(PERIOD.size)
        self._tau1 = 1.0
        self._inner = (0.0, 0.0, 0.0, 0.0)  # the bounds less bounds_margin, metres
        self.interventions = 0
        self.steps = 0

    def __getstate__(self) -> dict[str, Any]:
        # the episode's env, map and raster are not the filter's to copy: reset makes them
        state = self.__dict__.copy()
        state["_env"] = state["_map"] = state["_terrain"] = None
        return state

    # ------------------------------------------------------------------ the Agent API

    def reset(self, env: gym.Env, info: dict[str, Any]) -> None:
        unwrapped: Any = env.unwrapped
        tau1 = float(unwrapped.limits.tau1)
        if not self.margin < tau1:
            raise ValueError(f"margin must be below tau1 = {tau1}, got {self.margin!r}")
        settings = np.ascontiguousarray(unwrapped.physics_settings(), dtype=float)
        x_min, x_max, y_min, y_max = settings[_BOUNDS].tolist()
        b = self.bounds_margin
        if not (2 * b < x_max - x_min and 2 * b < y_max - y_min):
            raise ValueError(
                f"bounds_margin {b!r} m leaves nothing of the bounds {(x_min, x_max, y_min, y_max)}"
            )
        self.agent.reset(env, info)
        traversability_map = unwrapped.scenario.map
        if traversability_map is not self._map:  # maps are immutable
            self._terrain = map_view(traversability_map)
            self._map = traversability_map
        self._env, self._settings, self._tau1 = unwrapped, settings, tau1
        self._inner = (x_min + b, x_max - b, y_min + b, y_max - b)
        self.interventions = self.steps = 0

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: NDArray[Any] | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        if self._env is None or self._terrain is None:
            raise RuntimeError("SafetyFilter.reset(env, info) must be called first")
        action, state = self.agent.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )
        action = np.asarray(action, dtype=np.float32)
        self.steps += 1
        x, y, theta = (float(v) for v in self._env.state)
        self._settings[_TAU1] = self._threshold(x, y)
        x_min, x_max, y_min, y_max = self._inner
        self._settings[_BOUNDS] = (min(x_min, x), max(x_max, x), min(y_min, y), max(y_max, y))
        if self._is_safe(action, x, y, theta):
            return action, state
        self.interventions += 1
        for candidate in self.candidates(action):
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

    def candidates(self, action: NDArray[np.float32]) -> list[NDArray[np.float32]]:
        """What replaces an unsafe ``action``, nearest first (Euclidean distance in the
        normalised action space; ties in the order of ``speed_fractions``, then of the turn
        rates): each of ``speed_fractions`` of its speed with each of ``turn_rates`` turn
        rates and its own, ``action`` itself left out."""
        clipped = np.clip(action, -1.0, 1.0)
        speed = (float(clipped[0]) + 1.0) / 2.0  # in [0, 1]
        own = clipped[1:]  # its own turn rate, unless one of the grid's
        turns = self._turns if np.isin(own, self._turns).all() else np.append(self._turns, own)
        candidates = np.array(
            [(2.0 * f * speed - 1.0, turn) for f in self._fractions for turn in turns],
            dtype=np.float32,
        )
        distance = np.hypot(*(candidates - clipped).T)
        order = np.argsort(distance, kind="stable")
        return [candidates[i] for i in order if not np.array_equal(candidates[i], clipped)]

    # ------------------------------------------------------------------ internals

    def _threshold(self, x: float, y: float) -> float:
        """``tau1 - margin``, raised to the view's traversability at ``(x, y)`` where the
        robot already stands above it."""
        t = self._terrain
        assert t is not None  # (predict checked)
        here = terrain_value_and_gradient(t.params, t.values, t.x, t.y, x, y)[0]
        return max(self._tau1 - self.margin, here)

    def _is_safe(self, action: NDArray[np.float32], x: float, y: float, theta: float) -> bool:
        """Whether the period under ``action`` from ``(x, y, theta)`` stays, on the view,
        below the threshold and inside the bounds less ``bounds_margin``."""
        t = self._terrain
        assert t is not None  # (predict checked)
        u1, u2 = self._env.control_from_action(action)
        advance(t.params, t.values, t.x, t.y, self._settings, x, y, theta, u1, u2,
                self._env.dt, self._out, _NO_TRACE)  # fmt: skip
        return int(self._out[_EVENT]) not in (EVENT_NTA, EVENT_OUT_OF_BOUNDS)
