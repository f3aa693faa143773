"""Env steps/s of the native vector env (M sub-envs) at 1 and 2 numba threads, against the
single TravNav-v1 env, with resets.

The vector env is ``gym.make_vec("trav_env:TravNav-v1", num_envs=M,
vectorization_mode="vector_entry_point")`` (``--num-envs`` M, default 1024): random
scenarios, a new random terrain every episode, gymnasium's default ``NextStep`` autoreset,
uniform random actions in the action box. The reference is one ``gym.make`` TravNav-v1 env
with the same kind of scenarios and actions, reset when an episode ends. All run in the same
process, in alternating rounds (single env, then the vector env at each thread count);
every figure is a median over ``--rounds``. Episodes continue across rounds, so every
reset is timed (none is done outside a round).

Env steps are real transitions: a ``NextStep`` autoreset slot (a sub-env that only
resets, with reward 0) is not counted. ``with resets`` is env steps over the wall time of
the ``step`` calls (the autoresets inside them included); ``steps only`` is env steps over
that time less the time of the sub-env resets inside the calls (each timed), i.e. the
batched step itself: the compiled kernel, the infos and the observations. The single env
takes ``min(M * --steps, 20000)`` steps per round, its resets included. ``ratio`` is vector
with resets over single with resets, per round, then the median (targets: at least 3x on
one thread, 5x on two; :data:`TARGET_RATIOS`); the headline ``ratio_with_resets`` is that
of the better thread count. A thread count above
numba's ``NUMBA_NUM_THREADS`` is skipped.

Memory: the compiled step alone (``kernel.step_batch``, every row active, the same states
stepped again each repeat) in microseconds per sub-env step, three ways in alternating
repeats on the M sub-envs' rows: as the vector env runs it (software-pipelined, each
row's memory fetched during the previous row's physics), unpipelined (:func:`kernel.step`
row after row), and cache-resident (the same number of steps reading the episodes of the
first :data:`RESIDENT_ROWS` rows only, which stay in cache): the bound that more compact
rows could approach. Their ratios are ``pipelining_speedup`` and ``cache_gap`` (pipelined
over resident; 1 means nothing is left to gain from compacting the rows).

``--json`` prints one JSON object instead of text. Limits: ``--num-envs`` 1 to 8192
(about 100 kB of packed episode per sub-env), ``--steps`` 1 to 10^5, ``--rounds`` 1 to 100,
``--seed`` >= 0.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numba
import numpy as np

import trav_env  # noqa: F401  (registers TravNav-v1)
from trav_env.envs import kernel
from trav_env.training.cli import check_int

ENV_ID = "trav_env:TravNav-v1"
#: numba thread counts of the vector env's step
THREADS = (1, 2)
#: upper limits of the options
MAX_NUM_ENVS = 8192
MAX_STEPS = 10**5
MAX_ROUNDS = 100
#: steps per round of the single env: at most this (else ``num_envs * steps``)
MAX_SINGLE_STEPS = 20_000
#: bytes of pre-drawn vector actions (cycled through when a round is longer)
ACTION_POOL_BYTES = 2**24
#: episodes the cache-resident step reads (their rows stay in cache)
RESIDENT_ROWS = 64
#: repeats of each way of the kernel-only step
KERNEL_REPEATS = 15
#: target of ``ratio_with_resets`` per numba thread count
TARGET_RATIOS = {1: 3.0, 2: 5.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--num-envs",
        type=int,
        default=1024,
        help=f"sub-envs M of the vector env, 1 to {MAX_NUM_ENVS} (default 1024)",
    )
    parser.add_argument(
        "--steps",
        type=int,
        default=100,
        help="vector steps per round and thread count, 1 to 10^5 (default 100)",
    )
    parser.add_argument(
        "--rounds", type=int, default=5, help=f"alternating rounds, 1 to {MAX_ROUNDS} (default 5)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed, >= 0 (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


@numba.njit(cache=True)
def _step_rows_unpipelined(episodes, terrains, works, obs, actions, rows):
    """:func:`kernel.step` on ``works[i]`` with episode ``rows[i]``, one row after the
    other (``rows`` = ``arange(M)``: the plain loop; ``i % 64``: cache-resident)."""
    for i in range(works.shape[0]):
        r = rows[i]
        kernel.step(
            episodes[r],
            kernel.row_terrain(episodes[r], terrains[r]),
            works[i],
            obs[i],
            np.float64(actions[i, 0]),
            np.float64(actions[i, 1]),
        )


def _kernel_only(base: Any, actions: np.ndarray) -> dict[str, float]:
    """Microseconds per sub-env step of the compiled step alone, three ways (module doc)."""
    episodes, terrains = base._episodes, base._terrains
    works, obs = base._work.copy(), base._obs.copy()
    start = works.copy()
    m = works.shape[0]
    active = np.ones(m, dtype=bool)
    every = np.arange(m)
    resident = every % min(RESIDENT_ROWS, m)
    # each way: the step, and the states it starts from (the resident one steps row i's
    # episode i % 64 from that episode's own state)
    ways = {
        "pipelined": (
            lambda: kernel.step_batch(episodes, terrains, works, obs, actions, active),
            start,
        ),
        "unpipelined": (
            lambda: _step_rows_unpipelined(episodes, terrains, works, obs, actions, every),
            start,
        ),
        "resident": (
            lambda: _step_rows_unpipelined(episodes, terrains, works, obs, actions, resident),
            start[resident],
        ),
    }
    times: dict[str, list[float]] = {name: [] for name in ways}
    for way, states in ways.values():  # compile
        works[:] = states
        way()
    for repeat in range(KERNEL_REPEATS):
        order = list(ways) if repeat % 2 == 0 else list(reversed(ways))
        for name in order:
            way, states = ways[name]
            works[:] = states
            t = time.perf_counter()
            way()
            times[name].append((time.perf_counter() - t) / m * 1e6)
    median = {name: statistics.median(t) for name, t in times.items()}
    return {
        "kernel_us_per_step_pipelined": median["pipelined"],
        "kernel_us_per_step_unpipelined": median["unpipelined"],
        "kernel_us_per_step_resident": median["resident"],
        "pipelining_speedup": statistics.median(
            u / p for u, p in zip(times["unpipelined"], times["pipelined"], strict=True)
        ),
        "cache_gap": statistics.median(
            p / r for p, r in zip(times["pipelined"], times["resident"], strict=True)
        ),
    }


class _ResetTimer:
    """Wraps the vector env's reset of its ending sub-envs and adds up its wall time."""

    def __init__(self, reset: Callable[..., None]) -> None:
        self._reset = reset
        self.seconds = 0.0
        self.count = 0

    def __call__(self, which: np.ndarray, seeds: Any = None) -> None:
        start = time.perf_counter()
        self._reset(which, seeds)
        self.seconds += time.perf_counter() - start
        self.count += len(which)


