"""Training env steps/s of SB3 PPO on TravNav-v1: the native vector env against DummyVecEnv.

Two runs of ``stable_baselines3.PPO("MlpPolicy", env, device="cpu")`` with PPO's default
hyperparameters, ``--timesteps`` env steps each (rounded up to whole rollouts), on
TravNav-v1 (random scenarios on ``train`` terrains, a new terrain every episode):

* ``native``: :func:`trav_env.training.vec_env.make_native_vec_env` with ``--num-envs`` sub-envs
  (default 16), its batched step on ``--numba-threads`` (default 1, the calling thread,
  as ``trav-env train``: numba's idle pool workers would slow torch down);
* ``dummy``: SB3's ``DummyVecEnv`` of 4 ``gym.make`` envs.

Both collect the same rollout of ``--rollout-size`` env steps (default 2048, PPO's default
``n_steps`` of one env) before each update: ``n_steps = rollout_size / num_envs``, so
both make the same gradient updates per env step (10 epochs of minibatches of 64).
Torch runs on ``--threads`` threads (default 1) in both; the runs follow each other in
the same process, after an untimed warm-up of both envs.

Figures per run: ``steps_per_s`` = env steps over the wall time of ``learn``, and where
that time goes: ``env_s`` (the VecEnv's ``step_async`` + ``step_wait``, i.e. env stepping
and resets), ``policy_s`` (the rest of ``collect_rollouts``: the policy's forward passes,
the rollout buffer, the returns), ``train_s`` (PPO's ``train``: the gradient updates) and
``other_s`` (the rest of ``learn``: its set-up, the first reset, logging).
``collect_steps_per_s`` and ``env_steps_per_s`` are env steps over ``collect_rollouts``
and over ``env_s``. ``ratio`` = native / dummy ``steps_per_s`` (target >= 3x);
``collect_ratio`` and ``env_ratio`` are the same for the two narrower rates. ``--json``
prints one JSON object instead of text.

Limits: ``--timesteps`` 1 to 10^8, ``--num-envs`` 1 to 1024 and ``--rollout-size`` 4 to
10^6, both a divisor of the rollout size (as is the dummy's 4), ``--threads`` 1 to the
machine's CPU count, ``--numba-threads`` 1 to ``NUMBA_NUM_THREADS``, ``--seed`` >= 0.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

import gymnasium as gym
import numba
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

import trav_env  # noqa: F401  (registers TravNav-v1)
from trav_env.training.cli import check_int
from trav_env.training.vec_env import make_native_vec_env

ENV_ID = "trav_env:TravNav-v1"
#: envs of the DummyVecEnv reference
DUMMY_ENVS = 4
MAX_TIMESTEPS = 10**8
MAX_NUM_ENVS = 1024
MAX_ROLLOUT_SIZE = 10**6
TARGET_RATIO = 3.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--timesteps",
        type=int,
        default=50_000,
        help="env steps of each run, 1 to 10^8 (default 50000; whole rollouts)",
    )
    parser.add_argument(
        "--num-envs",
        type=int,
        default=16,
        help=f"sub-envs of the native vector env, 1 to {MAX_NUM_ENVS} (default 16)",
    )
    parser.add_argument(
        "--rollout-size",
        type=int,
        default=2048,
        help="env steps per rollout of both runs (n_steps x envs), default 2048",
    )
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads of both runs (default 1)"
    )
    parser.add_argument(
        "--numba-threads",
        type=int,
        default=1,
        help="numba threads of the native env's step, 1 to NUMBA_NUM_THREADS (default 1)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed, >= 0 (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


class _TimedVecEnv(VecEnvWrapper):
    """Adds up the wall time of the wrapped VecEnv's steps (autoresets included)."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.seconds = 0.0

    def reset(self) -> Any:
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        start = time.perf_counter()
        self.venv.step_async(actions)
        self.seconds += time.perf_counter() - start

    def step_wait(self) -> Any:
        start = time.perf_counter()
        result = self.venv.step_wait()
        self.seconds += time.perf_counter() - start
        return result


class _TimedPPO(PPO):
    """PPO that adds up the wall time of its two phases."""

    collect_s = 0.0
    train_s = 0.0

    def collect_rollouts(self, *args: Any, **kwargs: Any) -> bool:
        start = time.perf_counter()
        try:
            return super().collect_rollouts(*args, **kwargs)
        finally:
            self.collect_s += time.perf_counter() - start

    def train(self) -> None:
        start = time.perf_counter()
        try:
            super().train()
        finally:
            self.train_s += time.perf_counter() - start


