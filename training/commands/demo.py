"""The main job on built-in defaults: example maps, an SCvx plan, and every agent rolled out.

On the paper's scenario (map octaves 4, seed 10; start [-4, -7, 0], goal [4, 5, 0]):

1. draws a Fig. 1-style panel of Perlin maps (octaves 1 to 6, seed 10);
2. rolls out each agent in ``TravNav-v1`` with ``tf`` seconds (default 8) and prints,
   per agent, the outcome (success, nta, out_of_bounds, timeout), the paper's cost
   ``sum_k u1_k^2 + u2_k^2 + T_k``, the final distance to the goal, the largest
   traversability met, and the planning and wall times;
3. draws every driven path over the map.

Figures go to ``--out`` (default ``out/``; checked before any work, written atomically).
Nothing is downloaded; it runs on the CPU.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import gymnasium as gym

import trav_env  # noqa: F401  (registers the environments)
from baselines.registry import AGENTS, make_agent
from training.evaluation import run_episode
from trav_env.fileio import atomic_savefig, check_writable_file, check_writable_folder
from trav_env.maps import TraversabilityMap
from trav_env.paper import PAPER
from trav_env.plotting import map_axes, map_legend, map_panel_figure

DEFAULT_AGENTS = ("scvx", "scvx-openloop", "astar-pp", "mppi", "straight", "random")
#: the figures written into ``--out``
FIGURES = ("maps.png", "rollouts.png")


def add_arguments(parser: argparse.ArgumentParser) -> None:

    parser.add_argument(
        "--out", type=Path, default=Path("out"), help="figure folder (default out/)"
    )
    parser.add_argument(
        "--agents",
        nargs="+",
        default=list(DEFAULT_AGENTS),
        choices=sorted(AGENTS),
        metavar="NAME",
        help=f"agents to roll out (default: {' '.join(DEFAULT_AGENTS)})",
    )
    parser.add_argument("--tf", type=float, default=8.0, help="final time tf, seconds (default 8)")


def run(args: argparse.Namespace) -> int:

    if not (math.isfinite(args.tf) and args.tf > 0):
        raise ValueError(f"--tf must be a positive number of seconds, got {args.tf!r}")
    if args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out must be a folder, got the file {str(args.out)!r}")
    check_writable_folder(args.out, "--out")
    for name in FIGURES:
        check_writable_file(args.out / name, "--out")

    octaves = range(1, 7)
    maps = [TraversabilityMap.perlin(octaves=o, seed=PAPER.seed)[0] for o in octaves]
    panel = args.out / FIGURES[0]
    atomic_savefig(
        map_panel_figure(maps, [f"octaves {o}, seed {PAPER.seed}" for o in octaves]), panel
    )
    print(f"example maps: {panel}")

    env = gym.make("trav_env:TravNav-v1", scenario="paper", final_time=args.tf)
    records = []
    print(f"\nTravNav-v1, paper scenario, tf = {args.tf:g} s")
    header = (
        f"{'agent':<14} {'outcome':<14} {'paper cost':>10} {'goal err [m]':>12} "
        f"{'max T':>6} {'plan [s]':>8} {'wall [s]':>8}"
    )
    print(header)
    print("-" * len(header))
    try:
        for name in args.agents:
            record = run_episode(make_agent(name), env, seed=0)
            records.append(record)
            print(
                f"{record.agent:<14} {record.outcome:<14} {record.cost:>10.2f} "
                f"{record.final_goal_distance:>12.3f} {record.max_traversability:>6.3f} "
                f"{record.reset_time_s:>8.3f} {record.wall_time_s:>8.3f}"
            )
        scenario = env.unwrapped.scenario
        tau1 = env.unwrapped.limits.tau1
    finally:
        env.close()

    fig, ax = map_axes(
        scenario.map,
        tau1,
        scenario.start,
        scenario.goal,
        title=f"TravNav-v1, paper scenario, tf = {args.tf:g} s",
        figsize=(7.2, 6.2),
    )
    for record in records:
        ax.plot(
            record.path[:, 0], record.path[:, 1], lw=1.8, label=f"{record.agent}: {record.outcome}"
        )
    map_legend(ax, tau1)
    paths = args.out / FIGURES[1]
    atomic_savefig(fig, paths)
    print(f"\ndriven paths: {paths}")
    return 0
