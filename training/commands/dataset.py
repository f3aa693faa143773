"""Record an agent's episodes on a seeded suite as a Minari dataset (or a plain .npz).

Examples::

    trav-env dataset --env TravNav-v1 --agent scvx --episodes 200 --id trav-env/travnav-scvx-v0
    trav-env dataset --agent astar-pp --episodes 1000 --id trav-env/astar-v0 --workers 2
    trav-env dataset --agent sac-geo-control1.5-travnav --episodes 100 \\
        --id trav-env/ppo-v0 --backend ray --address 10.0.0.1:6379
    trav-env dataset --agent scvx --episodes 50 --id trav-env/scvx-v0 --format npz

The id is checked by Minari's own rule (and the package's, a little stricter) before any
episode is recorded. Episode ``i`` of the dataset is episode ``i`` of ``--suite`` (its
scenario fixed by the index), so the dataset is the same whatever ``--workers`` and
``--backend``. A run killed at any moment (Ctrl-C, SIGKILL) loses at most the shards in
flight: the same command again finishes it; a refused one leaves nothing. The dataset is
written under Minari's folder (``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``) and
opens with ``minari.load_dataset(ID)``; ``--format npz`` writes ``<folder>/<ID>.npz``
instead, readable without Minari (:func:`trav_env.training.datasets.load_npz_dataset`).
``ref_min_score`` is the random agent's mean return and ``ref_max_score`` the SCvx
expert's, over the suite's first ``--ref-episodes`` episodes.
"""

from __future__ import annotations

import argparse

from trav_env.baselines import ENVIRONMENTS
from trav_env.suites import SPLITS
from trav_env.training.backends import BACKENDS
from trav_env.training.cli import check_int
from trav_env.training.datasets import (
    DATASET_FORMATS,
    MAX_EPISODES,
    DatasetRequest,
    generate_dataset,
)
from trav_env.training.scoring import parse_agent


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--env", default="TravNav-v1", choices=sorted(ENVIRONMENTS), help="env id (TravNav-v1)"
    )
    parser.add_argument("--agent", default="scvx", help="the agent, as evaluate names it (scvx)")
    parser.add_argument("--episodes", type=int, required=True, help=f"1 to {MAX_EPISODES}")
    parser.add_argument(
        "--id",
        required=True,
        help="dataset id, namespace/name-v<k>: the namespace of 2 or more characters (at most "
        "two levels a/b), namespace and name of letters, digits, '_' and '-'",
    )
    parser.add_argument("--suite", choices=tuple(SPLITS), default="train", help="(train)")
    parser.add_argument("--format", choices=DATASET_FORMATS, default="hdf5", help="(hdf5)")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (1)")
    parser.add_argument("--backend", choices=BACKENDS, default="local", help="(local)")
    parser.add_argument("--address", default=None, help="a Ray cluster host:port")
    parser.add_argument("--shard-size", type=int, default=10, help="episodes per shard (10)")
    parser.add_argument("--ref-episodes", type=int, default=20, help="for ref scores (20)")
    parser.add_argument("--author", default=None, help="the dataset's author (trav-env)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    check_int(args.workers, "--workers", 1, 1024)
    check_int(args.episodes, "--episodes", 1, MAX_EPISODES)
    check_int(args.shard_size, "--shard-size", 1, 10**5)
    check_int(args.ref_episodes, "--ref-episodes", 1, 10**4)
    parse_agent(args.agent)
    request = DatasetRequest(
        dataset_id=args.id,
        env_id=args.env,
        agent=args.agent,
        episodes=args.episodes,
        suite=args.suite,
        data_format=args.format,
        shard_size=args.shard_size,
        ref_episodes=args.ref_episodes,
    )
    path = generate_dataset(
        request,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        progress=not args.no_progress,
        author=args.author,
    )
    print(f"dataset {args.id}: {args.episodes} episodes at {path}")
    return 0