def _run(venv: VecEnv, rollout_size: int, timesteps: int, seed: int) -> dict[str, float]:
    """Train PPO on ``venv`` for ``timesteps`` and return the run's figures."""
    timed = _TimedVecEnv(venv)
    model = _TimedPPO(
        "MlpPolicy",
        timed,
        n_steps=rollout_size // venv.num_envs,
        device="cpu",
        seed=seed,
        verbose=0,
    )
    try:
        start = time.perf_counter()
        model.learn(total_timesteps=timesteps)
        wall = time.perf_counter() - start
    finally:
        timed.close()
    steps = model.num_timesteps
    collect, train, env = model.collect_s, model.train_s, timed.seconds
    minibatches = -(-rollout_size // model.batch_size)  # the last one may be smaller
    return {
        "num_envs": venv.num_envs,
        "n_steps": model.n_steps,
        "timesteps": steps,
        "wall_s": wall,
        "steps_per_s": steps / wall,
        "collect_steps_per_s": steps / collect,
        "env_steps_per_s": steps / env,
        "env_s": env,
        "policy_s": collect - env,
        "train_s": train,
        "other_s": wall - collect - train,
        "gradient_steps": model.n_epochs * minibatches * (steps // rollout_size),
    }


def _warm_up(seed: int, numba_threads: int | None) -> None:
    """Step both kinds of env a little and make a few gradient updates (numba's compilation,
    its thread pool, torch's first calls), outside the timing."""
    env = gym.make(ENV_ID)
    env.reset(seed=seed)
    for _ in range(50):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    env.close()
    venv = make_native_vec_env(ENV_ID, 2, num_threads=numba_threads)
    PPO("MlpPolicy", venv, n_steps=32, n_epochs=2, device="cpu", seed=seed).learn(64)
    venv.close()


def measure(
    timesteps: int,
    num_envs: int,
    rollout_size: int,
    threads: int,
    seed: int,
    numba_threads: int | None = 1,
) -> dict[str, Any]:
    """Run the benchmark and return its figures (see the module docstring)."""
    check_int(timesteps, "--timesteps", 1, MAX_TIMESTEPS, "MAX_TIMESTEPS")
    check_int(num_envs, "--num-envs", 1, MAX_NUM_ENVS, "MAX_NUM_ENVS")
    check_int(rollout_size, "--rollout-size", DUMMY_ENVS, MAX_ROLLOUT_SIZE, "MAX_ROLLOUT_SIZE")
    check_int(threads, "--threads", 1, os.cpu_count() or 1, "the machine's CPU count")
    check_int(seed, "--seed", 0)
    if numba_threads is not None:
        check_int(
            numba_threads, "--numba-threads", 1, numba.config.NUMBA_NUM_THREADS, "NUMBA_NUM_THREADS"
        )
    for n, what in ((num_envs, f"--num-envs {num_envs}"), (DUMMY_ENVS, "the dummy's 4 envs")):
        if rollout_size % n:
            raise ValueError(
                f"--rollout-size must be a multiple of {what} (both runs collect the same "
                f"rollout), got {rollout_size}"
            )
    saved_threads = torch.get_num_threads(), numba.get_num_threads()
    torch.set_num_threads(threads)
    try:
        _warm_up(seed, numba_threads)
        dummy = _run(
            DummyVecEnv([lambda: gym.make(ENV_ID)] * DUMMY_ENVS), rollout_size, timesteps, seed
        )
        native = _run(
            make_native_vec_env(ENV_ID, num_envs, num_threads=numba_threads),
            rollout_size,
            timesteps,
            seed,
        )
    finally:
        torch.set_num_threads(saved_threads[0])
        numba.set_num_threads(saved_threads[1])
    return {
        "timesteps": timesteps,
        "rollout_size": rollout_size,
        "threads": threads,
        "numba_threads": numba_threads or numba.config.NUMBA_NUM_THREADS,
        "native": native,
        "dummy": dummy,
        "native_steps_per_s": native["steps_per_s"],
        "dummy_steps_per_s": dummy["steps_per_s"],
        "ratio": native["steps_per_s"] / dummy["steps_per_s"],
        "collect_ratio": native["collect_steps_per_s"] / dummy["collect_steps_per_s"],
        "env_ratio": native["env_steps_per_s"] / dummy["env_steps_per_s"],
        "target_ratio": TARGET_RATIO,
    }


def run(args: argparse.Namespace) -> int:
    figures = measure(
        args.timesteps,
        args.num_envs,
        args.rollout_size,
        args.threads,
        args.seed,
        args.numba_threads,
    )
    if args.json:
        print(json.dumps(figures, indent=2))
        return 0
    print(
        f"PPO (MlpPolicy, SB3 defaults, rollout {figures['rollout_size']} env steps, "
        f"{figures['threads']} torch thread(s), native env on {figures['numba_threads']} numba "
        "thread(s)) on TravNav-v1:"
    )
    for name, label in (("native", "native vector env"), ("dummy", "DummyVecEnv")):
        r = figures[name]
        wall = r["wall_s"]
        print(
            f"  {label:17s} {r['num_envs']:4d} envs x n_steps {r['n_steps']:5d}: "
            f"{r['steps_per_s']:8.0f} env steps/s ({r['timesteps']} steps in {wall:.1f} s; "
            f"collect {r['collect_steps_per_s']:.0f}/s, env alone {r['env_steps_per_s']:.0f}/s)"
        )
        print(
            "  "
            + " " * 17
            + f" time: env {r['env_s']:.1f} s ({100 * r['env_s'] / wall:.0f} %), policy + "
            f"buffer {r['policy_s']:.1f} s ({100 * r['policy_s'] / wall:.0f} %), gradient "
            f"updates {r['train_s']:.1f} s ({100 * r['train_s'] / wall:.0f} %), other "
            f"{r['other_s']:.1f} s"
        )
    print(
        f"ratio native/dummy = {figures['ratio']:.2f}   (target >= {TARGET_RATIO:g}x); "
        f"collect_rollouts only {figures['collect_ratio']:.2f}, env stepping only "
        f"{figures['env_ratio']:.2f}"
    )
    return 0
