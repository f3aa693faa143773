"""Steps/s of TravNav-v1 against gymnasium's Pendulum-v1 (both via gym.make), reset times
of TravNav-v1 and of TravTrack-v1 from a planned-ahead plan store.

Both environments run in the same process, in alternating rounds, with random
actions (TravNav: random scenarios, a new random terrain every episode). ``ratio`` =
TravNav steps/s / Pendulum steps/s with step time excluding resets (target >= 1.0);
``ratio_with_resets`` the same with the resets at episode ends included in the time
(Pendulum ends at its 200-step limit; target >= 0.6). Figures are medians over the rounds
(each ratio: the median of the per-round ratios). The time of a TravNav reset that draws a
new random terrain is reported twice: inside the episodes of the timed rounds (each reset
at an episode's end, between steps, as training sees it: ``reset_in_episodes_median_ms``
and ``_mean_ms``), and over ``--resets`` resets back to back (``reset_median_ms``, target
< 0.6 ms, and max, target ``target_reset_ms``, 25 ms), where the caches stay warm.

Terrain bank (``--terrain-bank N``, default 1000; 0 skips it): a third env in the same
rounds, ``TravNav-v1`` with ``terrain_seeds="train:N", terrain_bank=N``, so each reset draws a
new scenario (start and goal) on one of N terrains kept in memory once made (warmed up by
``4 N`` untimed resets): ``ratio_with_resets_bank`` against the same Pendulum rounds, and
its reset median.

TravTrack section (``--no-track`` skips it): ``--track-resets`` resets of
``TravTrack-v1`` made with ``plan_cache_dir=STORE`` and ``episode_pool=N``, so each reset
draws one of the ``train`` suite's episodes ``0..N-1`` and reads its reference plan from
the store (or from the env's in-memory cache of recent plans, as in training) instead of
planning: median (target <= 2 ms) and max (target <= 50 ms), the median of the resets
that read the store, and the cache's counts (``track_misses`` > 0: the store lacked an
episode, which was planned during a timed reset). The store is ``--plan-store DIR`` with
``--episode-pool N`` (e.g. filled by ``trav-env plan --suite train --episodes N --out
DIR``), else the bench plans one itself first into a temporary folder (``N`` =
``--episode-pool``, default 50: ``reset(seed=i)``, i < N, of a pool-less TravTrack env;
about 0.1 to 0.5 s a plan, excluded from the timing; the folder is removed afterwards).
One untimed reset precedes the timed ones.

``--json`` prints one JSON object instead of text. Limits: ``--steps`` 1 to 10^6,
``--rounds`` 1 to 100, ``--resets`` 1 to 10^4, ``--terrain-bank`` 0 to 10^5, ``--seed`` >= 0,
``--track-resets`` 1 to 10^5, ``--episode-pool`` 1 to 1000 when the bench plans it, to 10^7
with ``--plan-store``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import trav_env  # noqa: F401  (registers TravNav-v1)
from trav_env.training.cli import check_int

ENV_ID = "trav_env:TravNav-v1"
REFERENCE_ID = "Pendulum-v1"
TRACK_ID = "trav_env.baselines:TravTrack-v1"
#: upper limits of the options (a run at the limits takes hours, not forever)
MAX_STEPS = 10**6
MAX_ROUNDS = 100
MAX_RESETS = 10**4
MAX_TERRAIN_BANK = 10**5
MAX_TRACK_RESETS = 10**5
#: largest pool the bench plans itself (a plan takes 0.1 to 0.5 s), and with --plan-store
MAX_PLANNED_POOL = 1000
MAX_EPISODE_POOL = 10**7
TARGET_RATIO_WITH_RESETS = 0.6
TARGET_RESET_MEDIAN_MS = 0.6
TARGET_TRACK_RESET_MEDIAN_MS = 2.0
TARGET_TRACK_RESET_MAX_MS = 50.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--steps", type=int, default=20000, help="steps per env per round, 1 to 10^6"
    )
    parser.add_argument(
        "--rounds", type=int, default=5, help=f"alternating rounds, 1 to {MAX_ROUNDS}"
    )
    parser.add_argument("--resets", type=int, default=40, help="timed TravNav resets, 1 to 10^4")
    parser.add_argument(
        "--terrain-bank",
        type=int,
        default=1000,
        help="terrains of the banked env, 0 to 10^5 (default 1000; 0: no banked env)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed, >= 0 (default 0)")
    parser.add_argument("--json", action="store_true", help="print a JSON object")
    track = parser.add_argument_group("TravTrack-v1 resets from a planned-ahead store")
    track.add_argument("--no-track", action="store_true", help="skip the TravTrack section")
    track.add_argument(
        "--track-resets", type=int, default=1000, help="timed TravTrack resets, 1 to 10^5"
    )
    track.add_argument(
        "--plan-store",
        default=None,
        help="an existing plan store (trav-env plan --suite train ... --out DIR); default: "
        "plan --episode-pool episodes into a temporary folder first",
    )
    track.add_argument(
        "--episode-pool",
        type=int,
        default=50,
        help="episodes 0..N-1 of the train suite the resets draw among (default 50; "
        "at most 1000 planned by the bench)",
    )


def _step_rate(
    env: gym.Env, actions: np.ndarray, seed: int, resets: list[float] | None = None
) -> tuple[float, float]:
    """(steps/s excluding resets, steps/s including resets) over ``len(actions)`` steps;
    the wall time of each reset at an episode's end is appended to ``resets``."""
    env.reset(seed=seed)
    stepping = 0.0
    wall = time.perf_counter()
    n, total = 0, len(actions)
    while n < total:
        start = time.perf_counter()
        done = False
        while n < total and not done:
            _, _, terminated, truncated, _ = env.step(actions[n])
            n += 1
            done = terminated or truncated
        stepping += time.perf_counter() - start
        if done:
            start = time.perf_counter()
            env.reset()
            if resets is not None:
                resets.append(time.perf_counter() - start)
    wall = time.perf_counter() - wall
    return total / stepping, total / wall


