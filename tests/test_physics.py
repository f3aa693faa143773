"""The physics of a control period (:mod:`trav_env.physics`, through TravNav-v1) against
independent reference integrations, on adversarial cases.

The references are written here from the model's equations only: ``dx/dt = v cos(theta),
dy/dt = v sin(theta), dtheta/dt = u2`` with ``v = min(u1, limit(T))`` (clip) or ``u1``
(penalize), eq. (9) ``limit(T) = max_speed / (1 + K max(T - tau0, 0))``, integrated by
scipy's ``solve_ivp`` with terminal event functions (NTA entry ``T > tau1``, bounds exit,
goal pass ``|p - goal| <= goal_tolerance``), whose dense output is re-sampled every 10 us
so that an excursion shorter than a solver step is found too. The true terrain is
recomputed independently: bilinear interpolation of a raster written out here (checked
against scipy's ``RegularGridInterpolator``), or Perlin terrains through the ``noise``
package. Every assertion compares the env with these computations.
"""

from __future__ import annotations

import argparse
import bisect
import contextlib
import io
import json
import math
from dataclasses import dataclass
from itertools import repeat

import gymnasium as gym
import noise
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import RegularGridInterpolator
from scipy.optimize import brentq

import trav_env  # noqa: F401  (registers the environments)
from trav_env.maps import RasterTerrain

ENV_ID = "trav_env:TravNav-v1"
BOUNDS = (-7.5, 7.5, -7.5, 7.5)
KINDS = ("out_of_bounds", "nta", "goal")
FULL = np.array([1.0, 0.0], np.float32)  # full speed, straight

# Bounds on the env's states against the references, metres, set from measurements on these
# cases. An event state: the env locates it to event_tolerance = 1e-4 m of path after the
# event, plus its integration's own error (largest measured: 1.7e-4 m).
EVENT_POSITION_TOLERANCE = 3e-4
# The end of a period without event: the speed's interpolation error is controlled to
# speed_tolerance = 0.01 m/s, so over dt = 0.2 s the distance may drift by ~2e-3 m
# (largest measured: 1.7e-3 m on bilinear rasters, 5.3e-4 m on Perlin terrains).
END_STATE_TOLERANCE = 2e-3
PERLIN_END_TOLERANCE = 1e-3
SPEED_TOLERANCE = 0.05  # m/s, the speed along the env's trace against the true limit


def make(**config):
    return gym.make(ENV_ID, **config).unwrapped


def env_event(info) -> str:
    flags = [
        name
        for name, key in zip(KINDS, ("out_of_bounds", "nta", "is_success"), strict=True)
        if info[key]
    ]
    assert len(flags) <= 1, info
    return flags[0] if flags else "none"


def limit(c, t: float) -> float:
    """Eq. (9), written out."""
    return c["max_speed"] / (1.0 + c["speed_gain"] * max(t - c["tau0"], 0.0))


def limit_many(c, t):
    return c["max_speed"] / (1.0 + c["speed_gain"] * np.maximum(t - c["tau0"], 0.0))


# ---------------------------------------------------------------------------- terrains


class Bilinear:
    """A raster's ``T``: bilinear on increasing axes, the nearest border value outside.

    ``__call__`` is a scalar pure-Python version (for ``solve_ivp``), ``many`` scipy's
    ``RegularGridInterpolator(method="linear")`` on clamped coordinates (for arrays).
    """

    def __init__(self, x, y, values):
        self.x, self.y = np.asarray(x, float), np.asarray(y, float)
        self.values = np.asarray(values, float)
        self._ax, self._ay, self._v = self.x.tolist(), self.y.tolist(), self.values.tolist()
        self._rgi = RegularGridInterpolator((self.x, self.y), self.values, method="linear")

    def __call__(self, x: float, y: float) -> float:
        ax, ay, v = self._ax, self._ay, self._v
        x = min(max(x, ax[0]), ax[-1])
        y = min(max(y, ay[0]), ay[-1])
        i = min(max(bisect.bisect_right(ax, x) - 1, 0), len(ax) - 2)
        j = min(max(bisect.bisect_right(ay, y) - 1, 0), len(ay) - 2)
        u = (x - ax[i]) / (ax[i + 1] - ax[i])
        w = (y - ay[j]) / (ay[j + 1] - ay[j])
        return (1 - u) * ((1 - w) * v[i][j] + w * v[i][j + 1]) + u * (
            (1 - w) * v[i + 1][j] + w * v[i + 1][j + 1]
        )

    def many(self, x, y):
        x = np.clip(np.asarray(x, float), self.x[0], self.x[-1])
        y = np.clip(np.asarray(y, float), self.y[0], self.y[-1])
        return self._rgi(np.stack([x, y], axis=-1))

    def terrain(self) -> RasterTerrain:
        return RasterTerrain(self.values, self.x, self.y)


class NoiseT:
    """A :class:`~trav_env.maps.PerlinTerrain`'s ``T`` through the ``noise`` package:
    ``clip((pnoise2(x / scale + ox, y / scale + oy) - low) * inv_span, 0, 1)``."""

    def __init__(self, terrain):
        self.scale, self.ox, self.oy = terrain.scale, terrain._ox, terrain._oy
        self.low, self.inv_span = terrain._low, terrain._inv_span
        self.args = (terrain.octaves, terrain.persistence, terrain.lacunarity, 1024, 1024)
        self.base = terrain.seed % 256

    def __call__(self, x: float, y: float) -> float:
        o, p, lac, rx, ry = self.args
        raw = noise.pnoise2(
            x / self.scale + self.ox,
            y / self.scale + self.oy,
            octaves=o,
            persistence=p,
            lacunarity=lac,
            repeatx=rx,
            repeaty=ry,
            base=self.base,
        )
        return min(max((raw - self.low) * self.inv_span, 0.0), 1.0)

    def many(self, x, y):
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        u = (x.ravel() / self.scale + self.ox).tolist()
        v = (y.ravel() / self.scale + self.oy).tolist()
        raw = np.fromiter(
            map(noise.pnoise2, u, v, *(repeat(a) for a in (*self.args, self.base))),
            float,
            len(u),
        )
        return np.clip((raw - self.low) * self.inv_span, 0.0, 1.0).reshape(x.shape)


