"""Train a policy with Stable-Baselines3 or SBX (PPO, SAC, TD3, TQC; CrossQ in SBX).

Examples::

    trav-env train --algo ppo --env TravNav-v1 --seed 1 --out runs
    trav-env train --algo sac --env TravNav-v1 --timesteps 200000
    trav-env train --algo sac --library sb3 --seed 1
    trav-env train --algo crossq --library sbx
    trav-env train --algo ppo --env TravNav-v1 --init-from bc:runs/bc/TravNav-v1.zip
    trav-env train --resume runs/ppo/TravNav-v1_1
    trav-env train --algo sac --seeds 1-5 --workers 2 --out runs/sac-seeds
    trav-env train --algo sac --seeds 1,3,5 --backend ray --address 10.0.0.1:6379

The settings are rl-baselines3-zoo's YAML (the package's ``<algo>.yml`` by default;
``--config`` takes a file path, or the name of one of the package's files, such as
``--config reward_study/sac-geodesic-control-1.5.yml``, which works from any folder; the
same files run with ``python -m rl_zoo3.train --algo ppo --env TravNav-v1 --gym-packages
trav_env -conf training/hyperparams/ppo.yml`` from the repository). Every setting is
checked, against the chosen library's classes, before anything is made: a refused run
leaves no folder. The training env is the native batched env on the ``train`` terrains;
evaluation during training uses the ``val`` terrains; the run is written in the zoo's
layout under ``--out/<algo>/<env>_<n>/`` (final and best models, normalisation
statistics, ``config.yml``, ``evaluations.npz``, TensorBoard logs, checkpoints;
``run.json`` and ``args.yml`` name the library). ``--resume DIR`` continues a run from its
last checkpoint to the same result as an uninterrupted run.

With ``--init-from bc:PATH`` (PPO) the critic is warmed up first: for ``--critic-warmup
STEPS`` timesteps (default three rollouts, ``3 * n_steps * n_envs``: 12,288 with
``ppo.yml``; rounded up to whole rollouts; 0 turns it off) the actor stays the clone's and
only the value function learns, so that the first policy updates follow a critic fitted to
the clone rather than a random one. ``run.json`` and ``args.yml`` record the steps.

Libraries (``--library``): ``sb3`` is Stable-Baselines3 on torch (TQC from sb3-contrib);
``sbx`` is SBX, Stable-Baselines-Jax (``pip install "trav-env[jax]"``): the same
algorithms and zoo settings on JAX, whose compiled updates are faster where the gradient
updates dominate. The default is the faster library for the algorithm as ``trav-env bench
train`` measures it on the package's config, torch and JAX each on one thread, SBX's
steps/s over SB3's in rounds alternated in one process (a shared 2-core machine; the
record is ``docs/results/bench_learners.json``):

* ``sac``: SBX, a median 1.94x (rounds 1.62-2.02), the gradient updates being 94 % of an
  SB3 SAC run;
* ``ppo``: SBX, a median 1.36x (rounds 1.25-1.69) with ``ppo.yml``'s minibatches of 256
  (with minibatches of 64, SBX's per-call overhead can make it slower than SB3);
* ``tqc``, ``td3``: SB3 (not measured faster on SBX); ``crossq``: SBX, its only library;
* with ``--init-from`` (a torch policy): SB3.

SBX compiles its updates first (JIT; in the same record SAC's first 1,008 updating steps,
the compilation included, took 2.7 s, SB3's 5.7 s; PPO's first rollout and update 5.2 s,
SB3's 1.3 s), which only runs of a few thousand steps notice. JAX runs on one CPU thread
(``XLA_FLAGS``, unless set before the command), torch too. The zoo's
``nn.ReLU``/``nn.Tanh`` in ``policy_kwargs`` become SBX's flax functions; keys SBX's
algorithms or policies do not take are refused, naming the
file, key and value.

Several seeds (``--seeds 1-5``, ``--seeds 1,3,5``) train as parallel jobs, on ``--workers``
local processes or on Ray (``--backend ray``, a local Ray of ``--num-cpus`` CPUs or the
cluster at ``--address``, whose workers must see ``--out``), with the same results either
way: each seed is a run of its own, ``<env>_<n>`` numbered in seed order from the next
free number, with torch and JAX on one thread. A line is printed as each seed finishes,
then the run folders. Score the seeds as one agent with ``trav-env evaluate --agents
ALGO:OUT/ALGO/<env>_1 --seeds N``, which takes the first N runs of that folder: train the
seeds into a fresh ``--out`` so that they are its runs ``_1`` to ``_N``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from trav_env.baselines import ENVIRONMENTS
from trav_env.training.hyperparams import (
    DEFAULT_LIBRARY,
    LIBRARIES,
    MAX_TIMESTEPS,
    check_library,
    default_library,
)
from trav_env.training.train import SeedRun, parse_seeds, resume, train, train_seeds

_ALGOS = ("ppo", "sac", "td3", "tqc", "crossq")
#: The options of several seeds' jobs (refused without --seeds).
_JOB_OPTIONS = ("backend", "workers", "address", "num_cpus")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algo", choices=_ALGOS, default="ppo", help="algorithm (ppo)")
    defaults = ", ".join(f"{algo} {lib}" for algo, lib in DEFAULT_LIBRARY.items())
    parser.add_argument(
        "--library",
        choices=LIBRARIES,
        default=None,
        help=f"sb3 (torch) or sbx (JAX); default the faster for the algorithm by bench train: "
        f"{defaults}",
    )
    parser.add_argument(
        "--env", default="TravNav-v1", choices=sorted(ENVIRONMENTS), help="env id (TravNav-v1)"
    )
    parser.add_argument(
        "--config",
        default=None,
        metavar="FILE|NAME",
        help="a zoo-format YAML file, or a package config's name (reward_study/x.yml)",
    )
    parser.add_argument("--seed", type=int, default=None, help="training seed (0)")
    parser.add_argument(
        "--seeds",
        default=None,
        metavar="1-5|1,3,5",
        help="train several seeds as parallel jobs, each a run of its own",
    )
    parser.add_argument("--timesteps", type=int, default=None, help="overrides n_timesteps")
    parser.add_argument("--out", type=Path, default=Path("runs"), help="output folder (runs/)")
    parser.add_argument("--resume", type=Path, default=None, metavar="DIR", help="continue a run")
    parser.add_argument(
        "--init-from", default=None, metavar="bc:PATH", help="start from a cloned policy"
    )
    parser.add_argument(
        "--critic-warmup",
        type=int,
        default=None,
        metavar="STEPS",
        help="with --init-from (ppo): steps at the start in which only the critic learns "
        "(default 3 rollouts, 3 * n_steps * n_envs)",
    )
    parser.add_argument("--eval-freq", type=int, default=20_000, help="steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=20, help="val episodes per evaluation")
    parser.add_argument("--checkpoint-freq", type=int, default=100_000, help="steps per checkpoint")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    jobs = parser.add_argument_group("several seeds (--seeds)")
    jobs.add_argument(
        "--backend", default=None, choices=("local", "ray"), help="local processes or ray"
    )
    jobs.add_argument("--workers", type=int, default=None, help="local worker processes (1)")
    jobs.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local Ray")
    jobs.add_argument(
        "--address", default=None, help="a Ray cluster host:port to join (or $RAY_ADDRESS)"
    )


def _check(args: argparse.Namespace) -> None:
    """The arguments' checks that need no file: ValueError naming the option."""
    if args.resume is not None:
        given = [
            f"--{name.replace('_', '-')}"
            for name in ("seeds", "library", "seed", "critic_warmup", *_JOB_OPTIONS)
            if getattr(args, name) is not None
        ]
        if given:
            raise ValueError(f"--resume continues a run as it was recorded: drop {given}")
        return
    if args.timesteps is not None and not 1 <= args.timesteps <= MAX_TIMESTEPS:
        raise ValueError(f"--timesteps must lie in [1, 1e9], got {args.timesteps}")
    for name in ("eval_freq", "eval_episodes", "checkpoint_freq"):
        if getattr(args, name) < 0:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    if args.critic_warmup is not None:
        if args.critic_warmup < 0:
            raise ValueError(f"--critic-warmup must be >= 0, got {args.critic_warmup}")
        if args.critic_warmup > 0 and args.init_from is None:
            raise ValueError(
                f"--critic-warmup {args.critic_warmup} trains the critic of a cloned policy "
                "alone: give --init-from bc:PATH"
            )
    if args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out {str(args.out)!r} is a file; give a folder")
    library = args.library if args.library is not None else default_library(args.algo)
    check_library(args.algo, library)
    if args.seeds is None:
        given = [f"--{n.replace('_', '-')}" for n in _JOB_OPTIONS if getattr(args, n) is not None]
        if given:
            raise ValueError(f"{', '.join(given)}: options of --seeds (several seeds' jobs)")
        if args.seed is not None and not 0 <= args.seed < 2**31:
            raise ValueError(f"--seed must lie in [0, 2^31), got {args.seed}")
        return
    if args.seed is not None:
        raise ValueError("give --seed or --seeds, not both")
    if args.backend != "ray":
        for option, value in (("--address", args.address), ("--num-cpus", args.num_cpus)):
            if value is not None:
                raise ValueError(f"{option} is an option of --backend ray")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.num_cpus is not None and args.num_cpus < 1:
        raise ValueError(f"--num-cpus must be >= 1, got {args.num_cpus}")


