"""Steps/s of TravNav-v1 against gymnasium's Pendulum-v1 (both via gym.make), and reset time.

Both environments run in the same process, in alternating rounds, with random
actions; step time excludes resets (the time of a reset that draws a new
random terrain is reported separately, as a median). Figures are medians over
the rounds; ``ratio`` = TravNav steps/s / Pendulum steps/s (target >= 1.0, reset
target <= 25 ms). ``--json`` prints one JSON object instead of text.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any

import gymnasium as gym
import numpy as np

import trav_env  # noqa: F401  (registers TravNav-v1)

ENV_ID = "trav_env:TravNav-v1"
REFERENCE_ID = "Pendulum-v1"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--steps", type=int, default=20000, help="steps per env per round")
    parser.add_argument("--rounds", type=int, default=5, help="alternating rounds")
    parser.add_argument("--resets", type=int, default=40, help="timed TravNav resets")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print a JSON object")


def _step_rate(env: gym.Env, actions: np.ndarray, seed: int) -> tuple[float, float]:
    """(steps/s excluding resets, steps/s including resets) over ``len(actions)`` steps."""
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
            env.reset()
    wall = time.perf_counter() - wall
    return total / stepping, total / wall


def measure(steps: int, rounds: int, resets: int, seed: int) -> dict[str, Any]:
    """Run the benchmark and return its figures (see the module docstring)."""
    for name, value in (("steps", steps), ("rounds", rounds), ("resets", resets)):
        if value < 1:
            raise ValueError(f"--{name} must be >= 1, got {value}")
    envs = {"travnav": gym.make(ENV_ID), "pendulum": gym.make(REFERENCE_ID)}
    rng = np.random.default_rng(seed)
    actions = {}
    for name, env in envs.items():
        env.action_space.seed(seed)
        space = env.action_space
        actions[name] = rng.uniform(space.low, space.high, size=(steps, *space.shape)).astype(
            space.dtype
        )
        _step_rate(env, actions[name][: min(steps, 1000)], seed)  # warm-up (numba, caches)
    rates: dict[str, list[float]] = {k: [] for k in ("travnav", "pendulum")}
    wall_rates: dict[str, list[float]] = {k: [] for k in ("travnav", "pendulum")}
    ratios = []
    for r in range(rounds):
        for name, env in envs.items():
            rate, wall_rate = _step_rate(env, actions[name], seed + r)
            rates[name].append(rate)
            wall_rates[name].append(wall_rate)
        ratios.append(rates["travnav"][-1] / rates["pendulum"][-1])
    travnav = envs["travnav"]
    reset_times = []
    for k in range(resets):
        start = time.perf_counter()
        travnav.reset(seed=seed + 1000 + k)
        reset_times.append(time.perf_counter() - start)
    for env in envs.values():
        env.close()
    return {
        "travnav_steps_per_s": statistics.median(rates["travnav"]),
        "pendulum_steps_per_s": statistics.median(rates["pendulum"]),
        "ratio": statistics.median(ratios),
        "travnav_steps_per_s_with_resets": statistics.median(wall_rates["travnav"]),
        "pendulum_steps_per_s_with_resets": statistics.median(wall_rates["pendulum"]),
        "reset_median_ms": 1e3 * statistics.median(reset_times),
        "reset_max_ms": 1e3 * max(reset_times),
        "steps_per_round": steps,
        "rounds": rounds,
        "resets": resets,
        "target_ratio": 1.0,
        "target_reset_ms": 25.0,
    }


def run(args: argparse.Namespace) -> int:
    figures = measure(args.steps, args.rounds, args.resets, args.seed)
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
        f"reset with a new random terrain: median {figures['reset_median_ms']:.1f} ms, "
        f"max {figures['reset_max_ms']:.1f} ms   (target <= 25 ms)"
    )
    return 0
