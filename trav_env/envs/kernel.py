"""The step of ``TravNav`` and ``TravTrack`` as one compiled call: physics, rewards,
observation.

Everything fixed during an episode is packed in one float64 *episode* array: the
:data:`EPISODE` header (named fields, offsets of the arrays that follow) and those arrays
(observation bounds, patch offsets, spline control points, map values, the reference
plan). Everything that changes is a :data:`STATE` array. :func:`step` advances one
episode by one control period and writes the observation and an :data:`INFO` array;
:func:`step_batch` does it for many episodes (the native vector env). Both envs, single
and batched, run these two functions: there is one copy of the physics
(:func:`trav_env.physics.advance`), of the rewards and of the observation.

A step is two halves, the period's physics (:func:`_move`) and what follows from it
(:func:`_conclude`: observation, rewards, info). :func:`step_batch` interleaves them
across rows so that one row's physics runs while the cache lines the previous row's
observation will read (found from its new pose and requested by
:func:`~trav_env.prefetch.prefetch`) arrive: with a thousand sub-envs the rows do not
fit in cache, and each step would otherwise wait for them.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from trav_env.compiled_terrain import PARAMETERS as TERRAIN_PARAMETERS
from trav_env.compiled_terrain import (
    bilinear_value_and_gradient_at,
    bilinear_value_at,
    terrain_value_and_gradient,
)
from trav_env.layout import Layout, record_view
from trav_env.physics import (
    EVENT_GOAL,
    EVENT_NTA,
    EVENT_OUT_OF_BOUNDS,
    PERIOD,
    PHYSICS,
    advance,
    speed_limit,
)
from trav_env.prefetch import prefetch, prefetch_range
from trav_env.spline import surface_point

__all__ = [
    "EPISODE",
    "GEODESIC_FIELDS",
    "GOAL_HEAD",
    "INFO",
    "REWARD_TERMS",
    "STATE",
    "TRACKING_HEAD",
    "VECTOR_HEAD",
    "action_to_control",
    "episode_view",
    "goal_distance",
    "info_view",
    "observe",
    "start",
    "state_view",
    "step",
    "step_batch",
]

#: The reward terms, each a per-unit-weight contribution; the reward is the sum of each
#: term times the config key of the same name (both envs; a term an env does not use
#: has weight 0 there). Times ``dt`` are the period's (shorter if it ends at an event).
REWARD_TERMS = (
    "control_cost",  # -(u1^2 + u2^2) dt: applied controls (u1 the period's mean speed)
    "traversability_cost",  # -T(x_k) dt: the true terrain at the period's start node
    "speed_excess_cost",  # -integral of max(u1 - limit(T(x(t))), 0) dt, m (penalize mode)
    "progress_reward",  # d_k - d_{k+1}: decrease of the distance to the goal, m
    "success_reward",  # 1 on reaching the goal
    "nta_penalty",  # -1 on entering the NTA
    "out_of_bounds_penalty",  # -1 on leaving the bounds
    "timeout_penalty",  # -1 at the time limit without success
    "tracking_cost",  # TravTrack: -min(|p - p_ref|, tracking_clip)^2 dt
    "heading_cost",  # TravTrack: -wrap(theta_ref - theta)^2 dt
    "early_end_penalty",  # TravTrack: -(time left) x the largest tracking cost rate, on NTA
    # or out of bounds: ending early never pays
)

#: The per-episode header; array fields hold the offset of an array in the episode.
EPISODE = Layout(
    "episode",
    [
        ("physics", PHYSICS),
        ("terrain", TERRAIN_PARAMETERS),
        ("terrain_x", 1),  # offset of a raster terrain's x axis (the values are apart)
        ("terrain_nx", 1),
        ("terrain_y", 1),
        ("terrain_ny", 1),
        ("dt", 1),  # control period, s
        ("period_budget", 1),  # periods before truncation
        ("omega_max", 1),
        ("steering_bias", 1),  # added to the commanded turn rate, rad/s (a perturbation)
        ("weights", len(REWARD_TERMS)),
        ("tracking_clip", 1),  # m
        ("worst_tracking_rate", 1),  # largest tracking cost per second (early_end_penalty)
        ("goal_mode", 1),  # 1: goal-free head (HER)
        ("obs_size", 1),
        ("obs_low", 1),  # offset of (obs_size,) lower bounds
        ("obs_high", 1),  # offset of (obs_size,) upper bounds
        ("patch_count", 1),
        ("patch", 1),  # offset of (patch_count, 2) body-frame offsets (ahead, left), m
        ("coarse_count", 1),
        ("coarse", 1),  # offset of (coarse_count, 2) offsets of the coarse patch
        ("coef", 1),  # offset of the spline's control points
        ("coef_nx", 1),
        ("coef_ny", 1),
        ("spline_x0", 1),
        ("spline_y0", 1),
        ("spline_inv_h", 1),
        ("map", 1),  # offset of the map values (nx, ny)
        ("pooled", 1),  # offset of the max-pooled map (coarse patch), same shape
        ("geodesic", 1),  # offset of the geodesic distance to the goal, map-shaped (0: none)
        ("geodesic_observed", 1),  # 1: the observation carries GEODESIC_FIELDS
        ("map_nx", 1),
        ("map_ny", 1),
        ("map_x0", 1),
        ("map_y0", 1),
        ("map_inv_h", 1),
        ("reference_nodes", 1),  # 0: no reference (TravNav)
        ("reference", 1),  # offset of the reference: t (n,), X (n, 3), U (n, 2)
        ("preview_count", 1),
        ("preview", 1),  # offset of (preview_count,) preview times ahead, s
    ],
)

#: What changes during an episode.
STATE = Layout(
    "state",
    [
        ("x", 1),
        ("y", 1),
        ("theta", 1),  # unwrapped, rad
        ("time", 1),  # s
        ("periods", 1),  # control periods taken
        ("distance", 1),  # to the goal, m
        ("traversability", 1),  # true T at the robot
        ("speed_limit", 1),  # eq. (9) at the robot, m/s
        ("spline_value", 1),  # S at the robot
        ("done", 1),  # 1 once terminated or truncated
    ],
)

#: What :func:`step` reports (after the state, in its ``work`` array); the env's ``info``
#: dict is built from it.
INFO = Layout(
    "info",
    [
        ("period", PERIOD),  # trav_env.physics.PERIOD fields
        ("speed_command", 1),  # u1 commanded, m/s
        ("speed", 1),  # mean applied speed over the period, m/s
        ("turn_rate", 1),  # u2, rad/s
        ("rewards", len(REWARD_TERMS)),  # weighted terms
        ("reward", 1),
        ("terminated", 1),
        ("truncated", 1),
        ("distance_to_goal", 1),
        ("previous_x", 1),
        ("previous_y", 1),
        ("cost_control", 1),  # u1^2 + u2^2: the paper's control term
        ("cost_traversability", 1),  # T at the node: the paper's map term, on the terrain
        ("spline_traversability", 1),  # S at the node: the paper's map term, on the spline
        ("tracking_error", 1),  # TravTrack, m
        ("heading_error", 1),  # TravTrack, rad
    ],
)

#: Observation entries before the patch, ``obs_mode="vector"``.
VECTOR_HEAD = Layout(
    "vector_head",
    [
        ("goal_ahead", 1),  # goal in the body frame, m
        ("goal_left", 1),
        ("goal_bearing_sin", 1),  # of the bearing to the goal
        ("goal_bearing_cos", 1),
        ("speed_limit", 1),  # eq. (9) on the true terrain at the robot, m/s
        ("spline_value", 1),  # S at the robot
        ("spline_dx", 1),  # dS/dx, 1/m
        ("spline_dy", 1),
        ("time_left", 1),  # s
    ],
)
#: Observation entries before the patch, ``obs_mode="goal"`` (the goal is apart, for HER).
GOAL_HEAD = Layout(
    "goal_head",
    [
        ("heading_sin", 1),
        ("heading_cos", 1),
        ("speed_limit", 1),
        ("spline_value", 1),
        ("spline_dx", 1),
        ("spline_dy", 1),
        ("time_left", 1),
    ],
)
#: TravTrack's entries after the patches: the reference now, then previewed states.
TRACKING_HEAD = Layout(
    "tracking_head",
    [
        ("reference_ahead", 1),  # reference position now, body frame, m
        ("reference_left", 1),
        ("heading_error", 1),  # wrap(theta_ref - theta), rad
        ("reference_speed", 1),  # u1_ref now, m/s
        ("reference_turn_rate", 1),  # u2_ref now, rad/s
    ],
)
#: Entries after the patches with ``geodesic_observation``: the direction of steepest
#: descent of the geodesic distance in the body frame (a unit vector, 0 where the field is
#: flat) and the geodesic distance to the goal, m.
GEODESIC_FIELDS = Layout(
    "geodesic_fields",
    [("geodesic_ahead", 1), ("geodesic_left", 1), ("geodesic_distance", 1)],
)
#: Entries per previewed reference state: ahead, left (m), heading difference (rad).
PREVIEW_WIDTH = 3

_E = EPISODE.at  # offsets of the fields handed on as arrays
_I = INFO.at
_EPISODE_DTYPE, _STATE_DTYPE, _INFO_DTYPE = EPISODE.dtype, STATE.dtype, INFO.dtype
_STATE_SIZE, _PHYSICS_SIZE, _PERIOD_SIZE = STATE.size, PHYSICS.size, PERIOD.size
_V = VECTOR_HEAD.at
_G = GOAL_HEAD.at
_T = TRACKING_HEAD.at
_GF = GEODESIC_FIELDS.at
_R = {name: i for i, name in enumerate(REWARD_TERMS)}
_R_CONTROL, _R_TRAVERSABILITY = _R["control_cost"], _R["traversability_cost"]
_R_EXCESS = _R["speed_excess_cost"]
_R_PROGRESS, _R_SUCCESS, _R_NTA = _R["progress_reward"], _R["success_reward"], _R["nta_penalty"]
_R_OOB, _R_TIMEOUT = _R["out_of_bounds_penalty"], _R["timeout_penalty"]
_R_TRACKING, _R_HEADING = _R["tracking_cost"], _R["heading_cost"]
_R_EARLY = _R["early_end_penalty"]
_NUM_TERMS = len(REWARD_TERMS)


@numba.njit(cache=True)
def episode_view(episode: NDArray[np.float64]) -> np.void:
    """The :data:`EPISODE` header of ``episode`` by name (as
    :func:`~trav_env.physics.physics_view`): ``physics`` a
    :data:`~trav_env.physics.PHYSICS` record, ``terrain`` and ``weights`` arrays, the
    array fields the offsets (floats) of the arrays further on in ``episode``."""
    return record_view(episode, _EPISODE_DTYPE)


@numba.njit(cache=True)
def state_view(state: NDArray[np.float64]) -> np.void:
    """The :data:`STATE` fields of ``state`` (or of a ``work`` array) by name (as
    :func:`episode_view`)."""
    return record_view(state, _STATE_DTYPE)


@numba.njit(cache=True)
def info_view(info: NDArray[np.float64]) -> np.void:
    """The :data:`INFO` fields of ``info`` (a ``work`` array after its state) by name (as
    :func:`episode_view`): ``period`` a :data:`~trav_env.physics.PERIOD` record,
    ``rewards`` an array."""
    return record_view(info, _INFO_DTYPE)


@numba.njit(cache=True)
def action_to_control(
    a_speed: float, a_turn: float, max_speed: float, omega_max: float
) -> tuple[float, float]:
    """``(u1, u2)`` (m/s, rad/s) of an action in ``[-1, 1]^2`` (clipped into it)."""
    a_speed = min(max(a_speed, -1.0), 1.0)
    a_turn = min(max(a_turn, -1.0), 1.0)
    return 0.5 * (a_speed + 1.0) * max_speed, a_turn * omega_max


@numba.njit(cache=True)
def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(cache=True)
def _reference_at(
    episode: NDArray[np.float64], e: np.void, time: float
) -> tuple[float, float, float, float, float]:
    """The reference at ``time`` s (``e``: the episode's header): states linear between
    nodes, controls first-order hold, held outside ``[t_0, t_N]`` (as
    :meth:`trav_env.plans.PlanResult.at`)."""
    n = int(e.reference_nodes)
    o = int(e.reference)
    t = episode[o : o + n]
    X = episode[o + n : o + 4 * n].reshape((n, 3))
    U = episode[o + 4 * n : o + 6 * n].reshape((n, 2))
    if time <= t[0]:
        return X[0, 0], X[0, 1], X[0, 2], U[0, 0], U[0, 1]
    if time >= t[n - 1]:
        return X[n - 1, 0], X[n - 1, 1], X[n - 1, 2], U[n - 1, 0], U[n - 1, 1]
    k = min(max(np.searchsorted(t, time, side="right") - 1, 0), n - 2)
    s = (time - t[k]) / (t[k + 1] - t[k])
    return (
        X[k, 0] + s * (X[k + 1, 0] - X[k, 0]),
        X[k, 1] + s * (X[k + 1, 1] - X[k, 1]),
        X[k, 2] + s * (X[k + 1, 2] - X[k, 2]),
        U[k, 0] + s * (U[k + 1, 0] - U[k, 0]),
        U[k, 1] + s * (U[k + 1, 1] - U[k, 1]),
    )


@numba.njit(cache=True)
def goal_distance(episode: NDArray[np.float64], x: float, y: float) -> float:
    """The progress reward's distance to the goal from ``(x, y)``, metres: the geodesic field
    interpolated bilinearly (``progress_metric="geodesic"``), else the straight line; from
    the position clipped into the bounds (as goal observations are), so that goal mode's
    ``compute_reward`` recomputes exactly this progress."""
    return _goal_distance(episode, episode_view(episode), x, y)


@numba.njit(cache=True)
def _goal_distance(episode: NDArray[np.float64], e: np.void, x: float, y: float) -> float:
    """:func:`goal_distance`, given the episode's header ``e``."""
    if int(e.geodesic) == 0:
        ph = e.physics
        cx = min(max(x, ph.x_min), ph.x_max)
        cy = min(max(y, ph.y_min), ph.y_max)
        return np.hypot(ph.goal_x - cx, ph.goal_y - cy)
    return _geodesic_at(episode, e, x, y)[0]


@numba.njit(cache=True)
def _geodesic_at(
    episode: NDArray[np.float64], e: np.void, x: float, y: float
) -> tuple[float, float, float]:
    """The geodesic field (bilinear) and its gradient at ``(x, y)`` clipped into the bounds:
    ``(distance m, d/dx, d/dy)`` (``e``: the episode's header). The episode must have a
    field."""
    ph = e.physics
    cx = min(max(x, ph.x_min), ph.x_max)
    cy = min(max(y, ph.y_min), ph.y_max)
    at = int(e.geodesic)
    nx, ny = int(e.map_nx), int(e.map_ny)
    field = episode[at : at + nx * ny].reshape((nx, ny))
    return bilinear_value_and_gradient_at(field, e.map_x0, e.map_y0, e.map_inv_h, cx, cy)


@numba.njit(cache=True)
def _sample_patch(
    episode: NDArray[np.float64],
    e: np.void,
    grid_at: int,
    offsets_at: int,
    count: int,
    x: float,
    y: float,
    c: float,
    s: float,
    out: NDArray[np.float32],
    start: int,
) -> None:
    """Bilinear samples of a map-shaped grid on the rotated patch; outside the map: 1."""
    nx, ny = int(e.map_nx), int(e.map_ny)
    x0, y0, inv_h = e.map_x0, e.map_y0, e.map_inv_h
    x1, y1 = x0 + (nx - 1) / inv_h, y0 + (ny - 1) / inv_h
    values = episode[grid_at : grid_at + nx * ny].reshape((nx, ny))
    offsets = episode[offsets_at : offsets_at + 2 * count].reshape((count, 2))
    for k in range(count):
        px = x + c * offsets[k, 0] - s * offsets[k, 1]
        py = y + s * offsets[k, 0] + c * offsets[k, 1]
        if x0 <= px <= x1 and y0 <= py <= y1:
            out[start + k] = bilinear_value_at(values, x0, y0, inv_h, px, py)
        else:
            out[start + k] = 1.0


@numba.njit(cache=True)
def observe(
    episode: NDArray[np.float64], state: NDArray[np.float64], out: NDArray[np.float32]
) -> tuple[float, float]:
    """Write the observation of ``state`` into ``out`` (clipped into its bounds); return the
    tracking error (m) and heading error (rad) to the reference (0 without one).

    Also stores ``S`` at the robot in ``state``."""
    return _observe(episode, episode_view(episode), state_view(state), out)


@numba.njit(cache=True)
def _observe(
    episode: NDArray[np.float64], e: np.void, state: np.void, out: NDArray[np.float32]
) -> tuple[float, float]:
    """:func:`observe`, given the episode's header ``e`` and the :data:`STATE` record."""
    x, y, theta = state.x, state.y, state.theta
    c, s = np.cos(theta), np.sin(theta)
    at, nx, ny = int(e.coef), int(e.coef_nx), int(e.coef_ny)
    value, d_x, d_y, _, _, _ = surface_point(
        episode[at : at + nx * ny].reshape((nx, ny)),
        e.spline_x0,
        e.spline_y0,
        e.spline_inv_h,
        x,
        y,
    )
    state.spline_value = value
    time_left = max(e.period_budget * e.dt - state.time, 0.0)
    if e.goal_mode != 0.0:
        out[_G.heading_sin], out[_G.heading_cos] = s, c
        out[_G.speed_limit], out[_G.spline_value] = state.speed_limit, value
        out[_G.spline_dx], out[_G.spline_dy], out[_G.time_left] = d_x, d_y, time_left
        head = _G.size
    else:
        dx = e.physics.goal_x - x
        dy = e.physics.goal_y - y
        ahead, left = c * dx + s * dy, -s * dx + c * dy
        dist = np.hypot(ahead, left)
        out[_V.goal_ahead], out[_V.goal_left] = ahead, left
        out[_V.goal_bearing_sin] = left / dist if dist > 0.0 else 0.0
        out[_V.goal_bearing_cos] = ahead / dist if dist > 0.0 else 1.0
        out[_V.speed_limit], out[_V.spline_value] = state.speed_limit, value
        out[_V.spline_dx], out[_V.spline_dy], out[_V.time_left] = d_x, d_y, time_left
        head = _V.size
    patch = int(e.patch_count)
    _sample_patch(episode, e, int(e.map), int(e.patch), patch, x, y, c, s, out, head)
    coarse = int(e.coarse_count)
    if coarse > 0:
        _sample_patch(
            episode,
            e,
            int(e.pooled),
            int(e.coarse),
            coarse,
            x,
            y,
            c,
            s,
            out,
            head + patch,
        )
    o = head + patch + coarse
    if e.geodesic_observed != 0.0:
        distance, d_x, d_y = _geodesic_at(episode, e, x, y)
        norm = np.hypot(d_x, d_y)
        if norm > 0.0:  # steepest descent, in the body frame
            out[o + _GF.geodesic_ahead] = -(c * d_x + s * d_y) / norm
            out[o + _GF.geodesic_left] = -(-s * d_x + c * d_y) / norm
        else:
            out[o + _GF.geodesic_ahead] = out[o + _GF.geodesic_left] = 0.0
        out[o + _GF.geodesic_distance] = distance
        o += _GF.size
    tracking_error = heading_error = 0.0
    if e.reference_nodes > 0:
        time = state.time
        rx, ry, rth, ru1, ru2 = _reference_at(episode, e, time)
        dx, dy = rx - x, ry - y
        heading_error = _wrap(rth - theta)
        tracking_error = np.hypot(dx, dy)
        out[o + _T.reference_ahead] = c * dx + s * dy
        out[o + _T.reference_left] = -s * dx + c * dy
        out[o + _T.heading_error] = heading_error
        out[o + _T.reference_speed], out[o + _T.reference_turn_rate] = ru1, ru2
        o += _T.size
        count, preview_at = int(e.preview_count), int(e.preview)
        times = episode[preview_at : preview_at + count]
        for k in range(count):
            px, py, pth, _, _ = _reference_at(episode, e, time + times[k])
            dx, dy = px - x, py - y
            out[o + PREVIEW_WIDTH * k] = c * dx + s * dy
            out[o + PREVIEW_WIDTH * k + 1] = -s * dx + c * dy
            out[o + PREVIEW_WIDTH * k + 2] = _wrap(pth - theta)
    n = int(e.obs_size)
    low_at, high_at = int(e.obs_low), int(e.obs_high)
    for k in range(n):
        out[k] = min(max(out[k], episode[low_at + k]), episode[high_at + k])
    return tracking_error, heading_error


@numba.njit(cache=True)
def step(
    episode: NDArray[np.float64],
    terrain: NDArray[np.float64],
    work: NDArray[np.float64],
    obs: NDArray[np.float32],
    a_speed: float,
    a_turn: float,
) -> None:
    """One control period of an episode: the action ``(a_speed, a_turn)`` in ``[-1, 1]^2``
    (finite), the physics of :func:`trav_env.physics.advance`, the reward terms of
    :data:`REWARD_TERMS`, the observation.

    Args:
        episode: the episode array (:func:`pack_episode`).
        terrain: a raster terrain's values (its axes are in ``episode``); ``(1, 1)`` for
            a Perlin terrain.
        work: the :data:`STATE` fields, then the :data:`INFO` fields; both are written
            (1-d C-contiguous float64, as ``episode``).
        obs: the observation, written.
    """
    e = episode_view(episode)
    _move(episode, e, terrain, work, a_speed, a_turn)
    _conclude(episode, e, work, obs)


@numba.njit(cache=True)
def _move(
    episode: NDArray[np.float64],
    e: np.void,
    terrain: NDArray[np.float64],
    work: NDArray[np.float64],
    a_speed: float,
    a_turn: float,
) -> None:
    """The first half of :func:`step`: the period's physics and the new state, with the
    info fields the second half (:func:`_conclude`) reads (``e``: the episode's header)."""
    ph = e.physics
    state = state_view(work)
    info = info_view(work[_STATE_SIZE:])
    period = info.period
    omega_max = e.omega_max
    speed_command, turn_rate = action_to_control(a_speed, a_turn, ph.max_speed, omega_max)
    turn_rate = min(max(turn_rate + e.steering_bias, -omega_max), omega_max)
    info.speed_command, info.turn_rate = speed_command, turn_rate
    info.previous_x, info.previous_y = state.x, state.y
    info.spline_traversability = state.spline_value  # S at the node, before it moves
    tx, ty = int(e.terrain_x), int(e.terrain_y)
    advance(
        episode[_E.terrain : _E.terrain + TERRAIN_PARAMETERS],
        terrain,
        episode[tx : tx + int(e.terrain_nx)],
        episode[ty : ty + int(e.terrain_ny)],
        episode[_E.physics : _E.physics + _PHYSICS_SIZE],
        state.x,
        state.y,
        state.theta,
        speed_command,
        turn_rate,
        e.dt,
        work[_STATE_SIZE + _I.period : _STATE_SIZE + _I.period + _PERIOD_SIZE],
        np.empty((0, 5)),
    )
    state.x, state.y, state.theta = period.x, period.y, period.theta
    state.time += period.duration
    state.periods += 1.0
    state.traversability = period.traversability
    state.speed_limit = period.speed_limit
    distance = _goal_distance(episode, e, state.x, state.y)
    info.rewards[_R_PROGRESS] = state.distance - distance  # unweighted until _conclude
    state.distance = info.distance_to_goal = distance
    terminated = period.event != 0.0
    truncated = (not terminated) and state.periods >= e.period_budget - 1e-9
    state.done = 1.0 if (terminated or truncated) else 0.0
    info.terminated = 1.0 if terminated else 0.0
    info.truncated = 1.0 if truncated else 0.0


@numba.njit(cache=True)
def _conclude(
    episode: NDArray[np.float64], e: np.void, work: NDArray[np.float64], obs: NDArray[np.float32]
) -> None:
    """The second half of :func:`step`, after :func:`_move`: the observation, the reward
    terms and the rest of the info."""
    state = state_view(work)
    info = info_view(work[_STATE_SIZE:])
    period = info.period
    tracking_error, heading_error = _observe(episode, e, state, obs)
    duration = period.duration
    event = int(period.event)
    speed = period.distance / duration if duration > 0.0 else 0.0
    turn_rate = info.turn_rate
    cost_control = speed * speed + turn_rate * turn_rate
    terms = info.rewards
    terms[_R_CONTROL] = -cost_control * duration
    terms[_R_TRAVERSABILITY] = -period.start_traversability * duration
    terms[_R_EXCESS] = -period.speed_excess if e.physics.clip == 0.0 else 0.0
    terms[_R_SUCCESS] = 1.0 if event == EVENT_GOAL else 0.0
    terms[_R_NTA] = -1.0 if event == EVENT_NTA else 0.0
    terms[_R_OOB] = -1.0 if event == EVENT_OUT_OF_BOUNDS else 0.0
    terms[_R_TIMEOUT] = -1.0 if info.truncated != 0.0 else 0.0
    clip = e.tracking_clip
    terms[_R_TRACKING] = -(min(tracking_error, clip) ** 2) * duration
    terms[_R_HEADING] = -(heading_error**2) * duration
    failed = event in (EVENT_NTA, EVENT_OUT_OF_BOUNDS)
    time_left = max(e.period_budget * e.dt - state.time, 0.0)
    terms[_R_EARLY] = -time_left * e.worst_tracking_rate if failed else 0.0
    weights = e.weights
    reward = 0.0
    for k in range(_NUM_TERMS):
        terms[k] *= weights[k]
        reward += terms[k]
    info.speed = speed
    info.reward = reward
    info.cost_control = cost_control
    info.cost_traversability = period.start_traversability
    info.tracking_error = tracking_error
    info.heading_error = heading_error


@numba.njit(cache=True)
def start(
    episode: NDArray[np.float64],
    terrain: NDArray[np.float64],
    work: NDArray[np.float64],
    obs: NDArray[np.float32],
    x: float,
    y: float,
    theta: float,
) -> None:
    """Begin an episode at the start ``(x, y, theta)`` (m, m, rad): the :data:`STATE` and
    :data:`INFO` fields of ``work`` as a reset reports them (no period yet) and the
    observation ``obs``. ``episode`` and ``terrain`` as :func:`step`."""
    e = episode_view(episode)
    ph = e.physics
    state = state_view(work)
    info = info_view(work[_STATE_SIZE:])
    period = info.period
    tx, ty = int(e.terrain_x), int(e.terrain_y)
    t = terrain_value_and_gradient(
        episode[_E.terrain : _E.terrain + TERRAIN_PARAMETERS],
        terrain,
        episode[tx : tx + int(e.terrain_nx)],
        episode[ty : ty + int(e.terrain_ny)],
        x,
        y,
    )[0]
    limit = speed_limit(t, ph.max_speed, ph.speed_gain, ph.tau0)
    work[:] = 0.0
    state.x, state.y, state.theta = x, y, theta
    state.traversability = t
    state.speed_limit = limit
    state.distance = _goal_distance(episode, e, x, y)
    tracking_error, heading_error = _observe(episode, e, state, obs)
    info.distance_to_goal = state.distance
    info.previous_x, info.previous_y = x, y
    period.x, period.y = x, y
    period.traversability = t
    period.speed_limit = limit
    period.max_traversability = t
    info.tracking_error, info.heading_error = tracking_error, heading_error


@numba.njit(cache=True)
def row_terrain(episode: NDArray[np.float64], terrain: NDArray[np.float64]) -> NDArray[np.float64]:
    """The values of ``episode``'s terrain in a batch's slot ``terrain`` (at least its
    shape): the first ``terrain_nx x terrain_ny`` of them."""
    e = episode_view(episode)
    return terrain[: int(e.terrain_nx), : int(e.terrain_ny)]


@numba.njit(cache=True)
def _prefetch_header(episode: NDArray[np.float64], e: np.void) -> None:
    """Prefetch the entries of ``episode`` before its spline (header, observation bounds,
    patch offsets), at the offsets of ``e`` (the header of a row of the same layout)."""
    prefetch_range(episode, 0, int(e.coef))


@numba.njit(cache=True)
def _prefetch_observation(episode: NDArray[np.float64], e: np.void, state: np.void) -> None:
    """Prefetch what :func:`_observe` reads of ``episode`` at ``state``'s pose: the spline's
    cell and the map cells under the patch (``e``: the episode's header)."""
    x, y = state.x, state.y
    at, ny = int(e.coef), int(e.coef_ny)
    i = int(max((x - e.spline_x0) * e.spline_inv_h, 0.0))
    j = int(max((y - e.spline_y0) * e.spline_inv_h, 0.0))
    for a in range(4):  # the cell's 4 x 4 control points, row by row
        prefetch(episode, at + (i + a) * ny + j)
        prefetch(episode, at + (i + a) * ny + j + 3)
    c, s = np.cos(state.theta), np.sin(state.theta)
    map_at, map_ny = int(e.map), int(e.map_ny)
    x0, y0, inv_h = e.map_x0, e.map_y0, e.map_inv_h
    count, offsets_at = int(e.patch_count), int(e.patch)
    for k in range(count):
        ahead, left = episode[offsets_at + 2 * k], episode[offsets_at + 2 * k + 1]
        u = (x + c * ahead - s * left - x0) * inv_h
        v = (y + s * ahead + c * left - y0) * inv_h
        if u >= 0.0 and v >= 0.0:
            cell = map_at + int(u) * map_ny + int(v)
            prefetch(episode, cell)
            prefetch(episode, cell + map_ny)


@numba.njit(cache=True)
def _step_rows(
    episodes: NDArray[np.float64],
    terrains: NDArray[np.float64],
    works: NDArray[np.float64],
    obs: NDArray[np.float32],
    actions: NDArray[np.float32],
    active: NDArray[np.bool_],
    first: int,
    stop: int,
) -> None:
    """:func:`step` for the active rows ``first <= i < stop``, software-pipelined: row
    ``i``'s physics runs while the memory that row ``i - 1``'s observation reads (asked
    for with :func:`prefetch` after that row's physics) comes into cache. Each row's
    arithmetic is :func:`step`'s, so the results are bitwise its."""
    pending = -1  # the row whose physics is done and observation is not
    for i in range(first, stop):
        if active[i]:
            e = episode_view(episodes[i])
            if i + 1 < stop:
                _prefetch_header(episodes[i + 1], e)
            state = state_view(works[i])
            _move(
                episodes[i],
                e,
                row_terrain(episodes[i], terrains[i]),
                works[i],
                np.float64(actions[i, 0]),
                np.float64(actions[i, 1]),
            )
            _prefetch_observation(episodes[i], e, state)
        if pending >= 0:
            _conclude(
                episodes[pending], episode_view(episodes[pending]), works[pending], obs[pending]
            )
        pending = i if active[i] else -1
    if pending >= 0:
        _conclude(episodes[pending], episode_view(episodes[pending]), works[pending], obs[pending])


#: Rows a thread of :func:`step_batch_parallel` steps in one pipelined run.
_PARALLEL_CHUNK = 64


@numba.njit(cache=True)
def step_batch(
    episodes: NDArray[np.float64],
    terrains: NDArray[np.float64],
    works: NDArray[np.float64],
    obs: NDArray[np.float32],
    actions: NDArray[np.float32],
    active: NDArray[np.bool_],
) -> None:
    """:func:`step` for every row ``i`` with ``active[i]`` (rows: sub-envs; ``terrains`` is
    ``(M, nx, ny)``, each row's terrain its first ``terrain_nx x terrain_ny`` values, so that
    Perlin and raster terrains share a batch), in the calling thread, with each row's
    memory fetched while the previous row computes (:func:`_step_rows`)."""
    _step_rows(episodes, terrains, works, obs, actions, active, 0, episodes.shape[0])


@numba.njit(cache=True, parallel=True)
def step_batch_parallel(
    episodes: NDArray[np.float64],
    terrains: NDArray[np.float64],
    works: NDArray[np.float64],
    obs: NDArray[np.float32],
    actions: NDArray[np.float32],
    active: NDArray[np.bool_],
) -> None:
    """:func:`step_batch` over numba's threads (their pool starts at the first call), in
    chunks of :data:`_PARALLEL_CHUNK` rows."""
    m = episodes.shape[0]
    for chunk in numba.prange((m + _PARALLEL_CHUNK - 1) // _PARALLEL_CHUNK):
        first = chunk * _PARALLEL_CHUNK
        _step_rows(
            episodes, terrains, works, obs, actions, active, first, min(first + _PARALLEL_CHUNK, m)
        )


def pack_episode(
    *,
    physics: NDArray[np.float64],
    terrain_params: NDArray[np.float64],
    terrain_x: NDArray[np.float64],
    terrain_y: NDArray[np.float64],
    dt: float,
    period_budget: int,
    omega_max: float,
    steering_bias: float,
    weights: NDArray[np.float64],
    tracking_clip: float,
    worst_tracking_rate: float,
    goal_mode: bool,
    obs_low: NDArray[np.float32],
    obs_high: NDArray[np.float32],
    patch_offsets: NDArray[np.float64],
    coarse_offsets: NDArray[np.float64],
    coefficients: NDArray[np.float64],
    spline_origin: tuple[float, float],
    spline_h: float,
    map_values: NDArray[np.float64],
    map_origin: tuple[float, float],
    map_h: float,
    pooled: NDArray[np.float64] | None,
    geodesic: NDArray[np.float64] | None,
    reference: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None,
    preview_times: NDArray[np.float64],
    geodesic_observed: bool = False,
    reuse: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """The episode array of :func:`step`: the :data:`EPISODE` header and its arrays; written
    into the first entries of ``reuse`` (and that view returned) if ``reuse`` is a float64
    array of at least the episode's size (a vector env's row, sized for the largest
    episode of its batch; the rest is left as it was, never read), else new.

    Shapes: ``physics (PHYSICS.size,)``, ``terrain_params (TERRAIN_PARAMETERS,)`` and a
    raster terrain's axes ``terrain_x (nx,)``, ``terrain_y (ny,)`` (Perlin: ``(1,)`` each),
    ``weights (len(REWARD_TERMS),)``, ``obs_low``/``obs_high (n,)``, ``patch_offsets
    (P, 2)`` and ``coarse_offsets (C, 2)`` body-frame (ahead, left) metres, the spline's
    ``coefficients (nx + 2, ny + 2)``, ``map_values (nx, ny)`` and ``pooled`` (its
    max-pooled twin, or ``None`` without a coarse patch), the reference ``(t (n,), X (n, 3),
    U (n, 2))`` or ``None``, ``preview_times (K,)`` seconds ahead. ``geodesic_observed``
    (which needs ``geodesic``): the observation carries :data:`GEODESIC_FIELDS`.
    """
    if geodesic_observed and geodesic is None:
        raise ValueError("geodesic_observed needs a geodesic field")
    arrays: list[tuple[str, NDArray[np.float64]]] = [
        ("terrain_x", np.asarray(terrain_x, dtype=float)),
        ("terrain_y", np.asarray(terrain_y, dtype=float)),
        ("obs_low", np.asarray(obs_low, dtype=float)),
        ("obs_high", np.asarray(obs_high, dtype=float)),
        ("patch", np.asarray(patch_offsets, dtype=float).ravel()),
        ("coarse", np.asarray(coarse_offsets, dtype=float).ravel()),
        ("coef", np.asarray(coefficients, dtype=float).ravel()),
        ("map", np.asarray(map_values, dtype=float).ravel()),
        ("pooled", np.zeros(0) if pooled is None else np.asarray(pooled, dtype=float).ravel()),
        ("geodesic", np.zeros(0) if geodesic is None else np.ravel(geodesic)),
        (
            "reference",
            np.zeros(0)
            if reference is None
            else np.concatenate([np.asarray(a, dtype=float).ravel() for a in reference]),
        ),
        ("preview", np.asarray(preview_times, dtype=float)),
    ]
    offsets, at = {}, EPISODE.size
    for name, array in arrays:
        offsets[name] = at
        at += array.size
    if geodesic is None:
        offsets["geodesic"] = 0
    header = EPISODE.pack(
        physics=physics,
        terrain=terrain_params,
        terrain_nx=len(terrain_x),
        terrain_ny=len(terrain_y),
        dt=dt,
        period_budget=period_budget,
        omega_max=omega_max,
        steering_bias=steering_bias,
        weights=weights,
        tracking_clip=tracking_clip,
        worst_tracking_rate=worst_tracking_rate,
        goal_mode=float(goal_mode),
        obs_size=len(obs_low),
        patch_count=len(patch_offsets),
        coarse_count=len(coarse_offsets),
        coef_nx=coefficients.shape[0],
        coef_ny=coefficients.shape[1],
        spline_x0=spline_origin[0],
        spline_y0=spline_origin[1],
        spline_inv_h=1.0 / spline_h,
        map_nx=map_values.shape[0],
        map_ny=map_values.shape[1],
        map_x0=map_origin[0],
        map_y0=map_origin[1],
        map_inv_h=1.0 / map_h,
        geodesic_observed=float(geodesic_observed),
        reference_nodes=0 if reference is None else len(reference[0]),
        preview_count=len(preview_times),
        **offsets,
    )
    if reuse is not None and reuse.ndim == 1 and reuse.size >= at and reuse.dtype == np.float64:
        episode = reuse[:at]
    else:
        episode = np.empty(at)
    episode[: EPISODE.size] = header
    for name, array in arrays:
        episode[offsets[name] : offsets[name] + array.size] = array
    return episode
