"""Planner benchmark: SCvx against the direct IPOPT baseline, and SCvx's robustness.

On the paper scenario (tf = 8 s, N = 40), for SCvx and for the IPOPT baseline started
from each initial trajectory (straight line and A*), in the same run: the cold time (a
new planner's first plan, building its problem included), the warm time (median of
``--repeats`` further plans with the problem built, the planners' plans alternating so
that all see the same load of a shared machine), the iterations and the cost; then
``ratio = scvx warm / ipopt warm`` against the faster of the two IPOPT set-ups (with the
quartiles of the per-round ratios, a measure of the machine's noise) and ``cost_gap =
(scvx cost - ipopt cost) / ipopt cost``. Targets: ratio <= 0.5, |cost_gap| <= 2 %, SCvx
iterations <= 15. As the problem is non-convex the planners may stop at different local
optima, so IPOPT is also started from SCvx's plan (``ipopt_from_scvx``): a cost gap near 0
there says SCvx's plan is a local optimum of the NLP and the first gap is a matter of
basins.

Robustness: :func:`robustness` for each initialisation ("straight",
"astar") on ``--robustness`` seeded random scenarios of TravNav-v1's generator
(:func:`trav_env.scenarios.random_scenario` of ``numpy.random.default_rng([0, i])``),
with that function's per-scenario final time ``tf = max(8 s, 1.5 x
travel_time_estimate)`` (the grid A* path driven at its speed limits plus the turns on
the spot at both ends): random headings and detours make a fixed ``tf`` infeasible for
some scenarios. A plan counts if it is ``converged`` and every per-node margin is at
least -1e-6; an exception is counted, never raised. Target: >= 95 % with the default
initialisation.

``--json`` prints one JSON object instead of the tables (the progress bar goes to
stderr). Limits: ``--repeats`` 1 to 1000, ``--robustness`` 0 to 1000.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from tqdm import tqdm

from trav_env.baselines.astar import astar_path
from trav_env.baselines.ipopt import IpoptPlanner
from trav_env.baselines.scvx import SCvxConfig, SCvxPlanner
from trav_env.baselines.scvx.planner import Init
from trav_env.dynamics import wrap_angle
from trav_env.maps import TraversabilityMap
from trav_env.paper import PAPER
from trav_env.robot import RobotLimits
from trav_env.scenarios import Scenario, paper_scenario, random_scenario
from trav_env.spline import BSplineSurface
from trav_env.training.cli import check_int

#: final time of the paper scenario in the timing comparison, seconds
PAPER_FINAL_TIME = 8.0
#: initialisations compared in the robustness figure
INITS = ("straight", "astar")
#: a node margin above -this counts as satisfied (SCvx's feasibility tolerance)
NODE_TOLERANCE = 1e-6
#: largest ``--repeats`` (about a second per pair of warm plans)
MAX_REPEATS = 1000
#: largest ``--robustness`` (two plans per scenario, one per initialisation)
MAX_ROBUSTNESS = 1000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--repeats",
        type=int,
        default=15,
        metavar="R",
        help="warm plans per planner, alternating, the median is reported, 1 to "
        f"{MAX_REPEATS} (default 15)",
    )
    parser.add_argument(
        "--robustness",
        type=int,
        default=100,
        metavar="N",
        help=f"random scenarios of the robustness figure, up to {MAX_ROBUSTNESS} "
        "(default 100; 0 skips it)",
    )


def _plan(planner: Any, scenario: Scenario, spline: BSplineSurface, **kwargs: Any) -> Any:
    return planner.plan(
        spline,
        scenario.start,
        scenario.goal,
        final_time=PAPER_FINAL_TIME,
        traversability_map=scenario.map,
        **kwargs,
    )


def _summary(result: Any) -> dict[str, Any]:
    return {
        "iterations": result.iterations,
        "cost": result.cost,
        "status": result.status.value,
        "min_margin": min(float(m.min()) for m in result.margins.values()),
    }


def _time_planners(
    makers: dict[str, Callable[[], Any]], scenario: Scenario, spline: BSplineSurface, repeats: int
) -> tuple[dict[str, dict[str, Any]], dict[str, Any], dict[str, list[float]]]:
    """Each planner's cold time (a new planner's first plan), then ``repeats`` rounds of one
    warm plan of each in turn: per planner the cold and median warm times, iterations,
    cost and status; its last plan; and its warm time of every round."""
    planners: dict[str, Any] = {}
    plans: dict[str, Any] = {}
    cold: dict[str, float] = {}
    for name, make in makers.items():
        t0 = time.perf_counter()
        planners[name] = make()
        plans[name] = _plan(planners[name], scenario, spline)
        cold[name] = time.perf_counter() - t0
    warm: dict[str, list[float]] = {name: [] for name in makers}
    for _ in range(repeats):
        for name, planner in planners.items():
            t0 = time.perf_counter()
            plans[name] = _plan(planner, scenario, spline)
            warm[name].append(time.perf_counter() - t0)
    report = {
        name: {
            "cold_s": cold[name],
            "warm_s": statistics.median(warm[name]),
            **_summary(plans[name]),
        }
        for name in makers
    }
    return report, plans, warm


def travel_time_estimate(
    traversability_map: TraversabilityMap,
    spline: BSplineSurface,
    start: ArrayLike,
    goal: ArrayLike,
    limits: RobotLimits,
    epsilon: float,
) -> float:
    """Seconds to drive the grid A* path at its speed limits (14), plus the turns on the spot
    at both ends at ``omega_max``: a rough lower bound on a feasible ``tf``."""
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)
    path = astar_path(traversability_map, start[:2], goal[:2], limits.tau1 - epsilon)
    steps = np.diff(path, axis=0)
    lengths = np.hypot(steps[:, 0], steps[:, 1])
    middle = 0.5 * (path[1:] + path[:-1])
    speed = limits.speed_limit(spline.value(middle[:, 0], middle[:, 1]) + epsilon)
    tangent = np.arctan2(steps[:, 1], steps[:, 0])

    turning = abs(wrap_angle(float(tangent[0] - start[2]))) + abs(
        wrap_angle(float(goal[2] - tangent[-1]))
    )
    return float(np.sum(lengths / speed) + turning / limits.omega_max)


def robustness(
    num_scenarios: int = 100,
    init: Init | None = None,
    seed: int = 0,
    *,
    final_time: float | None = None,
    fit: str = "paper",
    node_tolerance: float = 1e-6,
    planner: SCvxPlanner | None = None,
) -> dict[str, Any]:
    """Plan on ``num_scenarios`` seeded random scenarios and count the successes.

    Scenario ``i`` is :func:`trav_env.scenarios.random_scenario` of
    ``numpy.random.default_rng([seed, i])``. A success is a ``converged`` plan whose every
    per-node margin is at least ``-node_tolerance``. Exceptions are caught and counted
    (there should be none). ``final_time`` is ``tf`` in seconds for every scenario, or
    None for ``max(8, 1.5 * travel_time_estimate)`` per scenario: random start and goal
    headings and detours around the NTA make a fixed ``tf = 8`` s infeasible for some.

    Returns:
        ``{"init", "num_scenarios", "successes", "success_rate", "statuses" (status ->
        count), "exceptions" (list of messages), "median_iterations", "median_time_s",
        "enters_nta" (successes whose dense true-terrain check enters the NTA),
        "final_time_s", "median_final_time_s"}``.
    """
    if isinstance(num_scenarios, bool) or not isinstance(num_scenarios, int) or num_scenarios < 1:
        raise ValueError(f"num_scenarios must be a positive integer, got {num_scenarios!r}")
    planner = planner if planner is not None else SCvxPlanner()
    init = planner.config.init if init is None else init
    if init != planner.config.init:
        planner = type(planner)(planner.config, init=init)
    statuses: Counter[str] = Counter()
    exceptions: list[str] = []
    iterations: list[int] = []
    times: list[float] = []
    final_times: list[float] = []
    successes = 0
    enters = 0
    for i in range(num_scenarios):
        scenario = random_scenario(np.random.default_rng([seed, i]))
        spline = BSplineSurface.from_map(scenario.map, fit=fit)
        try:
            tf = final_time
            if tf is None:
                estimate = travel_time_estimate(
                    scenario.map,
                    spline,
                    scenario.start,
                    scenario.goal,
                    planner.config.limits,
                    planner.config.epsilon,
                )
                tf = max(8.0, 1.5 * estimate)
            final_times.append(tf)
            result = planner.plan(
                spline,
                scenario.start,
                scenario.goal,
                final_time=tf,
                traversability_map=scenario.map,
            )
        except Exception as err:  # counted, not hidden: the figure reports every one
            exceptions.append(f"{scenario.name}: {type(err).__name__}: {err}")
            continue
        statuses[result.status.value] += 1
        iterations.append(result.iterations)
        times.append(result.solve_time_s)
        ok = result.converged and all(
            float(np.min(m)) >= -node_tolerance for m in result.margins.values()
        )
        if ok:
            successes += 1
            enters += result.verify(scenario.terrain, planner.config.limits).enters_nta
    return {
        "init": init,
        "num_scenarios": num_scenarios,
        "successes": successes,
        "success_rate": successes / num_scenarios,
        "statuses": dict(statuses),
        "exceptions": exceptions,
        "median_iterations": float(np.median(iterations)) if iterations else float("nan"),
        "median_time_s": float(np.median(times)) if times else float("nan"),
        "enters_nta": enters,
        "final_time_s": final_time,
        "median_final_time_s": float(np.median(final_times)) if final_times else float("nan"),
    }


def _robustness(num_scenarios: int) -> dict[str, Any]:
    """:func:`robustness` for each initialisation, with a progress bar."""

    class ProgressPlanner(SCvxPlanner):
        """An :class:`SCvxPlanner` that ticks the progress bar after each plan."""

        def plan(self, *args: Any, **kwargs: Any) -> Any:
            try:
                return super().plan(*args, **kwargs)
            finally:
                bar.update()

    report: dict[str, Any] = {
        "num_scenarios": num_scenarios,
        "scenarios": f"random_scenario(default_rng([0, i])), i = 0..{num_scenarios - 1}",
        "final_time": "max(8 s, 1.5 x travel_time_estimate) per scenario",
        "node_tolerance": NODE_TOLERANCE,
    }
    with tqdm(
        total=num_scenarios * len(INITS), desc="robustness", unit="plan", file=sys.stderr
    ) as bar:
        for init in INITS:
            report[init] = robustness(
                num_scenarios,
                init,
                final_time=None,
                node_tolerance=NODE_TOLERANCE,
                planner=ProgressPlanner(init=init),
            )
    return report


def _print_tables(report: dict[str, Any], repeats: int) -> None:
    print(
        f"Planner benchmark: paper scenario, tf = {PAPER_FINAL_TIME:g} s, "
        f"N = {PAPER.num_intervals}, warm = median of {repeats} plans each, alternating"
    )
    print(
        f"{'planner':<15} {'status':<15} {'cold (s)':>9} {'warm (s)':>9} {'iterations':>10} "
        f"{'cost':>12} {'min margin':>11}"
    )
    for name in ("scvx", *(f"ipopt_{i}" for i in INITS)):
        r = report[name]
        print(
            f"{name:<15} {r['status']:<15} {r['cold_s']:>9.3f} {r['warm_s']:>9.4f} "
            f"{r['iterations']:>10d} {r['cost']:>12.6f} {r['min_margin']:>11.2e}"
        )
    q1, _, q3 = report["ratio_quartiles"]
    print(
        f"ratio scvx warm / ipopt warm (the faster IPOPT, from {report['ipopt']['init']}): "
        f"{report['ratio']:.3f}   (target <= 0.5; per-round "
        f"ratios, quartiles: {q1:.3f} to {q3:.3f})"
    )
    print(
        f"cost gap (scvx - ipopt) / ipopt: {100 * report['cost_gap']:+.4f} %   (target within 2 %)"
    )
    print(f"scvx iterations: {report['scvx']['iterations']}   (target <= 15; paper: 15)")
    polished = report["ipopt_from_scvx"]
    print(
        f"ipopt started from the scvx plan: {polished['status']} in {polished['iterations']} "
        f"iterations, cost {polished['cost']:.6f} (scvx {100 * polished['cost_gap']:+.4f} %: "
        "near 0 when scvx stopped at a local optimum of the NLP)"
    )
    rob = report["robustness"]
    if not rob:
        return
    print()
    print(
        f"SCvx robustness: {rob['num_scenarios']} random scenarios "
        f"({rob['scenarios']}), tf = {rob['final_time']}"
    )
    print(
        f"{'init':<9} {'ok':>9} {'rate':>7} {'median it':>10} {'median (s)':>11} "
        f"{'median tf':>10} {'enters NTA':>10}  statuses"
    )
    for init in INITS:
        r = rob[init]
        statuses = ", ".join(f"{k} {v}" for k, v in sorted(r["statuses"].items()))
        if r["exceptions"]:
            statuses += f", exceptions {len(r['exceptions'])}"
        print(
            f"{init:<9} {r['successes']:>4d}/{rob['num_scenarios']:<4d} "
            f"{100 * r['success_rate']:>6.1f}% {r['median_iterations']:>10.1f} "
            f"{r['median_time_s']:>11.3f} {r['median_final_time_s']:>10.2f} "
            f"{r['enters_nta']:>10d}  {statuses}"
        )
        for line in r["exceptions"][:5]:
            print(f"    {line}")
    print(
        f"(ok = converged with every node margin >= -{rob['node_tolerance']:g}; enters NTA = ok "
        "plans whose dense check on the true terrain enters T > tau1; target >= 95 % with "
        "the default init)"
    )


def run(args: argparse.Namespace) -> int:
    check_int(args.repeats, "--repeats", 1, MAX_REPEATS, "MAX_REPEATS")
    check_int(args.robustness, "--robustness", 0, MAX_ROBUSTNESS, "MAX_ROBUSTNESS")
    scenario = paper_scenario()
    spline = BSplineSurface.from_map(scenario.map)
    spline.value_and_gradient(scenario.start[:2], scenario.goal[:2])  # load numba kernels
    init = SCvxConfig().init
    # IPOPT from both initial trajectories; the ratio is against the faster of the two
    timed, plans, warm = _time_planners(
        {
            "scvx": lambda: SCvxPlanner(init=init),
            **{f"ipopt_{i}": (lambda i=i: IpoptPlanner(init=i)) for i in INITS},
        },
        scenario,
        spline,
        args.repeats,
    )
    scvx, scvx_plan = timed["scvx"], plans["scvx"]
    fastest = min((f"ipopt_{i}" for i in INITS), key=lambda name: timed[name]["warm_s"])
    ipopt = timed[fastest]
    ratios = [a / b for a, b in zip(warm["scvx"], warm[fastest], strict=True)]
    # IPOPT started from SCvx's plan: is SCvx's plan a local optimum of the NLP?
    polished = _summary(
        _plan(IpoptPlanner(init=init), scenario, spline, initial=(scvx_plan.X, scvx_plan.U))
    )
    report: dict[str, Any] = {
        "scvx": scvx,
        "ipopt": {**ipopt, "init": fastest.removeprefix("ipopt_")},
        **{f"ipopt_{i}": timed[f"ipopt_{i}"] for i in INITS},
        "ratio": scvx["warm_s"] / ipopt["warm_s"],
        "ratio_quartiles": (
            statistics.quantiles(ratios, n=4, method="inclusive") if len(ratios) > 1 else ratios * 3
        ),
        "cost_gap": (scvx["cost"] - ipopt["cost"]) / abs(ipopt["cost"]),
        "ipopt_from_scvx": {
            **polished,
            "cost_gap": (scvx["cost"] - polished["cost"]) / abs(polished["cost"]),
        },
        "scenario": {
            "name": "paper",
            "final_time": PAPER_FINAL_TIME,
            "num_intervals": PAPER.num_intervals,
            "repeats": args.repeats,
        },
    }
    report["robustness"] = _robustness(args.robustness) if args.robustness else None
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print_tables(report, args.repeats)
    return 0
