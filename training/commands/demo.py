"""The main job on built-in defaults: the paper's plans, then the planner against the
shipped policies and the classical agents.

1. Plans the paper's scenario (map octaves 4, seed 10; start [-4, -7, 0], goal [4, 5, 0])
   with SCvx at tf = 8, 9, 10, 11 s: the table of ``trav-env plan`` and Figs. 2-5.
2. Scores the SCvx expert, the classical agents and every shipped policy
   (``training/reference_policies``) on the first ``--episodes`` episodes of the ``test`` suite of
   ``TravNav-v1`` (terrains never trained on): the table of ``trav-env evaluate``.
3. Scores the shipped ``TravTrack-v1`` policy against the open-loop replay of its SCvx
   reference under the steering-bias perturbation it was trained with.

Without the ``train`` extra (torch and SB3) the shipped policies are left out, with one
line saying so, and without the ``jax`` extra those trained with SBX; the planner and the
classical agents are scored all the same.

Everything goes to ``--out`` (default ``out/``, checked before any work, written
atomically): ``plan/`` (figures and JSON), ``evaluation/`` and ``tracking/``
(``summary.md``, ``episodes.csv``, ``results.json`` and plots), ``maps.png``. Nothing is
downloaded; it runs on the CPU in a few minutes.
"""

from __future__ import annotations

import argparse
import json
from importlib.metadata import version
from pathlib import Path
from typing import Any

from trav_env.baselines.plotting import plot_figures
from trav_env.baselines.registry import AGENTS
from trav_env.baselines.scvx import SCvxPlanner
from trav_env.fileio import (
    atomic_savefig,
    atomic_write,
    check_writable_file,
    check_writable_folder,
)
from trav_env.maps import TraversabilityMap
from trav_env.paper import PAPER
from trav_env.plotting import map_panel_figure
from trav_env.scenarios import paper_scenario
from trav_env.spline import BSplineSurface
from trav_env.training.cli import check_int
from trav_env.training.extras import MissingExtraError, require
from trav_env.training.report import agent_records, terminal_table, write_outputs
from trav_env.training.scoring import agent_specs, evaluate_suite, summarise
from trav_env.training.shipped import POLICIES_DIR, shipped_policies

#: The classical agents the demo scores beside the SCvx expert.
CLASSICAL = ("astar-pp", "mppi", "straight", "random")
#: Files the demo writes in ``--out`` (checked before any work; the folders hold more).
OUTPUTS = ("maps.png", "plan/plans.json", "evaluation/summary.md", "tracking/summary.md")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("out"), help="output folder (out/)")
    parser.add_argument(
        "--episodes", type=int, default=20, help="test-suite episodes per agent (20)"
    )
    parser.add_argument(
        "--workers", type=int, default=2, help="worker processes of the evaluation (2)"
    )
    parser.add_argument(
        "--agents",
        nargs="+",
        default=list(CLASSICAL),
        choices=sorted(AGENTS),
        metavar="NAME",
        help=f"classical agents scored beside SCvx (default: {' '.join(CLASSICAL)})",
    )


def _plan_paper(out: Path) -> None:
    scenario = paper_scenario()
    spline = BSplineSurface.from_map(scenario.map)
    planner = SCvxPlanner()
    limits = planner.config.limits
    print(
        f"1. SCvx on the paper's scenario (N = {PAPER.num_intervals}, epsilon = {PAPER.epsilon:g})"
    )
    print(
        f"{'tf [s]':>6}  {'status':<10} {'iterations':>10}  {'time [s]':>8}  {'cost':>8}  "
        "max T between nodes"
    )
    plans, rows = [], []
    for tf in PAPER.final_times:
        plan = planner.plan(
            spline, scenario.start, scenario.goal, final_time=tf, traversability_map=scenario.map
        )
        report = plan.verify(scenario.terrain, limits)
        print(
            f"{tf:6g}  {plan.status.value:<10} {plan.iterations:>10d}  "
            f"{plan.solve_time_s:>8.3f}  {plan.cost:>8.2f}  {report.max_traversability:.4f}"
        )
        plans.append(plan)
        rows.append({"tf": tf, **plan.to_dict(), "verify": report.as_dict()})
    text = json.dumps(rows, indent=1).encode()
    atomic_write(out / "plan" / "plans.json", lambda handle: handle.write(text))
    figures = plot_figures(
        plans, scenario.map, spline, limits, PAPER.epsilon, out / "plan", terrain=scenario.terrain
    )
    print(f"figures: {', '.join(str(p) for p in figures)}")


def _score(
    title: str,
    agents: list[str],
    env_id: str,
    episodes: int,
    workers: int,
    out: Path,
    env_kwargs: dict[str, Any] | None = None,
) -> None:
    specs = agent_specs(agents)
    results = evaluate_suite(
        specs, env_id, "test", episodes, env_kwargs=env_kwargs, workers=workers
    )
    summaries = summarise(results)
    print(f"\n{title}")
    print(terminal_table(summaries))
    meta = {
        "env": env_id,
        "suite": "test",
        "episodes": episodes,
        "agents": agent_records(specs),
        "env_kwargs": env_kwargs or {},
        "trav_env_version": version("trav-env"),
    }
    paths = write_outputs(out, summaries, results, meta)
    print(f"results: {out}/ ({len(paths)} files)")


def run(args: argparse.Namespace) -> int:
    check_int(args.episodes, "--episodes", 1, 10_000)
    check_int(args.workers, "--workers", 1, 64)
    if args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out must be a folder, got the file {str(args.out)!r}")
    check_writable_folder(args.out, "--out")
    for name in OUTPUTS:
        check_writable_file(args.out / name, "--out")
    models = shipped_policies()
    try:
        require("train", "scoring the shipped policies")
    except MissingExtraError as err:
        print(f"{err.args[0]}; the demo scores the planner and the classical agents alone\n")
        models = []
    if any(m.library == "sbx" for m in models):
        try:
            require("jax", "scoring the shipped SBX policies")
        except MissingExtraError as err:
            print(f"{err.args[0]}; the demo leaves them out\n")
            models = [m for m in models if m.library != "sbx"]

    octaves = range(1, 7)
    maps = [TraversabilityMap.perlin(octaves=o, seed=PAPER.seed)[0] for o in octaves]
    panel = args.out / "maps.png"
    atomic_savefig(
        map_panel_figure(maps, [f"octaves {o}, seed {PAPER.seed}" for o in octaves]), panel
    )
    print(f"example maps (Fig. 1): {panel}\n")

    _plan_paper(args.out)

    navigation = [m.name for m in models if m.env_id == "TravNav-v1"]
    _score(
        f"2. TravNav-v1, test suite, {args.episodes} episodes per agent "
        f"(policies from {POLICIES_DIR})",
        ["scvx", *navigation, *(a for a in args.agents if a != "scvx")],
        "TravNav-v1",
        args.episodes,
        args.workers,
        args.out / "evaluation",
    )
    tracking = [m.name for m in models if m.env_id == "TravTrack-v1"]
    if tracking:
        bias = next(m for m in models if m.env_id == "TravTrack-v1").env_kwargs.get(
            "steering_bias", 0.0
        )
        _score(
            f"3. TravTrack-v1 under a steering bias of {bias:g} rad/s, test suite, "
            f"{args.episodes} episodes per agent",
            [*tracking, "scvx-openloop", "scvx"],
            "TravTrack-v1",
            args.episodes,
            args.workers,
            args.out / "tracking",
            env_kwargs={"steering_bias": bias},
        )
    return 0
