"""Planner benchmark: SCvx against the direct IPOPT baseline, and SCvx's robustness.

On the paper scenario (tf = 8 s, N = 40), for SCvx and for the IPOPT baseline in the
same run: the cold time (a new planner's first plan, building its problem included),
the warm time (median of ``--repeats`` further plans with the problem built), the
iterations and the cost; then ``ratio = scvx warm / ipopt warm`` and ``cost_gap =
(scvx cost - ipopt cost) / ipopt cost``. Targets (issue 3): ratio <= 0.5, |cost_gap| <=
2 %, SCvx iterations <= 15.

Robustness: SCvx on ``--robustness`` seeded random scenarios
(:func:`trav_env.scenarios.random_scenario` with seeds 0 .. N-1, TravNav-v0's
generator), once per initialisation. The final time of a scenario at distance ``d``
between start and goal is ``tf = 2 d / max_speed + 2 pi / omega_max``: twice the
straight-line time at full speed plus the time of two half-turns in place (the
headings are random). A plan counts if it is ``converged`` and every per-node margin
is at least ``-feasibility_tolerance`` (1e-6); an exception is counted, never raised.
Target: >= 95 % with the default initialisation.

``--json`` prints one JSON object instead of the tables (the progress bar goes to
stderr).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
from tqdm import tqdm

from trav_env.robot import RobotLimits
from trav_env.scenarios import PAPER, Scenario, paper_scenario, random_scenario
from trav_env.spline import BSplineSurface

#: final time of the paper scenario in the timing comparison, seconds
PAPER_FINAL_TIME = 8.0
#: initialisations compared in the robustness figure
INITS = ("straight", "astar")
#: a node margin above -this counts as satisfied (SCvx's feasibility tolerance)
MARGIN_TOLERANCE = 1e-6


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--repeats",
        type=int,
        default=5,
        metavar="R",
        help="warm plans per planner, the median is reported (default 5)",
    )
    parser.add_argument(
        "--robustness",
        type=int,
        default=100,
        metavar="N",
        help="random scenarios of the robustness figure (default 100; 0 skips it)",
    )


def robustness_final_time(scenario: Scenario, limits: RobotLimits) -> float:
    """``tf = 2 d / max_speed + 2 pi / omega_max`` in seconds for a scenario at distance ``d``."""
    distance = float(np.hypot(*(scenario.goal[:2] - scenario.start[:2])))
    return 2.0 * distance / limits.max_speed + 2.0 * math.pi / limits.omega_max


def _time_planner(
    make_planner: Callable[[], Any], scenario: Scenario, spline: BSplineSurface, repeats: int
) -> dict[str, Any]:
    """Cold and warm (median) times, iterations, cost and status of one planner."""

    def plan(planner: Any) -> Any:
        return planner.plan(
            spline,
            scenario.start,
            scenario.goal,
            final_time=PAPER_FINAL_TIME,
            traversability_map=scenario.map,
        )

    t0 = time.perf_counter()
    planner = make_planner()
    result = plan(planner)
    cold = time.perf_counter() - t0
    warm = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = plan(planner)
        warm.append(time.perf_counter() - t0)
    return {
        "cold_s": cold,
        "warm_s": statistics.median(warm),
        "iterations": result.iterations,
        "cost": result.cost,
        "status": result.status.value,
        "min_margin": min(float(m.min()) for m in result.margins.values()),
    }


def _robustness(num_scenarios: int) -> dict[str, Any]:
    """SCvx's success count per initialisation on seeded random scenarios."""
    from baselines.scvx import SCvxPlanner

    planners = {init: SCvxPlanner(init=init) for init in INITS}
    limits = planners[INITS[0]].config.limits
    outcomes: dict[str, dict[str, Any]] = {
        init: {"ok": 0, "statuses": Counter(), "errors": [], "times": []} for init in INITS
    }
    for seed in tqdm(range(num_scenarios), desc="robustness", unit="scenario", file=sys.stderr):
        scenario = random_scenario(seed)
        spline = BSplineSurface.from_map(scenario.map)
        final_time = robustness_final_time(scenario, limits)
        for init, planner in planners.items():
            record = outcomes[init]
            t0 = time.perf_counter()
            try:
                result = planner.plan(
                    spline,
                    scenario.start,
                    scenario.goal,
                    final_time=final_time,
                    traversability_map=scenario.map,
                )
            except Exception as err:  # counted, never raised: the figure is about this
                record["statuses"]["exception"] += 1
                record["errors"].append(f"seed {seed}: {type(err).__name__}: {err}")
                continue
            record["times"].append(time.perf_counter() - t0)
            record["statuses"][result.status.value] += 1
            satisfied = all(float(m.min()) >= -MARGIN_TOLERANCE for m in result.margins.values())
            record["ok"] += int(result.converged and satisfied)
    return {
        "num_scenarios": num_scenarios,
        "seeds": f"0..{num_scenarios - 1}",
        "final_time_rule": "tf = 2 d / max_speed + 2 pi / omega_max",
        "margin_tolerance": MARGIN_TOLERANCE,
        **{
            init: {
                "converged_feasible": record["ok"],
                "rate": record["ok"] / num_scenarios if num_scenarios else float("nan"),
                "statuses": dict(record["statuses"]),
                "exceptions": record["errors"],
                "median_time_s": statistics.median(record["times"]) if record["times"] else None,
            }
            for init, record in outcomes.items()
        },
    }