def flat() -> Bilinear:
    return Bilinear([BOUNDS[0], BOUNDS[1]], [BOUNDS[2], BOUNDS[3]], np.zeros((2, 2)))


def strip(plateau: float, ramp: float, centre: float = 1.0) -> Bilinear:
    """An NTA strip across x: ``T = 1`` on ``|x - centre| <= plateau / 2``, ramping to 0
    over ``ramp`` metres on both sides (the bilinear interpolation of a grid of spacing
    ``ramp``), 0 elsewhere. Its NTA is ``plateau + 2 ramp (1 - tau1)`` metres wide."""
    a, b = centre - plateau / 2, centre + plateau / 2
    if plateau > 0:
        x = [BOUNDS[0], a - ramp, a, b, b + ramp, BOUNDS[1]]
        column = [0.0, 0.0, 1.0, 1.0, 0.0, 0.0]
    else:
        x = [BOUNDS[0], a - ramp, a, a + ramp, BOUNDS[1]]
        column = [0.0, 0.0, 1.0, 0.0, 0.0]
    return Bilinear(x, [BOUNDS[2], BOUNDS[3]], np.array(column)[:, None] * np.ones((1, 2)))


def reset(env, truth: Bilinear, start, goal=(-6.0, 6.0, 0.0)):
    env.reset(seed=0, options={"map": truth.terrain(), "start": start, "goal": goal})
    return env


# ---------------------------------------------------------------------------- reference


@dataclass
class Reference:
    kind: str  # the first event, or "none"
    t: float  # its time (the period's duration without event), s
    state: np.ndarray  # (x, y, theta, integral of max(u1 - limit, 0) dt) then
    peaks: dict  # kind -> largest event value along the path up to t
    sol: object  # solve_ivp's dense solution


def reference(
    truth,
    c,
    start,
    u1: float,
    u2: float,
    duration: float,
    goal,
    bounds=BOUNDS,
    *,
    mode: str = "clip",
    node: bool = False,
    events: bool = True,
    max_step: float = 1e-3,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    resolution: float = 1e-5,
) -> Reference:
    """One period from ``start`` under ``(u1, u2)`` on ``truth``, stopped at the first event
    (``events``). Event values: bounds ``max(x_min - x, x - x_max, ...)``, NTA ``T - tau1``,
    goal ``goal_tolerance - |p - goal|``; an event is the first instant one is > 0."""
    tau1, tol = c["tau1"], c["goal_tolerance"]
    gx, gy = float(goal[0]), float(goal[1])
    clip = mode == "clip"
    held = min(u1, limit(c, truth(start[0], start[1])))

    def rhs(_, s):
        lim = limit(c, truth(s[0], s[1]))
        v = (held if node else min(u1, lim)) if clip else u1
        return [v * math.cos(s[2]), v * math.sin(s[2]), u2, max(u1 - lim, 0.0)]

    def g_bounds(_, s):
        return max(bounds[0] - s[0], s[0] - bounds[1], bounds[2] - s[1], s[1] - bounds[3])

    def g_nta(_, s):
        return truth(s[0], s[1]) - tau1

    def g_goal(_, s):
        return tol - math.hypot(s[0] - gx, s[1] - gy)

    functions = [g_bounds, g_nta, g_goal]
    for f in functions:
        f.terminal, f.direction = True, 1.0
    sol = solve_ivp(
        rhs,
        (0.0, duration),
        [float(start[0]), float(start[1]), float(start[2]), 0.0],
        rtol=rtol,
        atol=atol,
        max_step=max_step,
        dense_output=True,
        events=functions if events else None,
    )
    assert sol.success, sol.message
    t_end, kind = float(sol.t[-1]), "none"
    if events and sol.status == 1:
        hits = [k for k, te in enumerate(sol.t_events) if len(te) and te[0] == sol.t[-1]]
        kind = KINDS[hits[0]]

    def values(ts):
        x, y = sol.sol(ts)[:2]
        outside = np.maximum.reduce([bounds[0] - x, x - bounds[1], bounds[2] - y, y - bounds[3]])
        return np.stack([outside, truth.many(x, y) - tau1, tol - np.hypot(x - gx, y - gy)])

    ts = np.linspace(0.0, t_end, max(math.ceil(t_end / resolution), 1) + 1)
    g = values(ts)
    if events:
        # an excursion between two solver steps: the first sample with an event value > 0
        inside = np.flatnonzero((g[:, :-1] > 1e-12).any(axis=0))
        if inside.size:
            i = int(inside[0])
            k = int(np.argmax(g[:, i]))
            if i == 0:
                t_end = 0.0
            else:
                t_end = brentq(lambda t: values(np.array([t]))[k, 0], ts[i - 1], ts[i], xtol=1e-13)
            kind = KINDS[k]
            g = g[:, : i + 1]
    state = sol.sol(t_end)
    return Reference(kind, t_end, state, dict(zip(KINDS, g.max(axis=1).tolist(), strict=True)), sol)


def along(state, ref: Reference) -> float:
    """Distance (m) between an env state and the reference's final state."""
    return math.hypot(state[0] - ref.state[0], state[1] - ref.state[1])


def step_and_reference(env, truth, action, *, mode="clip", node=False, **kwargs):
    """``env.step(action)`` and the reference of the same period from the state before."""
    c = env.config
    before = env.state
    u1, u2 = env.control_from_action(action)
    _, _, terminated, _, info = env.step(action)
    ref = reference(
        truth,
        c,
        before,
        u1,
        u2,
        env.dt,
        env.scenario.goal,
        env.scenario.map.bounds,
        mode=mode,
        node=node,
        **kwargs,
    )
    return info, terminated, ref


