"""One control period of the robot on the true terrain: the speed limit (9) along the whole
path, and every event inside it.

The car of Example 1 holds the command ``(u1, u2)`` for the period. Its heading turns at
``u2`` exactly; its speed is ``v(t) = min(u1, limit(T(x(t))))`` (``clip``: the speed
limit of eq. (9) on the true terrain, continuously) or ``u1`` (``penalize``: the excess
over the limit is integrated instead). :func:`advance` integrates this on *pieces*:

* on each piece the speed is linear in time between its values at the piece's ends, and
  the position is the exact Dubins arc at the piece's mean speed (the distance travelled
  is exact for the linear speed; the arc differs from the linear-speed path by at most
  ``|dv| |u2| tau^2 / 12``, below 1e-6 m);
* the end point comes from a predictor (the speed's slope along the heading, from the
  terrain's gradient) and a trapezoidal corrector, and the end speed is read on the true
  terrain there. Step-size control halves a piece (down to ``event_tolerance`` m)
  until two errors are below ``speed_tolerance`` m/s: the end speed against the
  predictor's (the distance was covered at their mean, so a piece ends within
  ``speed_tolerance * tau / 2`` m of the linear-speed distance) and, where the limit binds
  at an end, ``min(u1, limit)`` at the piece's half time against the mean of its ends (the
  interpolation error), and where the limit binds at one end only, half the change of
  ``min(u1, limit)`` over the piece (a bound of the error at the kink where the limit
  starts or stops binding, wherever it lies in the piece). A piece is never longer than
  ``integration_step`` metres; where the limit binds at neither end the speed is ``u1``.

Events are certified, not sampled. The event function
``G(p) = max((T(p) - tau1) / L, goal_tolerance - |p - goal|, outside(p))`` (``L`` the
terrain's Lipschitz constant, ``outside`` the signed distance beyond the bounds) is
1-Lipschitz in position, so along a piece of length ``ds`` with ends ``G_a, G_b <= 0`` it
stays below ``(G_a + G_b + ds) / 2``; where that bound is positive the piece is bisected,
earliest half first, down to ``event_tolerance`` metres. Hence an NTA entry, a bounds exit
or a goal pass (``|p - goal| <= goal_tolerance``) inside a period is found, and the state
reported is the state at the event to within ``event_tolerance`` metres of path; only an
excursion shorter than ``event_tolerance`` (an NTA peak below ``tau1 + L *
event_tolerance / 2``) can go unseen. Simultaneous events rank bounds, NTA, goal.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from trav_env.compiled_terrain import LIPSCHITZ, terrain_value_and_gradient
from trav_env.dynamics import dubins_arc, dubins_exact_step
from trav_env.layout import Layout, record_view

__all__ = [
    "EVENTS",
    "EVENT_GOAL",
    "EVENT_NONE",
    "EVENT_NTA",
    "EVENT_OUT_OF_BOUNDS",
    "PERIOD",
    "PHYSICS",
    "TRACE_COLUMNS",
    "advance",
    "period_view",
    "physics_view",
    "speed_limit",
]

EVENT_NONE, EVENT_OUT_OF_BOUNDS, EVENT_NTA, EVENT_GOAL = 0, 1, 2, 3
#: event code -> name
EVENTS = ("none", "out_of_bounds", "nta", "goal")

#: What :func:`advance` reads: the robot, the scheme and the task.
PHYSICS = Layout(
    "physics",
    [
        ("max_speed", 1),  # m/s
        ("speed_gain", 1),  # K of eq. (9)
        ("tau0", 1),
        ("tau1", 1),
        ("clip", 1),  # 1: v = min(u1, limit); 0: v = u1 (penalize)
        ("node_limit", 1),  # 1: the limit at the period's start, held (the paper's nodes)
        ("integration_step", 1),  # longest piece, m
        ("speed_tolerance", 1),  # step-size control of the speed's interpolation, m/s
        ("event_tolerance", 1),  # event localisation, m of path
        ("goal_x", 1),
        ("goal_y", 1),
        ("goal_tolerance", 1),  # m
        ("x_min", 1),
        ("x_max", 1),
        ("y_min", 1),
        ("y_max", 1),
    ],
)

#: What :func:`advance` writes: the state after the period (or at its event) and the
#: period's figures.
PERIOD = Layout(
    "period",
    [
        ("x", 1),
        ("y", 1),
        ("theta", 1),
        ("duration", 1),  # s: the period, or the time of its event
        ("event", 1),  # EVENT_*
        ("start_traversability", 1),  # T at the period's start (the node)
        ("traversability", 1),  # T at the end
        ("speed_limit", 1),  # eq. (9) at the end, m/s
        ("max_traversability", 1),  # over the pieces' ends
        ("speed_excess", 1),  # integral of max(u1 - limit, 0) dt, m (penalize)
        ("max_speed_excess", 1),  # largest u1 - limit at the pieces' ends, m/s
        ("clipped_time", 1),  # time the limit held the speed below u1, s (clip)
        ("clipped_distance", 1),  # integral of (u1 - v) dt, m (clip)
        ("max_clip", 1),  # largest u1 - v, m/s
        ("distance", 1),  # m
        ("pieces", 1),
        ("evaluations", 1),  # terrain evaluations
    ],
)

_PHYSICS_DTYPE, _PERIOD_DTYPE = PHYSICS.dtype, PERIOD.dtype  # numba constants

#: Columns of a trace row: time in the period (s), x, y (m), theta (rad), speed (m/s).
TRACE_COLUMNS = ("t", "x", "y", "theta", "speed")
_STACK = 96


@numba.njit(cache=True)
def physics_view(settings: NDArray[np.float64]) -> np.void:
    """The :data:`PHYSICS` fields of ``settings`` by name
    (:func:`~trav_env.layout.record_view`: in numba code, a record on the array's memory)."""
    return record_view(settings, _PHYSICS_DTYPE)


@numba.njit(cache=True)
def period_view(out: NDArray[np.float64]) -> np.void:
    """The :data:`PERIOD` fields of ``out`` by name (as :func:`physics_view`)."""
    return record_view(out, _PERIOD_DTYPE)


@numba.njit(cache=True)
def speed_limit(traversability: float, max_speed: float, gain: float, tau0: float) -> float:
    """Eq. (9): ``max_speed / (1 + K max(T - tau0, 0))``, m/s."""
    return max_speed / (1.0 + gain * max(traversability - tau0, 0.0))


@numba.njit(cache=True)
def _limit_and_slope(t: float, max_speed: float, gain: float, tau0: float) -> tuple[float, float]:
    """Eq. (9) and its derivative in ``T`` (0 below ``tau0``)."""
    if t <= tau0:
        return max_speed, 0.0
    q = 1.0 + gain * (t - tau0)
    return max_speed / q, -max_speed * gain / (q * q)


@numba.njit(cache=True)
def _event_value(ph: np.void, lipschitz: float, x: float, y: float, t: float) -> tuple[float, int]:
    """``(G, kind)`` of the module doc at a point with terrain value ``t`` (``ph``: the
    :data:`PHYSICS` record); ``kind`` is the component that is largest among the positive
    ones (bounds, NTA, goal), else none."""
    outside = max(ph.x_min - x, x - ph.x_max, ph.y_min - y, y - ph.y_max)
    nta = (t - ph.tau1) / lipschitz
    goal = ph.goal_tolerance - np.hypot(x - ph.goal_x, y - ph.goal_y)
    value = max(outside, nta, goal)
    kind = EVENT_NONE
    if outside > 0.0:
        kind = EVENT_OUT_OF_BOUNDS
    elif nta > 0.0:
        kind = EVENT_NTA
    elif goal > 0.0:
        kind = EVENT_GOAL
    return value, kind


@numba.njit(cache=True)
def advance(
    terrain_params: NDArray[np.float64],
    terrain_values: NDArray[np.float64],
    terrain_x: NDArray[np.float64],
    terrain_y: NDArray[np.float64],
    settings: NDArray[np.float64],
    x: float,
    y: float,
    theta: float,
    command_speed: float,
    turn_rate: float,
    duration: float,
    out: NDArray[np.float64],
    trace: NDArray[np.float64],
) -> int:
    """Drive one control period (module doc) from ``(x, y, theta)`` under the command
    ``(command_speed >= 0, turn_rate)`` (m/s, rad/s) for ``duration`` seconds.

    Args:
        terrain_params, terrain_values, terrain_x, terrain_y: the fields of a
            :class:`~trav_env.compiled_terrain.CompiledTerrain`.
        settings: :data:`PHYSICS` fields (1-d C-contiguous float64, as ``out``).
        out: :data:`PERIOD` fields, written.
        trace: ``(rows, 5)`` rows of :data:`TRACE_COLUMNS` at the start and each piece's
            end, written while there is room (``(0, 5)`` records nothing).

    Returns:
        The number of trace rows the period has (written or not).
    """
    ph = physics_view(settings)
    max_speed, gain, tau0 = ph.max_speed, ph.speed_gain, ph.tau0
    clip = ph.clip != 0.0
    node_limit = ph.node_limit != 0.0
    step_max = ph.integration_step
    tolerance = ph.speed_tolerance
    event_tolerance = ph.event_tolerance
    piece_min = event_tolerance
    lipschitz = max(terrain_params[LIPSCHITZ], 1e-12)
    v_cmd = max(command_speed, 0.0)

    t_a, gx_a, gy_a = terrain_value_and_gradient(
        terrain_params, terrain_values, terrain_x, terrain_y, x, y
    )
    evaluations = 1
    start_t = t_a
    lim_a, dlim_a = _limit_and_slope(t_a, max_speed, gain, tau0)
    held = min(v_cmd, lim_a) if clip else v_cmd  # the speed of the node_limit mode
    v_a = held if node_limit else (min(v_cmd, lim_a) if clip else v_cmd)
    g_a, kind = _event_value(ph, lipschitz, x, y, t_a)

    rows = trace.shape[0]
    count = 0
    if count < rows:
        trace[count, 0], trace[count, 1], trace[count, 2] = 0.0, x, y
        trace[count, 3], trace[count, 4] = theta, v_a
    count += 1

    now = 0.0
    event = kind if g_a > 0.0 else EVENT_NONE
    max_t = t_a
    excess = clipped_time = clipped_distance = distance = 0.0
    max_excess = v_cmd - lim_a
    max_clip = v_cmd - v_a
    pieces = 0
    tau = duration if v_a <= 0.0 else min(duration, step_max / v_a)
    while event == EVENT_NONE and now < duration - 1e-12:
        tau = min(tau, duration - now)
        if v_a > 0.0:
            tau = min(tau, step_max / v_a)
        limited = clip and not node_limit and lim_a < v_cmd
        along_a = gx_a * np.cos(theta) + gy_a * np.sin(theta)  # dT/ds along the heading
        slope_a = dlim_a * along_a if limited else 0.0
        while True:
            # the piece's arc per unit speed (the predictor and the corrector share it)
            ax, ay, thc = dubins_arc(theta, turn_rate, tau)
            # predictor: dv/dt = slope * v along the heading
            s_pred = max(v_a * tau * (1.0 + 0.5 * slope_a * tau), 0.0)
            xb, yb = x + (s_pred / tau) * ax, y + (s_pred / tau) * ay
            t_b, _, _ = terrain_value_and_gradient(
                terrain_params, terrain_values, terrain_x, terrain_y, xb, yb
            )
            lim_b, _ = _limit_and_slope(t_b, max_speed, gain, tau0)
            v_b = held if node_limit else (min(v_cmd, lim_b) if clip else v_cmd)
            # corrector: the trapezoid's end point, where the terrain is read exactly
            v_mean = 0.5 * (v_a + v_b)
            xc, yc = x + v_mean * ax, y + v_mean * ay
            t_c, gx_c, gy_c = terrain_value_and_gradient(
                terrain_params, terrain_values, terrain_x, terrain_y, xc, yc
            )
            evaluations += 2
            lim_c, dlim_c = _limit_and_slope(t_c, max_speed, gain, tau0)
            v_c = held if node_limit else (min(v_cmd, lim_c) if clip else v_cmd)
            # the error of the linear speed: the end speed against the one the distance
            # was covered with, and the limited speed min(u1, limit) at the half time
            # against the mean of its ends (clip: the speed; penalize: the excess's base)
            error = abs(v_c - v_b)
            if not node_limit and (lim_a < v_cmd or lim_b < v_cmd or lim_c < v_cmd):
                q_a, q_c = min(v_cmd, lim_a), min(v_cmd, lim_c)
                v_half = v_a + 0.25 * (v_c - v_a)  # mean speed over the first half
                xm, ym, _ = dubins_exact_step(x, y, theta, v_half, turn_rate, 0.5 * tau)
                t_m, _, _ = terrain_value_and_gradient(
                    terrain_params, terrain_values, terrain_x, terrain_y, xm, ym
                )
                evaluations += 1
                lim_m, _ = _limit_and_slope(t_m, max_speed, gain, tau0)
                error = max(error, abs(min(v_cmd, lim_m) - 0.5 * (q_a + q_c)))
                if (lim_a < v_cmd) != (lim_c < v_cmd):  # a kink of min(u1, limit) inside
                    error = max(error, 0.5 * abs(q_c - q_a))
            if error <= tolerance or tau * max(v_a, v_c) <= piece_min:
                break
            tau *= 0.5
        length = v_mean * tau
        g_c, kind_c = _event_value(ph, lipschitz, xc, yc, t_c)
        v_hi = max(v_a, v_c)
        end = tau
        if g_c > 0.0 or 0.5 * (g_a + g_c + v_hi * tau) > 0.0:
            # certified search for the first time G > 0 in (0, tau], earliest half first;
            # a row is a pending interval (s_a, G_a, s_b, G_b, kind at s_b)
            stack = np.empty((_STACK, 5))
            stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3], stack[0, 4] = (
                0.0,
                g_a,
                tau,
                g_c,
                kind_c,
            )
            top = 1
            found, found_kind = -1.0, EVENT_NONE
            while top > 0:
                top -= 1
                sa, ga, sb, gb = stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3]
                small = (sb - sa) * v_hi <= event_tolerance
                if gb > 0.0 and small:
                    found, found_kind = sb, int(stack[top, 4])
                    break
                if gb <= 0.0 and (small or 0.5 * (ga + gb + v_hi * (sb - sa)) <= 0.0):
                    continue
                if top + 2 > _STACK:
                    break
                sm = 0.5 * (sa + sb)
                v_eff = v_a + 0.5 * (v_c - v_a) * sm / tau
                xm, ym, _ = dubins_exact_step(x, y, theta, v_eff, turn_rate, sm)
                t_m, _, _ = terrain_value_and_gradient(
                    terrain_params, terrain_values, terrain_x, terrain_y, xm, ym
                )
                evaluations += 1
                g_m, kind_m = _event_value(ph, lipschitz, xm, ym, t_m)
                stack[top, 0], stack[top, 1], stack[top, 2] = sm, g_m, sb
                stack[top, 3], stack[top, 4] = gb, stack[top, 4]
                stack[top + 1, 0], stack[top + 1, 1], stack[top + 1, 2] = sa, ga, sm
                stack[top + 1, 3], stack[top + 1, 4] = g_m, kind_m
                top += 2
            if found >= 0.0:
                end = found
                v_c = v_a + (v_c - v_a) * end / tau
                v_mean = 0.5 * (v_a + v_c)
                xc, yc, thc = dubins_exact_step(x, y, theta, v_mean, turn_rate, end)
                t_c, gx_c, gy_c = terrain_value_and_gradient(
                    terrain_params, terrain_values, terrain_x, terrain_y, xc, yc
                )
                evaluations += 1
                lim_c, dlim_c = _limit_and_slope(t_c, max_speed, gain, tau0)
                g_c, _ = _event_value(ph, lipschitz, xc, yc, t_c)
                length = v_mean * end
                event = found_kind
        # the piece's integrals (trapezoid) and extremes
        excess += 0.5 * (max(v_cmd - lim_a, 0.0) + max(v_cmd - lim_c, 0.0)) * end
        clip_a, clip_c = v_cmd - v_a, v_cmd - v_c
        clipped_distance += 0.5 * (clip_a + clip_c) * end
        if clip_a > 1e-12 or clip_c > 1e-12:
            clipped_time += end
        max_clip = max(max_clip, clip_c)
        max_excess = max(max_excess, v_cmd - lim_c)
        max_t = max(max_t, t_c)
        distance += length
        pieces += 1
        x, y, theta = xc, yc, thc
        t_a, gx_a, gy_a, lim_a, dlim_a, v_a, g_a = t_c, gx_c, gy_c, lim_c, dlim_c, v_c, g_c
        now += end
        if count < rows:
            trace[count, 0], trace[count, 1], trace[count, 2] = now, x, y
            trace[count, 3], trace[count, 4] = theta, v_a
        count += 1
        if error > 0.0:
            tau *= min(2.0, max(0.5, 0.9 * np.sqrt(tolerance / error)))
        else:
            tau *= 2.0
    period = period_view(out)
    period.x, period.y, period.theta = x, y, theta
    period.duration = now
    period.event = event
    period.start_traversability = start_t
    period.traversability = t_a
    period.speed_limit = speed_limit(t_a, max_speed, gain, tau0)
    period.max_traversability = max(max_t, t_a)
    period.speed_excess = excess
    period.max_speed_excess = max(max_excess, 0.0)
    period.clipped_time = clipped_time
    period.clipped_distance = clipped_distance
    period.max_clip = max(max_clip, 0.0)
    period.distance = distance
    period.pieces = pieces
    period.evaluations = evaluations
    return count
