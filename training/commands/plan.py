"""Plan with SCvx on the paper's scenario or a random one: table, Figs. 2-5, JSON.

Examples::

    trav-env plan --scenario paper --tf 8 9 10 11 --plot figures/ --json plans.json
    trav-env plan --seed 3 --tf 8 --init straight --solver ECOS
    trav-env plan --suite train --episodes 1000 --workers 2

With ``--suite``, the references of ``TravTrack-v1``'s episodes ``0 .. episodes-1`` of that
suite (``reset(seed=i)``, at each ``--tf``, default the env's 8 s) are planned ahead, in
parallel, into the plan store ``--out``; a ``TravTrack-v1`` made with ``plan_cache_dir=OUT``
(and ``episode_pool=N`` to draw its training episodes among them) then resets from the
store without planning. A plan is keyed on everything that can change it, so the env
reads the store only with the settings it was planned with: ``final_time`` (``--tf``),
``num_intervals`` (``--num-intervals``), ``fit`` (``--fit``), ``reference_time_budget``
(``--time-budget``, default the env's 2 s) and the planner's settings (``--init``,
``--solver``, ``--smoothing``); the defaults are the env's own. Episodes already in the
store are not planned again.

The table has, per final time: status, iterations, wall time, the paper's cost, the
largest spline value T~ at the nodes, and the largest true T along the continuous
path (the plan's controls integrated densely on the true terrain).

Every argument and both output paths are checked before any planning: ``--tf`` finite
and positive, ``--seed`` >= 0 (a random scenario: not with ``--scenario paper``), ``2 <=
--num-intervals <= 1000``, ``1 <= --verify-substeps <= 1000``, ``0 <= --smoothing <=`` the
domain size (15 m), ``--solver`` one of CLARABEL, ECOS; with ``--suite``, each ``--tf``
must give ``TravTrack-v1`` an episode of at most ``MAX_PERIODS`` control periods (the
message names the smallest ``--tf`` that does) and ``0 < --time-budget <= 3600`` s.
``--json`` is written (atomically) before the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from trav_env.baselines.plotting import plot_figures
from trav_env.baselines.scvx import SCvxConfig, SCvxPlanner
from trav_env.envs.travtrack import TRAVTRACK_SCHEMA
from trav_env.fileio import atomic_write, check_writable_file, check_writable_folder
from trav_env.paper import PAPER
from trav_env.plan_store import DEFAULT_MAX_BYTES, PlanStore, default_cache_dir
from trav_env.scenarios import paper_scenario, random_scenario
from trav_env.spline import BSplineSurface
from trav_env.suites import SPLITS
from trav_env.training.backends import BACKENDS, map_tasks
from trav_env.training.cli import check_int, check_number

#: convex solvers SCvx supports (``--solver`` puts one first, the others follow)
SOLVERS: tuple[str, ...] = tuple(SCvxConfig().solvers)
#: largest ``--num-intervals``: 25 x the paper's N = 40; the subproblem grows with N and a
#: plan at N = 200 already takes seconds per final time
MAX_NUM_INTERVALS = 1000
#: largest ``--verify-substeps`` (the check integrates 2 x substeps pieces per interval)
MAX_VERIFY_SUBSTEPS = 1000
#: largest ``--smoothing``, metres: the size of the scenarios' domain (the paper's 15 m);
#: a Gaussian wider than the map only flattens it further, at a cost growing with sigma
MAX_SMOOTHING = max(PAPER.bounds[1] - PAPER.bounds[0], PAPER.bounds[3] - PAPER.bounds[2])
#: largest ``--episodes`` of ``--suite``
MAX_SUITE_EPISODES = 10**7
#: ``TravTrack-v1``'s default ``reference_time_budget``, s: ``--time-budget``'s default
_DEFAULT_BUDGET = TRAVTRACK_SCHEMA.options["reference_time_budget"].default
#: ``TravTrack-v1`` config keys ``--suite`` sets, and the options that set them
_SUITE_KEYS = {
    "final_time": "--tf",
    "num_intervals": "--num-intervals",
    "fit": "--fit",
    "reference_time_budget": "--time-budget",
    "plan_cache_max_mb": "--max-mb",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario",
        choices=("paper", "random"),
        default=None,
        help="the paper's set-up or a random scenario (default paper; random with --seed)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of a random scenario, >= 0 (implies --scenario random; default 0)",
    )
    parser.add_argument(
        "--tf",
        type=float,
        nargs="+",
        default=None,
        help="final times in seconds, positive (default 8 9 10 11; with --suite, 8)",
    )
    parser.add_argument(
        "--num-intervals",
        type=int,
        default=PAPER.num_intervals,
        help=f"N, from 2 to {MAX_NUM_INTERVALS} (default 40)",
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
        help="map smoothing of the first (continuation) phase, 0 for none, at most "
        f"{MAX_SMOOTHING:g} (the domain size; default: the planner's, 0.3)",
    )
    parser.add_argument(
        "--solver",
        type=str.upper,
        choices=SOLVERS,
        default=None,
        help=f"first convex solver to try: {' or '.join(SOLVERS)} (the others follow; any case)",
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
        help="integration pieces per interval of the true-terrain check, from 1 to "
        f"{MAX_VERIFY_SUBSTEPS} (default 20)",
    )

    suite = parser.add_argument_group("planning a suite ahead (for TravTrack-v1)")
    suite.add_argument("--suite", choices=tuple(SPLITS), default=None, help="a seed split")
    suite.add_argument("--episodes", type=int, default=None, help="its episodes 0..N-1")
    suite.add_argument(
        "--out",
        type=Path,
        default=None,
        help="the plan store folder (default the plan cache TravTrack-v1 reads by default: "
        "$TRAV_ENV_CACHE_DIR or ~/.cache/trav-env/plans)",
    )
    suite.add_argument(
        "--time-budget",
        type=float,
        default=None,
        metavar="SECONDS",
        help="wall time a plan may take, the env's reference_time_budget: an env reads the "
        f"store with the budget it was planned with (default the env's {_DEFAULT_BUDGET:g} s)",
    )
    suite.add_argument("--workers", type=int, default=1, help="worker processes (1)")
    suite.add_argument("--backend", choices=BACKENDS, default="local", help="local or ray")
    suite.add_argument("--address", default=None, help="a Ray cluster host:port")
    suite.add_argument(
        "--max-mb",
        type=float,
        default=DEFAULT_MAX_BYTES / 2**20,
        help=f"size bound of the store, MiB (default {DEFAULT_MAX_BYTES // 2**20})",
    )


def check_args(args: argparse.Namespace) -> None:
    """Every argument and output path, before any work; ValueError naming the bad one."""
    if args.tf is None:
        args.tf = [PAPER.final_time] if args.suite else list(PAPER.final_times)
    for tf in args.tf:
        if not (math.isfinite(tf) and tf > 0):
            raise ValueError(f"--tf values must be positive finite seconds, got {tf!r}")
    if args.seed is not None and args.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {args.seed}")
    if args.seed is not None and args.scenario == "paper":
        raise ValueError(
            f"--seed {args.seed} draws a random scenario; the paper's has no seed: give "
            "--scenario random (or no --scenario) with --seed, or drop --seed"
        )
    check_int(
        args.num_intervals,
        "--num-intervals",
        2,
        MAX_NUM_INTERVALS,
        "MAX_NUM_INTERVALS, 25 x the paper's N = 40",
    )
    check_int(args.verify_substeps, "--verify-substeps", 1, MAX_VERIFY_SUBSTEPS)
    if args.smoothing is not None:
        check_number(
            args.smoothing,
            "--smoothing",
            low=0.0,
            high=MAX_SMOOTHING,
            unit="m",
            why="the size of the domain",
        )
    if args.solver is not None and args.solver.upper() not in SOLVERS:
        raise ValueError(f"--solver must be one of {', '.join(SOLVERS)}, got {args.solver!r}")
    if args.suite is not None:
        if args.episodes is None:
            raise ValueError("--suite needs --episodes N")
        if args.out is None:
            args.out = default_cache_dir()
        check_int(args.episodes, "--episodes", 1, MAX_SUITE_EPISODES)
        check_int(args.workers, "--workers", 1, 1024)
        check_number(args.max_mb, "--max-mb", positive=True, high=2**20, unit="MiB")
        check_writable_folder(args.out, "--out")
        if (args.plot, args.json, args.seed, args.scenario) != (None,) * 4:
            raise ValueError(
                "--suite plans the suite's scenarios into --out; --plot, --json, --seed and "
                "--scenario do not apply"
            )
        if args.time_budget is None:
            args.time_budget = _DEFAULT_BUDGET
        for tf in args.tf:
            _check_suite_config(_suite_config(args, tf))
    elif args.episodes is not None or args.out is not None or args.time_budget is not None:
        raise ValueError("--episodes, --out and --time-budget plan a suite ahead: give --suite too")
    if args.json is not None:
        check_writable_file(args.json, "--json")
    if args.plot is not None:
        check_writable_folder(args.plot, "--plot")


def _suite_config(args: argparse.Namespace, tf: float) -> dict[str, Any]:
    """The ``TravTrack-v1`` config of ``--suite`` at final time ``tf`` (no folder)."""
    return {
        "terrain_seeds": args.suite,
        "final_time": float(tf),
        "num_intervals": args.num_intervals,
        "fit": args.fit,
        "reference_time_budget": args.time_budget,
        "plan_cache_max_mb": args.max_mb,
    }


def _refusal(config: dict[str, Any]) -> str | None:
    """Why ``TravTrack-v1`` refuses ``config``, or None."""
    try:
        TRAVTRACK_SCHEMA.make(config)
    except ValueError as err:
        return str(err)
    return None


def _smallest_final_time(config: dict[str, Any]) -> float | None:
    """The smallest final time, to 3 significant digits, above ``config``'s (refused) one
    that ``TravTrack-v1`` accepts with the rest of ``config`` (None: none up to its limit):
    a bisection on the env's own check."""
    high = TRAVTRACK_SCHEMA.options["final_time"].check.limits[1]

    def accepted(tf: float) -> bool:
        return _refusal({**config, "final_time": tf}) is None

    low = config["final_time"]
    if not accepted(high):
        return None
    while high / low > 1 + 1e-6:
        middle = math.sqrt(low * high)
        low, high = (low, middle) if accepted(middle) else (middle, high)
    unit = 10.0 ** (math.floor(math.log10(high)) - 2)
    step = math.ceil(high / unit)
    while not accepted(float(f"{step * unit:.3g}")):
        step += 1
    return float(f"{step * unit:.3g}")


