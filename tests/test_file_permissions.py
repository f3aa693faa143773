"""Files and folders as the operating system really has them: a read-only package and home,
foreign and read-only cache folders in a fresh interpreter that obeys mode bits, and
files written with the user's umask."""

from __future__ import annotations

import inspect
import json
import os
import shutil
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

import trav_env  # noqa: F401  (registers the environments)
from trav_env.fileio import atomic_write
from trav_env.maps import TraversabilityMap
from trav_env.plan_store import PlanStore
from trav_env.plans import PlanRequest
from trav_env.robot import RobotLimits
from trav_env.scenarios import Scenario
from trav_env.spline import BSplineSurface

from support import REPO, SMALL, StraightPlanner

# -- unprivileged: a fresh interpreter that obeys mode bits, on a read-only copy of trav_env --

#: Run by :func:`unprivileged` in a fresh interpreter that no mode bits let write (see
#: there): each part's outcome, or its traceback, as one JSON line.
UNPRIVILEGED_SCRIPT = """
import contextlib, io, json, os, sys, traceback, warnings
paths = json.loads(sys.argv[1])
out = {"writable": []}
for name in ("home", "src", "read_only", "foreign", "locked_out"):
    try:
        with open(os.path.join(paths[name], ".probe"), "w"):
            out["writable"].append(name)
    except OSError:
        pass
try:
    import trav_env, gymnasium as gym
    env = gym.make('trav_env:TravNav-v1')
    env.reset(seed=0)
    env.step(env.action_space.sample())
    import numba
    out["import"] = {"file": trav_env.__file__, "numba_cache_dir": numba.config.CACHE_DIR}
except Exception:
    out["import"] = {"error": traceback.format_exc()}
    print(json.dumps(out)); sys.exit(0)

import numpy as np
from trav_env.plans import PlanResult, PlanStatus
PLANNER_SOURCE

out["cache"] = {}
for name in ("read_only", "foreign"):
    StraightPlanner.calls = 0
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            env = gym.make("trav_env.baselines:TravTrack-v1", planner=StraightPlanner(),
                           plan_cache_dir=paths[name])
            env.reset(seed=0)
            env.step(env.action_space.sample())
            env.reset(seed=1)  # another scenario: the disk is not tried again
        out["cache"][name] = {
            "warnings": [str(w.message) for w in caught if w.category is RuntimeWarning],
            "calls": StraightPlanner.calls,
        }
    except Exception:
        out["cache"][name] = {"error": traceback.format_exc()}

out["cli"] = []
try:
    from trav_env.training.cli import main
    locked = paths["locked_out"]
    for argv in (
        ["plan", "--json", locked + "/plans.json"],
        ["plan", "--plot", locked + "/figs"],
        ["map", "--out", locked + "/m.npz"],
    ):
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            code = main(argv)
        out["cli"].append([code, err.getvalue()])
except Exception:
    out["cli"] = {"error": traceback.format_exc()}
print(json.dumps(out))
"""

#: Linux capabilities that let root write through mode bits: CAP_CHOWN, CAP_DAC_OVERRIDE,
#: CAP_DAC_READ_SEARCH, CAP_FOWNER.
_OVERRIDING_CAPABILITIES = (0, 1, 2, 3)
_PR_CAPBSET_DROP = 24