def _print_tables(report: dict[str, Any], repeats: int) -> None:
    print(
        f"Planner benchmark: paper scenario, tf = {PAPER_FINAL_TIME:g} s, "
        f"N = {PAPER['num_intervals']}, warm = median of {repeats} plans"
    )
    print(
        f"{'planner':<8} {'status':<15} {'cold (s)':>9} {'warm (s)':>9} {'iterations':>10} "
        f"{'cost':>12} {'min margin':>11}"
    )
    for name in ("scvx", "ipopt"):
        r = report[name]
        print(
            f"{name:<8} {r['status']:<15} {r['cold_s']:>9.3f} {r['warm_s']:>9.4f} "
            f"{r['iterations']:>10d} {r['cost']:>12.6f} {r['min_margin']:>11.2e}"
        )
    print(f"ratio scvx warm / ipopt warm: {report['ratio']:.3f}   (target <= 0.5)")
    print(
        f"cost gap (scvx - ipopt) / ipopt: {100 * report['cost_gap']:+.4f} %   (target within 2 %)"
    )
    print(f"scvx iterations: {report['scvx']['iterations']}   (target <= 15; paper: 15)")
    rob = report.get("robustness")
    if not rob:
        return
    print()
    print(
        f"SCvx robustness: {rob['num_scenarios']} random scenarios (seeds {rob['seeds']}), "
        f"{rob['final_time_rule']}"
    )
    print(f"{'init':<9} {'ok':>9} {'rate':>7} {'median (s)':>11}  statuses")
    for init in INITS:
        r = rob[init]
        median = f"{r['median_time_s']:.3f}" if r["median_time_s"] is not None else "-"
        statuses = ", ".join(f"{k} {v}" for k, v in sorted(r["statuses"].items()))
        print(
            f"{init:<9} {r['converged_feasible']:>4d}/{rob['num_scenarios']:<4d} "
            f"{100 * r['rate']:>6.1f}% {median:>11}  {statuses}"
        )
        for line in r["exceptions"][:5]:
            print(f"    {line}")
    print("(ok = converged with every node margin >= -1e-6; target >= 95 % with the default init)")


def run(args: argparse.Namespace) -> int:
    if args.repeats < 1:
        raise ValueError(f"--repeats must be >= 1, got {args.repeats}")
    if args.robustness < 0:
        raise ValueError(f"--robustness must be >= 0, got {args.robustness}")
    from baselines.ipopt import IpoptPlanner
    from baselines.scvx import SCvxConfig, SCvxPlanner

    scenario = paper_scenario()
    spline = BSplineSurface.from_map(scenario.map)
    spline.value_and_gradient(scenario.start[:2], scenario.goal[:2])  # load numba kernels
    init = SCvxConfig().init  # both planners start from SCvx's default initialisation
    scvx = _time_planner(lambda: SCvxPlanner(init=init), scenario, spline, args.repeats)
    ipopt = _time_planner(lambda: IpoptPlanner(init=init), scenario, spline, args.repeats)
    report: dict[str, Any] = {
        "scvx": scvx,
        "ipopt": ipopt,
        "ratio": scvx["warm_s"] / ipopt["warm_s"],
        "cost_gap": (scvx["cost"] - ipopt["cost"]) / abs(ipopt["cost"]),
        "scenario": {
            "name": "paper",
            "final_time": PAPER_FINAL_TIME,
            "num_intervals": PAPER["num_intervals"],
            "repeats": args.repeats,
        },
    }
    report["robustness"] = _robustness(args.robustness) if args.robustness else None
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print_tables(report, args.repeats)
    return 0