def trace_samples(trace, u2, spacing=1e-3):
    """``(t, x, y, speed, mismatch)`` along an env trace every ``spacing`` s: the speed
    linear in time between rows (``TRACE_COLUMNS``), the position on the piece's Dubins arc
    between its two rows at the distance that speed covers, scaled to the distance the rows'
    positions are apart. ``mismatch`` (one per piece, m/s): the mean speed the positions
    imply minus the mean of the rows' speeds (0 if the trace is consistent)."""
    times = trace[:, 0]
    t = np.append(np.arange(0.0, times[-1], spacing), times[-1])
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(trace) - 2)
    tau = np.diff(times)
    chord = np.hypot(np.diff(trace[:, 1]), np.diff(trace[:, 2]))
    moved = chord / _sinc(0.5 * u2 * tau)  # the arc length between the rows
    rows_mean = 0.5 * (trace[:-1, 4] + trace[1:, 4])
    mismatch = np.where(tau > 0, moved / np.where(tau > 0, tau, 1.0) - rows_mean, 0.0)
    r = t - times[k]
    va, vb, tk = trace[k, 4], trace[k + 1, 4], np.where(tau[k] > 0, tau[k], 1.0)
    speed = va + (vb - va) * r / tk
    covered = va * r + 0.5 * (vb - va) * r * r / tk
    full = rows_mean[k] * tau[k]
    s = np.where(full > 0, covered * moved[k] / np.where(full > 0, full, 1.0), 0.0)
    # on the arc of constant curvature through both rows: the heading parameter at s
    r_arc = np.where(moved[k] > 0, s / np.where(moved[k] > 0, moved[k], 1.0), 0.0) * tau[k]
    half = 0.5 * u2 * r_arc
    x = trace[k, 1] + s * _sinc(half) * np.cos(trace[k, 3] + half)
    y = trace[k, 2] + s * _sinc(half) * np.sin(trace[k, 3] + half)
    return t, x, y, speed, mismatch


def _sinc(half):
    half = np.asarray(half, float)
    safe = np.where(half == 0.0, 1.0, half)
    return np.where(np.abs(half) < 1e-8, 1.0 - half * half / 6.0, np.sin(safe) / safe)


# ---------------------------------------------------------------------------- premises


def test_reference_terrains_are_the_env_terrains():
    """The independent terrains of these tests are the fields the env drives on: the
    bilinear raster against scipy's RegularGridInterpolator, the ``noise`` Perlin against
    the env's terrain (float32 rounding in ``noise``)."""
    rng = np.random.default_rng(0)
    truth = strip(0.05, 0.2)
    x, y = rng.uniform(-8, 8, 500), rng.uniform(-8, 8, 500)
    x[:100] = rng.uniform(0.6, 1.4, 100)
    scalar = np.array([truth(a, b) for a, b in zip(x, y, strict=True)])
    np.testing.assert_allclose(scalar, truth.many(x, y), atol=1e-14)
    np.testing.assert_allclose(scalar, truth.terrain()(x, y), atol=1e-12)
    env = make(scenario="paper")
    env.reset(seed=0)
    n = NoiseT(env.scenario.terrain)
    x, y = rng.uniform(-7.5, 7.5, 500), rng.uniform(-7.5, 7.5, 500)
    mine = n.many(x, y)
    np.testing.assert_allclose(mine, [n(a, b) for a, b in zip(x, y, strict=True)], atol=1e-15)
    np.testing.assert_allclose(mine, env.scenario.terrain(x, y), atol=2e-5)
    assert 0.2 < mine.mean() < 0.8


# ---------------------------------------------------------------------------- NTA strips

# (plateau, ramp) metres: NTA widths 0.04 (one node of a 0.2 m grid), 0.09, 0.44, 0.052
# (ramp of 1 cm: |grad T| = 100 / m) and 0.51 m
STRIPS = [(0.0, 0.2), (0.05, 0.2), (0.4, 0.2), (0.05, 0.01), (0.5, 0.05)]


@pytest.mark.parametrize("mode", ["clip", "penalize"])
@pytest.mark.parametrize("angle", [0, 30, 60, 80])
@pytest.mark.parametrize(("plateau", "ramp"), STRIPS)
def test_thin_strip_entered_mid_period(plateau, ramp, angle, mode):
    """A thin NTA strip crossed at full speed at a slant ``angle`` (degrees from the strip's
    normal), entered in the middle of a control period: NTA is reported in that period and
    no other, at the reference's entry state."""
    env = make(speed_limit_mode=mode)
    c = env.config
    truth = strip(plateau, ramp)
    u1, dt, tau1 = c["max_speed"], env.dt, c["tau1"]
    heading = math.radians(angle)
    direction = np.array([math.cos(heading), math.sin(heading)])
    edge = 1.0 - plateau / 2 - ramp  # where T starts to rise
    near = edge + ramp * tau1  # the NTA's near side (T = tau1)
    width = plateau + 2 * ramp * (1 - tau1)
    # time of the entry from a start 5 cm before the ramp (flat there: speed u1)
    probe = np.array([edge - 0.05 * direction[0], -3.0 - 0.05 * direction[1], heading])
    first = reference(truth, c, probe, u1, 0.0, 1.5, (-6, 6), mode=mode)
    assert first.kind == "nta"
    # move the start back along the (flat) approach so that the entry falls mid-period
    delay = (0.5 * dt - first.t) % dt
    start = probe.copy()
    start[:2] -= u1 * delay * direction
    reset(env, truth, start)
    for k in range(10):
        before = env.state
        info, terminated, ref = step_and_reference(env, truth, FULL, mode=mode)
        assert env_event(info) == ref.kind, (k, ref)
        if ref.kind == "none":
            assert along(env.state, ref) < END_STATE_TOLERANCE
            continue
        assert 0.3 * dt < ref.t < 0.7 * dt  # the case is as designed
        assert terminated and info["nta"]
        error = along(env.state, ref)
        assert error < EVENT_POSITION_TOLERANCE, error
        assert truth(*env.state[:2]) > tau1  # the reported state is in the true NTA
        assert ref.state[0] == pytest.approx(near, abs=1e-9)
        if mode == "penalize" and width < 0.45 * u1 * dt * math.cos(heading):
            # adversarial by construction: the period's two ends are outside the strip
            free = reference(truth, c, before, u1, 0.0, dt, (-6, 6), mode=mode, events=False)
            assert truth(*before[:2]) < tau1 and truth(*free.state[:2]) < tau1
            assert free.state[0] > near + width
        break
    else:
        raise AssertionError("no NTA entry")


