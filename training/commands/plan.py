"""Plan with SCvx on the paper's scenario or a random one: table, Figs. 2-5, JSON.

Examples::

    trav-env plan --scenario paper --tf 8 9 10 11 --plot figures/ --json plans.json
    trav-env plan --seed 3 --tf 8 --init straight --solver ECOS

The table has, per final time: status, iterations, wall time, the paper's cost, the
largest spline value T~ at the nodes, and the largest true T along the continuous
path (the plan's controls integrated densely on the true terrain).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from baselines.plotting import plot_figures
from baselines.scvx import SCvxConfig, SCvxPlanner
from trav_env.fileio import atomic_write
from trav_env.paper import PAPER
from trav_env.scenarios import paper_scenario, random_scenario
from trav_env.spline import BSplineSurface


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario",
        choices=("paper", "random"),
        default="paper",
        help="the paper's set-up or a random scenario (default paper)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of a random scenario (implies --scenario random)",
    )
    parser.add_argument(
        "--tf",
        type=float,
        nargs="+",
        default=list(PAPER.final_times),
        help="final times in seconds (default 8 9 10 11)",
    )
    parser.add_argument(
        "--num-intervals", type=int, default=PAPER.num_intervals, help="N (default 40)"
    )
    parser.add_argument(
        "--init",
        choices=("astar", "straight"),
        default=None,
        help="initial trajectory (default: the planner's, astar)",
    )
    parser.add_argument(
        "--smoothing",
        type=float,
        default=None,
        metavar="METRES",
        help="map smoothing of the first (continuation) phase, 0 for none "
        "(default: the planner's, 0.3)",
    )
    parser.add_argument(
        "--solver",
        default=None,
        help="first convex solver to try, e.g. CLARABEL or ECOS (the others follow)",
    )
    parser.add_argument(
        "--fit",
        choices=("paper", "interpolate"),
        default="paper",
        help="B-spline fit of the map (default paper)",
    )
    parser.add_argument("--plot", metavar="DIR", default=None, help="write Figs. 2-5 as PNGs here")
    parser.add_argument("--json", metavar="FILE", default=None, help="write the plans as JSON")
    parser.add_argument(
        "--verify-substeps",
        type=int,
        default=20,
        help="integration pieces per interval of the true-terrain check",
    )


def run(args: argparse.Namespace) -> int:

    if any(tf <= 0 for tf in args.tf):
        raise ValueError(f"--tf values must be positive seconds, got {args.tf}")
    if args.seed is not None or args.scenario == "random":
        scenario = random_scenario(0 if args.seed is None else args.seed)
    else:
        scenario = paper_scenario()
    spline = BSplineSurface.from_map(scenario.map, fit=args.fit)
    overrides = {}
    if args.init is not None:
        overrides["init"] = args.init
    if args.smoothing is not None:
        overrides["continuation_smoothing"] = args.smoothing
    if args.solver is not None:
        first = args.solver.upper()
        overrides["solvers"] = (first, *(s for s in SCvxConfig().solvers if s != first))
    planner = SCvxPlanner(**overrides)
    limits = planner.config.limits
    for tf in args.tf:  # every bad input is reported before any solve
        planner.problem(spline, scenario.start, scenario.goal, tf, args.num_intervals)
    results, rows = [], []
    header = (
        f"{'tf [s]':>6}  {'status':<14} {'iters':>5}  {'time [s]':>8}  {'cost':>9}  "
        f"{'max T~ nodes':>12}  {'max T between':>13}  NTA"
    )
    print(
        f"scenario {scenario.name}: start {scenario.start.tolist()}, "
        f"goal {scenario.goal.tolist()}, "
        f"N = {args.num_intervals}, init {planner.config.init}, fit {args.fit}, "
        f"continuation smoothing {planner.config.continuation_smoothing:g} m"
    )
    print(header)
    for tf in args.tf:
        result = planner.plan(
            spline,
            scenario.start,
            scenario.goal,
            final_time=tf,
            num_intervals=args.num_intervals,
            traversability_map=scenario.map,
        )
        report = result.verify(scenario.terrain, limits, substeps=args.verify_substeps)
        node_max = float(spline.value(result.X[:, 0], result.X[:, 1]).max())
        print(
            f"{tf:6g}  {result.status.value:<14} {result.iterations:5d}  "
            f"{result.solve_time_s:8.3f}  {result.cost:9.3f}  {node_max:12.4f}  "
            f"{report.max_traversability:13.4f}  {'yes' if report.enters_nta else 'no'}"
        )
        results.append(result)
        rows.append(
            {
                "tf": tf,
                **result.to_dict(),
                "continuation": result.settings["continuation"],
                "max_spline_traversability_nodes": node_max,
                "verify": report.as_dict(),
                "map": {
                    **dict(scenario.map.params),
                    "fit": args.fit,
                    "bounds": list(scenario.map.bounds),
                    "h": scenario.map.h,
                },
                "start": scenario.start.tolist(),
                "goal": scenario.goal.tolist(),
                "epsilon": planner.config.epsilon,
                "limits": limits.as_dict(),
                "scenario": scenario.name,
            }
        )
    if args.plot is not None:
        paths = plot_figures(
            results,
            scenario.map,
            spline,
            limits,
            planner.config.epsilon,
            args.plot,
            terrain=scenario.terrain,
        )
        print("figures: " + ", ".join(str(p) for p in paths))
    if args.json is not None:
        path = Path(args.json)
        text = json.dumps(rows, indent=1).encode()
        atomic_write(path, lambda handle: handle.write(text))
        print(f"plans: {path}")
    return 0
