"""Roll out one episode of an agent and print its outcome, the paper's cost and the time taken.

Examples::

    trav-env rollout --agent scvx                     # the paper's scenario, tf = 8 s
    trav-env rollout --agent scvx --tf 11 --plot scvx.png
    trav-env rollout --agent astar-pp --seed 3        # a random scenario (reset seed 3)
    trav-env rollout --agent mppi --env TravTrack-v1 --json

The outcome is one of success, nta (entered the non-traversable area), out_of_bounds or
timeout. The paper's cost is ``sum_k u1_k^2 + u2_k^2 + T(x_k)`` over the driven steps,
with ``T`` the true terrain at the nodes (and, as a planner computes it, with the spline).
``--plot`` draws the driven path over the map, with the agent's plan (or waypoints); its
path is checked before the episode and the PNG is written atomically.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import gymnasium as gym

import trav_env  # noqa: F401  (registers the environments)
from trav_env.baselines import ENVIRONMENTS, gym_id
from trav_env.baselines.registry import AGENTS, make_agent
from trav_env.fileio import atomic_savefig, check_writable_file
from trav_env.plotting import map_axes, map_legend
from trav_env.training.evaluation import run_episode


def add_arguments(parser: argparse.ArgumentParser) -> None:

    parser.add_argument(
        "--agent", default="scvx", choices=sorted(AGENTS), help="agent to roll out (default: scvx)"
    )
    parser.add_argument(
        "--scenario",
        choices=("paper", "random"),
        default=None,
        help="'paper' (default without --seed) or 'random' (default with --seed)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="reset seed (a random scenario unless --scenario paper)",
    )
    parser.add_argument(
        "--tf",
        type=float,
        default=None,
        help="final time tf of the problem, seconds (default: the env's, 8)",
    )
    parser.add_argument(
        "--env",
        default="TravNav-v1",
        choices=sorted(ENVIRONMENTS),
        help="environment id (default: TravNav-v1)",
    )
    parser.add_argument(
        "--plot",
        type=Path,
        default=None,
        metavar="FILE",
        help="write a PNG of the driven path over the map",
    )
    parser.add_argument("--json", action="store_true", help="print the record as JSON")


def _config(args: argparse.Namespace) -> dict[str, Any]:
    scenario = args.scenario or ("random" if args.seed is not None else "paper")
    config: dict[str, Any] = {"scenario": scenario}
    if args.tf is not None:
        if not (math.isfinite(args.tf) and args.tf > 0):
            raise ValueError(f"--tf must be a positive number of seconds, got {args.tf!r}")
        config["final_time"] = float(args.tf)
    if args.seed is not None and args.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {args.seed!r}")
    return config


def plot_rollout(record: Any, env: Any, path: Path, reference_label: str = "plan") -> None:
    """Write a PNG: the map, the NTA, the driven path, the agent's reference, start and goal."""

    unwrapped = env.unwrapped
    env_id = env.spec.id if env.spec is not None else type(unwrapped).__name__
    scenario = unwrapped.scenario
    tau1 = unwrapped.limits.tau1
    fig, ax = map_axes(
        scenario.map,
        tau1,
        scenario.start,
        scenario.goal,
        goal_tolerance=float(unwrapped.config["goal_tolerance"]),
        figsize=(6.4, 5.6),
    )
    ax.set_title(
        f"{record.agent} in {env_id} on {record.scenario}, tf = {record.final_time:g} s: "
        f"{record.outcome}\n"
        f"paper cost {record.cost:.1f}, {record.sim_time_s:.1f} s driven",
        fontsize=10,
    )
    driven = record.path
    ax.plot(driven[:, 0], driven[:, 1], "-", color="tab:red", lw=2.2, label="driven")
    if record.reference_path is not None:
        ref = record.reference_path
        ax.plot(ref[:, 0], ref[:, 1], "--", color="black", lw=1.2, label=reference_label)
        ax.plot(ref[:, 0], ref[:, 1], ".", color="black", ms=2.5)
    map_legend(ax, tau1, fontsize=8)
    atomic_savefig(fig, path, dpi=110)


def run(args: argparse.Namespace) -> int:

    config = _config(args)
    if args.plot is not None:
        if args.plot.suffix.lower() != ".png":
            raise ValueError(f"--plot must name a .png file, got {str(args.plot)!r}")
        check_writable_file(args.plot, "--plot")
    env = gym.make(gym_id(args.env), **config)
    try:
        agent = make_agent(args.agent)
        record = run_episode(agent, env, seed=args.seed)
        if args.plot is not None:
            plot_rollout(record, env, args.plot, reference_label=agent.reference_label)
    finally:
        env.close()
    if args.json:
        summary = record.summary()
        print(
            json.dumps(
                {
                    k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                    for k, v in summary.items()
                },
                indent=2,
            )
        )
    else:
        print(f"agent        {record.agent}")
        print(f"scenario     {record.scenario} (seed {record.seed}), tf = {record.final_time:g} s")
        print(f"outcome      {record.outcome}: {record.reason}")
        print(
            f"paper cost   {record.cost:.3f}  (controls {record.cost_control:.3f}, "
            f"traversability {record.cost_traversability:.3f}); on the spline "
            f"{record.cost_on_spline:.3f}"
        )
        if not math.isnan(record.plan_deviation):
            print(f"plan gap     {record.plan_deviation:.3f} m (largest distance to the plan)")
        print(f"steps        {record.steps} ({record.sim_time_s:.2f} s simulated)")
        print(f"goal error   {record.final_goal_distance:.3f} m")
        print(f"max T        {record.max_traversability:.3f}")
        print(
            f"time taken   {record.wall_time_s:.3f} s wall ({record.reset_time_s:.3f} s in "
            f"agent reset / planning)"
        )
        if args.plot is not None:
            print(f"plot         {args.plot}")
    return 0