def _reset_times(env: gym.Env, resets: int, seed: int | None) -> list[float]:
    """Wall times, s, of ``resets`` resets of ``env`` (seeds ``seed + k``, or unseeded)."""
    times = []
    for k in range(resets):
        start = time.perf_counter()
        env.reset(seed=None if seed is None else seed + k)
        times.append(time.perf_counter() - start)
    return times


def _check_track(track_resets: int, plan_store: str | None, episode_pool: int) -> Path | None:
    """The checked TravTrack options: the store's folder (``None``: the bench plans one)."""
    check_int(track_resets, "--track-resets", 1, MAX_TRACK_RESETS, "MAX_TRACK_RESETS")
    if plan_store is None:
        check_int(
            episode_pool,
            "--episode-pool",
            1,
            MAX_PLANNED_POOL,
            "planned by the bench; use --plan-store for a larger pool",
        )
        return None
    check_int(episode_pool, "--episode-pool", 1, MAX_EPISODE_POOL, "the env's limit")
    folder = Path(plan_store).expanduser()
    if not folder.is_dir():
        raise ValueError(f"--plan-store {plan_store!r} is not a folder")
    return folder


def plan_store_ahead(folder: Path, episodes: int) -> float:
    """Plan the ``train`` suite's TravTrack episodes ``0..episodes-1`` into ``folder``
    (``reset(seed=i)`` of a pool-less env with the default ``reference_time_budget``, the
    budget the measured env reads the store with); returns the wall time, s."""
    start = time.perf_counter()
    env = gym.make(TRACK_ID, plan_cache_dir=str(folder))
    try:
        for i in range(episodes):
            env.reset(seed=i)
    finally:
        env.close()
    return time.perf_counter() - start


def measure_track(
    track_resets: int, plan_store: str | None, episode_pool: int, seed: int
) -> dict[str, Any]:
    """The TravTrack section's figures (module docstring)."""
    folder = _check_track(track_resets, plan_store, episode_pool)
    with tempfile.TemporaryDirectory(prefix="trav-env-bench-store-") as tmp:
        planning_s = 0.0
        if folder is None:
            folder = Path(tmp)
            print(
                f"planning {episode_pool} TravTrack-v1 episodes into a temporary store "
                "(not timed)...",
                file=sys.stderr,
                flush=True,
            )
            planning_s = plan_store_ahead(folder, episode_pool)
        env = gym.make(TRACK_ID, plan_cache_dir=str(folder), episode_pool=episode_pool)
        try:
            cache = env.unwrapped.reference_planner
            env.reset(seed=seed)  # untimed: first calls of the env's code
            before = (cache.stats.memory_hits, cache.stats.disk_hits, cache.stats.misses)
            times, disk_times = [], []
            for _ in range(track_resets):
                disk_hits = cache.stats.disk_hits
                start = time.perf_counter()
                env.reset()
                elapsed = time.perf_counter() - start
                times.append(elapsed)
                if cache.stats.disk_hits > disk_hits:
                    disk_times.append(elapsed)
            stats = cache.stats
        finally:
            env.close()
    misses = stats.misses - before[2]
    if misses:
        print(
            f"warning: {misses} of {track_resets} TravTrack resets planned (their episodes "
            "were not in the store)",
            file=sys.stderr,
        )
    return {
        "track_reset_median_ms": 1e3 * statistics.median(times),
        "track_reset_max_ms": 1e3 * max(times),
        "track_reset_store_median_ms": (
            1e3 * statistics.median(disk_times) if disk_times else None
        ),
        "track_resets": track_resets,
        "track_episode_pool": episode_pool,
        "track_plan_store": None if plan_store is None else str(plan_store),
        "track_planned_ahead": 0 if plan_store is not None else episode_pool,
        "track_planning_s": planning_s,
        "track_memory_hits": stats.memory_hits - before[0],
        "track_disk_hits": stats.disk_hits - before[1],
        "track_misses": misses,
        "target_track_reset_median_ms": TARGET_TRACK_RESET_MEDIAN_MS,
        "target_track_reset_max_ms": TARGET_TRACK_RESET_MAX_MS,
    }


