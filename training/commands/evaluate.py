"""Score agents and trained policies against the SCvx planner on a seeded suite.

Examples::

    trav-env evaluate --agents scvx astar-pp straight sac-travnav \\
        --suite test --episodes 200 --out out/evaluation
    trav-env evaluate --agents scvx best=sac:runs/sac/TravNav-v1_2 --suite val --episodes 50
    trav-env evaluate --agents scvx ppo:runs/ppo/TravNav-v1_1 --seeds 3 --suite val --episodes 50
    trav-env evaluate --agents scvx mppi --suite paper --episodes 4 --json scores.json
    trav-env evaluate --agents scvx sac-geo-control1.5-travnav safe:sac-geo-control1.5-travnav

Every agent runs the same episodes (episode ``i`` of a suite has one scenario for all):
the terrain splits ``train``, ``val``, ``test``, ``holdout`` (disjoint seed ranges), the
real-terrain splits ``dem-train``, ``dem-val``, ``dem-test``, or ``paper`` (the paper's
scenario at tf = 8, 9, 10, 11 s). Agents are the classical ones (``scvx``,
``scvx-mpc``, ``scvx-openloop``, ``astar-pp``, ``mppi``, ``straight``, ``random``), the shipped
policies by their index names (``sac-travnav``, ...: ``training/reference_policies``) and
trained policies ``ppo:PATH``, ``sac:PATH``, ``tqc:PATH``, ``td3:PATH``, ``bc:PATH`` (a
model zip or a ``trav-env train`` run folder; scored with their normalisation statistics,
in the observation settings they were trained with). ``safe:AGENT`` is any of these
behind a safety filter (:class:`~trav_env.baselines.safety.SafetyFilter`: each action
driven one period ahead on the map's cubic view (``map_view``) and replaced when it
would enter ``T > tau1 - margin`` or come within 0.05 m of the bounds; margin 0.005),
``safe@MARGIN:AGENT`` with a margin of its own; it is labelled ``AGENT+safe``
(``AGENT+safe@MARGIN``), and the costs stay paired with the unfiltered ``scvx``.
``NAME=AGENT`` labels an agent
``NAME`` in every table, file and plot; without it an agent is labelled by its name, a
policy by its kind and run folder or zip (``sac:TravNav-v1_2``); labels are unique (the
same agent twice needs two labels). ``--seeds K`` scores K training
seeds of each policy (the run folders ``<env>_1 .. <env>_K`` beside the one named; a
shipped policy, one run, once) and adds the IQM, mean and median over seeds with 95 %
stratified-bootstrap intervals.
``--env-kwargs`` configures the env of every agent, except what the suite sets for each
episode (``scenario``, ``terrain_seeds``, ...: choose those with ``--suite``).

Prints a table; ``--out DIR`` writes ``summary.md``, ``episodes.csv``, ``results.json``
and plots (scores, driven paths, learning curves); ``--json FILE`` the JSON alone (strict
JSON: a cost of no success is ``null``).
``--backend ray`` (with ``--num-cpus`` or ``--address``) runs the episodes as Ray tasks,
with the same results as the local backend.
"""

from __future__ import annotations

import argparse
from importlib.metadata import version
from pathlib import Path

from trav_env.baselines import ENVIRONMENTS
from trav_env.fileio import atomic_write, check_writable_file
from trav_env.suites import SUITES
from trav_env.training.backends import BACKENDS
from trav_env.training.cli import parse_key_values
from trav_env.training.report import (
    agent_records,
    strict_json,
    summary_json,
    terminal_table,
    write_outputs,
)
from trav_env.training.scoring import agent_specs, check_env_kwargs, evaluate_suite, summarise

#: The agents of ``--agents`` by default.
DEFAULT_AGENTS = ("scvx", "astar-pp", "straight")
#: Episodes are at most this many per agent.
MAX_EPISODES = 100_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--agents",
        nargs="+",
        default=list(DEFAULT_AGENTS),
        metavar="AGENT",
        help="agents, shipped policies and policies kind:PATH, each as AGENT, safe:AGENT "
        "or safe@MARGIN:AGENT (behind the safety filter) or NAME=AGENT "
        f"(default: {' '.join(DEFAULT_AGENTS)})",
    )
    parser.add_argument(
        "--env", default="TravNav-v1", choices=sorted(ENVIRONMENTS), help="env id (TravNav-v1)"
    )
    parser.add_argument("--suite", default="test", choices=SUITES, help="episode suite (test)")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per agent (100)")
    parser.add_argument("--seeds", type=int, default=1, help="training seeds per policy (1)")
    parser.add_argument(
        "--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE", help="env config for all agents"
    )
    parser.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the JSON")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR", help="write all outputs")
    parser.add_argument("--no-plots", action="store_true", help="with --out: no plots")
    parser.add_argument("--backend", default="local", choices=BACKENDS, help="local or ray")
    parser.add_argument("--workers", type=int, default=1, help="local worker processes (1)")
    parser.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local Ray")
    parser.add_argument(
        "--address", default=None, help="a Ray cluster host:port to join (or $RAY_ADDRESS)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if not 1 <= args.episodes <= MAX_EPISODES:
        raise ValueError(f"--episodes must lie in [1, {MAX_EPISODES}], got {args.episodes}")
    if not 1 <= args.seeds <= 100:
        raise ValueError(f"--seeds must lie in [1, 100], got {args.seeds}")
    if args.num_cpus is not None and args.num_cpus < 1:
        raise ValueError(f"--num-cpus must be >= 1, got {args.num_cpus}")
    if args.backend != "ray":
        for option, value in (("--address", args.address), ("--num-cpus", args.num_cpus)):
            if value is not None:
                raise ValueError(f"{option} is an option of --backend ray")
    if args.json is not None:
        check_writable_file(args.json, "--json")
    if args.out is not None:
        if args.out.exists() and not args.out.is_dir():
            raise ValueError(f"--out {str(args.out)!r} is a file; give a folder")
        check_writable_file(args.out / "summary.md", "--out")
    env_kwargs = parse_key_values(args.env_kwargs, "--env-kwargs")
    check_env_kwargs(env_kwargs, args.suite)
    specs = agent_specs(args.agents, args.seeds)
    results = evaluate_suite(
        specs,
        args.env,
        args.suite,
        args.episodes,
        env_kwargs=env_kwargs,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        num_cpus=args.num_cpus,
        progress=not args.no_progress,
    )
    summaries = summarise(results)
    print(f"{args.env}, suite {args.suite}, {args.episodes} episodes per agent")
    print(terminal_table(summaries))
    meta = {
        "env": args.env,
        "suite": args.suite,
        "episodes": args.episodes,
        "seeds": args.seeds,
        "agents": agent_records(specs),
        "env_kwargs": env_kwargs,
        "trav_env_version": version("trav-env"),
    }
    if args.out is not None:
        paths = write_outputs(args.out, summaries, results, meta, plots=not args.no_plots)
        print(f"results: {', '.join(str(p) for p in paths[:3])} (+ {len(paths) - 3} plots)")
    if args.json is not None:
        text = strict_json(summary_json(summaries, results, meta)).encode()
        atomic_write(args.json, lambda handle: handle.write(text))
        print(f"json: {args.json}")
    return 0