def test_isolated_nta_nodes_crossed_at_random():
    """Single nodes at 1 on a 0.2 m grid (NTA 'beads' about 4 cm across, with the bilinear
    saddles between them) crossed by random full-speed straight and turning paths, many
    of them grazing: the env reports NTA exactly when the reference enters, at its state.
    Only an excursion below the stated resolution (peak ``T - tau1 <= L tol / 2``) may go
    either way."""
    h = 0.2
    axis = np.round(np.arange(BOUNDS[0], BOUNDS[1] + h / 2, h), 9)
    values = np.zeros((axis.size, axis.size))
    nodes = [(i, j) for i in range(30, 46, 5) for j in range(30, 46, 5)]
    for i, j in nodes:
        values[i, j] = 1.0
    truth = Bilinear(axis, axis, values)
    rng = np.random.default_rng(3)
    hits = misses = 0
    for mode in ("clip", "penalize"):
        env = make(speed_limit_mode=mode)
        c = env.config
        # |grad T| <= 5 sqrt(2) / m (at a node): the stated resolution in T
        resolution = 0.5 * 5.0 * math.sqrt(2.0) * c["event_tolerance"]
        for _ in range(14):
            i, j = nodes[rng.integers(len(nodes))]
            heading = rng.uniform(-math.pi, math.pi)
            turn = rng.choice([0.0, rng.uniform(-1, 1)])
            offset = rng.uniform(-0.03, 0.03)
            normal = np.array([-math.sin(heading), math.cos(heading)])
            ahead = np.array([math.cos(heading), math.sin(heading)])
            back = rng.uniform(0.2, 0.9) * c["max_speed"] * env.dt
            p = np.array([axis[i], axis[j]]) + offset * normal - back * ahead
            if truth(*p) > c["tau1"] - 0.05:
                continue
            p_start = (p[0], p[1], heading)
            reset(env, truth, p_start)
            action = np.array([1.0, turn], np.float32)
            info, _, ref = step_and_reference(env, truth, action, mode=mode)
            u1, u2 = env.control_from_action(action)
            free = reference(
                truth, c, p_start, u1, u2, env.dt, env.scenario.goal, mode=mode, events=False
            )
            if abs(free.peaks["nta"]) <= 2 * resolution:
                continue  # within the stated resolution: either answer is right
            assert env_event(info) == ref.kind, (mode, p, heading, turn, ref.peaks)
            if ref.kind == "nta":
                hits += 1
                assert along(env.state, ref) < EVENT_POSITION_TOLERANCE
            else:
                misses += 1
                assert along(env.state, ref) < END_STATE_TOLERANCE
    assert hits >= 5 and misses >= 5  # both sides of the question are exercised


# ---------------------------------------------------------------------------- the goal


@pytest.mark.parametrize("distance", [0.499, 0.4999, 0.49999, 0.4999999, 0.5001, 0.501])
def test_goal_grazed_between_samples_on_a_straight_path(distance):
    """A straight full-speed path passing ``distance`` metres from the goal (tolerance
    0.5 m) in the middle of a period: success iff the path enters the disc, at the pass."""
    env = make()
    c = env.config
    tol = c["goal_tolerance"]
    chord = math.sqrt(max(tol**2 - distance**2, 0.0))
    start = (-3.0, 0.0, 0.0)
    goal = (-3.0 + 0.5 * c["max_speed"] * env.dt + chord, distance, 0.0)
    reset(env, flat(), start, goal)
    info, terminated, ref = step_and_reference(env, flat(), FULL)
    free = reference(flat(), c, start, c["max_speed"], 0.0, env.dt, goal, events=False)
    assert free.peaks["goal"] == pytest.approx(tol - distance, abs=1e-9)
    if distance < tol:
        assert ref.kind == "goal" and info["is_success"] and terminated
        assert 0.4 * env.dt < ref.t < 0.6 * env.dt
        assert along(env.state, ref) < EVENT_POSITION_TOLERANCE
        assert math.hypot(env.state[0] - goal[0], env.state[1] - goal[1]) <= tol
    else:
        assert ref.kind == "none" and not info["is_success"] and not terminated
        assert along(env.state, ref) < 1e-9  # flat: the exact arc


@pytest.mark.parametrize("side", [1.0, -1.0])
@pytest.mark.parametrize("distance", [0.499, 0.4999, 0.5001, 0.501])
def test_goal_grazed_by_a_speed_limited_turn(distance, side):
    """A turning full-speed period on the paper's terrain, where the limit slows the car,
    passing ``distance`` from the goal (inside or outside the turn: ``side``); the goal is
    placed from the reference path itself, so the pass is where the reference says."""
    env = make(scenario="paper")
    env.reset(seed=0)
    c = env.config
    truth = NoiseT(env.scenario.terrain)
    u1, u2 = c["max_speed"], 0.8 * c["omega_max"]
    start = np.array([-1.0, -3.0, 0.3])
    free = reference(truth, c, start, u1, u2, env.dt, (99, 99), events=False)
    tm = 0.5 * env.dt
    xm, ym, thm, _ = free.sol.sol(tm)
    assert limit(c, truth(xm, ym)) < 0.8 * u1  # the limit binds there
    normal = side * np.array([-math.sin(thm), math.cos(thm)])
    goal = np.array([xm, ym]) + distance * normal
    ts = np.linspace(0.0, env.dt, 20001)
    for _ in range(3):  # the closest approach of the reference path at exactly `distance`
        path = free.sol.sol(ts)[:2]
        gap = np.hypot(path[0] - goal[0], path[1] - goal[1])
        k = int(np.argmin(gap))
        goal = path[:, k] + distance * (goal - path[:, k]) / gap[k]
    assert 0.3 * env.dt < ts[k] < 0.7 * env.dt
    env.reset(seed=0, options={"start": start, "goal": (goal[0], goal[1], 0.0)})
    action = env.action_from_control((u1, u2))
    info, terminated, ref = step_and_reference(env, truth, action, rtol=1e-11)
    gap = np.hypot(*(free.sol.sol(ts)[:2] - goal[:, None]))
    assert c["goal_tolerance"] - gap.min() == pytest.approx(
        c["goal_tolerance"] - distance, abs=1e-9
    )
    if distance < c["goal_tolerance"]:
        assert ref.kind == "goal" and info["is_success"] and terminated
        assert along(env.state, ref) < EVENT_POSITION_TOLERANCE
    else:
        assert ref.kind == "none" and not terminated and not info["is_success"]
        assert along(env.state, ref) < END_STATE_TOLERANCE


