"""Train a policy with Stable-Baselines3 (PPO, SAC, TD3; TQC from sb3-contrib).

Examples::

    trav-env train --algo ppo --env TravNav-v1 --seed 1 --out runs
    trav-env train --algo sac --env TravNav-v1 --timesteps 200000
    trav-env train --algo ppo --env TravNav-v1 --init-from bc:runs/bc/TravNav-v1.zip
    trav-env train --resume runs/ppo/TravNav-v1_1

The settings are rl-baselines3-zoo's YAML (the package's ``<algo>.yml`` by default;
``--config`` takes a file path, or the name of one of the package's files, such as
``--config reward_study/sac-geodesic-control-1.5.yml``, which works from any folder; the
same files run with ``python -m rl_zoo3.train --algo ppo --env TravNav-v1 --gym-packages
trav_env -conf training/hyperparams/ppo.yml`` from the repository). Every setting is
checked before anything is made: a refused run leaves no folder. The
training env is the native batched env on the ``train`` terrains; evaluation during
training uses the ``val`` terrains; the run is written in the zoo's layout under
``--out/<algo>/<env>_<n>/`` (final and best models, normalisation statistics,
``config.yml``, ``evaluations.npz``, TensorBoard logs, checkpoints). ``--resume DIR``
continues a run from its last checkpoint to the same result as an uninterrupted run.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from trav_env.baselines import ENVIRONMENTS
from trav_env.training.hyperparams import MAX_TIMESTEPS, algorithm_class
from trav_env.training.train import resume, train

_ALGOS = ("ppo", "sac", "td3", "tqc")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algo", choices=_ALGOS, default="ppo", help="algorithm (ppo)")
    parser.add_argument(
        "--env", default="TravNav-v1", choices=sorted(ENVIRONMENTS), help="env id (TravNav-v1)"
    )
    parser.add_argument(
        "--config",
        default=None,
        metavar="FILE|NAME",
        help="a zoo-format YAML file, or a package config's name (reward_study/x.yml)",
    )
    parser.add_argument("--seed", type=int, default=0, help="training seed (0)")
    parser.add_argument("--timesteps", type=int, default=None, help="overrides n_timesteps")
    parser.add_argument("--out", type=Path, default=Path("runs"), help="output folder (runs/)")
    parser.add_argument("--resume", type=Path, default=None, metavar="DIR", help="continue a run")
    parser.add_argument(
        "--init-from", default=None, metavar="bc:PATH", help="start from a cloned policy"
    )
    parser.add_argument("--eval-freq", type=int, default=20_000, help="steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=20, help="val episodes per evaluation")
    parser.add_argument("--checkpoint-freq", type=int, default=100_000, help="steps per checkpoint")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if args.resume is not None:
        run_dir = resume(args.resume, progress=not args.no_progress)
        print(f"resumed and finished: {run_dir}")
        return 0
    if args.timesteps is not None and not 1 <= args.timesteps <= MAX_TIMESTEPS:
        raise ValueError(f"--timesteps must lie in [1, 1e9], got {args.timesteps}")
    for name in ("eval_freq", "eval_episodes", "checkpoint_freq"):
        if getattr(args, name) < 0:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    if args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out {str(args.out)!r} is a file; give a folder")
    algorithm_class(args.algo)
    run_dir = train(
        args.algo,
        args.env,
        config=args.config,
        seed=args.seed,
        timesteps=args.timesteps,
        out=args.out,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        checkpoint_freq=args.checkpoint_freq,
        init_from=args.init_from,
        progress=not args.no_progress,
    )
    print(f"run: {run_dir}")
    return 0