def measure(
    steps: int,
    rounds: int,
    resets: int,
    seed: int,
    *,
    track: bool = False,
    track_resets: int = 1000,
    plan_store: str | None = None,
    episode_pool: int = 50,
    terrain_bank: int = 1000,
) -> dict[str, Any]:
    """Run the benchmark and return its figures (see the module docstring); the TravTrack
    section with ``track``, the banked env with ``terrain_bank > 0``."""
    for name, value, high in (
        ("steps", steps, MAX_STEPS),
        ("rounds", rounds, MAX_ROUNDS),
        ("resets", resets, MAX_RESETS),
    ):
        check_int(value, f"--{name}", 1, high, f"MAX_{name.upper()}")
    check_int(terrain_bank, "--terrain-bank", 0, MAX_TERRAIN_BANK, "MAX_TERRAIN_BANK")
    check_int(seed, "--seed", 0)
    if track:
        _check_track(track_resets, plan_store, episode_pool)  # before any long work
    envs = {"travnav": gym.make(ENV_ID), "pendulum": gym.make(REFERENCE_ID)}
    if terrain_bank:
        banked = gym.make(ENV_ID, terrain_seeds=f"train:{terrain_bank}", terrain_bank=terrain_bank)
        banked.reset(seed=seed)
        for _ in range(4 * terrain_bank):  # untimed: make the bank's terrains
            banked.reset()
        envs["travnav_bank"] = banked
    rng = np.random.default_rng(seed)
    actions = {}
    for name, env in envs.items():
        env.action_space.seed(seed)
        space = env.action_space
        actions[name] = rng.uniform(space.low, space.high, size=(steps, *space.shape)).astype(
            space.dtype
        )
        _step_rate(env, actions[name][: min(steps, 1000)], seed)  # warm-up (numba, caches)
    rates: dict[str, list[float]] = {k: [] for k in envs}
    wall_rates: dict[str, list[float]] = {k: [] for k in envs}
    ratios, wall_ratios, bank_ratios = [], [], []
    in_episode: dict[str, list[float]] = {k: [] for k in envs}
    for r in range(rounds):
        for name, env in envs.items():
            rate, wall_rate = _step_rate(env, actions[name], seed + r, in_episode[name])
            rates[name].append(rate)
            wall_rates[name].append(wall_rate)
        ratios.append(rates["travnav"][-1] / rates["pendulum"][-1])
        wall_ratios.append(wall_rates["travnav"][-1] / wall_rates["pendulum"][-1])
        if terrain_bank:
            bank_ratios.append(wall_rates["travnav_bank"][-1] / wall_rates["pendulum"][-1])
    reset_times = _reset_times(envs["travnav"], resets, seed + 1000)
    bank_reset_times = _reset_times(envs["travnav_bank"], resets, None) if terrain_bank else []
    for env in envs.values():
        env.close()
    figures = {
        "travnav_steps_per_s": statistics.median(rates["travnav"]),
        "pendulum_steps_per_s": statistics.median(rates["pendulum"]),
        "ratio": statistics.median(ratios),
        "travnav_steps_per_s_with_resets": statistics.median(wall_rates["travnav"]),
        "pendulum_steps_per_s_with_resets": statistics.median(wall_rates["pendulum"]),
        "reset_median_ms": 1e3 * statistics.median(reset_times),
        "reset_in_episodes_median_ms": 1e3 * statistics.median(in_episode["travnav"] or [0.0]),
        "reset_in_episodes_mean_ms": 1e3 * statistics.fmean(in_episode["travnav"] or [0.0]),
        "resets_in_episodes": len(in_episode["travnav"]),
        "reset_max_ms": 1e3 * max(reset_times),
        "steps_per_round": steps,
        "rounds": rounds,
        "resets": resets,
        "target_ratio": 1.0,
        "target_reset_ms": 25.0,
        "ratio_with_resets": statistics.median(wall_ratios),
        "target_ratio_with_resets": TARGET_RATIO_WITH_RESETS,
        "target_reset_median_ms": TARGET_RESET_MEDIAN_MS,
        "track": track,
        "terrain_bank": terrain_bank,
        "travnav_bank_steps_per_s_with_resets": (
            statistics.median(wall_rates["travnav_bank"]) if terrain_bank else None
        ),
        "ratio_with_resets_bank": statistics.median(bank_ratios) if terrain_bank else None,
        "reset_bank_median_ms": (
            1e3 * statistics.median(bank_reset_times) if terrain_bank else None
        ),
    }
    if track:
        figures.update(measure_track(track_resets, plan_store, episode_pool, seed))
    return figures


