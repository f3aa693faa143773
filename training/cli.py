"""The ``trav-env`` command line: ``trav-env <command> --help`` for each command."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

#: command name -> module in :mod:`training.commands`
COMMANDS: dict[str, str] = {
    "demo": "demo",
    "map": "map",
    "spline-error": "spline_error",
    "plan": "plan",
    "rollout": "rollout",
}
#: ``trav-env bench <target>`` -> module in :mod:`training.commands`
BENCHMARKS: dict[str, str] = {
    "env": "bench_env",
    "spline": "bench_spline",
    "planner": "bench_planner",
}


def _add(subparsers: argparse._SubParsersAction, name: str, module_name: str) -> None:
    module = importlib.import_module(f"training.commands.{module_name}")
    summary = (module.__doc__ or "").strip().splitlines()[0] if module.__doc__ else ""
    parser = subparsers.add_parser(
        name,
        help=summary,
        description=module.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    module.add_arguments(parser)
    parser.set_defaults(_run=module.run)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="trav-env",
        description="Rough-terrain navigation: maps, B-spline surfaces, environments, planners.",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        _add(subparsers, name, module_name)
    bench = subparsers.add_parser("bench", help="benchmarks that print their figures")
    targets = bench.add_subparsers(dest="target", required=True, metavar="TARGET")
    for name, module_name in BENCHMARKS.items():
        _add(targets, name, module_name)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except (ValueError, FileNotFoundError) as err:
        print(f"trav-env {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
