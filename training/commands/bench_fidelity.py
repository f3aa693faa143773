"""Physics fidelity of TravNav-v1 against an independent 1 ms reference: events, speed limit.

Two policies each run ``--episodes`` N episodes on the random scenarios of reset seeds
0..N-1 (the same N scenarios for both, so 2N episodes in all), in ``--mode clip``
(default) or ``penalize``:

* ``random_turning``: full speed ``u1 = max_speed``, turn rate ``u2`` uniform in
  ``[-omega_max, omega_max]``, a new draw every step from one generator seeded by
  ``--seed`` (drawn on across the episodes);
* ``straight_to_goal``: :class:`trav_env.baselines.heuristics.StraightToGoalAgent`.

Every control period is re-integrated from the env's state before the step, independently
of :mod:`trav_env.physics`: RK4 with ``--reference-step`` (1 ms) steps of ``dx/dt = v
cos(theta), dy/dt = v sin(theta)``, ``theta = theta0 + u2 t``, with ``v = min(u1,
limit(T))`` (clip; eq. (9) ``limit = max_speed / (1 + K max(T - tau0, 0))``) or ``u1``
(penalize, with the integral of ``max(u1 - limit, 0)``), ``T`` the true terrain
recomputed through the ``noise`` package. Events (NTA ``T > tau1``, goal pass ``|p - goal|
<= goal_tolerance``, bounds exit) are checked at every sample; in a step that could hide
one (goal and bounds: the 1-Lipschitz bound ``G_a + G_b + ds > 0``; NTA: either end above
``tau1`` minus twice the largest slope of T measured on the samples times half the step)
at 19 more sub-samples (so the reference resolves excursions down to 0.3 mm of path at
full speed), and the first crossing is bisected to ~1e-8 s.

Counted per event kind, per period (the reference runs 2 ms past the period, to see events
that fall on the other side of a period boundary):

* ``missed``: the reference has the event in the period, the env does not report it then;
* ``extra``: the env reports an event the reference does not have in the period (of
  which ``confirmed``: the env's event state is in the event region of the true terrain);
* ``straddled``: env and reference put the same event within 2 ms of a period boundary,
  on its two sides (counted as matched);
* event position error: the largest distance between the env's event state and the
  reference's first event sample; end-state error: the same at the end of periods
  without event.

Along the env's own trace (``env.unwrapped.period_trace``: speed linear in time between
rows, positions on each piece's Dubins arc between its two rows), sampled every 1 ms: the
largest speed excess ``v_env - limit(T(x_env))`` and under-speed ``min(u1, limit) -
v_env`` (clip mode; penalize: the largest ``|v_env - u1|`` and the error of the step's
integrated excess, from the ``speed_excess_cost`` reward term), with where they occur, and
the largest gap between the mean speed of a piece that its rows' positions imply and the
mean of its rows' speeds (0 for a consistent trace). Per policy, from the step infos: the
fraction of steps whose speed the limit clipped (``speed_clipped_time > 0``) and the clip:
``speed_command - speed`` (the period's mean loss, m/s), its mean over the clipped steps,
and the largest ``speed_clip_max``. Targets: 0 missed events, excess <= 0.05 m/s.
``--set KEY=VALUE`` passes an env config key; ``--json`` prints one JSON object instead of
the table (disagreements listed, up to 10 per policy). Limits, checked before any work:
``--episodes`` 1 to 10^6, ``--seed`` >= 0, ``--reference-step`` from 1e-5 to 1e-2 s and a
whole fraction of the env's control period (``final_time / num_intervals``, 0.2 s).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from itertools import repeat
from typing import Any

import gymnasium as gym
import noise
import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import RegularGridInterpolator
from tqdm import tqdm

import trav_env  # noqa: F401  (registers TravNav-v1)
from trav_env.baselines.heuristics import StraightToGoalAgent
from trav_env.maps import RasterTerrain
from trav_env.training.cli import check_int, check_number, parse_key_values

ENV_ID = "trav_env:TravNav-v1"
POLICIES = ("random_turning", "straight_to_goal")
KINDS = ("out_of_bounds", "nta", "goal")  # the reference's ranking of simultaneous events
TARGET_EXCESS = 0.05  # m/s
MAX_EPISODES = 10**6  # episodes per policy: a day's run at about 10 ms an episode
#: range of ``--reference-step``, s: finer than 10 us only slows the RK4 reference down
REFERENCE_STEP_RANGE = (1e-5, 1e-2)
STRADDLE = 2e-3  # s: events this close to a period boundary may fall on either side
SUBSAMPLES = 20  # sub-intervals of a reference step where an event may hide
BATCH = 4096  # periods re-integrated together
DETAILS = 10  # disagreements listed in the JSON, per policy


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--episodes", type=int, default=1000, help=f"episodes per policy, 1 to {MAX_EPISODES:.0e}"
    )
    parser.add_argument("--mode", choices=("clip", "penalize"), default="clip")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random turning, >= 0")
    parser.add_argument(
        "--reference-step",
        type=float,
        default=1e-3,
        help="RK4 step of the reference, s: 1e-5 to 1e-2, dividing the control period (1e-3)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an env config key (VALUE in JSON, e.g. event_tolerance=0.001); repeatable",
    )
    parser.add_argument("--json", action="store_true", help="print a JSON object")


# ---------------------------------------------------------------------------- the true terrain


class TrueTerrain:
    """``T`` of the periods' Perlin terrains through the ``noise`` package:
    ``clip((pnoise2(x / scale + ox, y / scale + oy) - low) * inv_span, 0, 1)`` (the
    documented field of :class:`trav_env.maps.PerlinTerrain`), each point on the terrain of
    its period ``rows``; of raster terrains (DEM windows), their bilinear interpolation by
    :class:`scipy.interpolate.RegularGridInterpolator`."""

    def __init__(self, terrains: list[Any]) -> None:
        self.rasters = None
        if terrains and all(isinstance(t, RasterTerrain) for t in terrains):
            # raster truths (DEM windows, terrain_seeds='dem-train'): bilinear through scipy
            self.rasters = [RegularGridInterpolator((t.x, t.y), t.values) for t in terrains]
            return
        for t in terrains:
            if not hasattr(t, "_ox"):
                raise ValueError(
                    f"bench fidelity needs Perlin terrains or raster terrains (not a mix), "
                    f"got {type(t).__name__}"
                )
        self.scale = np.array([t.scale for t in terrains])
        self.ox = np.array([t._ox for t in terrains])
        self.oy = np.array([t._oy for t in terrains])
        self.low = np.array([t._low for t in terrains])
        self.inv_span = np.array([t._inv_span for t in terrains])
        self.octaves = np.array([t.octaves for t in terrains])
        self.persistence = np.array([t.persistence for t in terrains])
        self.lacunarity = np.array([t.lacunarity for t in terrains])
        self.base = np.array([t.seed % 256 for t in terrains])

    def __call__(self, x: NDArray, y: NDArray, rows: NDArray) -> NDArray[np.float64]:
        x, y, rows = np.broadcast_arrays(x, y, rows)
        r = rows.ravel()
        if self.rasters is not None:  # outside a raster: its nearest border value
            t = np.empty(r.size)
            for row in np.unique(r):
                at = r == row
                f = self.rasters[row]
                gx, gy = f.grid
                px = np.clip(x.ravel()[at], gx[0], gx[-1])
                py = np.clip(y.ravel()[at], gy[0], gy[-1])
                t[at] = f(np.column_stack([px, py]))
            return t.reshape(x.shape)
        u = (x.ravel() / self.scale[r] + self.ox[r]).tolist()
        v = (y.ravel() / self.scale[r] + self.oy[r]).tolist()
        raw = np.fromiter(
            map(
                noise.pnoise2,
                u,
                v,
                self.octaves[r].tolist(),
                self.persistence[r].tolist(),
                self.lacunarity[r].tolist(),
                repeat(1024),
                repeat(1024),
                self.base[r].tolist(),
            ),
            float,
            len(u),
        )
        t = np.clip((raw - self.low[r]) * self.inv_span[r], 0.0, 1.0)
        return t.reshape(x.shape)


# ---------------------------------------------------------------------------- the reference


@dataclass
class Physics:
    """The model's constants, from the env's config."""

    max_speed: float
    gain: float
    tau0: float
    tau1: float
    goal_tolerance: float
    clip: bool

    def limit(self, t: NDArray) -> NDArray[np.float64]:
        """Eq. (9)."""
        return self.max_speed / (1.0 + self.gain * np.maximum(t - self.tau0, 0.0))


@dataclass
class Batch:
    """Periods to re-integrate: per period its start, command, terrain (an index into the
    batch's terrains), goal and bounds, and the env's record of it."""

    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    theta: list[float] = field(default_factory=list)
    u1: list[float] = field(default_factory=list)
    u2: list[float] = field(default_factory=list)
    terrain: list[int] = field(default_factory=list)
    goal: list[tuple[float, float]] = field(default_factory=list)
    bounds: list[tuple[float, ...]] = field(default_factory=list)
    records: list[dict[str, Any]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.x)

    def add(self, state, u1, u2, terrain, goal, bounds, record) -> None:
        self.x.append(float(state[0]))
        self.y.append(float(state[1]))
        self.theta.append(float(state[2]))
        self.u1.append(float(u1))
        self.u2.append(float(u2))
        self.terrain.append(terrain)
        self.goal.append(goal)
        self.bounds.append(bounds)
        self.records.append(record)


@dataclass
class Starts:
    """The starting points of RK4 steps (arrays of one shape): the row of each point's period
    (its terrain), position, the period's start heading and command."""

    rows: NDArray[np.int64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    theta0: NDArray[np.float64]
    u1: NDArray[np.float64]
    u2: NDArray[np.float64]

    def take(self, index: Any) -> Starts:
        return Starts(*(getattr(self, f)[index] for f in ("rows", "x", "y", "theta0", "u1", "u2")))


def rk4_step(terrain: TrueTerrain, physics: Physics, p: Starts, t0, h):
    """One RK4 step of ``h`` seconds from ``p`` at time ``t0`` of its period (the heading is
    ``theta0 + u2 t``): ``(x, y, excess, T)``, the position after it, the step's integral of
    ``max(u1 - limit, 0) dt`` and ``T`` at the start."""

    def stage(px, py):
        t = terrain(px, py, p.rows)
        lim = physics.limit(t)
        v = np.minimum(p.u1, lim) if physics.clip else p.u1
        return t, v, np.maximum(p.u1 - lim, 0.0)

    th1, thm, th2 = (p.theta0 + p.u2 * (t0 + f * h) for f in (0.0, 0.5, 1.0))
    c1, s1, cm, sm, c2, s2 = (f(a) for a in (th1, thm, th2) for f in (np.cos, np.sin))
    t_start, v1, g1 = stage(p.x, p.y)
    _, v2, g2 = stage(p.x + 0.5 * h * v1 * c1, p.y + 0.5 * h * v1 * s1)
    _, v3, g3 = stage(p.x + 0.5 * h * v2 * cm, p.y + 0.5 * h * v2 * sm)
    _, v4, g4 = stage(p.x + h * v3 * cm, p.y + h * v3 * sm)
    x = p.x + h / 6.0 * (v1 * c1 + 2.0 * (v2 + v3) * cm + v4 * c2)
    y = p.y + h / 6.0 * (v1 * s1 + 2.0 * (v2 + v3) * sm + v4 * s2)
    return x, y, h / 6.0 * (g1 + 2.0 * (g2 + g3) + g4), t_start


def _event_values(physics, terrain_values, x, y, gx, gy, bounds):
    """``(3, ...)``: bounds ``max(x_min - x, x - x_max, ...)``, NTA ``T - tau1``, goal
    ``tolerance - |p - goal|`` (an event where > 0); ``bounds`` ``(4, ...)``."""
    outside = np.maximum.reduce([bounds[0] - x, x - bounds[1], bounds[2] - y, y - bounds[3]])
    goal = physics.goal_tolerance - np.hypot(x - gx, y - gy)
    return np.stack([outside, terrain_values - physics.tau1, goal])


@dataclass
class ReferenceResult:
    kind: NDArray[np.int64]  # -1 none, else index into KINDS
    time: NDArray[np.float64]  # of the first event (inf without)
    state: NDArray[np.float64]  # (M, 2) at the event
    samples_x: NDArray[np.float64]  # (M, S + 1)
    samples_y: NDArray[np.float64]
    samples_t: NDArray[np.float64]  # (S + 1,) times
    excess: NDArray[np.float64]  # (M, S + 1) the integral of max(u1 - limit, 0)
    peaks: NDArray[np.float64]  # (M, 3) the largest sample event value before the event


def integrate_reference(
    batch: Batch, terrain: TrueTerrain, physics: Physics, dt: float, h: float
) -> ReferenceResult:
    """The reference of every period of ``batch`` over ``dt + STRADDLE`` seconds (module
    doc): RK4 samples every ``h`` seconds, then the first event of each period."""
    m = len(batch)
    steps = math.ceil((dt + STRADDLE) / h - 1e-9)
    p = Starts(
        *(np.asarray(v) for v in (batch.terrain, batch.x, batch.y, batch.theta)),
        np.asarray(batch.u1),
        np.asarray(batch.u2),
    )
    gx, gy = (np.asarray(v, float) for v in zip(*batch.goal, strict=True))
    bounds = np.asarray(batch.bounds, float).T  # (4, M)
    xs, ys = np.empty((m, steps + 1)), np.empty((m, steps + 1))
    ts, es = np.empty((m, steps + 1)), np.zeros((m, steps + 1))
    xs[:, 0], ys[:, 0] = p.x, p.y
    for n in range(steps):
        step = Starts(p.rows, xs[:, n], ys[:, n], p.theta0, p.u1, p.u2)
        xs[:, n + 1], ys[:, n + 1], de, ts[:, n] = rk4_step(terrain, physics, step, n * h, h)
        es[:, n + 1] = es[:, n] + de
    ts[:, steps] = terrain(xs[:, steps], ys[:, steps], p.rows)
    times = h * np.arange(steps + 1)
    g = _event_values(physics, ts, xs, ys, gx[:, None], gy[:, None], bounds[:, :, None])
    # the first sample event (not the start: the env starts a period outside every event)
    positive = (g[:, :, 1:] > 0.0).any(axis=0)
    first_sample = np.where(positive.any(axis=1), positive.argmax(axis=1) + 1, steps + 1)
    # steps that could hide an event, up to that sample: certified for goal and bounds (G is
    # 1-Lipschitz in position, the step at most u1 h long), for the NTA either end above
    # tau1 minus twice the largest slope of T measured on the samples times half the step
    ds = p.u1[:, None] * h
    slope = np.abs(np.diff(ts, axis=1)) / np.maximum(np.hypot(np.diff(xs), np.diff(ys)), 1e-12)
    margin = np.maximum(2.0 * float(slope.max(initial=0.0)) * 0.5 * ds, 1e-3)
    flag = (
        (g[0, :, :-1] + g[0, :, 1:] + ds > 0.0)
        | (np.maximum(g[1, :, :-1], g[1, :, 1:]) > -margin)
        | (g[2, :, :-1] + g[2, :, 1:] + ds > 0.0)
    )
    flag &= np.arange(steps)[None, :] < first_sample[:, None]
    pm, pn = np.nonzero(flag)
    kind = np.full(m, -1)
    event_time = np.full(m, np.inf)
    state = np.full((m, 2), np.nan)
    if pm.size:
        # SUBSAMPLES sub-samples of each such step (the last one is the next sample)
        shape = (pm.size, SUBSAMPLES)
        sub = Starts(
            *(
                np.broadcast_to(v[:, None], shape)
                for v in (p.rows[pm], xs[pm, pn], ys[pm, pn], p.theta0[pm], p.u1[pm], p.u2[pm])
            )
        )
        t0 = np.broadcast_to((pn * h)[:, None], shape)
        sub_h = np.broadcast_to(np.arange(1, SUBSAMPLES + 1) * h / SUBSAMPLES, shape)
        sx, sy, _, _ = rk4_step(terrain, physics, sub, t0, sub_h)
        sg = _event_values(
            physics,
            terrain(sx, sy, sub.rows),
            sx,
            sy,
            gx[pm][:, None],
            gy[pm][:, None],
            bounds[:, pm][:, :, None],
        )
        hit = (sg > 0.0).any(axis=0)  # (K, SUBSAMPLES)
        # per period, its earliest step with an event
        chosen: dict[int, int] = {}
        for k in np.lexsort((pn, pm)):
            if hit[k].any():
                chosen.setdefault(int(pm[k]), int(k))
        if chosen:
            ks = np.array(list(chosen.values()))
            js = hit[ks].argmax(axis=1)  # the first sub-sample inside: bracket (js, js + 1]
            lo, hi = js * h / SUBSAMPLES, (js + 1) * h / SUBSAMPLES
            start, t_start = sub.take((ks, 0)), pn[ks] * h
            periods = pm[ks]
            g_args = (gx[periods], gy[periods], bounds[:, periods])
            for _ in range(12):  # bisection of the crossing, to h / SUBSAMPLES / 4096
                mid = 0.5 * (lo + hi)
                mx, my, _, _ = rk4_step(terrain, physics, start, t_start, mid)
                mg = _event_values(physics, terrain(mx, my, start.rows), mx, my, *g_args)
                inside = (mg > 0.0).any(axis=0)
                hi, lo = np.where(inside, mid, hi), np.where(inside, lo, mid)
            ex, ey, _, _ = rk4_step(terrain, physics, start, t_start, hi)
            eg = _event_values(physics, terrain(ex, ey, start.rows), ex, ey, *g_args)
            kind[periods] = (eg > 0.0).argmax(axis=0)  # simultaneous: ranked as KINDS
            event_time[periods] = t_start + hi
            state[periods, 0], state[periods, 1] = ex, ey
    # a sample event that no flagged step before it explains (cannot happen: its own step is
    # flagged), kept for safety
    for i in np.flatnonzero((kind < 0) & (first_sample <= steps)):
        n = first_sample[i]
        kind[i] = int(np.argmax(g[:, i, n] > 0.0))
        event_time[i] = times[n]
        state[i] = xs[i, n], ys[i, n]
    before = times[None, :] <= event_time[:, None]
    peaks = np.where(before[None], g, -np.inf).max(axis=2).T
    return ReferenceResult(kind, event_time, state, xs, ys, times, es, peaks)


# ---------------------------------------------------------------------------- the env's side


def trace_samples(
    trace: NDArray, u2: float, spacing: float
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """``(x, y, speed, mismatch)`` along an env trace every ``spacing`` s (and at its end):
    the speed linear in time between rows, the position on the piece's Dubins arc between
    its two rows at the distance that speed covers, scaled to the distance the rows are
    apart. ``mismatch`` (per piece, m/s): the mean speed the rows' positions imply minus
    the mean of their speeds (0 for a consistent trace)."""
    times = trace[:, 0]
    if len(trace) < 2:
        return trace[:1, 1].copy(), trace[:1, 2].copy(), trace[:1, 4].copy(), np.zeros(1)
    t = np.append(np.arange(0.0, times[-1], spacing), times[-1])
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(trace) - 2)
    tau = np.diff(times)
    positive = tau > 0.0
    safe_tau = np.where(positive, tau, 1.0)
    moved = np.hypot(np.diff(trace[:, 1]), np.diff(trace[:, 2])) / _sinc(0.5 * u2 * tau)
    rows_mean = 0.5 * (trace[:-1, 4] + trace[1:, 4])
    mismatch = np.where(positive, moved / safe_tau - rows_mean, 0.0)
    r = t - times[k]
    va, vb = trace[k, 4], trace[k + 1, 4]
    speed = va + (vb - va) * r / safe_tau[k]
    covered = va * r + 0.5 * (vb - va) * r * r / safe_tau[k]
    full = rows_mean[k] * tau[k]
    s = np.where(full > 0.0, covered * moved[k] / np.where(full > 0.0, full, 1.0), 0.0)
    r_arc = np.where(moved[k] > 0.0, s / np.where(moved[k] > 0.0, moved[k], 1.0), 0.0) * tau[k]
    half = 0.5 * u2 * r_arc
    x = trace[k, 1] + s * _sinc(half) * np.cos(trace[k, 3] + half)
    y = trace[k, 2] + s * _sinc(half) * np.sin(trace[k, 3] + half)
    return x, y, speed, mismatch


def _sinc(half: NDArray) -> NDArray:
    """``sin(half) / half``."""
    half = np.asarray(half, float)
    safe = np.where(half == 0.0, 1.0, half)
    return np.where(np.abs(half) < 1e-8, 1.0 - half * half / 6.0, np.sin(safe) / safe)


def _env_kind(info: dict[str, Any]) -> int:
    flags = [info["out_of_bounds"], info["nta"], info["is_success"]]
    if sum(flags) > 1:
        raise RuntimeError(f"the env reports several events at once: {info}")
    return flags.index(True) if any(flags) else -1


class Tally:
    """The figures of one policy."""

    def __init__(self) -> None:
        self.episodes = self.steps = 0
        self.events = {
            k: dict.fromkeys(
                ("reference", "env", "matched", "missed", "extra", "confirmed", "straddled"), 0
            )
            for k in KINDS
        }
        self.event_error = self.end_error = 0.0
        self.excess = self.under = -math.inf
        self.excess_at: dict[str, Any] = {}  # where the largest excess and under-speed are
        self.under_at: dict[str, Any] = {}
        self.command_error = 0.0  # penalize: |v_env - u1|
        self.excess_integral_error = 0.0  # penalize: the step's excess against the reference
        self.inconsistent = 0  # steps whose trace end is not the env's state after the step
        self.mismatch = 0.0  # largest |mean speed of a piece by its positions - by its rows|
        self.clipped = 0
        self.clip_loss: list[float] = []
        self.clip_max = 0.0
        self.missed_details: list[dict[str, Any]] = []
        self.extra_details: list[dict[str, Any]] = []

    def figures(self) -> dict[str, Any]:
        missed = sum(e["missed"] for e in self.events.values())
        extra = sum(e["extra"] for e in self.events.values())
        return {
            "episodes": self.episodes,
            "steps": self.steps,
            "terminations": sum(e["env"] for e in self.events.values()),
            "events": self.events,
            "missed_events": missed,
            "extra_events": extra,
            "extra_confirmed": sum(e["confirmed"] for e in self.events.values()),
            "straddled_events": sum(e["straddled"] for e in self.events.values()),
            "event_position_error_max_m": self.event_error,
            "end_state_error_max_m": self.end_error,
            "speed_excess_max_mps": max(self.excess, 0.0),
            "speed_excess_at": self.excess_at,
            "speed_under_max_mps": max(self.under, 0.0),
            "speed_under_at": self.under_at,
            "penalize_speed_error_max_mps": self.command_error,
            "penalize_excess_integral_error_max_m": self.excess_integral_error,
            "trace_speed_mismatch_max_mps": self.mismatch,
            "trace_inconsistencies": self.inconsistent,
            "clip": {
                "fraction_of_steps_clipped": self.clipped / max(self.steps, 1),
                "mean_clip_mps": float(np.mean(self.clip_loss)) if self.clip_loss else 0.0,
                "max_clip_mps": self.clip_max,
            },
            "missed_details": self.missed_details[:DETAILS],
            "extra_details": self.extra_details[:DETAILS],
        }


def _compare(
    batch: Batch,
    ref: ReferenceResult,
    terrain: TrueTerrain,
    physics: Physics,
    dt: float,
    tally: Tally,
    policy: str,
) -> None:
    """Count the batch's periods into ``tally`` (module doc)."""
    records = batch.records
    # the env's speed along its traces, on the true terrain
    pieces, rows = [], []
    for i, rec in enumerate(records):
        px, py, pv, mismatch = trace_samples(rec["trace"], batch.u2[i], 1e-3)
        tally.mismatch = max(tally.mismatch, float(np.abs(mismatch).max()))
        pieces.append((px, py, pv))
        rows.append(np.full(px.size, batch.terrain[i]))
    if pieces:
        px = np.concatenate([p[0] for p in pieces])
        py = np.concatenate([p[1] for p in pieces])
        lim = physics.limit(terrain(px, py, np.concatenate(rows)))
        offsets = np.cumsum([0] + [p[0].size for p in pieces])
    for i, rec in enumerate(records):
        u1 = batch.u1[i]
        v = pieces[i][2]
        li = lim[offsets[i] : offsets[i + 1]]
        where = {"policy": policy, "seed": rec["seed"], "step": rec["step"]}
        if physics.clip:
            for gap, name in ((v - li, "excess"), (np.minimum(u1, li) - v, "under")):
                k = int(np.argmax(gap))
                if gap[k] > getattr(tally, name):  # the worst so far, and where it was
                    setattr(tally, name, float(gap[k]))
                    setattr(
                        tally,
                        f"{name}_at",
                        {
                            **where,
                            "time": min(1e-3 * k, rec["duration"]),
                            "speed": float(v[k]),
                            "limit": float(li[k]),
                        },
                    )
        else:
            tally.command_error = max(tally.command_error, float(np.max(np.abs(v - u1))))
            reference_excess = float(np.interp(rec["duration"], ref.samples_t, ref.excess[i]))
            tally.excess_integral_error = max(
                tally.excess_integral_error, abs(rec["excess"] - reference_excess)
            )
        env_kind, r_kind, r_time = rec["kind"], int(ref.kind[i]), float(ref.time[i])
        p_env = rec["end"]
        ref_in = r_kind >= 0 and r_time <= dt + 1e-12
        if env_kind >= 0:
            name = KINDS[env_kind]
            tally.events[name]["env"] += 1
            if r_kind == env_kind and r_time <= dt + STRADDLE:
                tally.events[name]["matched"] += 1
                tally.events[name]["reference"] += 1
                if r_time > dt + 1e-12:
                    tally.events[name]["straddled"] += 1
                error = math.hypot(p_env[0] - ref.state[i, 0], p_env[1] - ref.state[i, 1])
                tally.event_error = max(tally.event_error, error)
            else:
                tally.events[name]["extra"] += 1
                confirmed = _in_event_region(
                    env_kind,
                    p_env,
                    terrain,
                    physics,
                    batch.terrain[i],
                    batch.goal[i],
                    batch.bounds[i],
                )
                tally.events[name]["confirmed"] += int(confirmed)
                tally.extra_details.append(
                    {
                        **where,
                        "kind": name,
                        "time": rec["duration"],
                        "confirmed": confirmed,
                        "reference_kind": KINDS[r_kind] if r_kind >= 0 else "none",
                        "reference_time": r_time if r_kind >= 0 else None,
                        "reference_peaks": ref.peaks[i].tolist(),
                    }
                )
                if ref_in:
                    tally.events[KINDS[r_kind]]["reference"] += 1
                    tally.events[KINDS[r_kind]]["missed"] += 1
                    tally.missed_details.append(
                        {**where, "kind": KINDS[r_kind], "time": r_time, "env_kind": name}
                    )
        else:
            n = int(np.argmin(np.abs(ref.samples_t - rec["duration"])))
            end_error = math.hypot(p_env[0] - ref.samples_x[i, n], p_env[1] - ref.samples_y[i, n])
            if not ref_in:
                tally.end_error = max(tally.end_error, end_error)
                continue
            name = KINDS[r_kind]
            following = rec.get("next")
            if (
                r_time > dt - STRADDLE
                and following is not None
                and following["kind"] == r_kind
                and following["duration"] <= STRADDLE
            ):
                tally.events[name]["straddled"] += 1  # counted at the next period
                continue
            tally.events[name]["reference"] += 1
            tally.events[name]["missed"] += 1
            tally.missed_details.append(
                {
                    **where,
                    "kind": name,
                    "time": r_time,
                    "env_kind": "none",
                    "reference_peaks": ref.peaks[i].tolist(),
                    "end_error_m": end_error,
                }
            )


def _in_event_region(kind, p, terrain, physics, row, goal, bounds) -> bool:
    """Is ``p`` inside the region of event ``kind`` on the true terrain?"""
    x, y = float(p[0]), float(p[1])
    if kind == 0:
        return max(bounds[0] - x, x - bounds[1], bounds[2] - y, y - bounds[3]) > 0.0
    if kind == 1:
        return float(terrain(np.array([x]), np.array([y]), np.array([row]))[0]) > physics.tau1
    return math.hypot(x - goal[0], y - goal[1]) <= physics.goal_tolerance


# ---------------------------------------------------------------------------- the run


def _run_episode(env, agent, rng, obs, episode: int, row: int, batch: Batch, tally) -> None:
    """Step one episode to its end, recording every period into ``batch``."""
    base = env.unwrapped
    c = base.config
    omega_max = c["omega_max"]
    weight = c["speed_excess_cost"]
    scenario = base.scenario
    goal = (float(scenario.goal[0]), float(scenario.goal[1]))
    bounds = tuple(float(b) for b in scenario.map.bounds)
    previous = None
    step = 0
    done = False
    while not done:
        state = base.state
        if agent is None:
            action = np.array([1.0, rng.uniform(-1.0, 1.0)], np.float32)
        else:
            action = np.asarray(agent.predict(obs)[0], np.float32)
        # (u1, u2) from the documented rescaling of the action, clipped into the box
        a = np.clip(action.astype(float), -1.0, 1.0)
        u1 = 0.5 * (a[0] + 1.0) * c["max_speed"]
        u2 = min(max(a[1] * omega_max + c["steering_bias"], -omega_max), omega_max)
        trace, period = base.period_trace(state, action)
        if trace[-1, 0] != period["duration"]:  # more rows than the default room
            trace, period = base.period_trace(state, action, max_rows=int(period["pieces"]) + 2)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        end = base.state
        if not np.allclose(trace[-1, 1:3], end[:2], rtol=0.0, atol=1e-12) or (
            abs(info["speed_command"] - u1) > 1e-9 or abs(info["turn_rate"] - u2) > 1e-9
        ):
            tally.inconsistent += 1
        tally.steps += 1
        if info["speed_clipped_time"] > 0.0:
            tally.clipped += 1
            tally.clip_loss.append(info["speed_command"] - info["speed"])
        tally.clip_max = max(tally.clip_max, info["speed_clip_max"])
        record = {
            "seed": episode,
            "step": step,
            "trace": trace,
            "kind": _env_kind(info),
            "duration": float(trace[-1, 0]),
            "end": end[:2].copy(),
            "excess": -info["rewards"]["speed_excess_cost"] / weight if weight else 0.0,
        }
        if previous is not None:
            previous["next"] = record
        previous = record
        batch.add(state, u1, u2, row, goal, bounds, record)
        step += 1
    tally.episodes += 1


def measure(
    episodes: int,
    mode: str = "clip",
    seed: int = 0,
    reference_step: float = 1e-3,
    config: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run the benchmark and return its figures (see the module docstring); ``config``:
    more keys for the env (``speed_limit_mode`` is ``mode``)."""
    check_int(episodes, "--episodes", 1, MAX_EPISODES)
    check_int(seed, "--seed", 0)
    low, high = REFERENCE_STEP_RANGE
    check_number(reference_step, "--reference-step", low=low, high=high, unit="s")
    started = time.perf_counter()
    env = gym.make(ENV_ID, **{**(config or {}), "speed_limit_mode": mode})
    base = env.unwrapped
    c = base.config
    dt = base.dt
    per_period = dt / reference_step
    if abs(per_period - round(per_period)) >= 1e-6:
        env.close()
        raise ValueError(
            f"--reference-step must divide the control period {dt:g} s into whole steps, "
            f"got {reference_step:g} s"
        )
    physics = Physics(
        c["max_speed"], c["speed_gain"], c["tau0"], c["tau1"], c["goal_tolerance"], mode == "clip"
    )
    tallies = {name: Tally() for name in POLICIES}
    progress = tqdm(
        total=episodes * len(POLICIES),
        desc="bench fidelity",
        file=sys.stderr,
        unit="episode",
    )
    for policy in POLICIES:
        tally = tallies[policy]
        rng = np.random.default_rng(seed)
        agent = StraightToGoalAgent() if policy == "straight_to_goal" else None
        terrains: list[Any] = []
        batch = Batch()
        for episode in range(episodes):
            obs, info = env.reset(seed=episode)
            if agent is not None:
                agent.reset(env, info)
            terrains.append(base.scenario.terrain)
            _run_episode(env, agent, rng, obs, episode, len(terrains) - 1, batch, tally)
            progress.update()
            if len(batch) >= BATCH or episode == episodes - 1:
                # whole episodes only: a period's successor is in the same batch
                terrain = TrueTerrain(terrains)
                ref = integrate_reference(batch, terrain, physics, dt, reference_step)
                _compare(batch, ref, terrain, physics, dt, tally, policy)
                terrains, batch = [], Batch()
    progress.close()
    env.close()
    figures = {name: t.figures() for name, t in tallies.items()}
    totals = {
        key: sum(f[key] for f in figures.values())
        for key in ("steps", "missed_events", "extra_events", "extra_confirmed", "straddled_events")
    }
    return {
        "episodes": episodes,
        "mode": mode,
        "reset_seeds": [0, episodes - 1],
        "reference_step_s": reference_step,
        "max_speed": c["max_speed"],
        "event_tolerance_m": c["event_tolerance"],
        "config": dict(config or {}),
        "policies": figures,
        **totals,
        "event_position_error_max_m": max(
            f["event_position_error_max_m"] for f in figures.values()
        ),
        "end_state_error_max_m": max(f["end_state_error_max_m"] for f in figures.values()),
        "speed_excess_max_mps": max(f["speed_excess_max_mps"] for f in figures.values()),
        "speed_under_max_mps": max(f["speed_under_max_mps"] for f in figures.values()),
        "targets": {"missed_events": 0, "speed_excess_mps": TARGET_EXCESS},
        "time_s": time.perf_counter() - started,
    }


def run(args: argparse.Namespace) -> int:
    figures = measure(
        args.episodes,
        args.mode,
        args.seed,
        args.reference_step,
        parse_key_values(args.set, "--set"),
    )
    if args.json:
        print(json.dumps(figures, indent=2))
        return 0
    dem = str(figures["config"].get("terrain_seeds", "")).startswith("dem-")
    truth = "the DEM rasters by scipy" if dem else "the noise package's terrain"
    print(
        f"TravNav-v1 physics against a {1e3 * figures['reference_step_s']:g} ms RK4 reference on "
        f"{truth}, {figures['mode']} mode: {figures['episodes']} random "
        f"scenarios (reset seeds 0..{figures['episodes'] - 1}) per policy"
    )
    head = (
        f"{'policy':18s}{'steps':>7s}{'events ref/env':>16s}{'missed':>8s}{'extra':>7s}"
        f"{'straddled':>10s}{'event err':>11s}{'end err':>10s}"
    )
    if figures["mode"] == "clip":
        head += f"{'excess':>9s}{'under':>8s}{'clipped':>9s}{'mean clip':>11s}{'max clip':>10s}"
    else:
        head += f"{'|v-u1|':>9s}{'excess int err':>16s}"
    print(head)
    for name, p in figures["policies"].items():
        ref_events = sum(e["reference"] for e in p["events"].values())
        events = f"{ref_events}/{p['terminations']}"
        line = f"{name:18s}{p['steps']:7d}{events:>16s}"
        line += (
            f"{p['missed_events']:8d}{p['extra_events']:7d}{p['straddled_events']:10d}"
            f"{p['event_position_error_max_m']:11.2e}{p['end_state_error_max_m']:10.2e}"
        )
        if figures["mode"] == "clip":
            clip = p["clip"]
            line += (
                f"{p['speed_excess_max_mps']:9.4f}{p['speed_under_max_mps']:8.4f}"
                f"{100 * clip['fraction_of_steps_clipped']:8.1f}%"
                f"{clip['mean_clip_mps']:11.3f}{clip['max_clip_mps']:10.3f}"
            )
        else:
            line += (
                f"{p['penalize_speed_error_max_mps']:9.1e}"
                f"{p['penalize_excess_integral_error_max_m']:16.2e}"
            )
        print(line)
        kinds = ", ".join(
            f"{k} {e['reference']}/{e['env']} (missed {e['missed']}, extra {e['extra']})"
            for k, e in p["events"].items()
        )
        print(f"{'':18s}by kind, reference/env: {kinds}")
        print(
            f"{'':18s}trace rows: largest gap between the mean speed their positions imply "
            f"and their speeds' {p['trace_speed_mismatch_max_mps']:.2e} m/s"
        )
    print(
        f"missed events: {figures['missed_events']}   (target 0); extra: "
        f"{figures['extra_events']} ({figures['extra_confirmed']} in the true event region)"
    )
    if figures["mode"] == "clip":
        print(
            f"largest speed excess over the true limit: {figures['speed_excess_max_mps']:.4f} m/s"
            f"   (target <= {TARGET_EXCESS} m/s); largest under-speed "
            f"{figures['speed_under_max_mps']:.4f} m/s"
        )
    print(f"time: {figures['time_s']:.1f} s")
    return 0