# ---------------------------------------------------------------------------- bounds


@pytest.mark.parametrize("aim", [(7.5, 7.5), (7.5, 7.499), (7.499, 7.5), (7.5, 7.49999)])
def test_leaving_through_a_corner(aim):
    """A full-speed straight path aimed at the corner (7.5, 7.5) or just beside it, leaving
    mid-period: out of bounds at the exit state."""
    env = make()
    u1 = env.config["max_speed"]
    heading = math.atan2(aim[1] - 6.9, aim[0] - 6.9)
    travel = 0.5 * u1 * env.dt
    start = (aim[0] - travel * math.cos(heading), aim[1] - travel * math.sin(heading), heading)
    reset(env, flat(), start, goal=(-5.0, -5.0, 0.0))
    info, terminated, ref = step_and_reference(env, flat(), FULL)
    assert ref.kind == "out_of_bounds" and info["out_of_bounds"] and terminated
    assert ref.state[:2] == pytest.approx(aim, abs=1e-9)
    assert along(env.state, ref) < EVENT_POSITION_TOLERANCE
    assert max(env.state[0], env.state[1]) > 7.5  # the reported state is outside


@pytest.mark.parametrize("depth", [1e-2, 1e-3, 1e-5, -1e-5, -1e-3])
def test_turn_clipping_the_edge_near_a_corner(depth):
    """A full-speed left turn tangent to the line ``x = 7.5 + depth`` at ``y = 7.2``, in the
    middle of a period: for ``depth > 0`` it leaves through the x edge for a moment (a
    chord of ``2 sqrt(2 R depth)``, 2 cm at 1e-5) and is out of bounds there; for
    ``depth < 0`` it stays in by ``|depth|`` and leaves later through the y edge, near the
    corner, in the same period."""
    env = make()
    c = env.config
    u1, u2 = c["max_speed"], c["omega_max"]
    radius = u1 / u2
    centre = np.array([7.5 + depth - radius, 7.2])
    theta0 = math.pi / 2 - u2 * 0.5 * env.dt  # the tangent is reached mid-period
    start = (*(centre + radius * np.array([math.sin(theta0), -math.cos(theta0)])), theta0)
    reset(env, flat(), start, goal=(-5.0, -5.0, 0.0))
    info, terminated, ref = step_and_reference(env, flat(), np.array([1.0, 1.0], np.float32))
    assert ref.kind == "out_of_bounds" and info["out_of_bounds"] and terminated
    assert ref.peaks["out_of_bounds"] <= max(depth, 0.0) + 1e-9
    if depth > 0:
        assert ref.state[0] == pytest.approx(7.5, abs=1e-9) and ref.t < 0.5 * env.dt
    else:
        assert ref.state[1] == pytest.approx(7.5, abs=1e-9) and ref.t > 0.5 * env.dt
    assert along(env.state, ref) < EVENT_POSITION_TOLERANCE


# ---------------------------------------------------------------------------- no false events


@pytest.mark.parametrize("mode", ["clip", "penalize"])
@pytest.mark.parametrize("gap", [1e-3, 1e-4, -1e-4, -1e-3])
def test_turn_grazing_the_nta_contour(gap, mode):
    """A full-speed turn tangent to the strip's ``T = tau1`` contour, ``gap`` metres
    outside it (``gap < 0``: inside), the tangent mid-period; the start is found by secant
    iteration on the reference path (in clip mode the speed falls as T rises). Outside:
    no event (no false positive 1e-4 m from the NTA); inside: NTA, at the entry."""
    env = make(speed_limit_mode=mode)
    c = env.config
    truth = strip(0.05, 0.2)  # |grad T| = 5 / m on the ramp
    u1, u2 = c["max_speed"], c["omega_max"]
    contour = 1.0 - 0.025 - 0.2 + 0.2 * c["tau1"]
    theta0 = math.pi / 2 - u2 * 0.5 * env.dt  # heading +y at the tangent, mid-period

    def deepest(x0):
        free = reference(
            truth, c, (x0, -3.0, theta0), u1, u2, env.dt, (99, 99), mode=mode, events=False
        )
        ts = np.linspace(0.0, env.dt, 4001)
        return float(free.sol.sol(ts)[0].max())

    target = contour - gap
    x0, x1 = contour - 0.3, contour - 0.2
    f0, f1 = deepest(x0) - target, deepest(x1) - target
    for _ in range(12):
        x0, x1, f0 = x1, x1 - f1 * (x1 - x0) / (f1 - f0), f1
        f1 = deepest(x1) - target
        if abs(f1) < 1e-10:
            break
    assert abs(f1) < 1e-8
    reset(env, truth, (x1, -3.0, theta0))
    info, terminated, ref = step_and_reference(
        env, truth, np.array([1.0, 1.0], np.float32), mode=mode
    )
    free = reference(
        truth, c, (x1, -3.0, theta0), u1, u2, env.dt, (99, 99), mode=mode, events=False
    )
    assert free.peaks["nta"] == pytest.approx(-5.0 * gap, abs=1e-6)
    if gap > 0:
        assert ref.kind == "none" and env_event(info) == "none" and not terminated
        assert along(env.state, ref) < END_STATE_TOLERANCE
    else:
        assert ref.kind == "nta" and info["nta"]
        assert along(env.state, ref) < EVENT_POSITION_TOLERANCE


