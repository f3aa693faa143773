"""Training steps/s: SB3 against SBX on the package's configs, or the native vector env
against DummyVecEnv.

``--compare learners`` (the default) trains each algorithm of ``--algos`` (default
``sac,ppo``) with both libraries in the same process, with the package's settings
(``training/hyperparams/<algo>.yml`` for TravNav-v1: the same env stack, native vector env
with ``n_envs`` sub-envs, ``VecMonitor``, ``VecNormalize``, as ``trav-env train``):

* warm-up, untimed in the rates and reported apart: SAC's ``learning_starts`` random steps
  (``random_s``), then ``--warmup-steps`` steps of training (``first_updates_s``: JAX's
  JIT compilation for SBX, torch's first calls for SB3); PPO's first rollout and update;
* ``--rounds`` rounds (default 3), each ``--round-steps`` env steps (default 2000 for SAC,
  one rollout, ``n_steps x n_envs``, for PPO) of each library, alternated round by round
  (the order swapped every round), so both see the same machine load.

Figures per algorithm and library: ``steps_per_s`` (each round's), their median and range;
``ratio`` is SBX's steps/s over SB3's of the same round, reported per round, as the median
and the range. The SAC target is a ratio >= 1.7. Torch runs on ``--threads`` threads
(default 1); JAX on one (``XLA_FLAGS``, unless set before the command); the env's step on
the calling thread. The default run takes a few minutes; more rounds narrow the range.

``--compare envs``: two runs of ``stable_baselines3.PPO("MlpPolicy", env, device="cpu")``
with PPO's default hyperparameters, ``--timesteps`` env steps each (rounded up to whole
rollouts), on TravNav-v1 (random scenarios on ``train`` terrains, a new terrain every
episode):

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
``collect_ratio`` and ``env_ratio`` are the same for the two narrower rates.

``--json`` prints one JSON object instead of text.

Limits: ``--rounds`` 1 to 100, ``--round-steps`` and ``--warmup-steps`` 1 to 10^6;
``--timesteps`` 1 to 10^8, ``--num-envs`` 1 to 1024 and ``--rollout-size`` 4 to
10^6, both a divisor of the rollout size (as is the dummy's 4), ``--threads`` 1 to the
machine's CPU count, ``--numba-threads`` 1 to ``NUMBA_NUM_THREADS``, ``--seed`` >= 0.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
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
from trav_env.training.extras import require
from trav_env.training.hyperparams import (
    DEFAULT_LIBRARY,
    LIBRARIES,
    jax_on_one_thread,
    load_hyperparams,
)
from trav_env.training.vec_env import make_native_vec_env

ENV_ID = "trav_env:TravNav-v1"
#: What the bench compares.
COMPARISONS = ("learners", "envs")
#: The algorithms both libraries have, which ``--compare learners`` can time.
LEARNER_ALGOS = ("ppo", "sac", "td3", "tqc")
#: SBX's steps/s over SB3's that SAC should reach.
TARGET_SAC_RATIO = 1.7
#: Rounds of each library per algorithm, and an off-policy round's env steps.
DEFAULT_ROUNDS = 3
OFF_POLICY_ROUND_STEPS = 2000
#: Off-policy steps of training in the warm-up, after learning_starts.
DEFAULT_WARMUP_STEPS = 1000
MAX_ROUNDS = 100
MAX_ROUND_STEPS = 10**6
#: envs of the DummyVecEnv reference
DUMMY_ENVS = 4
MAX_TIMESTEPS = 10**8
MAX_NUM_ENVS = 1024
MAX_ROLLOUT_SIZE = 10**6
TARGET_RATIO = 3.0


#: The options of each comparison (the others are refused with it) and their defaults.
_ENVS_OPTIONS = {"timesteps": 50_000, "num_envs": 16, "rollout_size": 2048, "numba_threads": 1}
_LEARNERS_OPTIONS = {
    "algos": "sac,ppo",
    "rounds": DEFAULT_ROUNDS,
    "round_steps": None,
    "warmup_steps": DEFAULT_WARMUP_STEPS,
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--compare",
        choices=COMPARISONS,
        default="learners",
        help="learners: SB3 against SBX on the package's configs (default); envs: the "
        "native vector env against DummyVecEnv",
    )
    learners = parser.add_argument_group("--compare learners")
    learners.add_argument(
        "--algos",
        default=None,
        metavar="A,B",
        help=f"algorithms, of {', '.join(LEARNER_ALGOS)} (default sac,ppo)",
    )
    learners.add_argument(
        "--rounds",
        type=int,
        default=None,
        help=f"timed rounds of each library, 1 to {MAX_ROUNDS} (default {DEFAULT_ROUNDS})",
    )
    learners.add_argument(
        "--round-steps",
        type=int,
        default=None,
        help=f"env steps per round (default {OFF_POLICY_ROUND_STEPS} off-policy, one "
        "rollout for PPO)",
    )
    learners.add_argument(
        "--warmup-steps",
        type=int,
        default=None,
        help="off-policy steps of training in the warm-up, after learning_starts "
        f"(default {DEFAULT_WARMUP_STEPS})",
    )
    envs = parser.add_argument_group("--compare envs")
    envs.add_argument(
        "--timesteps",
        type=int,
        default=None,
        help="env steps of each run, 1 to 10^8 (default 50000; whole rollouts)",
    )
    envs.add_argument(
        "--num-envs",
        type=int,
        default=None,
        help=f"sub-envs of the native vector env, 1 to {MAX_NUM_ENVS} (default 16)",
    )
    envs.add_argument(
        "--rollout-size",
        type=int,
        default=None,
        help="env steps per rollout of both runs (n_steps x envs), default 2048",
    )
    envs.add_argument(
        "--numba-threads",
        type=int,
        default=None,
        help="numba threads of the native env's step, 1 to NUMBA_NUM_THREADS (default 1)",
    )
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads of every run (default 1)"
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


def measure_envs(
    timesteps: int,
    num_envs: int,
    rollout_size: int,
    threads: int,
    seed: int,
    numba_threads: int | None = 1,
) -> dict[str, Any]:
    """Run ``--compare envs`` and return its figures (see the module docstring)."""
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
        "compare": "envs",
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


def _options(args: argparse.Namespace) -> dict[str, Any]:
    """The chosen comparison's options (defaults filled in); ValueError for an option of
    the other comparison."""
    own, other = (
        (_LEARNERS_OPTIONS, _ENVS_OPTIONS)
        if args.compare == "learners"
        else (_ENVS_OPTIONS, _LEARNERS_OPTIONS)
    )
    for name in other:
        if getattr(args, name) is not None:
            flag = "--" + name.replace("_", "-")
            kind = "envs" if args.compare == "learners" else "learners"
            raise ValueError(f"{flag} is an option of --compare {kind}")
    return {
        name: default if getattr(args, name) is None else getattr(args, name)
        for name, default in own.items()
    }


def run(args: argparse.Namespace) -> int:
    options = _options(args)
    if args.compare == "learners":
        figures = measure_learners(
            parse_algos(options["algos"]),
            options["rounds"],
            options["round_steps"],
            options["warmup_steps"],
            args.threads,
            args.seed,
        )
        print(json.dumps(figures, indent=2) if args.json else _learners_text(figures))
        return 0
    figures = measure_envs(
        options["timesteps"],
        options["num_envs"],
        options["rollout_size"],
        args.threads,
        args.seed,
        options["numba_threads"],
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


# ---------------------------------------------------------------------- --compare learners


def parse_algos(text: str) -> list[str]:
    """``sac,ppo`` as a list; ValueError naming an algorithm both libraries do not have, or
    one named twice."""
    algos = [name.strip() for name in str(text).split(",")]
    for name in algos:
        if name not in LEARNER_ALGOS:
            only = " (SBX only: nothing to compare it with)" if name == "crossq" else ""
            raise ValueError(
                f"--algos: {name!r} is not an algorithm of both libraries{only}; they are "
                f"{', '.join(LEARNER_ALGOS)}"
            )
    if len(set(algos)) != len(algos):
        raise ValueError(f"--algos names an algorithm twice: {text!r}")
    return algos


def _spread(values: list[float]) -> dict[str, Any]:
    return {
        "rounds": values,
        "median": statistics.median(values),
        "min": min(values),
        "max": max(values),
    }


def _learn_timed(model: Any, steps: int) -> tuple[int, float]:
    """``model.learn`` for ``steps`` more env steps: ``(steps made, seconds)``."""
    before = model.num_timesteps
    start = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=before == 0)
    return model.num_timesteps - before, time.perf_counter() - start


def _warm_up_learner(model: Any, algo: str, warmup_steps: int) -> dict[str, Any]:
    """The untimed part of a learner's run: an off-policy model's random steps, then its
    first updates (JAX's compilation); PPO's first rollout and update."""
    if algo == "ppo":
        steps, seconds = _learn_timed(model, model.n_steps * model.n_envs)
        return {
            "random_steps": 0,
            "random_s": 0.0,
            "first_updates_steps": steps,
            "first_updates_s": seconds,
        }
    random_steps, random_s = (0, 0.0)
    if model.learning_starts > 0:
        random_steps, random_s = _learn_timed(model, model.learning_starts)
    steps, seconds = _learn_timed(model, warmup_steps)
    return {
        "random_steps": random_steps,
        "random_s": random_s,
        "first_updates_steps": steps,
        "first_updates_s": seconds,
    }


def measure_learners(
    algos: list[str],
    rounds: int = DEFAULT_ROUNDS,
    round_steps: int | None = None,
    warmup_steps: int = DEFAULT_WARMUP_STEPS,
    threads: int = 1,
    seed: int = 0,
    config: str | None = None,
) -> dict[str, Any]:
    """Run ``--compare learners`` and return its figures (see the module docstring);
    ``config``: a zoo file of TravNav-v1 settings instead of the package's ``<algo>.yml``."""
    from trav_env.training.train import training_model

    for name in algos:
        parse_algos(name)
    check_int(rounds, "--rounds", 1, MAX_ROUNDS, "MAX_ROUNDS")
    if round_steps is not None:
        check_int(round_steps, "--round-steps", 1, MAX_ROUND_STEPS, "MAX_ROUND_STEPS")
    check_int(warmup_steps, "--warmup-steps", 1, MAX_ROUND_STEPS, "MAX_ROUND_STEPS")
    check_int(threads, "--threads", 1, os.cpu_count() or 1, "the machine's CPU count")
    check_int(seed, "--seed", 0)
    require("jax", "trav-env bench train --compare learners")
    jax_on_one_thread()
    saved_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    figures: dict[str, Any] = {
        "compare": "learners",
        "threads": threads,
        "xla_flags": os.environ.get("XLA_FLAGS"),
        "rounds": rounds,
        "algos": {},
    }
    try:
        for algo in algos:
            models = {
                library: training_model(load_hyperparams(algo, "TravNav-v1", config, library), seed)
                for library in LIBRARIES
            }
            try:
                figures["algos"][algo] = _compare(algo, models, rounds, round_steps, warmup_steps)
            finally:
                for model in models.values():
                    model.get_env().close()
    finally:
        torch.set_num_threads(saved_threads)
    sac = figures["algos"].get("sac")
    figures["target_sac_ratio"] = TARGET_SAC_RATIO
    figures["sac_ratio"] = None if sac is None else sac["ratio"]["median"]
    return figures


def _compare(
    algo: str, models: dict[str, Any], rounds: int, round_steps: int | None, warmup_steps: int
) -> dict[str, Any]:
    """One algorithm's figures: both libraries warmed up, then timed round by round."""
    sb3 = models["sb3"]
    steps = round_steps or (sb3.n_steps * sb3.n_envs if algo == "ppo" else OFF_POLICY_ROUND_STEPS)
    result: dict[str, Any] = {
        "n_envs": sb3.n_envs,
        "round_steps": steps,
        "default_library": DEFAULT_LIBRARY[algo],
    }
    for library, model in models.items():
        result[library] = {"warmup": _warm_up_learner(model, algo, warmup_steps)}
    rates: dict[str, list[float]] = {library: [] for library in models}
    for k in range(rounds):
        order = list(models) if k % 2 == 0 else list(reversed(list(models)))
        for library in order:
            made, seconds = _learn_timed(models[library], steps)
            rates[library].append(made / seconds)
    for library in models:
        result[library]["steps_per_s"] = _spread(rates[library])
    result["ratio"] = _spread([x / y for x, y in zip(rates["sbx"], rates["sb3"], strict=True)])
    return result


def _learners_text(figures: dict[str, Any]) -> str:
    lines = [
        f"SB3 against SBX on TravNav-v1, the package's configs; torch on {figures['threads']} "
        f"thread(s), XLA_FLAGS={figures['xla_flags']!r}; {figures['rounds']} rounds "
        "alternated after a warm-up:"
    ]
    for algo, r in figures["algos"].items():
        lines.append(
            f"{algo.upper()} ({algo}.yml, {r['n_envs']} envs, rounds of {r['round_steps']} "
            f"env steps; default library {r['default_library']}):"
        )
        for library in LIBRARIES:
            w = r[library]["warmup"]
            rate = r[library]["steps_per_s"]
            random = (
                f"{w['random_steps']} random steps {w['random_s']:.1f} s, "
                if w["random_steps"]
                else ""
            )
            lines.append(
                f"  {library.upper()}: {rate['median']:7.0f} steps/s (range "
                f"{rate['min']:.0f}-{rate['max']:.0f}; rounds "
                f"{', '.join(f'{x:.0f}' for x in rate['rounds'])}); warm-up {random}"
                f"first updates {w['first_updates_steps']} steps {w['first_updates_s']:.1f} s"
            )
        ratio = r["ratio"]
        target = ""
        if algo == "sac":
            met = "met" if ratio["median"] >= figures["target_sac_ratio"] else "missed"
            target = f"   (target >= {figures['target_sac_ratio']:g}x: {met})"
        lines.append(
            f"  ratio SBX/SB3 = {ratio['median']:.2f} (range {ratio['min']:.2f}-"
            f"{ratio['max']:.2f}; rounds {', '.join(f'{x:.2f}' for x in ratio['rounds'])})" + target
        )
    return "\n".join(lines)