def _single_round(env: gym.Env, actions: np.ndarray, needs_reset: bool) -> tuple[float, bool]:
    """Steps/s of ``env`` over ``actions``, its resets included; and whether it needs a reset
    now (the episode goes on into the next round)."""
    start = time.perf_counter()
    for action in actions:
        if needs_reset:
            env.reset()
        _, _, terminated, truncated, _ = env.step(action)
        needs_reset = terminated or truncated
    return len(actions) / (time.perf_counter() - start), needs_reset


def _vector_round(
    vec: Any, timer: _ResetTimer, pool: np.ndarray, steps: int, resetting: np.ndarray
) -> tuple[float, float, int, int, np.ndarray]:
    """``(steps/s with resets, steps/s steps only, env steps, episodes ended, resetting)``
    over ``steps`` vector steps; ``resetting`` marks the sub-envs whose next slot is a
    ``NextStep`` autoreset (carried across rounds)."""
    timer.seconds = 0.0
    env_steps = ended = 0
    start = time.perf_counter()
    for s in range(steps):
        _, _, terminated, truncated, _ = vec.step(pool[s % len(pool)])
        env_steps += resetting.size - int(np.count_nonzero(resetting))
        resetting = terminated | truncated
        ended += int(np.count_nonzero(resetting))
    wall = time.perf_counter() - start
    stepping = max(wall - timer.seconds, 1e-12)
    return env_steps / wall, env_steps / stepping, env_steps, ended, resetting


