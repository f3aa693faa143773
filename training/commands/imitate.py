"""Clone the planner: behaviour cloning (and DAgger) from an expert's demonstrations.

Examples::

    trav-env imitate --env TravNav-v1 --expert scvx --episodes 200 --out runs/bc/TravNav-v1.zip
    trav-env imitate --env TravNav-v1 --episodes 200 --dagger-rounds 3 --out bc.zip
    trav-env imitate --env TravNav-v1 --dataset trav-env/scvx-travnav-v1 --out bc.zip
    trav-env train --algo ppo --env TravNav-v1 --init-from bc:runs/bc/TravNav-v1.zip

The expert drives episodes ``0 .. episodes-1`` of the ``train`` split (DAgger rounds take
the episodes after those); ``--dataset`` reads a Minari dataset of ``trav-env dataset``
instead. The env is configured by the ``env_kwargs`` of the PPO hyperparameters of
``--env`` (the package's ``ppo.yml``, or ``--config``: a file path or a package config's
name, as ``trav-env train`` takes), so the cloned policy fits the PPO run it starts. The
file is an SB3 PPO zip whose policy is the clone (``PPO.load(PATH)`` reads it), with the
observation statistics it was cloned on (``obs_rms.pkl``, to normalise observations as
``VecNormalize`` does) and the command's settings (``meta.pkl``) as extra members;
``trav-env evaluate --agents bc:PATH`` scores it. The same command writes the same bytes
(seeded, on one torch thread, fixed dates in the zip).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym

from trav_env.baselines import ENVIRONMENTS, gym_id
from trav_env.baselines.registry import AGENTS, make_agent
from trav_env.fileio import check_writable_file
from trav_env.training.cli import check_int
from trav_env.training.datasets import load_demonstrations
from trav_env.training.hyperparams import load_hyperparams
from trav_env.training.imitation import clone, collect_demonstrations, dagger, save_cloned_policy


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--env", default="TravNav-v1", choices=sorted(ENVIRONMENTS), help="env id (TravNav-v1)"
    )
    parser.add_argument("--expert", default="scvx", choices=sorted(AGENTS), help="expert (scvx)")
    parser.add_argument("--episodes", type=int, default=200, help="expert episodes (200)")
    parser.add_argument("--dataset", default=None, help="a Minari dataset id instead of rollouts")
    parser.add_argument("--dagger-rounds", type=int, default=0, help="DAgger rounds (0: BC only)")
    parser.add_argument("--dagger-episodes", type=int, default=50, help="episodes per round (50)")
    parser.add_argument("--epochs", type=int, default=30, help="BC epochs (30)")
    parser.add_argument(
        "--net-arch", type=int, nargs="+", default=[128, 128], help="hidden layers (128 128)"
    )
    parser.add_argument(
        "--config",
        default=None,
        metavar="FILE|NAME",
        help="zoo YAML for env_kwargs (a file, or a package config's name; ppo.yml)",
    )
    parser.add_argument("--seed", type=int, default=0, help="torch and shuffling seed (0)")
    parser.add_argument(
        "--out", type=Path, default=Path("runs/bc/TravNav-v1.zip"), help="the policy file"
    )


def run(args: argparse.Namespace) -> int:
    check_int(args.episodes, "--episodes", 1, 100_000)
    check_int(args.dagger_rounds, "--dagger-rounds", 0, 100)
    check_int(args.dagger_episodes, "--dagger-episodes", 1, 100_000)
    check_int(args.epochs, "--epochs", 1, 10_000)
    check_int(args.seed, "--seed", 0, 2**32 - 1)
    for width in args.net_arch:
        check_int(width, "--net-arch", 1, 4096)
    check_writable_file(args.out, "--out")
    params = load_hyperparams("ppo", args.env, args.config)
    env_kwargs = {**params.env_kwargs, "terrain_seeds": "train"}
    env = gym.make(gym_id(args.env), **env_kwargs)
    expert = make_agent(args.expert)
    if args.dataset is not None:
        demonstrations = load_demonstrations(args.dataset, env)
    else:
        demonstrations = collect_demonstrations(expert, env, list(range(args.episodes)))
    print(f"{len(demonstrations)} expert transitions")
    if args.dagger_rounds:
        result, data = dagger(
            expert,
            env,
            demonstrations,
            rounds=args.dagger_rounds,
            episodes_per_round=args.dagger_episodes,
            seeds_start=max(args.episodes, 100_000),
            epochs=args.epochs,
            seed=args.seed,
            net_arch=tuple(args.net_arch),
        )
        print(f"DAgger: {args.dagger_rounds} rounds, {len(data)} transitions")
    else:
        result = clone(
            demonstrations, env, epochs=args.epochs, seed=args.seed, net_arch=tuple(args.net_arch)
        )
    print(f"negative log-likelihood: {result.losses[0]:.3f} -> {result.losses[-1]:.3f}")
    meta = {
        "env_id": args.env,
        "env_kwargs": params.env_kwargs,
        "expert": args.expert,
        "episodes": args.episodes,
        "dataset": args.dataset,
        "dagger_rounds": args.dagger_rounds,
        "net_arch": list(args.net_arch),
        "seed": args.seed,
    }
    save_cloned_policy(result, args.out, meta)
    print(f"wrote {args.out}")
    return 0