def test_driving_along_the_nta_contour_and_the_edge():
    """Straight along the y axis 1e-4 m outside the NTA contour and 1e-4 m inside the x
    bound, for a whole period (clip mode: at the speed limit of T = tau1 - 5e-4): no event."""
    c = make().config
    truth = strip(0.05, 0.2)
    contour = 1.0 - 0.025 - 0.2 + 0.2 * c["tau1"]
    for x0, slant in ((contour - 1e-4, 0.0), (7.5 - 1e-4, 0.0), (contour - 1e-3, 1e-3)):
        env = make()
        reset(env, truth, (x0, -3.0, math.pi / 2 - slant))
        for _ in range(3):
            info, terminated, ref = step_and_reference(env, truth, FULL)
            assert ref.kind == "none" and env_event(info) == "none" and not terminated
            assert along(env.state, ref) < END_STATE_TOLERANCE


# ---------------------------------------------------------------------------- the speed limit


@pytest.mark.parametrize("scenario", ["paper", "random"])
def test_continuous_speed_limit_on_perlin_terrain(scenario):
    """Random full-speed periods on Perlin terrains: the end state (or event state) against
    solve_ivp (rtol 1e-9, max_step 1e-3) of ``v = min(u1, limit(T_noise))``; along the env's
    own trace, sampled every 1 ms, the speed stays within 0.05 m/s of ``min(u1, limit)`` on
    the true terrain at the trace's positions (never above the limit, never below it)."""
    env = make(scenario=scenario)
    rng = np.random.default_rng(11)
    worst_end = worst_over = worst_under = worst_mismatch = 0.0
    binding = periods = 0
    for episode in range(1 if scenario == "paper" else 3):
        env.reset(seed=episode)
        c = env.config
        truth = NoiseT(env.scenario.terrain)
        u1, goal = c["max_speed"], env.scenario.goal
        count = 24 if scenario == "paper" else 8
        while count:
            state = np.array([*rng.uniform(-6.5, 6.5, 2), rng.uniform(-math.pi, math.pi)])
            if truth(*state[:2]) > c["tau1"] - 0.02:
                continue
            count -= 1
            action = np.array([1.0, rng.uniform(-1, 1)], np.float32)
            u2 = env.control_from_action(action)[1]
            trace, period = env.period_trace(state, action)
            ref = reference(truth, c, state, u1, u2, env.dt, goal, rtol=1e-9, max_step=1e-3)
            kind = KINDS[int(period["event"]) - 1] if period["event"] else "none"
            assert kind == ref.kind
            if ref.kind == "none":
                assert period["duration"] == pytest.approx(env.dt, abs=1e-12)
            assert trace[-1, 1:3] == pytest.approx([period["x"], period["y"]], abs=0)
            assert trace[-1, 3] == pytest.approx(state[2] + u2 * trace[-1, 0], abs=1e-12)
            worst_end = max(worst_end, along(trace[-1, 1:3], ref))
            _, x, y, speed, mismatch = trace_samples(trace, u2)
            lim = limit_many(c, truth.many(x, y))
            worst_over = max(worst_over, float(np.max(speed - lim)))
            worst_under = max(worst_under, float(np.max(np.minimum(u1, lim) - speed)))
            worst_mismatch = max(worst_mismatch, float(np.abs(mismatch).max()))
            binding += bool(lim.min() < u1 - 0.5)
            periods += 1
    assert binding >= periods // 3  # the limit binds over a good part of the periods
    assert worst_end < PERLIN_END_TOLERANCE, worst_end
    assert worst_mismatch < 0.01, worst_mismatch  # rows' positions agree with their speeds
    assert worst_over < SPEED_TOLERANCE, worst_over
    assert worst_under < SPEED_TOLERANCE, worst_under


def test_penalize_mode_speed_is_the_command_and_the_excess_integral():
    """Penalize mode on the paper's terrain: the car runs at ``u1`` (the trace's speed),
    the end state is the exact arc, and the step's ``speed_excess_cost`` reward term over
    its weight, negated, is the reference's integral of ``max(u1 - limit(T), 0) dt``."""
    env = make(scenario="paper", speed_limit_mode="penalize")
    env.reset(seed=0)
    c = env.config
    truth = NoiseT(env.scenario.terrain)
    rng = np.random.default_rng(5)
    checked = 0
    worst = 0.0
    while checked < 16:
        state = np.array([*rng.uniform(-6.5, 6.5, 2), rng.uniform(-math.pi, math.pi)])
        if truth(*state[:2]) > c["tau1"] - 0.02:
            continue
        action = np.array([rng.uniform(0.0, 1.0), rng.uniform(-1, 1)], np.float32)
        u1, _ = env.control_from_action(action)
        trace, _ = env.period_trace(state, action)
        np.testing.assert_allclose(trace[:, 4], u1, rtol=0, atol=1e-12)
        env.reset(seed=0, options={"start": state})
        info, _, ref = step_and_reference(env, truth, action, mode="penalize", rtol=1e-9)
        assert env_event(info) == ref.kind
        excess = -info["rewards"]["speed_excess_cost"] / c["speed_excess_cost"]
        worst = max(worst, abs(excess - ref.state[3]))
        assert excess == pytest.approx(ref.state[3], abs=1e-3)
        assert along(env.state, ref) < EVENT_POSITION_TOLERANCE
        checked += ref.state[3] > 0.05  # periods with a real excess
    assert worst < 1e-3


