"""Episodes/s of `trav-env evaluate` on each backend: local with 1 and 2 workers, Ray.

The same evaluation (:func:`trav_env.training.scoring.evaluate_suite`: ``--agent`` on episodes
``0 .. --episodes - 1`` of the ``--suite`` suite of TravNav-v1) runs four times in this
process, one after the other: the local backend with 1 worker (this process), with 2
worker processes (spawned), and Ray started on this machine with ``--num-cpus`` CPUs
(default 2; a Ray session already running in the process is used as it is, and
``ray_started_here`` says which), then once more on the started Ray (``_warm``). Each figure is
episodes over the wall time of the whole call, the backend's start-up included (spawning
the workers and importing the package there, torch with it; starting Ray and its
workers), since that is what a user waits for; the warm Ray run shows the rate once that
is paid, as on a long-lived cluster. ``ratio`` is each run's episodes/s over the 1-worker
run's, so the overhead of a backend shows as a ratio below its worker count.
``identical`` says whether every run gave the same episodes (outcome, steps, paper cost
and return, bitwise) as the 1-worker run: it must, as an episode's index fixes its
scenario. Ray is the optional extra ``trav-env[ray]``; without it the Ray runs are
skipped and said so. ``RAY_ADDRESS`` must not be set (this bench measures this machine).

``--json`` prints one JSON object instead of text. Limits: ``--episodes`` 1 to 10,000,
``--num-cpus`` 1 to 256.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

from trav_env.suites import SUITES
from trav_env.training.cli import check_int
from trav_env.training.scoring import EpisodeResult, evaluate_suite, parse_agent

ENV_ID = "TravNav-v1"
MAX_EPISODES = 10_000
MAX_CPUS = 256


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--agent", default="scvx", help="the agent evaluated (default scvx)")
    parser.add_argument(
        "--episodes", type=int, default=40, help="episodes per backend, 1 to 10^4 (default 40)"
    )
    parser.add_argument(
        "--suite", default="val", choices=list(SUITES), help="scenario suite (default val)"
    )
    parser.add_argument(
        "--num-cpus", type=int, default=2, help="CPUs of the local Ray, 1 to 256 (default 2)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _fingerprint(results: list[EpisodeResult]) -> list[tuple[Any, ...]]:
    """What must not depend on the backend: each episode's outcome, length, cost, return."""
    return [
        (r.record.outcome, r.record.steps, r.record.cost, r.record.total_reward) for r in results
    ]


def measure(agent: str, episodes: int, suite: str, num_cpus: int) -> dict[str, Any]:
    """The figures of the module doc, as a dict."""
    spec = parse_agent(agent)
    figures: dict[str, Any] = {"agent": agent, "suite": suite, "episodes": episodes, "runs": {}}
    reference: list[tuple[Any, ...]] = []

    def timed(name: str, started: float | None = None, **options: Any) -> None:
        start = time.perf_counter() if started is None else started
        results = evaluate_suite([spec], ENV_ID, suite, episodes, progress=False, **options)
        seconds = time.perf_counter() - start
        if not reference:
            reference.extend(_fingerprint(results))
        figures["runs"][name] = {
            "seconds": seconds,
            "episodes_per_s": episodes / seconds,
            "identical": _fingerprint(results) == reference,
        }

    timed("local_1", backend="local", workers=1)
    timed("local_2", backend="local", workers=2)
    try:
        import ray  # the optional extra
    except ImportError:
        figures["runs"]["ray"] = {"skipped": "Ray is not installed: pip install trav-env[ray]"}
    else:
        started = time.perf_counter()
        owned = not ray.is_initialized()  # else: the caller's session, left running
        if owned:
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
        try:
            cpus = int(ray.cluster_resources().get("CPU", 0))
            # from cold: Ray's start (when this bench starts it) and its workers' imports
            timed(f"ray_{cpus}_cpus", started, backend="ray")
            figures["runs"][f"ray_{cpus}_cpus"]["ray_started_here"] = owned
            timed(f"ray_{cpus}_cpus_warm", backend="ray")  # on the started workers
        finally:
            if owned:
                ray.shutdown()
    base = figures["runs"]["local_1"]["episodes_per_s"]
    for run_figures in figures["runs"].values():
        if "episodes_per_s" in run_figures:
            run_figures["ratio"] = run_figures["episodes_per_s"] / base
    figures["identical"] = all(r.get("identical", True) for r in figures["runs"].values())
    return figures


def run(args: argparse.Namespace) -> int:
    check_int(args.episodes, "--episodes", 1, MAX_EPISODES)
    check_int(args.num_cpus, "--num-cpus", 1, MAX_CPUS)
    if os.environ.get("RAY_ADDRESS"):
        raise ValueError(
            f"RAY_ADDRESS={os.environ['RAY_ADDRESS']!r} is set: bench scale starts its own "
            "Ray on this machine (--num-cpus); unset it"
        )
    figures = measure(args.agent, args.episodes, args.suite, args.num_cpus)
    if args.json:
        print(json.dumps(figures, indent=2))
        return 0
    print(f"{args.agent} on {args.episodes} episodes of the {args.suite} suite of {ENV_ID}")
    for name, run_figures in figures["runs"].items():
        if "skipped" in run_figures:
            print(f"{name:12s} skipped: {run_figures['skipped']}")
            continue
        print(
            f"{name:12s} {run_figures['episodes_per_s']:8.2f} episodes/s "
            f"({run_figures['seconds']:6.1f} s, start-up included)  "
            f"ratio to local_1 = {run_figures['ratio']:.2f}  "
            f"same episodes: {'yes' if run_figures['identical'] else 'NO'}"
        )
    return 0