def _finished(run: SeedRun) -> None:
    success = "" if run.val_success is None else f", last val success {run.val_success:.1%}"
    print(f"seed {run.seed}: {run.run_dir} ({run.seconds:.0f} s{success})", flush=True)


def run(args: argparse.Namespace) -> int:
    _check(args)
    if args.resume is not None:
        run_dir = resume(args.resume, progress=not args.no_progress)
        print(f"resumed and finished: {run_dir}")
        return 0
    common = dict(
        config=args.config,
        library=args.library,
        timesteps=args.timesteps,
        out=args.out,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        checkpoint_freq=args.checkpoint_freq,
        init_from=args.init_from,
        critic_warmup_steps=args.critic_warmup,
    )
    if args.seeds is None:
        run_dir = train(
            args.algo,
            args.env,
            seed=0 if args.seed is None else args.seed,
            progress=not args.no_progress,
            **common,
        )
        print(f"run: {run_dir}")
        return 0
    seeds = parse_seeds(args.seeds)
    runs = train_seeds(
        args.algo,
        args.env,
        seeds,
        backend=args.backend or "local",
        workers=args.workers or 1,
        address=args.address,
        num_cpus=args.num_cpus,
        on_done=_finished,
        **common,
    )
    print(f"{len(runs)} runs of {args.algo} on {args.env}:")
    for seed_run in runs:
        print(f"  seed {seed_run.seed}: {seed_run.run_dir}")
    numbers = [int(r.run_dir.name.rsplit("_", 1)[1]) for r in runs]
    first = runs[0].run_dir.parent / f"{runs[0].run_dir.name.rsplit('_', 1)[0]}_1"
    if sorted(numbers) == list(range(1, len(runs) + 1)):
        print(
            f"score them as one agent: trav-env evaluate --agents {args.algo}:{first} "
            f"--seeds {len(runs)}"
        )
    else:
        print(
            f"note: {first.parent} holds other runs too; evaluate --seeds {len(runs)} takes "
            f"its first {len(runs)} runs: train the seeds into a fresh --out to score them "
            "as one agent"
        )
    return 0