def test_node_sampling_holds_the_limit_of_the_period_start():
    """``speed_limit_sampling="node"``: over the period the speed is exactly
    ``min(u1, limit(T(start)))`` (the paper's node constraint), whatever the terrain does
    later in the period; the end state is the arc at that speed."""
    env = make(scenario="paper", speed_limit_sampling="node")
    env.reset(seed=0)
    c = env.config
    truth = NoiseT(env.scenario.terrain)
    rng = np.random.default_rng(7)
    changed = 0
    for _ in range(20):
        while True:
            state = np.array([*rng.uniform(-6.5, 6.5, 2), rng.uniform(-math.pi, math.pi)])
            if truth(*state[:2]) < c["tau1"] - 0.02:
                break
        action = np.array([rng.uniform(0.0, 1.0), rng.uniform(-1, 1)], np.float32)
        u1, u2 = env.control_from_action(action)
        held = min(u1, limit(c, truth(*state[:2])))
        trace, _ = env.period_trace(state, action)
        np.testing.assert_allclose(trace[:, 4], held, rtol=0, atol=1e-5)
        env.reset(seed=0, options={"start": state})
        info, _, ref = step_and_reference(env, truth, action, node=True)
        assert env_event(info) == ref.kind
        assert along(env.state, ref) < (EVENT_POSITION_TOLERANCE if ref.kind != "none" else 1e-5)
        assert info["speed"] == pytest.approx(held, abs=1e-5)
        _, x, y, _, _ = trace_samples(trace, u2)
        changed += bool(np.ptp(np.minimum(u1, limit_many(c, truth.many(x, y)))) > 0.1)
    assert changed >= 5  # the continuous limit would have differed


# ---------------------------------------------------------------------------- steep ramps


def ramp(level_left: float, level_right: float, width: float) -> Bilinear:
    """T = level_left for x <= 0, linear to level_right at x = width, constant beyond."""
    column = np.array([level_left, level_left, level_right, level_right])
    return Bilinear(
        [BOUNDS[0], 0.0, width, BOUNDS[1]],
        [BOUNDS[2], BOUNDS[3]],
        column[:, None] * np.ones((1, 2)),
    )


@pytest.mark.parametrize(
    ("level", "width", "x0"), [(0.8, 0.05, 0.0053), (0.5, 0.1, 0.0486), (0.3, 0.3, 0.0771)]
)
def test_speed_recovers_when_leaving_constrained_ground(level, width, x0):
    """T falls from ``level`` to 0 over ``width`` metres ahead of a full-speed car (clip):
    along the trace the speed stays within 0.05 m/s of ``min(u1, limit(T))`` on the true
    terrain, and the period ends where the reference does. (The step-size control once let a
    piece run 1.55 -> 5.56 m/s linearly over 32 ms where the truth reaches 5.56 m/s in
    13 ms: 2.3 m/s under it, the period 23 mm short.)"""
    env = make()
    c = env.config
    truth = ramp(level, 0.0, width)
    reset(env, truth, (x0, 0.0, 0.0), goal=(6.0, 6.0, 0.0))
    trace, _ = env.period_trace(env.state, FULL)
    _, x, y, speed, _ = trace_samples(trace, 0.0, 1e-5)
    true_speed = np.minimum(c["max_speed"], limit_many(c, truth.many(x, y)))
    assert np.max(true_speed - speed) < SPEED_TOLERANCE
    assert np.max(speed - true_speed) < SPEED_TOLERANCE
    ref = reference(truth, c, (x0, 0.0, 0.0), c["max_speed"], 0.0, env.dt, (6.0, 6.0))
    assert along(trace[-1, 1:3], ref) < END_STATE_TOLERANCE


@pytest.mark.parametrize("x0", [-1.0785714285714285, -0.3257142857142856])
def test_trace_rows_agree_with_their_speeds_entering_a_steep_ramp(x0):
    """T rises from 0 to 1 over 5 cm ahead of a full-speed car (clip): the distance between
    two trace rows is the one the linear speed between them covers (within 0.01 m/s of
    mean speed), and the period ends where (and when) the reference does. (A piece once
    covered 1.5 m/s less than its rows' speeds said: the car ended 6.6 mm behind or
    entered the NTA 2.6 ms late.)"""
    env = make()
    c = env.config
    truth = ramp(0.0, 1.0, 0.05)
    reset(env, truth, (x0, 0.0, 0.0), goal=(-6.0, 6.0, 0.0))
    trace, period = env.period_trace(env.state, FULL)
    *_, mismatch = trace_samples(trace, 0.0)
    assert np.abs(mismatch).max() < 0.01
    ref = reference(truth, c, (x0, 0.0, 0.0), c["max_speed"], 0.0, env.dt, (-6.0, 6.0))
    assert along(trace[-1, 1:3], ref) < END_STATE_TOLERANCE
    assert period["duration"] == pytest.approx(ref.t, abs=2e-4)


# ---------------------------------------------------------------------------- bench command


def test_bench_reference_agrees_with_solve_ivp():
    """The bench's own reference (RK4 at 1 ms, sub-sampled event search, bisection) against
    this file's solve_ivp reference, on random full-speed periods of the paper's terrain
    (many of them leaving the bounds or entering the NTA) and a goal pass."""
    from trav_env.training.commands import bench_fidelity as bf

    env = make(scenario="paper")
    env.reset(seed=0)
    c = env.config
    truth = NoiseT(env.scenario.terrain)
    physics = bf.Physics(
        c["max_speed"], c["speed_gain"], c["tau0"], c["tau1"], c["goal_tolerance"], True
    )
    goal, bounds = env.scenario.goal, env.scenario.map.bounds
    rng = np.random.default_rng(2)
    batch, starts = bf.Batch(), []
    while len(starts) < 24:
        state = np.array([*rng.uniform(-7.4, 7.4, 2), rng.uniform(-math.pi, math.pi)])
        if truth(*state[:2]) < c["tau1"] - 0.02:
            starts.append((state, rng.uniform(-1, 1) * c["omega_max"]))
    axis = np.arange(-7.0, 7.0, 0.05)
    gx, gy = np.meshgrid(axis, axis, indexing="ij")
    deep = np.flatnonzero(truth.many(gx, gy).ravel() > c["tau1"] + 0.02)
    while len(starts) < 30:  # toward an NTA point 0.2 m away
        k = deep[rng.integers(deep.size)]
        heading = rng.uniform(-math.pi, math.pi)
        x, y = gx.flat[k] - 0.2 * math.cos(heading), gy.flat[k] - 0.2 * math.sin(heading)
        if truth(x, y) < c["tau1"] - 0.02:
            starts.append((np.array([x, y, heading]), 0.0))
    # through the goal disc, 0.3 m from the goal, 0.4 m after the start
    ahead, normal = (
        np.array([math.cos(0.4), math.sin(0.4)]),
        np.array([-math.sin(0.4), math.cos(0.4)]),
    )
    starts.append((np.array([*(goal[:2] - 0.8 * ahead + 0.3 * normal), 0.4]), 0.0))
    for state, u2 in starts:
        batch.add(state, c["max_speed"], u2, 0, (goal[0], goal[1]), tuple(bounds), {})
    ref = bf.integrate_reference(
        batch, bf.TrueTerrain([env.scenario.terrain]), physics, env.dt, 1e-3
    )
    kinds = set()
    for i, (state, u2) in enumerate(starts):
        mine = reference(truth, c, state, c["max_speed"], u2, env.dt, goal, bounds)
        kind = bf.KINDS[ref.kind[i]] if ref.kind[i] >= 0 and ref.time[i] <= env.dt else "none"
        assert kind == mine.kind, i
        kinds.add(kind)
        if kind == "none":
            end = ref.samples_x[i, 200], ref.samples_y[i, 200]
            assert math.hypot(end[0] - mine.state[0], end[1] - mine.state[1]) < 1e-6
        else:
            assert ref.time[i] == pytest.approx(mine.t, abs=1e-6)
            assert math.hypot(*(ref.state[i] - mine.state[:2])) < 1e-6
    assert kinds == {"none", "out_of_bounds", "nta", "goal"}


