"""The ``trav-env`` command line: ``trav-env <command> --help`` for each command.

Every command checks its arguments and output paths before any long work. A bad value
(a :class:`ValueError`) or a file-system error (an :class:`OSError`, e.g. a full disk
while writing) ends the command with a one-line ``trav-env <command>: error: ...`` on
stderr and exit code 2; Ctrl-C ends it with ``trav-env <command>: interrupted`` and exit
code 130. Files are written atomically (:mod:`trav_env.fileio`): an interrupted or failed
write leaves an existing file as it was.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import math
import numbers
import os
import sys
from collections.abc import Sequence
from typing import Any

from trav_env.training.extras import from_import_error

#: command name -> (module in :mod:`trav_env.training.commands`, one-line summary). Only the
#: chosen command's module is imported, so ``trav-env --help`` and the commands of the base
#: install never import an extra (torch, SB3, Minari, Ray).
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("demo", "the main job: the paper's plans, then the planner against the agents"),
    "map": ("map", "build a traversability map and its B-spline surface; save, plot, measure"),
    "spline-error": ("spline_error", "the B-spline error of both fits against the spacing h"),
    "plan": ("plan", "plan with SCvx on the paper's scenario, a random one or a suite"),
    "rollout": ("rollout", "roll out one episode of an agent: outcome, cost, time"),
    "train": ("train", "train a policy with Stable-Baselines3 or SBX (train, jax extras)"),
    "imitate": ("imitate", "behaviour cloning and DAgger from the planner (train extra)"),
    "evaluate": ("evaluate", "score agents and trained policies against the planner on a suite"),
    "dataset": ("dataset", "record an agent's episodes as a Minari dataset or an .npz"),
}
#: ``trav-env bench <target>`` -> (module, summary), as :data:`COMMANDS`.
BENCHMARKS: dict[str, tuple[str, str]] = {
    "env": ("bench_env", "env steps/s and reset times against gymnasium's Pendulum-v1"),
    "spline": ("bench_spline", "spline value and gradient against scipy's RectBivariateSpline"),
    "planner": ("bench_planner", "SCvx against IPOPT, alternated, and SCvx's robustness"),
    "fidelity": ("bench_fidelity", "the physics against an independent 1 ms reference"),
    "vec": ("bench_vec", "the native vector env's steps/s against the single env"),
    "train": ("bench_train", "training steps/s: SB3 against SBX, or the vector envs"),
    "scale": ("bench_scale", "evaluation episodes/s on the local and Ray backends"),
}


#: exit code of a command ended by Ctrl-C (128 + SIGINT, as a shell reports it)
EXIT_INTERRUPTED = 130
#: exit code of a command given a bad value, or stopped by a file-system error
EXIT_ERROR = 2


def parse_key_values(items: Sequence[str], option: str) -> dict[str, Any]:
    """``KEY=VALUE`` items as a dict, each VALUE read as JSON when it parses (numbers,
    booleans, lists), else kept as a string; ValueError naming ``option`` otherwise."""
    values: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ValueError(f"{option} takes KEY=VALUE, got {item!r}")
        try:
            values[key] = json.loads(text)
        except json.JSONDecodeError:
            values[key] = text
    return values


def check_int(value: int, option: str, low: int, high: int | None = None, why: str = "") -> int:
    """``value`` if ``low <= value <= high``; ValueError naming ``option``, the value and the
    limit otherwise (``why`` says why the upper limit exists)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{option} must be an integer, got {value!r}")
    value = int(value)
    if value < low:
        raise ValueError(f"{option} must be >= {low}, got {value}")
    if high is not None and value > high:
        reason = f" ({why})" if why else ""
        raise ValueError(f"{option} must be <= {high}{reason}, got {value}")
    return value


def check_number(
    value: float,
    option: str,
    *,
    low: float | None = None,
    high: float | None = None,
    positive: bool = False,
    unit: str = "",
    why: str = "",
) -> float:
    """``value`` as a float if finite and within ``[low, high]`` (``> 0`` with ``positive``);
    ValueError naming ``option``, the value and the limit otherwise."""
    units = f" {unit}" if unit else ""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{option} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{option} must be positive, got {value:g}{units}")
    if low is not None and value < low:
        raise ValueError(f"{option} must be >= {low:g}{units}, got {value:g}")
    if high is not None and value > high:
        reason = f" ({why})" if why else ""
        raise ValueError(f"{option} must be <= {high:g}{units}{reason}, got {value:g}")
    return float(value)