def measure(num_envs: int, steps: int, rounds: int, seed: int) -> dict[str, Any]:
    """Run the benchmark and return its figures (see the module docstring)."""
    check_int(num_envs, "--num-envs", 1, MAX_NUM_ENVS, "MAX_NUM_ENVS")
    check_int(steps, "--steps", 1, MAX_STEPS, "MAX_STEPS")
    check_int(rounds, "--rounds", 1, MAX_ROUNDS, "MAX_ROUNDS")
    check_int(seed, "--seed", 0)
    threads = [k for k in THREADS if k <= numba.config.NUMBA_NUM_THREADS]
    rng = np.random.default_rng(seed)
    single_steps = min(num_envs * steps, MAX_SINGLE_STEPS)
    single_actions = rng.uniform(-1.0, 1.0, size=(single_steps, 2)).astype(np.float32)
    pool_size = min(steps, max(1, ACTION_POOL_BYTES // (num_envs * 2 * 4)))
    pool = rng.uniform(-1.0, 1.0, size=(pool_size, num_envs, 2)).astype(np.float32)

    saved_threads = numba.get_num_threads()
    single = gym.make(ENV_ID)
    vec = gym.make_vec(
        ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point", num_threads=1
    )
    try:
        base = getattr(vec, "unwrapped", vec)
        if not callable(getattr(base, "_reset_envs", None)):
            raise RuntimeError("the vector env has no _reset_envs to time its resets by")
        timer = _ResetTimer(base._reset_envs)
        base._reset_envs = timer  # the instance attribute shadows the method
        single.action_space.seed(seed)
        single.reset(seed=seed)
        vec.reset(seed=seed + 1)
        # warm-up: numba's compilation, its thread pool, the caches
        _, single_needs_reset = _single_round(single, single_actions[:500], False)
        resetting = np.zeros(num_envs, dtype=bool)
        for k in threads:
            base.num_threads = k
            *_, resetting = _vector_round(vec, timer, pool, min(steps, 5), resetting)

        single_rates: list[float] = []
        with_resets: dict[int, list[float]] = {k: [] for k in threads}
        steps_only: dict[int, list[float]] = {k: [] for k in threads}
        ratios: dict[int, list[float]] = {k: [] for k in threads}
        reset_share: dict[int, list[float]] = {k: [] for k in threads}
        env_steps = ended = 0
        for _ in range(rounds):
            rate, single_needs_reset = _single_round(single, single_actions, single_needs_reset)
            single_rates.append(rate)
            for k in threads:
                base.num_threads = k
                wall_rate, step_rate, n, e, resetting = _vector_round(
                    vec, timer, pool, steps, resetting
                )
                with_resets[k].append(wall_rate)
                steps_only[k].append(step_rate)
                ratios[k].append(wall_rate / rate)
                reset_share[k].append(1.0 - wall_rate / step_rate)
                env_steps, ended = env_steps + n, ended + e
        base.num_threads = 1
        kernel_figures = _kernel_only(base, pool[0])
    finally:
        single.close()
        vec.close()
        numba.set_num_threads(saved_threads)

    figures: dict[str, Any] = {
        "num_envs": num_envs,
        "steps_per_round": steps,
        "single_steps_per_round": single_steps,
        "rounds": rounds,
        "threads": threads,
        "single_steps_per_s_with_resets": statistics.median(single_rates),
    }
    for k in threads:
        suffix = f"{k}_thread" if k == 1 else f"{k}_threads"
        figures[f"vector_steps_per_s_{suffix}"] = statistics.median(steps_only[k])
        figures[f"vector_steps_per_s_with_resets_{suffix}"] = statistics.median(with_resets[k])
        figures[f"ratio_with_resets_{suffix}"] = statistics.median(ratios[k])
        figures[f"reset_time_share_{suffix}"] = statistics.median(reset_share[k])
        figures[f"target_ratio_{suffix}"] = TARGET_RATIOS[k]
    best = max(threads, key=lambda k: statistics.median(ratios[k]))
    figures["best_threads"] = best
    figures["ratio_with_resets"] = statistics.median(ratios[best])
    figures["vector_mean_episode_steps"] = env_steps / max(ended, 1)
    figures.update(kernel_figures)
    figures["resident_rows"] = RESIDENT_ROWS
    return figures


def run(args: argparse.Namespace) -> int:
    figures = measure(args.num_envs, args.steps, args.rounds, args.seed)
    if args.json:
        print(json.dumps(figures, indent=2))
        return 0
    m = figures["num_envs"]
    print(
        f"single TravNav-v1 (gym.make), with resets  "
        f"{figures['single_steps_per_s_with_resets']:10.0f} env steps/s"
    )
    for k in figures["threads"]:
        suffix = f"{k}_thread" if k == 1 else f"{k}_threads"
        print(
            f"vector M={m}, {k} numba thread{'s' if k > 1 else ' '}: with resets "
            f"{figures[f'vector_steps_per_s_with_resets_{suffix}']:10.0f} env steps/s, "
            f"steps only {figures[f'vector_steps_per_s_{suffix}']:10.0f} "
            f"(resets {100 * figures[f'reset_time_share_{suffix}']:.0f} % of the time); "
            f"ratio vector/single with resets = {figures[f'ratio_with_resets_{suffix}']:.2f}"
            f"   (target >= {TARGET_RATIOS[k]:g}x)"
        )
    print(
        f"ratio vector/single with resets = {figures['ratio_with_resets']:.2f} "
        f"({figures['best_threads']} thread(s)); "
        f"episodes last {figures['vector_mean_episode_steps']:.1f} steps on average"
    )
    print(
        f"compiled step alone, us per sub-env step: pipelined "
        f"{figures['kernel_us_per_step_pipelined']:.2f}, unpipelined "
        f"{figures['kernel_us_per_step_unpipelined']:.2f} "
        f"(pipelining x{figures['pipelining_speedup']:.2f}), cache-resident "
        f"{figures['kernel_us_per_step_resident']:.2f} (pipelined/resident "
        f"{figures['cache_gap']:.2f})"
    )
    return 0