def _check_suite_config(config: dict[str, Any]) -> None:
    """ValueError naming the option if ``TravTrack-v1`` refuses the suite's ``config``."""
    reason = _refusal(config)
    if reason is None:
        return
    tf = config["final_time"]
    if reason.startswith("invalid config time_limit="):  # derived from tf: too many periods
        smallest = _smallest_final_time(config)
        advice = (
            ""
            if smallest is None
            else f"; the smallest --tf it accepts with {config['num_intervals']} intervals is "
            f"{smallest:g} s"
        )
        raise ValueError(
            f"--tf {tf:g} s is too short for --num-intervals {config['num_intervals']}: "
            f"TravTrack-v1 refuses it ({reason}){advice}"
        )
    for key, option in _SUITE_KEYS.items():
        if reason.startswith(f"invalid config {key}="):
            value = config[key]
            shown = f"{value:g}" if isinstance(value, float) else str(value)
            raise ValueError(f"{option} {shown}: TravTrack-v1 refuses it ({reason})")
    raise ValueError(f"--suite at --tf {tf:g} s: TravTrack-v1 refuses it ({reason})")


def _planner_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The SCvx settings ``--init``, ``--smoothing`` and ``--solver`` give (the planner's
    defaults for the others)."""
    overrides: dict[str, Any] = {}
    if args.init is not None:
        overrides["init"] = args.init
    if args.smoothing is not None:
        overrides["continuation_smoothing"] = args.smoothing
    if args.solver is not None:
        first = args.solver.upper()
        overrides["solvers"] = (first, *(s for s in SOLVERS if s != first))
    return overrides


def run(args: argparse.Namespace) -> int:
    check_args(args)
    if args.suite is not None:
        return plan_suite(args)
    if args.scenario == "random" or args.seed is not None:
        scenario = random_scenario(0 if args.seed is None else args.seed)
    else:
        scenario = paper_scenario()
    spline = BSplineSurface.from_map(scenario.map, fit=args.fit)
    planner = SCvxPlanner(**_planner_overrides(args))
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
    if args.json is not None:
        path = Path(args.json)
        text = json.dumps(rows, indent=1).encode()
        atomic_write(path, lambda handle: handle.write(text))
        print(f"plans: {path}")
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
    return 0


@dataclass(frozen=True)
class _SuiteTask:
    """Episode ``index`` of ``TravTrack-v1`` made with ``config`` (:func:`_suite_config`'s
    pairs) and the SCvx ``planner`` overrides, planned into ``store``."""

    index: int
    store: str
    config: tuple[tuple[str, Any], ...]
    planner: tuple[tuple[str, Any], ...] = ()


_ENVS: dict[tuple[Any, ...], gym.Env] = {}


def _plan_episode(task: _SuiteTask) -> dict[str, Any]:
    """Reset ``TravTrack-v1`` on the task's episode: its reference is planned (or found)
    in the store. One env per setting per worker process."""
    key = (task.store, task.config, task.planner)
    env = _ENVS.get(key)
    if env is None:
        env = gym.make(
            "trav_env.baselines:TravTrack-v1",
            plan_cache_dir=task.store,
            planner=dict(task.planner) or None,
            **dict(task.config),
        )
        _ENVS[key] = env
    cache = env.unwrapped.reference_planner
    misses = cache.stats.misses
    _, info = env.reset(seed=task.index)
    return {
        "planned": cache.stats.misses > misses,
        "converged": bool(info["reference_converged"]),
        "solve_time_s": float(env.unwrapped.reference.solve_time_s),
    }


def plan_suite(args: argparse.Namespace) -> int:
    """``--suite``: plan the suite's references ahead into the store ``--out``."""
    planner = tuple(sorted(_planner_overrides(args).items()))
    tasks = [
        _SuiteTask(i, str(args.out), tuple(sorted(_suite_config(args, tf).items())), planner)
        for tf in args.tf
        for i in range(args.episodes)
    ]
    results = map_tasks(
        _plan_episode,
        tasks,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        num_cpus=args.workers if args.backend == "ray" and args.address is None else None,
        description="plans",
    )
    planned = [r for r in results if r["planned"]]
    times = np.array([r["solve_time_s"] for r in planned]) if planned else np.zeros(1)
    store = PlanStore(args.out, max_bytes=int(args.max_mb * 2**20))
    print(
        f"suite {args.suite}, episodes 0..{args.episodes - 1}, tf {args.tf}, "
        f"time budget {args.time_budget:g} s: "
        f"{len(planned)} planned, {len(results) - len(planned)} already in the store; "
        f"{sum(r['converged'] for r in results)}/{len(results)} converged"
    )
    print(
        f"planning time per episode: median {np.median(times):.3f} s, max {times.max():.3f} s; "
        f"store {args.out}: {len(store)} plans, {store.size_bytes() / 2**20:.1f} MiB "
        f"(bound {args.max_mb:g} MiB)"
    )
    if len(store) < len(results):
        print(
            f"warning: the store holds {len(store)} of {len(results)} plans: raise --max-mb",
            file=sys.stderr,
        )
    return 0