def _chosen(argv: Sequence[str]) -> tuple[str | None, str | None]:
    """The command and bench target named in ``argv`` (None where absent): the first two
    words that are not options."""
    words = [word for word in argv if not word.startswith("-")]
    command = words[0] if words else None
    target = words[1] if command == "bench" and len(words) > 1 else None
    return command, target


def _add(
    subparsers: argparse._SubParsersAction, name: str, module_name: str, summary: str, load: bool
) -> None:
    """A sub-command; with ``load`` its module is imported for its arguments and ``run``."""
    if not load:
        subparsers.add_parser(name, help=summary, add_help=False)
        return
    module = importlib.import_module(f"trav_env.training.commands.{module_name}")
    parser = subparsers.add_parser(
        name,
        help=summary,
        description=module.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    module.add_arguments(parser)
    parser.set_defaults(_run=module.run)


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The parser of ``trav-env``, with the arguments of the command that ``argv`` names
    (every other command is listed by its summary alone, its module not imported)."""
    command, target = _chosen(argv)
    parser = argparse.ArgumentParser(
        prog="trav-env",
        description="Rough-terrain navigation: maps, B-spline surfaces, environments, planners.",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module_name, summary) in COMMANDS.items():
        _add(subparsers, name, module_name, summary, load=name == command)
    bench = subparsers.add_parser("bench", help="benchmarks that print their figures")
    targets = bench.add_subparsers(dest="target", required=True, metavar="TARGET")
    for name, (module_name, summary) in BENCHMARKS.items():
        _add(targets, name, module_name, summary, load=command == "bench" and name == target)
    return parser


def _name(args: argparse.Namespace | None) -> str:
    """``trav-env``, ``trav-env plan``, ``trav-env bench planner``: the prefix of messages."""
    parts = ["trav-env"]
    if args is not None:
        parts += [getattr(args, key) for key in ("command", "target") if getattr(args, key, None)]
    return " ".join(parts)


def _os_message(err: OSError) -> str:
    """One line for a file-system error, naming the path when the error has one."""
    reason = err.strerror or str(err) or type(err).__name__
    if err.filename is None:
        return reason
    where = repr(os.fsdecode(err.filename))
    if err.filename2 is not None:
        where += f" -> {os.fsdecode(err.filename2)!r}"
    return f"{where}: {reason}"


def _one_line(text: str) -> str:
    return "; ".join(line.strip() for line in str(text).splitlines() if line.strip())


def _report(message: str) -> None:
    with contextlib.suppress(OSError, ValueError):  # stderr closed: the exit code says it
        print(message, file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``trav-env`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code.

    0 on success, 2 for a bad argument (argparse's own errors exit 2 through SystemExit),
    an error while writing or a missing extra (one line naming its ``pip install``), 130 on
    Ctrl-C.
    """
    args = None
    argv = sys.argv[1:] if argv is None else list(argv)
    command, target = _chosen(argv)
    try:
        try:
            args = build_parser(argv).parse_args(argv)
        except ImportError as err:
            # the chosen command's module needs an extra that is not installed
            missing = from_import_error(err, "this command")
            if missing is None:
                raise
            prefix = " ".join(["trav-env", *filter(None, (command, target))])
            _report(f"{prefix}: error: {missing.args[0]}")
            return EXIT_ERROR
        try:
            return int(args._run(args) or 0)
        except BrokenPipeError:
            # the reader of stdout went away (``trav-env ... | head``): stop quietly
            try:
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, sys.stdout.fileno())
                os.close(devnull)
            except (OSError, ValueError):  # no real stdout (captured): nothing to silence
                pass
            return EXIT_ERROR
        except OSError as err:
            _report(f"{_name(args)}: error: {_os_message(err)}")
            return EXIT_ERROR
        except ValueError as err:
            _report(f"{_name(args)}: error: {_one_line(str(err))}")
            return EXIT_ERROR
        except ImportError as err:
            missing = from_import_error(err, "this command")
            if missing is None:
                raise
            _report(f"{_name(args)}: error: {missing.args[0]}")
            return EXIT_ERROR
    except KeyboardInterrupt:
        _report(f"{_name(args)}: interrupted")
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