def _drop_root_overrides() -> None:
    """In the child before exec: drop the capabilities by which root ignores mode bits from
    the bounding set, so the interpreter, still uid 0, obeys them as any user does."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    for capability in _OVERRIDING_CAPABILITIES:
        if libc.prctl(_PR_CAPBSET_DROP, capability, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


def _read_only_tree(root: Path) -> None:
    for path in [root, *root.rglob("*")]:
        mode = path.stat().st_mode
        path.chmod(mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))


@pytest.fixture(scope="module")
def unprivileged():
    """Runs :data:`UNPRIVILEGED_SCRIPT` once, in a fresh interpreter that cannot write where
    the mode bits say so: with HOME a read-only folder, NUMBA_CACHE_DIR unset, and
    ``trav_env`` imported from a read-only copy of its sources (it imports nothing above
    it). Root writes through any mode bits, so as root the child keeps uid 0 but loses the
    capabilities that override them (and ``foreign`` belongs to another uid); as another
    user, the folders are its own without write bits (``foreign`` is then read-only too)."""
    if not sys.platform.startswith("linux"):
        pytest.skip("Linux permissions and capabilities")
    as_root = os.geteuid() == 0
    base = Path(tempfile.mkdtemp(prefix="trav-env-permissions-"))
    try:
        src, home = base / "src", base / "home"
        shutil.copytree(
            REPO / "trav_env", src / "trav_env", ignore=shutil.ignore_patterns("__pycache__")
        )
        home.mkdir()
        paths = {name: base / name for name in ("read_only", "foreign", "locked_out")}
        for path in paths.values():
            path.mkdir()
        (paths["foreign"] / "keep").write_text("another user's file")
        if as_root:  # another uid's folder and file, 0755 and 0644: readable, not writable
            for path in (paths["foreign"], paths["foreign"] / "keep"):
                os.chown(path, 65534, 65534)
            paths["foreign"].chmod(0o755)
        else:
            _read_only_tree(paths["foreign"])
        for path in (src, home, paths["read_only"], paths["locked_out"]):
            _read_only_tree(path)
        env = {
            k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")
        }
        env.update(HOME=str(home), PYTHONPATH=str(src), TRAV_ENV_CACHE_DIR=str(base / "none"))
        (base / "matplotlib").mkdir()  # matplotlib's own complaint about HOME is not ours
        env["MPLCONFIGDIR"] = str(base / "matplotlib")
        script = UNPRIVILEGED_SCRIPT.replace("PLANNER_SOURCE", inspect.getsource(StraightPlanner))
        arg = {name: str(path) for name, path in paths.items()}
        arg.update(home=str(home), src=str(src / "trav_env"))
        try:
            run = subprocess.run(
                [sys.executable, "-c", script, json.dumps(arg)],
                cwd=base,
                env=env,
                capture_output=True,
                text=True,
                timeout=600,
                preexec_fn=_drop_root_overrides if as_root else None,
            )
        except subprocess.SubprocessError as err:  # the capabilities could not be dropped
            pytest.skip(f"cannot run an interpreter that obeys mode bits here: {err}")
        assert run.returncode == 0, run.stderr[-3000:]
        result = json.loads(run.stdout.strip().splitlines()[-1])
        if result["writable"]:
            pytest.skip(f"these folders stayed writable to the child: {result['writable']}")
        result["paths"] = paths
        result["src"] = src
        result["src_files"] = sorted(str(p.relative_to(src)) for p in src.rglob("*"))
        yield result
    finally:
        for path in [base, *base.rglob("*")]:
            if path.is_dir() and not path.is_symlink():
                path.chmod(0o755)
        shutil.rmtree(base, ignore_errors=True)


def test_import_with_an_unwritable_home_and_package_folder_falls_back_to_no_cache(unprivileged):
    """ "`import trav_env` where the home folder is not writable and the package
    folder is not writable (numba's on-disk cache, `cache=True` on many njit functions):
    falls back to no cache, never fails the import." """
    part = unprivileged["import"]
    assert "error" not in part, part.get("error")
    assert Path(part["file"]) == unprivileged["src"] / "trav_env" / "__init__.py"  # the copy
    folder = part["numba_cache_dir"]
    assert folder, "numba had a writable place after all: nothing was tested"
    assert not Path(folder).exists()  # the stand-in folder went at exit
    assert not any("__pycache__" in name for name in unprivileged["src_files"])


@pytest.mark.parametrize("name", ["read_only", "foreign"])
def test_an_unusable_cache_folder_of_the_env_warns_once_and_plans(unprivileged, name):
    """ "Plan cache (... TravTrack-v1 via config key plan_cache_dir): a read-only
    or foreign-owned cache folder ...: the env warns once and plans without caching, never
    raises." """
    part = unprivileged["cache"][name]
    assert "error" not in part, part.get("error")
    assert part["calls"] == 2  # both scenarios planned
    assert len(part["warnings"]) == 1 and "not usable" in part["warnings"][0], part
    assert str(unprivileged["paths"][name]) in part["warnings"][0]
    left = sorted(p.name for p in unprivileged["paths"][name].iterdir())
    assert left == (["keep"] if name == "foreign" else [])  # nothing written, nothing lost


def test_an_unwritable_output_folder_for_real(unprivileged):
    """ "CLI output paths: ... `--json` or `--plot` under ... an unwritable
    folder: check output paths before the work; any OSError on output is a clear message
    and exit 2." (test_cli_hardening simulates the permission; here it is real.)"""
    part = unprivileged["cli"]
    assert isinstance(part, list), part
    for (code, err), command in zip(part, ("plan", "plan", "map"), strict=True):
        assert code == 2, err
        assert err.startswith(f"trav-env {command}: error: ") and err.count("\n") == 1, err
        assert "is not writable" in err and str(unprivileged["paths"]["locked_out"]) in err
    assert list(unprivileged["paths"]["locked_out"].iterdir()) == []


# -- files written with the user's umask ------------------------------------------------------


@pytest.mark.parametrize("mask", [0o002, 0o022, 0o077])
def test_package_writers_follow_the_umask(tmp_path, mask):
    """ "Files the package writes are created with the user's umask
    (atomic_write's temp file must not leave them 0600)." """
    small = TraversabilityMap.perlin(octaves=2, seed=1, h=0.5, bounds=SMALL)[0]
    plan = StraightPlanner().plan(request_on(small))
    old = os.umask(mask)
    try:
        atomic_write(tmp_path / "raw.bin", lambda handle: handle.write(b"x"))
        small.save(tmp_path / "map.npz")
        plan.save(tmp_path / "plan.npz")
        PlanStore(tmp_path / "store").put("ab" * 32, plan)
    finally:
        os.umask(old)
    for path in (tmp_path / "raw.bin", tmp_path / "map.npz", tmp_path / "plan.npz"):
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask, path
    stored = PlanStore(tmp_path / "store").path("ab" * 32)
    assert stat.S_IMODE(stored.stat().st_mode) == 0o666 & ~mask
    assert not list(tmp_path.rglob("*.tmp"))


def request_on(m: TraversabilityMap) -> PlanRequest:
    """A plan request on map ``m``, from its first to its last node."""
    start, goal = np.array([m.x[0], m.y[0], 0.0]), np.array([m.x[-1], m.y[-1], 0.0])
    scenario = Scenario(m.terrain(), m, start, goal, "test")
    return PlanRequest(scenario, BSplineSurface.from_map(m), RobotLimits(), 0.05, 8.0, 12)