def test_bench_counts_a_missed_and_an_extra_event():
    """The bench's bookkeeping on made-up env records: an env that reports nothing where
    the reference leaves the bounds has missed it; one that reports a goal nowhere near the
    goal has an extra, unconfirmed event."""
    from trav_env.training.commands import bench_fidelity as bf

    env = make(scenario="paper")
    env.reset(seed=0)
    c = env.config
    physics = bf.Physics(
        c["max_speed"], c["speed_gain"], c["tau0"], c["tau1"], c["goal_tolerance"], True
    )
    terrain = bf.TrueTerrain([env.scenario.terrain])
    goal, bounds = env.scenario.goal, tuple(env.scenario.map.bounds)
    u1, dt = c["max_speed"], env.dt
    batch = bf.Batch()
    starts = [np.array([-7.0, y, math.pi]) for y in np.linspace(-6, 6, 25)]
    starts = [s for s in starts if env.scenario.terrain.value_at(*s[:2]) < 0.5]
    leaving, staying = starts[0], np.array([*starts[0][:2], 0.0])
    for state, kind in ((leaving, -1), (staying, 2)):
        end = state[:2] + u1 * dt * np.array([math.cos(state[2]), math.sin(state[2])])
        trace = np.array([[0.0, *state, u1], [dt, *end, state[2], u1]])
        record = {
            "seed": 0,
            "step": 0,
            "trace": trace,
            "kind": kind,
            "duration": dt,
            "end": end,
            "excess": 0.0,
        }
        batch.add(state, u1, 0.0, 0, (goal[0], goal[1]), bounds, record)
    ref = bf.integrate_reference(batch, terrain, physics, dt, 1e-3)
    assert bf.KINDS[ref.kind[0]] == "out_of_bounds" and ref.time[0] < dt
    tally = bf.Tally()
    bf._compare(batch, ref, terrain, physics, dt, tally, "made-up")
    figures = tally.figures()
    assert figures["events"]["out_of_bounds"]["missed"] == 1
    assert figures["events"]["goal"]["extra"] == 1 and figures["extra_confirmed"] == 0
    assert figures["missed_events"] == 1 and figures["extra_events"] == 1


def _bench_json(*argv):
    from trav_env.training.commands import bench_fidelity

    parser = argparse.ArgumentParser()
    bench_fidelity.add_arguments(parser)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert bench_fidelity.run(parser.parse_args([*argv, "--json"])) == 0
    return json.loads(out.getvalue())


def test_bench_fidelity_command():
    """``trav-env bench fidelity --episodes 4 --json``: one JSON object with the figures,
    consistent, no missed event on these episodes; a coarse integration (``--set
    integration_step=1.0 --set speed_tolerance=1.0``) shows in the end-state error."""
    figures = _bench_json("--episodes", "4")
    assert figures["episodes"] == 4 and figures["mode"] == "clip"
    assert set(figures["policies"]) == {"random_turning", "straight_to_goal"}
    for name, p in figures["policies"].items():
        assert p["episodes"] == 4 and p["steps"] >= 4
        for kind in KINDS:
            counts = p["events"][kind]
            for key in ("reference", "env", "matched", "missed", "extra", "confirmed", "straddled"):
                assert isinstance(counts[key], int) and counts[key] >= 0, (name, kind, key)
            assert counts["matched"] + counts["missed"] == counts["reference"]
            assert counts["matched"] + counts["extra"] == counts["env"]
            assert counts["missed"] == 0, (name, kind)
        assert p["missed_events"] == sum(p["events"][k]["missed"] for k in KINDS) == 0
        # every episode ends in an event or at the time limit
        assert p["terminations"] == sum(p["events"][k]["env"] for k in KINDS) <= p["episodes"]
        assert p["trace_inconsistencies"] == 0
        assert 0 < p["event_position_error_max_m"] < EVENT_POSITION_TOLERANCE
        assert 0 < p["end_state_error_max_m"] < END_STATE_TOLERANCE
        assert 0 < p["speed_excess_max_mps"] <= SPEED_TOLERANCE
        assert 0 < p["speed_under_max_mps"] <= SPEED_TOLERANCE
        clip = p["clip"]
        assert 0.0 < clip["fraction_of_steps_clipped"] <= 1.0
        assert 0.0 < clip["mean_clip_mps"] <= clip["max_clip_mps"] <= figures["max_speed"]
    assert figures["missed_events"] == 0
    assert figures["targets"] == {"missed_events": 0, "speed_excess_mps": 0.05}
    coarse = _bench_json(
        "--episodes", "4", "--set", "integration_step=1.0", "--set", "speed_tolerance=1.0"
    )
    assert coarse["config"] == {"integration_step": 1.0, "speed_tolerance": 1.0}
    assert coarse["end_state_error_max_m"] > END_STATE_TOLERANCE