def run(args: argparse.Namespace) -> int:
    figures = measure(
        args.steps,
        args.rounds,
        args.resets,
        args.seed,
        track=not args.no_track,
        track_resets=args.track_resets,
        plan_store=args.plan_store,
        episode_pool=args.episode_pool,
        terrain_bank=args.terrain_bank,
    )
    if args.json:
        print(json.dumps(figures, indent=2))
        return 0
    print(
        f"TravNav-v1   {figures['travnav_steps_per_s']:10.0f} steps/s "
        f"({1e6 / figures['travnav_steps_per_s']:.2f} us/step, resets excluded)"
    )
    print(
        f"Pendulum-v1  {figures['pendulum_steps_per_s']:10.0f} steps/s "
        f"({1e6 / figures['pendulum_steps_per_s']:.2f} us/step)"
    )
    print(f"ratio TravNav/Pendulum = {figures['ratio']:.2f}   (target >= 1.0)")
    print(
        f"with resets: TravNav {figures['travnav_steps_per_s_with_resets']:.0f} steps/s, "
        f"Pendulum {figures['pendulum_steps_per_s_with_resets']:.0f} steps/s"
    )
    print(
        f"ratio TravNav/Pendulum with resets = {figures['ratio_with_resets']:.2f}   "
        f"(target >= {TARGET_RATIO_WITH_RESETS:g})"
    )
    print(
        f"reset with a new random terrain, inside episodes: median "
        f"{figures['reset_in_episodes_median_ms']:.2f} ms, mean "
        f"{figures['reset_in_episodes_mean_ms']:.2f} ms over {figures['resets_in_episodes']}"
    )
    print(
        f"reset with a new random terrain, back to back: median {figures['reset_median_ms']:.2f} "
        f"ms (target < {TARGET_RESET_MEDIAN_MS:g} ms), max {figures['reset_max_ms']:.1f} ms "
        f"(target <= 25 ms)"
    )
    if figures["terrain_bank"]:
        print(
            f"with a bank of {figures['terrain_bank']} terrains (terrain_bank, new start and "
            f"goal each reset): TravNav {figures['travnav_bank_steps_per_s_with_resets']:.0f} "
            f"steps/s, ratio {figures['ratio_with_resets_bank']:.2f} "
            f"(target >= {TARGET_RATIO_WITH_RESETS:g}), reset median "
            f"{figures['reset_bank_median_ms']:.2f} ms"
        )
    if figures["track"]:
        store = figures["track_plan_store"] or (
            f"a temporary store of {figures['track_planned_ahead']} episodes planned first "
            f"in {figures['track_planning_s']:.1f} s"
        )
        print(
            f"TravTrack-v1 reset, episode_pool={figures['track_episode_pool']}, {store}: "
            f"median {figures['track_reset_median_ms']:.2f} ms "
            f"(target <= {TARGET_TRACK_RESET_MEDIAN_MS:g} ms), "
            f"max {figures['track_reset_max_ms']:.1f} ms "
            f"(target <= {TARGET_TRACK_RESET_MAX_MS:g} ms) over {figures['track_resets']} resets"
        )
        store_median = figures["track_reset_store_median_ms"]
        print(
            f"  plans from memory {figures['track_memory_hits']}, from the store "
            f"{figures['track_disk_hits']}"
            + (f" (median {store_median:.2f} ms)" if store_median is not None else "")
            + f", planned {figures['track_misses']}"
        )
    return 0
