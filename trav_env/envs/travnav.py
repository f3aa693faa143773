"""``TravNav-v0``: drive a Dubins car to a goal across a traversability map (paper, sec. IV-V)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numba
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from trav_env.dynamics import dubins_exact_step
from trav_env.envs.config import TRAVNAV_SCHEMA, ConfigSchema
from trav_env.maps import Terrain, TraversabilityMap, bilinear_at
from trav_env.robot import RobotLimits
from trav_env.scenarios import Scenario, check_endpoint, paper_scenario, random_scenario
from trav_env.spline import BSplineSurface, evaluate_kernel

__all__ = ["TravNavEnv"]

#: Observation entries before the map patch.
_HEAD = 9
#: Header of the packed episode buffer: n_obs, n_patch, coef rows, coef cols, map nx, map ny,
#: spline x0, spline y0, spline 1/h, goal x, goal y, goal mode (0 or 1).
_HEADER = 12


@numba.njit(cache=True, fastmath=True, error_model="numpy")
def _observe(
    out: NDArray[np.float32],
    packed: NDArray[np.float64],
    x: float,
    y: float,
    theta: float,
    speed_limit: float,
    time_left: float,
) -> float:
    """Fill the observation ``out`` (layout in :class:`TravNavEnv`); return ``S`` at the robot.

    ``packed`` holds everything fixed during an episode (one array and few
    arguments keep numba's call overhead low), laid out by
    :meth:`TravNavEnv._pack_episode`: the header, the clip bounds ``low`` and
    ``high`` (n_obs each), the body-frame patch offsets (n_patch, 2), a work
    space (5,), the spline coefficients and the map values and axes.
    """
    n_obs, n_patch = int(packed[0]), int(packed[1])
    ncx, ncy, nx, ny = int(packed[2]), int(packed[3]), int(packed[4]), int(packed[5])
    o = _HEADER
    low = packed[o : o + n_obs]
    high = packed[o + n_obs : o + 2 * n_obs]
    o += 2 * n_obs
    offsets = packed[o : o + 2 * n_patch].reshape((n_patch, 2))
    o += 2 * n_patch
    work = packed[o : o + 5]
    o += 5
    coef = packed[o : o + ncx * ncy].reshape((ncx, ncy))
    o += ncx * ncy
    values = packed[o : o + nx * ny].reshape((nx, ny))
    o += nx * ny
    map_x = packed[o : o + nx]
    map_y = packed[o + nx : o + nx + ny]

    goal_x, goal_y, goal_mode = packed[9], packed[10], packed[11] != 0.0
    c, s = np.cos(theta), np.sin(theta)
    if goal_mode:
        out[0], out[1], out[2], out[3] = s, c, 0.0, 0.0
    else:
        dx, dy = goal_x - x, goal_y - y
        ahead, left = c * dx + s * dy, -s * dx + c * dy
        dist = np.hypot(ahead, left)
        out[0], out[1] = ahead, left
        out[2] = left / dist if dist > 0.0 else 0.0
        out[3] = ahead / dist if dist > 0.0 else 1.0
    work[0], work[1] = x, y
    evaluate_kernel(
        coef, packed[6], packed[7], packed[8], work[0:1], work[1:2], 1, work[2:5].reshape((3, 1))
    )
    value = work[2]
    out[4], out[5], out[6], out[7], out[8] = speed_limit, value, work[3], work[4], time_left
    # bilinear samples of the map (uniform grid) on the rotated patch; outside reads 1.0
    inv_h = 1.0 / (map_x[1] - map_x[0])
    for k in range(n_patch):
        px = x + c * offsets[k, 0] - s * offsets[k, 1]
        py = y + s * offsets[k, 0] + c * offsets[k, 1]
        if map_x[0] <= px <= map_x[nx - 1] and map_y[0] <= py <= map_y[ny - 1]:
            out[_HEAD + k] = bilinear_at(values, map_x[0], map_y[0], inv_h, px, py)
        else:
            out[_HEAD + k] = 1.0
    for k in range(n_obs):
        out[k] = min(max(out[k], low[k]), high[k])
    return value


def goal_distance(
    achieved: NDArray[np.float64], desired: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Distances in metres between positions ``(..., 2)`` (broadcast over leading axes)."""
    return np.hypot(achieved[..., 0] - desired[..., 0], achieved[..., 1] - desired[..., 1])


def read_step_infos(
    info: Mapping[str, Any] | Sequence[Mapping[str, Any]],
    read: Callable[[Mapping[str, Any]], Any],
    needs: str,
) -> NDArray[np.float64]:
    """``read(i)`` for each step info ``i`` of a ``compute_reward`` call, as a float array.

    ``info`` is one info dict or an array/sequence of them (an HER batch); row ``k``
    of the result is ``read`` of the ``k``-th. ValueError, naming ``needs``, when an
    info lacks what ``read`` takes from it.
    """
    infos = [info] if isinstance(info, Mapping) else list(np.asarray(info, dtype=object).ravel())
    try:
        return np.array([read(i) for i in infos], dtype=float)
    except (KeyError, TypeError):
        raise ValueError(
            f"compute_reward needs the step info ({needs}); with SB3's HerReplayBuffer pass "
            "replay_buffer_kwargs={'copy_info_dict': True}"
        ) from None


class TravNavEnv(gym.Env):
    """Drive a Dubins car from a start to a goal across a traversability map.

    The robot (paper, Example 1) lives on a terrain ``T(x, y)`` in ``[0, 1]`` and
    perceives it through a map (grid of spacing ``h``) and the map's cubic
    B-spline surface ``S``. Entering the non-traversable area (``T > tau1``) or
    leaving the bounds ends the episode; on constrained ground (``T > tau0``) the
    speed is limited by eq. (9). Physical defaults are the paper's (section V).

    ## Action space
    ``Box(-1, 1, (2,), float32)``: ``u1 = (a0 + 1) / 2 * max_speed`` in
    ``[0, max_speed]`` m/s and ``u2 = a1 * omega_max`` in ``[-omega_max,
    omega_max]`` rad/s. Finite actions outside the box are clipped into it; a
    NaN or infinite action raises :class:`ValueError`.

    ## Observation space
    ``obs_mode="vector"``: ``Box(float32)`` of ``9 + P*P`` entries, finite bounds,
    every entry clipped into them:

    | index | entry                                         | bounds             |
    |-------|-----------------------------------------------|--------------------|
    | 0, 1  | goal in the body frame (ahead, left), m       | +- domain diagonal |
    | 2, 3  | sin, cos of the bearing to the goal           | [-1, 1]            |
    | 4     | speed limit eq. (9) (true terrain), m/s       | [0, max_speed]     |
    | 5     | S (spline of the map) at the robot            | [0, 1]             |
    | 6, 7  | dS/dx, dS/dy at the robot, 1/m                | +- 4 / h           |
    | 8     | time left, s                                  | [0, time_limit]    |
    | 9 ... | map patch, P x P (default 9 x 9), row-major   | [0, 1]             |

    The patch samples the **map** bilinearly on a grid of ``P = patch_size``
    points per side, ``patch_spacing`` metres apart, centred on the robot and
    rotated with it: entry ``(a, b)`` lies ``(a - (P-1)/2) * spacing`` metres
    ahead and ``(b - (P-1)/2) * spacing`` metres to the left. Points outside the
    map read ``1.0`` (non-traversable).

    ``obs_mode="goal"``: ``Dict(observation, achieved_goal, desired_goal)`` for
    HER. ``observation`` has the same layout with entries 0-3 replaced by
    ``(sin theta, cos theta, 0, 0)`` (goal-free); ``achieved_goal`` is the robot
    position ``(x, y)`` and ``desired_goal`` the goal position, both
    ``Box(float64)`` over the bounds. In this mode (only) the env has
    ``compute_reward = goal_reward``, which recomputes the step reward for any
    goal, batched; it needs the step ``info`` (use SB3's
    ``HerReplayBuffer(copy_info_dict=True)``).

    ## Dynamics
    The control is held over the control period ``dt = final_time /
    num_intervals`` (0.2 s) and integrated in ``substeps`` exact Dubins arcs
    (:func:`trav_env.dynamics.dubins_exact_step`). The speed limit of eq. (9) is
    evaluated on the **true terrain** at the robot at the start of the period
    (the node ``x_k``, as in the paper's constraint (10)). ``speed_limit_mode=
    "clip"`` drives ``min(u1, limit)``; ``"penalize"`` drives the command and
    charges the excess in the reward. As the integration is exact, ``substeps``
    (default 2: every 0.1 s, at most 0.56 m apart at top speed) only sets how
    often the NTA, the bounds and the goal are checked along the arc.

    ## Rewards
    Per step, with ``(u1, u2)`` the applied controls and ``T_k`` the true terrain
    at the node::

        reward = -(w_control (u1^2 + u2^2) + w_traversability T_k) dt   # paper stage cost
                 - w_speed_excess max(u1 - limit, 0) dt                # penalize mode only
                 - nta_penalty [NTA]  - out_of_bounds_penalty [left bounds]
                 + w_progress (d_{k} - d_{k+1})                        # goal distance, m
                 + success_bonus [reached the goal]

    ``info`` carries every component (``reward_stage``, ``reward_speed_excess``,
    ``reward_terminal``, ``reward_progress``, ``reward_success``) and the raw
    paper terms ``cost_control = u1^2 + u2^2`` and ``cost_traversability = T_k``
    (``spline_traversability = S(x_k)``). The paper's objective of a rollout,
    ``sum_k (u1_k^2 + u2_k^2 + T(x_k))``, is ``sum(info["cost_control"] +
    info["cost_traversability"])`` over its steps (with ``S``:
    ``spline_traversability``). Other keys: ``is_success``, ``nta``,
    ``out_of_bounds``, ``speed_limit`` (m/s, at the node), ``speed_excess``
    (command over the limit, m/s), ``speed`` and ``turn_rate`` (applied controls),
    ``traversability`` (true T at the new position), ``max_traversability`` (over
    the node and the substeps), ``distance_to_goal``, ``previous_position``,
    ``time``.

    ## Episode end
    Terminated at the first substep that leaves the bounds, enters the NTA
    (true ``T > tau1``) or comes within ``goal_tolerance`` metres of the goal
    position (the goal heading is not required); the state is that substep's.
    Truncated when the elapsed time reaches ``time_limit`` (default ``2 *
    final_time`` = 16 s, 80 steps): the env keeps its own time budget, so it is
    registered without ``max_episode_steps``.

    ## Scenarios and reset options
    ``scenario="random"`` (default): each reset draws a new solvable terrain,
    start and goal (:func:`trav_env.scenarios.random_scenario`), the terrain seed
    taken from ``terrain_seeds`` (a list, or a ``(low, high)`` range) if given.
    ``scenario="paper"``: the paper's map, start and goal. ``reset(options=
    {"map": m, "start": s, "goal": g})`` uses your own map: ``m`` a
    :class:`TraversabilityMap` (its bilinear interpolation is the terrain), a
    :class:`~trav_env.maps.Terrain` (sampled at ``h``) or a :class:`Scenario`;
    ``start``/``goal`` are ``(x, y, theta)``, required with a map and optional
    otherwise; a start or goal in the NTA or out of bounds raises ValueError.

    ## Privileged API (on ``env.unwrapped``; agents rely on these names)
    ``scenario`` (the current :class:`Scenario`), ``spline`` (the
    :class:`BSplineSurface` of its map, ``fit`` from the config), ``limits``
    (:class:`RobotLimits`), ``config`` (the merged config dict), ``dt`` (control
    period, s), ``final_time`` (tf, s), ``state`` (copy of ``(x, y, theta)``,
    theta unwrapped), ``time`` (elapsed, s), ``control_from_action(action) ->
    (u1, u2)`` and ``action_from_control(control) -> action``.

    ## Arguments
    ``gym.make("trav_env:TravNav-v0", render_mode=None, **config)``: every key
    of :func:`trav_env.envs.config.default_config` (unknown keys and invalid
    values raise ValueError). ``render_mode`` is ``"rgb_array"`` or ``"human"``
    (a window only if matplotlib has an interactive backend).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 5}  # noqa: RUF012
    config_schema: ConfigSchema = TRAVNAV_SCHEMA

    def __init__(self, render_mode: str | None = None, **config: Any) -> None:
        self.config: dict[str, Any] = self.config_schema.make(
            {**config, "render_mode": render_mode}
        )
        c = self.config
        self.render_mode: str | None = c["render_mode"]
        self.limits = RobotLimits(
            max_speed=c["max_speed"],
            omega_max=c["omega_max"],
            speed_gain=c["speed_gain"],
            tau0=c["tau0"],
            tau1=c["tau1"],
        )
        self.final_time: float = c["final_time"]
        self.dt: float = c["final_time"] / c["num_intervals"]
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.dt}
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

        patch = c["patch_size"]
        b = c["bounds"]
        reach = math.hypot(b[1] - b[0], b[3] - b[2])
        gradient = 4.0 / c["h"]
        low = [-reach, -reach, -1.0, -1.0, 0.0, 0.0, -gradient, -gradient, 0.0]
        high = [reach, reach, 1.0, 1.0, c["max_speed"], 1.0, gradient, gradient, c["time_limit"]]
        self._low = np.array(low + [0.0] * patch**2, dtype=np.float32)
        self._high = np.array(high + [1.0] * patch**2, dtype=np.float32)
        self._goal_mode = c["obs_mode"] == "goal"
        if self._goal_mode:
            # only goal-mode envs have compute_reward: SB3 takes its presence for a GoalEnv
            self.compute_reward = self.goal_reward
            self._low[:4] = -1.0  # (sin theta, cos theta, 0, 0) instead of the goal entries
            self._high[:4] = 1.0
            position = spaces.Box(np.array([b[0], b[2]]), np.array([b[1], b[3]]), dtype=np.float64)
            self.observation_space = spaces.Dict(
                {
                    "observation": spaces.Box(self._low, self._high, dtype=np.float32),
                    "achieved_goal": position,
                    "desired_goal": position,
                }
            )
        else:
            self.observation_space = spaces.Box(self._low, self._high, dtype=np.float32)
        self._position_low = np.array([b[0], b[2]])
        self._position_high = np.array([b[1], b[3]])

        ticks = (np.arange(patch) - 0.5 * (patch - 1)) * c["patch_spacing"]
        ahead, left = np.meshgrid(ticks, ticks, indexing="ij")
        self._patch_offsets = np.ascontiguousarray(np.stack([ahead.ravel(), left.ravel()], axis=1))
        self._obs = np.zeros(self._low.shape, dtype=np.float32)

        self._substeps: int = c["substeps"]
        self._substep_dt = self.dt / self._substeps
        self._substep_budget = math.ceil(c["time_limit"] / self._substep_dt - 1e-9)
        self._clip_speed = c["speed_limit_mode"] == "clip"
        self._tau1 = c["tau1"]
        self._max_speed, self._omega_max = c["max_speed"], c["omega_max"]
        self._goal_tolerance = c["goal_tolerance"]
        self._reward_weights = tuple(
            c[k]
            for k in (
                "w_control",
                "w_traversability",
                "w_speed_excess",
                "w_progress",
                "success_bonus",
                "nta_penalty",
                "out_of_bounds_penalty",
            )
        )
        self._paper: Scenario | None = None
        self._spline_map: TraversabilityMap | None = None
        self._renderer = None
        self._window = None
        self.scenario: Scenario | None = None
        self.spline: BSplineSurface | None = None

    # ------------------------------------------------------------------ public API

    @property
    def state(self) -> NDArray[np.float64]:
        """Copy of the robot state ``(x, y, theta)``: metres, metres, radians (unwrapped)."""
        return np.array([self._x, self._y, self._theta])

    @property
    def time(self) -> float:
        """Elapsed time of the episode, s."""
        return self._substeps_done * self._substep_dt

    def control_from_action(self, action: ArrayLike) -> tuple[float, float]:
        """``(u1, u2)`` in (m/s, rad/s) of an action (clipped into ``[-1, 1]^2``)."""
        if type(action) is np.ndarray and action.shape == (2,):
            a_speed, a_turn = action.tolist()
        else:
            a = np.asarray(action, dtype=float)
            if a.shape != (2,):
                raise ValueError(f"action must have shape (2,), got {a.shape}: {action!r}")
            a_speed, a_turn = a.tolist()
        if not (math.isfinite(a_speed) and math.isfinite(a_turn)):
            raise ValueError(f"action must be finite, got {action!r}")
        a_speed = -1.0 if a_speed < -1.0 else (1.0 if a_speed > 1.0 else a_speed)
        a_turn = -1.0 if a_turn < -1.0 else (1.0 if a_turn > 1.0 else a_turn)
        return 0.5 * (a_speed + 1.0) * self._max_speed, a_turn * self._omega_max

    def action_from_control(self, control: ArrayLike) -> NDArray[np.float32]:
        """The action in ``[-1, 1]^2`` (float32) of ``(u1, u2)``, clipped into the box."""
        u = np.asarray(control, dtype=float)
        if u.shape != (2,) or not np.all(np.isfinite(u)):
            raise ValueError(f"control must be 2 finite numbers (u1, u2), got {control!r}")
        action = np.array([2.0 * u[0] / self.limits.max_speed - 1.0, u[1] / self.limits.omega_max])
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    # ------------------------------------------------------------------ gym API

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        self.scenario = self._make_scenario(options or {})
        if self.spline is None or self._spline_map is not self.scenario.map:
            # a map is immutable: its spline is rebuilt only for a new map
            self.spline = BSplineSurface.from_map(self.scenario.map, fit=self.config["fit"])
            self._spline_map = self.scenario.map
        start, goal = self.scenario.start, self.scenario.goal
        self._x, self._y, self._theta = float(start[0]), float(start[1]), float(start[2])
        self._goal_x, self._goal_y = float(goal[0]), float(goal[1])
        self._desired_goal = np.clip(
            (self._goal_x, self._goal_y), self._position_low, self._position_high
        )
        self._pack_episode()
        self._bounds = self.scenario.map.bounds
        self._terrain_at = self.scenario.terrain.value_at
        self._traversability = self._terrain_at(self._x, self._y)
        self._speed_limit = self.limits.speed_limit(self._traversability)
        self._distance = math.hypot(self._goal_x - self._x, self._goal_y - self._y)
        self._substeps_done = 0
        self._path_x, self._path_y = [self._x], [self._y]
        if self._renderer is not None:
            self._renderer.start_episode(self.scenario)
        observation = self._observation()
        info = {
            "scenario": self.scenario.name,
            "speed_limit": self._speed_limit,
            "traversability": self._traversability,
            "distance_to_goal": self._distance,
        }
        if self.render_mode == "human":
            self.render()
        return observation, info

    def step(self, action: ArrayLike) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self.scenario is None:
            raise RuntimeError("call reset() before step()")
        speed_command, turn_rate = self.control_from_action(action)
        speed_limit, t_node, s_node = self._speed_limit, self._traversability, self._spline_value
        speed_excess = speed_command - speed_limit if speed_command > speed_limit else 0.0
        speed = speed_command - speed_excess if self._clip_speed else speed_command

        x0, y0, goal_x, goal_y = self._x, self._y, self._goal_x, self._goal_y
        x, y, theta, t_max = x0, y0, self._theta, t_node
        x_lo, x_hi, y_lo, y_hi = self._bounds
        nta = out_of_bounds = success = False
        substeps, substep_dt, terrain_at = 0, self._substep_dt, self._terrain_at
        for _ in range(self._substeps):
            x, y, theta = dubins_exact_step(x, y, theta, speed, turn_rate, substep_dt)
            substeps += 1
            t_here = terrain_at(x, y)
            t_max = t_here if t_here > t_max else t_max
            if not (x_lo <= x <= x_hi and y_lo <= y <= y_hi):
                out_of_bounds = True
                break
            if t_here > self._tau1:
                nta = True
                break
            if math.hypot(goal_x - x, goal_y - y) <= self._goal_tolerance:
                success = True
                break
        self._x, self._y, self._theta, self._traversability = x, y, theta, t_here
        self._substeps_done += substeps
        self._speed_limit = self.limits.speed_limit(t_here)
        distance = math.hypot(goal_x - x, goal_y - y)

        w_control, w_traversability, w_excess, w_progress, bonus, nta_penalty, oob_penalty = (
            self._reward_weights
        )
        cost_control = speed * speed + turn_rate * turn_rate
        reward_stage = -(w_control * cost_control + w_traversability * t_node) * self.dt
        reward_excess = 0.0 if self._clip_speed else -w_excess * speed_excess * self.dt
        reward_terminal = -nta_penalty if nta else (-oob_penalty if out_of_bounds else 0.0)
        reward_progress = w_progress * (self._distance - distance)
        reward_success = bonus if success else 0.0
        self._distance = distance
        terminated = nta or out_of_bounds or success
        truncated = not terminated and self._substeps_done >= self._substep_budget

        observation = self._observation()
        info = {
            "is_success": success,
            "nta": nta,
            "out_of_bounds": out_of_bounds,
            "speed_limit": speed_limit,
            "speed_excess": speed_excess,
            "speed": speed,
            "turn_rate": turn_rate,
            "traversability": t_here,
            "max_traversability": t_max,
            "cost_control": cost_control,
            "cost_traversability": t_node,
            "spline_traversability": s_node,
            "reward_stage": reward_stage,
            "reward_speed_excess": reward_excess,
            "reward_terminal": reward_terminal,
            "reward_progress": reward_progress,
            "reward_success": reward_success,
            "distance_to_goal": distance,
            "previous_position": (x0, y0),
            "time": self._substeps_done * self._substep_dt,
        }
        observation, reward = self._finish_step(observation, info)
        if self.render_mode is not None:
            self._path_x.append(x)
            self._path_y.append(y)
            if self.render_mode == "human":
                self.render()
        return observation, reward, terminated, truncated, info

    def _finish_step(self, observation: Any, info: dict[str, Any]) -> tuple[Any, float]:
        """The step's ``(observation, reward)`` from the new ``observation`` and the step
        ``info`` (reward terms in the class doc); a subclass may extend both and ``info``."""
        if self._goal_mode:
            return observation, self.goal_reward(
                observation["achieved_goal"], observation["desired_goal"], info
            )
        return observation, (
            info["reward_stage"]
            + info["reward_speed_excess"]
            + info["reward_terminal"]
            + info["reward_progress"]
            + info["reward_success"]
        )

    def goal_reward(
        self, achieved_goal: ArrayLike, desired_goal: ArrayLike, info: Mapping | Sequence[Mapping]
    ) -> float | NDArray[np.float64]:
        """The step reward for goal positions ``(..., 2)`` (metres), batched over leading axes.

        ``info`` is the step's info dict, or an array/sequence of them (one per
        batch entry). The goal-free terms (``reward_stage``, ``reward_speed_excess``,
        ``reward_terminal``) come from ``info``; the progress from
        ``info["previous_position"]`` to ``achieved_goal`` and the success bonus are
        recomputed for ``desired_goal``.
        """
        achieved = np.asarray(achieved_goal, dtype=float)
        desired = np.asarray(desired_goal, dtype=float)
        rows = read_step_infos(
            info,
            lambda i: (
                i["reward_stage"] + i["reward_speed_excess"] + i["reward_terminal"],
                *i["previous_position"],
            ),
            "reward terms and 'previous_position'",
        )
        shape = np.broadcast_shapes(achieved.shape, desired.shape)[:-1]
        previous = rows[:, 1:].reshape(*shape, 2)
        d_after = goal_distance(achieved, desired)
        reward = (
            rows[:, 0].reshape(shape)
            + self.config["w_progress"] * (goal_distance(previous, desired) - d_after)
            + self._success_bonus(d_after)
        )
        return float(reward) if reward.ndim == 0 else reward

    def _success_bonus(self, distance: ArrayLike) -> NDArray[np.float64]:
        """The success bonus at distances to the goal ``distance`` (metres), any shape."""
        c = self.config
        return np.where(np.asarray(distance) <= c["goal_tolerance"], c["success_bonus"], 0.0)

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self.scenario is None:
            raise RuntimeError("call reset() before render()")
        if self._renderer is None:
            from trav_env.envs.rendering import EpisodeRenderer

            self._renderer = EpisodeRenderer(
                self.config["render_size"], self.limits.tau1, self.config["goal_tolerance"]
            )
            self._renderer.start_episode(self.scenario)
        frame = self._renderer.frame(self._path_x, self._path_y, self._theta)
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            from trav_env.envs.rendering import HumanWindow

            self._window = HumanWindow(self.metadata["render_fps"])
        self._window.show(frame)
        return None

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None
        self._renderer = None

    # ------------------------------------------------------------------ internals

    def _pack_episode(self) -> None:
        """Pack the episode's fixed arrays for :func:`_observe` (layout in its docstring)."""
        coef = self.spline.coefficients
        m = self.scenario.map
        header = [
            self._low.size,
            self._patch_offsets.shape[0],
            *coef.shape,
            *m.shape,
            self.spline.x[0],
            self.spline.y[0],
            1.0 / self.spline.h,
            self._goal_x,
            self._goal_y,
            float(self._goal_mode),
        ]
        self._packed = np.concatenate(
            [
                np.array(header, dtype=float),
                self._low,
                self._high,
                self._patch_offsets.ravel(),
                np.zeros(5),
                coef.ravel(),
                m.values.ravel(),
                m.x,
                m.y,
            ]
        )

    def _observation(self) -> Any:
        time_left = (self._substep_budget - self._substeps_done) * self._substep_dt
        self._spline_value = _observe(
            self._obs,
            self._packed,
            self._x,
            self._y,
            self._theta,
            self._speed_limit,
            time_left,
        )
        if not self._goal_mode:
            return self._obs.copy()
        return {
            "observation": self._obs.copy(),
            "achieved_goal": np.clip((self._x, self._y), self._position_low, self._position_high),
            "desired_goal": self._desired_goal.copy(),
        }

    def _make_scenario(self, options: Mapping[str, Any]) -> Scenario:
        unknown = sorted(set(options) - {"map", "start", "goal"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid: ['goal', 'map', 'start']")
        source = options.get("map")
        if source is not None and not isinstance(source, Scenario):
            if "start" not in options or "goal" not in options:
                raise ValueError("reset option 'map' needs 'start' and 'goal' (x, y, theta) too")
            terrain, traversability_map = self._terrain_and_map(source)
            base = Scenario(terrain, traversability_map, np.zeros(3), np.zeros(3), "custom")
        elif source is not None:
            base = source
        if source is not None:
            # the observation space (goal positions, relative-goal range) is declared over
            # the config's bounds: a map beyond them would be observed clipped
            inner, outer = base.map.bounds, self.config["bounds"]
            if not (
                outer[0] <= inner[0]
                and inner[1] <= outer[1]
                and outer[2] <= inner[2]
                and inner[3] <= outer[3]
            ):
                raise ValueError(
                    f"reset option 'map' has bounds {tuple(inner)}, beyond the env's bounds "
                    f"{tuple(outer)} (config 'bounds', over which the observations are declared)"
                )
        elif self.config["scenario"] == "paper":
            if self._paper is None:
                self._paper = paper_scenario(h=self.config["h"])
            base = self._paper
        else:
            base = self._random_scenario()
        if "start" not in options and "goal" not in options:
            return base
        bounds, tau1 = base.map.bounds, self.limits.tau1
        start = check_endpoint(
            options.get("start", base.start), base.terrain, bounds, tau1, "start"
        )
        goal = check_endpoint(options.get("goal", base.goal), base.terrain, bounds, tau1, "goal")
        return Scenario(base.terrain, base.map, start, goal, base.name)

    def _terrain_and_map(self, source: Any) -> tuple[Terrain, TraversabilityMap]:
        if isinstance(source, TraversabilityMap):
            return source.terrain(), source
        if isinstance(source, Terrain):
            return source, TraversabilityMap.from_terrain(source, h=self.config["h"])
        raise ValueError(
            f"reset option 'map' must be a TraversabilityMap, a Terrain or a Scenario, "
            f"got {type(source).__name__}"
        )

    def _random_scenario(self) -> Scenario:
        c = self.config
        seeds = c["terrain_seeds"]
        kwargs = dict(
            bounds=c["bounds"],
            h=c["h"],
            octaves=c["octaves"],
            scale=c["terrain_scale"],
            tau0=c["tau0"],
            tau1=c["tau1"],
            epsilon=c["epsilon"],
            min_distance=c["min_distance"],
            border_margin=c["border_margin"],
        )
        if seeds is None:
            return random_scenario(self.np_random, **kwargs)
        tried = []
        for _ in range(20):
            terrain_seed = seeds[int(self.np_random.integers(len(seeds)))]
            try:
                return random_scenario(self.np_random, terrain_seed=terrain_seed, **kwargs)
            except RuntimeError:
                tried.append(terrain_seed)
        raise RuntimeError(
            f"terrain seeds {sorted(set(tried))} give no solvable start/goal pair; "
            f"relax min_distance, tau0 or border_margin"
        )
