"""Planner benchmark: SCvx against the direct IPOPT baseline, and SCvx's robustness.

**IPOPT set-ups.** The same NLP (:class:`~trav_env.baselines.ipopt.IpoptPlanner`) in
:data:`IPOPT_SETUPS`:

- ``ipopt_straight``, ``ipopt_astar``: each interval integrated with 10 RK4 steps (SCvx's
  discretisation, plans exact to about 1e-8 m), from a straight line or from A*;
- ``ipopt_rk4``: one RK4 step per interval on the first-order-hold controls, from a
  straight line: a coarser NLP (its plans meet the exact flow to about 1e-4 m on the
  paper scenario, its cost 0.002 % from the 10-step one) at about half the time;
- ``ipopt_rk4_jit``, ``ipopt_rk4_jit_astar``: the same with the NLP's functions compiled
  to C (CasADi's JIT, ``gcc -O3``; the build takes 10-30 s more, excluded from the warm
  time), from a straight line and from A*: the fastest set-ups found, the first on the
  paper scenario, the second on random ones (fewer iterations from A* there: a median
  of 33.5 against 44 on 20 scenarios). Checked against ``ipopt_rk4`` on the paper
  scenario, alternated in one process (the same cost to 0.001 % unless said): the A*
  start, 31 iterations against 29, 11 % slower; ``mu_strategy adaptive``, 38 iterations,
  1.4-1.9x slower (from A*: cost 192.73, another local optimum);
  ``hessian_approximation limited-memory``, 40 iterations, 1.9x slower; ``tol`` 1e-6 or
  1e-4 instead of 1e-8, 28 and 27 iterations, within noise; no NLP scaling or no MUMPS
  scaling, within noise; ``fixed_variable_treatment relax_bounds``, 38 iterations; the
  JIT, 10-25 % faster (``-O3`` 12 % less CPU time than ``-O1``). Kept in all set-ups:
  MUMPS (the only linear solver of CasADi's IPOPT), ``print_level 0``, ``sb yes``, no
  multipliers of the parameters, the dynamics in SX with exact derivatives (the map's
  parametric B-spline exists only in MX, so ``expand`` cannot make the whole NLP SX).
  The JIT set-ups are skipped, and said so, without ``gcc`` on the PATH.

**Timing.** A planner's cold time is its first plan (building its problem included).
Then ``--repeats`` rounds on the paper scenario (tf = 8 s, N = 40): in round ``r`` one
SCvx plan, then one plan of each IPOPT set-up, so that all see the same load of a shared
machine; a planner's warm time is the median of its rounds, and ``ratio = scvx warm /
ipopt warm`` is the median of the per-round ratios (with their quartiles, a measure of
the machine's noise; ``cpu_ratio`` the same of process CPU times; ``rounds_s`` and
``rounds_cpu_s`` the times of every round). The reference
(``ipopt``) is the fastest set-up: the one with the largest ratio. ``cost_gap = (scvx
cost - ipopt cost) / ipopt cost``. Targets: ratio <= 0.5, |cost_gap| <= 2 %, SCvx
iterations <= 15. As the problem is non-convex the planners may stop at different local
optima, so IPOPT is also started from SCvx's plan (``ipopt_from_scvx``): a cost gap near 0
there says SCvx's plan is a local optimum of the NLP and the first gap is a matter of
basins.

**Random scenarios** (``--scenarios``, default 20): scenario ``i`` is
:func:`trav_env.scenarios.random_scenario` of ``numpy.random.default_rng([0, i])``, with
the robustness figure's final time (:func:`scenario_final_time`). Per scenario,
``--scenario-repeats`` alternating rounds of every planner (already built, so warm); per
scenario and set-up the median of the per-round ratios; per set-up, over the scenarios
where SCvx and that set-up both succeed (converged, every node margin >= -1e-6), the
median and quartiles of those ratios and the median cost gap; and each planner's number
of successes. The reference is again the set-up with the largest median ratio. Target:
ratio <= 0.5.

**Robustness**: :func:`robustness` for each initialisation ("straight",
"astar") on ``--robustness`` seeded random scenarios of TravNav-v1's generator
(:func:`trav_env.scenarios.random_scenario` of ``numpy.random.default_rng([0, i])``),
with :func:`scenario_final_time` per scenario: random headings and detours make a fixed
``tf`` infeasible for some scenarios. A plan counts if it succeeds as above; an exception
is counted, never raised. Target: >= 95 % with the default initialisation.

``--json`` prints one JSON object instead of the tables (progress bars go to stderr).
Limits: ``--repeats`` and ``--scenario-repeats`` 1 to 1000, ``--scenarios`` and
``--robustness`` 0 to 1000 (0 skips the part).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import time
from collections import Counter
from collections.abc import Sequence
from typing import Any, cast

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
from trav_env.plans import PlanResult
from trav_env.robot import RobotLimits
from trav_env.scenarios import Scenario, paper_scenario, random_scenario
from trav_env.spline import BSplineSurface
from trav_env.training.cli import check_int

#: final time of the paper scenario in the timing comparison, seconds
PAPER_FINAL_TIME = 8.0
#: initialisations compared in the robustness figure
INITS = ("straight", "astar")
#: the IPOPT set-ups timed against SCvx: name -> :class:`IpoptPlanner` settings
IPOPT_SETUPS: dict[str, dict[str, Any]] = {
    "ipopt_straight": {"init": "straight"},
    "ipopt_astar": {"init": "astar"},
    "ipopt_rk4": {"init": "straight", "substeps": 1},
    "ipopt_rk4_jit": {"init": "straight", "substeps": 1, "jit": True},
    "ipopt_rk4_jit_astar": {"init": "astar", "substeps": 1, "jit": True},
}
#: the :class:`IpoptConfig` fields that tell the set-ups apart, reported with each
SETUP_FIELDS = ("init", "substeps", "jit", "hessian_approximation", "mu_strategy", "tolerance")
#: a node margin above -this counts as satisfied (SCvx's feasibility tolerance)
NODE_TOLERANCE = 1e-6
#: largest ``--repeats`` and ``--scenario-repeats`` (about a second a round)
MAX_REPEATS = 1000
#: largest ``--robustness`` (two plans per scenario, one per initialisation)
MAX_ROBUSTNESS = 1000
#: largest ``--scenarios`` (a round of every planner per scenario and repeat)
MAX_SCENARIOS = 1000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--repeats",
        type=int,
        default=15,
        metavar="R",
        help="alternating rounds of warm plans on the paper scenario, the medians are "
        f"reported, 1 to {MAX_REPEATS} (default 15)",
    )
    parser.add_argument(
        "--scenarios",
        type=int,
        default=20,
        metavar="N",
        help=f"random scenarios of the SCvx-IPOPT comparison, up to {MAX_SCENARIOS} "
        "(default 20; 0 skips it)",
    )
    parser.add_argument(
        "--scenario-repeats",
        type=int,
        default=5,
        metavar="K",
        help=f"alternating rounds per random scenario, 1 to {MAX_REPEATS} (default 5)",
    )
    parser.add_argument(
        "--robustness",
        type=int,
        default=100,
        metavar="N",
        help=f"random scenarios of the robustness figure, up to {MAX_ROBUSTNESS} "
        "(default 100; 0 skips it)",
    )


def _plan(
    planner: Any,
    scenario: Scenario,
    spline: BSplineSurface,
    final_time: float = PAPER_FINAL_TIME,
    **kwargs: Any,
) -> PlanResult:
    return planner.plan(
        spline,
        scenario.start,
        scenario.goal,
        final_time=final_time,
        traversability_map=scenario.map,
        **kwargs,
    )


def _succeeded(result: PlanResult, node_tolerance: float = NODE_TOLERANCE) -> bool:
    """A ``converged`` plan whose every per-node margin is at least ``-node_tolerance``."""
    return result.converged and all(
        float(np.min(m)) >= -node_tolerance for m in result.margins.values()
    )


def _summary(result: PlanResult) -> dict[str, Any]:
    return {
        "iterations": result.iterations,
        "cost": result.cost,
        "status": result.status.value,
        "min_margin": min(float(m.min()) for m in result.margins.values()),
    }


def _quartiles(values: Sequence[float]) -> list[float]:
    """``[q1, median, q3]`` (inclusive method; one value is its own quartiles)."""
    if len(values) == 1:
        return [float(values[0])] * 3
    return [float(q) for q in statistics.quantiles(values, n=4, method="inclusive")]


def _median(values: Sequence[float]) -> float:
    """The median; NaN of no values."""
    return float(statistics.median(values)) if values else float("nan")


def _alternate(
    planners: dict[str, Any],
    scenario: Scenario,
    spline: BSplineSurface,
    final_time: float,
    rounds: int,
    catch: bool = False,
) -> tuple[dict[str, list[float]], dict[str, list[float]], dict[str, PlanResult | str]]:
    """``rounds`` rounds of one plan of each planner in turn: per planner its wall times and
    process CPU times, seconds, and its last plan. With ``catch``, a plan that raises ends
    that planner's rounds and its "plan" is the exception's message."""
    wall: dict[str, list[float]] = {name: [] for name in planners}
    cpu: dict[str, list[float]] = {name: [] for name in planners}
    last: dict[str, PlanResult | str] = {}
    for _ in range(rounds):
        for name, planner in planners.items():
            if isinstance(last.get(name), str):
                continue
            w0, c0 = time.perf_counter(), time.process_time()
            try:
                last[name] = _plan(planner, scenario, spline, final_time)
            except Exception as err:  # counted in the report, never hidden
                if not catch:
                    raise
                last[name] = f"{type(err).__name__}: {err}"
                wall[name], cpu[name] = [], []
                continue
            cpu[name].append(time.process_time() - c0)
            wall[name].append(time.perf_counter() - w0)
    return wall, cpu, last


def _ratios(numerator: list[float], denominator: list[float]) -> list[float]:
    return [a / b for a, b in zip(numerator, denominator, strict=True)]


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


def scenario_final_time(
    scenario: Scenario, spline: BSplineSurface, limits: RobotLimits, epsilon: float
) -> float:
    """``tf = max(8 s, 1.5 x travel_time_estimate)``, seconds: the final time of a random
    scenario in this benchmark."""
    estimate = travel_time_estimate(
        scenario.map, spline, scenario.start, scenario.goal, limits, epsilon
    )
    return max(8.0, 1.5 * estimate)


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
    None for :func:`scenario_final_time` per scenario: random start and goal headings and
    detours around the NTA make a fixed ``tf = 8`` s infeasible for some.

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
                tf = scenario_final_time(
                    scenario, spline, planner.config.limits, planner.config.epsilon
                )
            final_times.append(tf)
            result = _plan(planner, scenario, spline, tf)
        except Exception as err:  # counted, not hidden: the figure reports every one
            exceptions.append(f"{scenario.name}: {type(err).__name__}: {err}")
            continue
        statuses[result.status.value] += 1
        iterations.append(result.iterations)
        times.append(result.solve_time_s)
        if _succeeded(result, node_tolerance):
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


def _settings(planner: IpoptPlanner) -> dict[str, Any]:
    return {name: getattr(planner.config, name) for name in SETUP_FIELDS}


def _setups() -> tuple[dict[str, dict[str, Any]], list[str]]:
    """The IPOPT set-ups this machine can run, and a note per skipped one."""
    if shutil.which("gcc") is not None:
        return dict(IPOPT_SETUPS), []
    setups = {k: v for k, v in IPOPT_SETUPS.items() if not v.get("jit")}
    return setups, [f"{k}: gcc is not on the PATH" for k in IPOPT_SETUPS if k not in setups]


def _paper_comparison(
    planners: dict[str, Any],
    cold: dict[str, float],
    scenario: Scenario,
    spline: BSplineSurface,
    repeats: int,
) -> dict[str, Any]:
    """The alternated rounds on the paper scenario: per planner its cold and warm times,
    plan summary and (IPOPT) ratio; the reference set-up, ratio, cost gaps."""
    wall, cpu, last = _alternate(planners, scenario, spline, PAPER_FINAL_TIME, repeats)
    entries: dict[str, dict[str, Any]] = {}
    for name in planners:
        plan = cast(PlanResult, last[name])  # no exception is caught here
        entries[name] = {
            "cold_s": cold[name],
            "warm_s": statistics.median(wall[name]),
            "warm_cpu_s": statistics.median(cpu[name]),
            "rounds_s": wall[name],
            "rounds_cpu_s": cpu[name],
            **_summary(plan),
        }
        if name != "scvx":
            ratios = _ratios(wall["scvx"], wall[name])
            cpu_ratios = _ratios(cpu["scvx"], cpu[name])
            entries[name] |= {
                **_settings(planners[name]),
                "ratio": statistics.median(ratios),
                "ratio_quartiles": _quartiles(ratios),
                "cpu_ratio": statistics.median(cpu_ratios),
                "cpu_ratio_quartiles": _quartiles(cpu_ratios),
            }
    ipopt_names = [name for name in planners if name != "scvx"]
    fastest = max(ipopt_names, key=lambda name: entries[name]["ratio"])
    scvx, ipopt = entries["scvx"], entries[fastest]
    scvx_plan = cast(PlanResult, last["scvx"])
    # IPOPT started from SCvx's plan: is SCvx's plan a local optimum of the NLP?
    polished = _summary(
        _plan(planners["ipopt_straight"], scenario, spline, initial=(scvx_plan.X, scvx_plan.U))
    )
    return {
        **entries,
        "ipopt": {**ipopt, "setup": fastest},
        "ratio": ipopt["ratio"],
        "ratio_quartiles": ipopt["ratio_quartiles"],
        "cpu_ratio": ipopt["cpu_ratio"],
        "cpu_ratio_quartiles": ipopt["cpu_ratio_quartiles"],
        "cost_gap": (scvx["cost"] - ipopt["cost"]) / abs(ipopt["cost"]),
        "ipopt_from_scvx": {
            **polished,
            "cost_gap": (scvx["cost"] - polished["cost"]) / abs(polished["cost"]),
        },
    }


def _random_comparison(planners: dict[str, Any], num_scenarios: int, repeats: int) -> dict:
    """The alternated rounds on ``num_scenarios`` random scenarios (see the module)."""
    config = planners["scvx"].config
    scenarios: list[dict[str, Any]] = []
    with tqdm(
        total=num_scenarios, desc="random scenarios", unit="scenario", file=sys.stderr
    ) as bar:
        for i in range(num_scenarios):
            scenario = random_scenario(np.random.default_rng([0, i]))
            spline = BSplineSurface.from_map(scenario.map)
            tf = scenario_final_time(scenario, spline, config.limits, config.epsilon)
            wall, cpu, last = _alternate(planners, scenario, spline, tf, repeats, catch=True)
            plans: dict[str, dict[str, Any]] = {}
            for name, plan in last.items():
                if isinstance(plan, str):
                    plans[name] = {"succeeded": False, "exception": plan}
                    continue
                plans[name] = {
                    "succeeded": _succeeded(plan),
                    "warm_s": statistics.median(wall[name]),
                    "rounds_s": wall[name],
                    **_summary(plan),
                }
            for name, plan in plans.items():
                if name != "scvx" and plan["succeeded"] and plans["scvx"]["succeeded"]:
                    plan["ratio"] = statistics.median(_ratios(wall["scvx"], wall[name]))
                    plan["cpu_ratio"] = statistics.median(_ratios(cpu["scvx"], cpu[name]))
            scenarios.append({"name": scenario.name, "final_time": tf, "plans": plans})
            bar.update()
    successes = {name: sum(s["plans"][name]["succeeded"] for s in scenarios) for name in planners}
    setups: dict[str, dict[str, Any]] = {}
    for name in planners:
        if name == "scvx":
            continue
        both = [
            s["plans"]
            for s in scenarios
            if s["plans"]["scvx"]["succeeded"] and s["plans"][name]["succeeded"]
        ]
        ratios = [p[name]["ratio"] for p in both]
        gaps = [(p["scvx"]["cost"] - p[name]["cost"]) / abs(p[name]["cost"]) for p in both]
        setups[name] = {
            "compared": len(both),
            "ratio": _median(ratios),
            "ratio_quartiles": _quartiles(ratios) if ratios else [float("nan")] * 3,
            "cpu_ratio": _median([p[name]["cpu_ratio"] for p in both]),
            "median_cost_gap": _median(gaps),
            "median_warm_s": _median([p[name]["warm_s"] for p in both]),
            "median_iterations": _median([p[name]["iterations"] for p in both]),
        }
    compared = [name for name in setups if setups[name]["compared"]]
    fastest = max(compared, key=lambda name: setups[name]["ratio"]) if compared else None
    scvx_ok = [s["plans"]["scvx"] for s in scenarios if s["plans"]["scvx"]["succeeded"]]
    reference = setups[fastest] if fastest else {}
    return {
        "num_scenarios": num_scenarios,
        "repeats": repeats,
        "scenarios": f"random_scenario(default_rng([0, i])), i = 0..{num_scenarios - 1}",
        "final_time": "max(8 s, 1.5 x travel_time_estimate) per scenario",
        "successes": successes,
        "scvx": {
            "median_warm_s": _median([p["warm_s"] for p in scvx_ok]),
            "median_iterations": _median([p["iterations"] for p in scvx_ok]),
        },
        "setups": setups,
        "ipopt": fastest,
        "ratio": reference.get("ratio", float("nan")),
        "ratio_quartiles": reference.get("ratio_quartiles", [float("nan")] * 3),
        "cpu_ratio": reference.get("cpu_ratio", float("nan")),
        "compared": reference.get("compared", 0),
        "per_scenario": scenarios,
    }


def _print_tables(report: dict[str, Any]) -> None:
    names = ["scvx", *report["setups"]]
    repeats = report["scenario"]["repeats"]
    print(
        f"Planner benchmark: paper scenario, tf = {PAPER_FINAL_TIME:g} s, "
        f"N = {PAPER.num_intervals}, {repeats} alternating rounds (warm = median)"
    )
    print(
        f"{'planner':<20} {'status':<10} {'cold (s)':>8} {'warm (s)':>8} {'it':>4} "
        f"{'cost':>11} {'min margin':>10}  ratio scvx/this (quartiles)   cpu ratio"
    )
    for name in names:
        r = report[name]
        ratio = (
            f"{r['ratio']:.3f} ({r['ratio_quartiles'][0]:.3f}-{r['ratio_quartiles'][2]:.3f})"
            f"      {r['cpu_ratio']:.3f}"
            if name != "scvx"
            else ""
        )
        print(
            f"{name:<20} {r['status']:<10} {r['cold_s']:>8.3f} {r['warm_s']:>8.4f} "
            f"{r['iterations']:>4d} {r['cost']:>11.4f} {r['min_margin']:>10.2e}  {ratio}"
        )
    for note in report["skipped"]:
        print(f"skipped {note}")
    q1, _, q3 = report["ratio_quartiles"]
    print(
        f"ratio scvx warm / fastest ipopt warm ({report['ipopt']['setup']}): "
        f"{report['ratio']:.3f}   (target <= 0.5; per-round quartiles {q1:.3f} to {q3:.3f}; "
        f"cpu {report['cpu_ratio']:.3f})"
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
    rnd = report["random"]
    if rnd:
        print()
        print(
            f"Random scenarios: {rnd['num_scenarios']} ({rnd['scenarios']}), tf = "
            f"{rnd['final_time']}, {rnd['repeats']} alternating rounds each"
        )
        print(
            f"scvx: succeeded on {rnd['successes']['scvx']}/{rnd['num_scenarios']}, "
            f"median warm {rnd['scvx']['median_warm_s']:.4f} s, median iterations "
            f"{rnd['scvx']['median_iterations']:g}"
        )
        print(
            f"{'set-up':<20} {'ok':>7} {'both':>5} {'median ratio (quartiles)':>26} "
            f"{'cpu ratio':>9} {'warm (s)':>9} {'it':>5} {'cost gap':>9}"
        )
        for name, r in rnd["setups"].items():
            q1, _, q3 = r["ratio_quartiles"]
            print(
                f"{name:<20} {rnd['successes'][name]:>3d}/{rnd['num_scenarios']:<3d} "
                f"{r['compared']:>5d} {r['ratio']:>9.3f} ({q1:.3f}-{q3:.3f})      "
                f"{r['cpu_ratio']:>9.3f} {r['median_warm_s']:>9.4f} {r['median_iterations']:>5g} "
                f"{100 * r['median_cost_gap']:>+8.3f}%"
            )
        print(
            f"ratio scvx warm / fastest ipopt warm ({rnd['ipopt']}), median over the "
            f"{rnd['compared']} scenarios both succeed on: {rnd['ratio']:.3f}   (target <= 0.5; "
            f"cpu {rnd['cpu_ratio']:.3f})"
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
    check_int(args.scenarios, "--scenarios", 0, MAX_SCENARIOS, "MAX_SCENARIOS")
    check_int(args.scenario_repeats, "--scenario-repeats", 1, MAX_REPEATS, "MAX_REPEATS")
    check_int(args.robustness, "--robustness", 0, MAX_ROBUSTNESS, "MAX_ROBUSTNESS")
    scenario = paper_scenario()
    spline = BSplineSurface.from_map(scenario.map)
    spline.value_and_gradient(scenario.start[:2], scenario.goal[:2])  # load numba kernels
    setups, skipped = _setups()
    makers = {
        "scvx": lambda: SCvxPlanner(init=SCvxConfig().init),
        **{name: (lambda s=settings: IpoptPlanner(**s)) for name, settings in setups.items()},
    }
    # cold: a new planner's first plan, its problem built
    planners: dict[str, Any] = {}
    cold: dict[str, float] = {}
    for name, make in makers.items():
        t0 = time.perf_counter()
        planners[name] = make()
        _plan(planners[name], scenario, spline)
        cold[name] = time.perf_counter() - t0
    report: dict[str, Any] = {
        **_paper_comparison(planners, cold, scenario, spline, args.repeats),
        "setups": {name: _settings(planners[name]) for name in setups},
        "skipped": skipped,
        "scenario": {
            "name": "paper",
            "final_time": PAPER_FINAL_TIME,
            "num_intervals": PAPER.num_intervals,
            "repeats": args.repeats,
        },
    }
    report["random"] = (
        _random_comparison(planners, args.scenarios, args.scenario_repeats)
        if args.scenarios
        else None
    )
    report["robustness"] = _robustness(args.robustness) if args.robustness else None
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print_tables(report)
    return 0
