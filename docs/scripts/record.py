"""Run a command and record its JSON output as a results file of the documentation.

Usage::

    python docs/scripts/record.py OUT.json [--drop KEY ...] -- COMMAND ...

runs ``COMMAND`` (from the repository root) and writes ``OUT.json``: ``{"command": the
command line, "remake": this script's command line, "produced": "run",
"trav_env_version": ..., "result": the command's JSON}``.
The command's JSON is its standard output, or, when an argument of the command is the
placeholder ``{json}``, the file the command writes there (``trav-env evaluate --json
{json}``). ``--drop KEY`` leaves a top-level key of the result out (``episodes``: the
per-episode records of an evaluation). The results pages of the docs are generated from
these files; each page names the command that remakes its table.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
from importlib.metadata import version
from pathlib import Path

from trav_env.fileio import atomic_write

ROOT = Path(__file__).resolve().parents[2]


def make_record(
    command: list[str], result: object, out: Path, drop: list[str]
) -> dict[str, object]:
    """The results file's content: the command (``{json}`` shown as ``FILE``), the one
    that remakes the file, the package version and the result."""
    remake = ["python", "docs/scripts/record.py", str(out)]
    for key in drop:
        remake += ["--drop", key]
    return {
        "command": shlex.join(["FILE" if a == "{json}" else a for a in command]),
        "remake": shlex.join([*remake, "--", *command]),
        "produced": "run",
        "trav_env_version": version("trav-env"),
        "result": result,
    }


def record(out: Path, command: list[str], drop: list[str]) -> None:
    """Run ``command`` and write its JSON result to ``out`` (see the module doc)."""
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(tmp) / "result.json"
        argv = [str(target) if a == "{json}" else a for a in command]
        local = Path(sys.executable).with_name(argv[0])
        if local.exists():  # trav-env of this interpreter's environment
            argv[0] = str(local)
        run = subprocess.run(argv, cwd=ROOT, stdout=subprocess.PIPE, text=True, check=False)
        if run.returncode != 0:
            raise SystemExit(f"record: {shlex.join(command)} exited with {run.returncode}")
        text = target.read_text() if "{json}" in command else run.stdout
    result = json.loads(text)
    for key in drop:
        result.pop(key, None)
    record = make_record(command, result, out, drop)
    data = json.dumps(record, indent=1, sort_keys=False) + "\n"
    atomic_write(out, lambda handle: handle.write(data.encode()))


def main(argv: list[str]) -> int:
    if "--" not in argv:
        print("usage: python docs/scripts/record.py OUT.json [--drop KEY ...] -- COMMAND ...")
        return 2
    split = argv.index("--")
    parser = argparse.ArgumentParser(prog="record.py")
    parser.add_argument("out", type=Path)
    parser.add_argument("--drop", action="append", default=[])
    args = parser.parse_args(argv[:split])
    record(args.out, argv[split + 1 :], args.drop)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
