"""Grid A* followed by pure pursuit: the classic pipeline the paper contrasts itself with.

At reset, :func:`trav_env.baselines.astar.astar_path` searches the episode's traversability **map**
(8-connected, cost ``T``, nodes above ``tau1 - epsilon`` forbidden) from start to goal.
The waypoints are resampled every ``spacing`` metres, and a pure-pursuit controller
follows them: with the look-ahead point at arc length ``s + lookahead`` past the closest
path point, bearing ``alpha`` in the body frame, the curvature is
``kappa = 2 sin(alpha) / lookahead`` and ``u2 = u1 kappa``. The speed ``u1`` is the
smallest of

- the speed limit of eq. (9) on the spline plus the margin ``epsilon`` (as eq. (14)), at
  the robot and over the next ``preview`` metres of the path (so it slows down before it
  enters constrained ground, not after),
- ``omega_max / |kappa|`` (so the turn rate is reachable),
- ``arrival_gain * (path length left)`` (to stop on the goal).

When the look-ahead point is behind the car (``|alpha| > pi/2``) it turns on the spot.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from trav_env.baselines.agents import PrivilegedAgent
from trav_env.baselines.astar import astar_path
from trav_env.dynamics import wrap_angle

__all__ = ["PurePursuitAgent", "resample_path"]


def resample_path(waypoints: NDArray[np.float64], spacing: float) -> NDArray[np.float64]:
    """Points every ``spacing`` metres along the polyline ``waypoints`` ``(K, 2)``, ends kept."""
    waypoints = np.asarray(waypoints, dtype=float)
    if waypoints.ndim != 2 or waypoints.shape[1] != 2 or waypoints.shape[0] < 1:
        raise ValueError(f"waypoints must have shape (K, 2) with K >= 1, got {waypoints.shape}")
    if not (math.isfinite(spacing) and spacing > 0):
        raise ValueError(f"spacing must be a positive number of metres, got {spacing!r}")
    seg = np.hypot(*np.diff(waypoints, axis=0).T) if waypoints.shape[0] > 1 else np.zeros(0)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    if arc[-1] == 0.0:
        return waypoints[:1].copy()
    samples = np.append(np.arange(0.0, arc[-1], spacing), arc[-1])
    return np.stack(
        [np.interp(samples, arc, waypoints[:, 0]), np.interp(samples, arc, waypoints[:, 1])],
        axis=-1,
    )


class PurePursuitAgent(PrivilegedAgent):
    """A* on the map plus pure pursuit under the speed limit (privileged: reads ``env.unwrapped``).

    Args:
        lookahead: look-ahead distance along the path, metres.
        spacing: resampling step of the A* path, metres.
        preview: path length ahead over which the speed limit is taken, metres.
        arrival_gain: speed per metre of path left, 1/s.
        margin: forbid map nodes above ``tau1 - margin`` in the search and add it to ``T~``
            in the speed limit (``None``: the env's ``epsilon``).
    """

    name = "astar-pp"
    reference_label = "A* path"

    def __init__(
        self,
        lookahead: float = 0.8,
        spacing: float = 0.05,
        preview: float = 1.0,
        arrival_gain: float = 1.5,
        margin: float | None = None,
    ) -> None:
        super().__init__()
        for label, value in (
            ("lookahead", lookahead),
            ("spacing", spacing),
            ("arrival_gain", arrival_gain),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be a positive finite number, got {value!r}")
        if not (math.isfinite(preview) and preview >= 0):
            raise ValueError(f"preview must be >= 0 metres, got {preview!r}")
        if margin is not None and not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin must be >= 0 or None, got {margin!r}")
        self.lookahead = float(lookahead)
        self.spacing = float(spacing)
        self.preview = float(preview)
        self.arrival_gain = float(arrival_gain)
        self.margin = margin
        self.waypoints: NDArray[np.float64] | None = None
        self.path: NDArray[np.float64] = np.zeros((0, 2))
        self._arc: NDArray[np.float64] = np.zeros(0)
        self._limit_along: NDArray[np.float64] = np.zeros(0)
        self._margin = 0.0
        self._closest = 0

    @property
    def reference_path(self) -> NDArray[np.float64] | None:
        return self.waypoints

    def reset(self, env: gym.Env, info: dict[str, Any]) -> None:
        super().reset(env, info)
        unwrapped = self.env
        scenario = unwrapped.scenario
        margin = float(unwrapped.config["epsilon"]) if self.margin is None else self.margin
        self.waypoints = np.asarray(
            astar_path(
                scenario.map,
                scenario.start[:2],
                scenario.goal[:2],
                forbidden_above=unwrapped.limits.tau1 - margin,
            ),
            dtype=float,
        )
        self.path = resample_path(self.waypoints, self.spacing)
        seg = np.hypot(*np.diff(self.path, axis=0).T) if len(self.path) > 1 else np.zeros(0)
        self._arc = np.concatenate([[0.0], np.cumsum(seg)])
        self._margin = margin
        traversability = unwrapped.spline.value(self.path[:, 0], self.path[:, 1]) + margin
        self._limit_along = np.asarray(unwrapped.limits.speed_limit(traversability), dtype=float)
        self._closest = 0

    def control(self, state: NDArray[np.float64], time: float) -> NDArray[np.float64]:
        env = self.env
        limits = env.limits
        # closest path point, searched forward from the last one (progress is monotonic)
        window = self._arc <= self._arc[self._closest] + 2.0 * self.lookahead + 1.0
        window[: self._closest] = False
        candidates = np.flatnonzero(window)
        dist = np.hypot(self.path[candidates, 0] - state[0], self.path[candidates, 1] - state[1])
        self._closest = int(candidates[np.argmin(dist)])
        s = self._arc[self._closest]
        target = int(np.searchsorted(self._arc, s + self.lookahead))
        target = min(target, len(self.path) - 1)
        dx, dy = self.path[target, 0] - state[0], self.path[target, 1] - state[1]
        distance = math.hypot(dx, dy)
        if distance < 1e-9:
            return np.zeros(2)
        alpha = float(wrap_angle(math.atan2(dy, dx) - state[2]))
        if abs(alpha) > 0.5 * math.pi:
            return np.array([0.0, math.copysign(limits.omega_max, alpha)])
        curvature = 2.0 * math.sin(alpha) / max(distance, 1e-6)
        # the path from the closest point to ``preview`` metres on (never empty: it holds
        # the closest point itself; the arc is non-decreasing)
        ahead_end = int(np.searchsorted(self._arc, s + self.preview, side="right"))
        speed = min(
            float(limits.speed_limit(env.spline.value_at(state[0], state[1]) + self._margin)),
            float(self._limit_along[self._closest : ahead_end].min()),
            limits.omega_max / max(abs(curvature), 1e-9),
            self.arrival_gain * max(self._arc[-1] - s, distance),
        )
        omega = float(np.clip(speed * curvature, -limits.omega_max, limits.omega_max))
        return np.array([max(speed, 0.0), omega])
