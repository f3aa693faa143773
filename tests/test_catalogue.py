"""The hardening catalogue of issue 9: the items that no other test file pins.

Each test quotes its catalogue item. What is pinned elsewhere (output paths and Ctrl-C of
the CLI, ``--solver``, the CLI's size limits, the plan store's own unit tests, the
layering) stays in ``test_cli_hardening.py``, ``test_plan_cache.py``, ``test_env.py``,
``test_maps.py`` and ``test_layering.py``; these add the env-level and the unprivileged
(really read-only, really foreign) cases, and the values that had no test.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import shutil
import stat
import struct
import subprocess
import sys
import tempfile
import time
import warnings
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import trav_env  # noqa: F401  (registers the environments)
from trav_env.baselines.ipopt import IpoptConfig
from trav_env.baselines.scvx import SCvxPlanner
from trav_env.baselines.scvx.algorithm import MAX_SUBSTEPS
from trav_env.envs.config import TRAVNAV_SCHEMA, make_config
from trav_env.envs.travtrack import TRAVTRACK_SCHEMA
from trav_env.fileio import atomic_write
from trav_env.maps import PerlinTerrain, TraversabilityMap
from trav_env.plan_store import DEFAULT_MAX_BYTES, PlanStore, plan_key
from trav_env.plans import PlanRequest, PlanResult, PlanStatus, plan_defect
from trav_env.robot import RobotLimits
from trav_env.scenarios import Scenario
from trav_env.spline import BSplineSurface
from trav_env.training.cli import main

REPO = Path(__file__).resolve().parents[1]
NAV = "trav_env:TravNav-v1"
TRACK = "trav_env.baselines:TravTrack-v1"
SMALL = (-2.0, 2.0, -1.5, 1.5)


class StraightPlanner:
    """A reference planner that serves any request: a straight line from the start to the
    goal at constant speed, heading held (cheap; its plans pass ``check_serves``)."""

    calls = 0

    @property
    def settings(self):
        return {"planner": "straight-line"}

    def plan(self, request):
        type(self).calls += 1
        n, tf = int(request.num_intervals), float(request.final_time)
        start = np.asarray(request.scenario.start, float)
        goal = np.asarray(request.scenario.goal, float)
        s = np.linspace(0.0, 1.0, n + 1)[:, None]
        X = np.column_stack([(1 - s) * start[:2] + s * goal[:2], np.full(n + 1, start[2])])
        speed = float(np.hypot(*(goal[:2] - start[:2]))) / tf
        U = np.column_stack([np.full(n + 1, speed), np.zeros(n + 1)])
        t = np.linspace(0.0, tf, n + 1)
        return PlanResult(PlanStatus.CONVERGED, "straight", t, X, U, 0.0, 1, 0.0)


def one_line_error(capsys, command: str) -> str:
    err = capsys.readouterr().err
    assert err.startswith(f"trav-env {command}: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    return err


def make_track(cache_dir, **config):
    """TravTrack-v1 through gym.make, its references from a counted :class:`StraightPlanner`."""
    config.setdefault("scenario", "paper")
    return gym.make(TRACK, planner=StraightPlanner(), plan_cache_dir=str(cache_dir), **config)


def runtime_warnings(caught) -> list[str]:
    return [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]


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
    base = Path(tempfile.mkdtemp(prefix="trav-env-catalogue-"))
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
    """Catalogue: "`import trav_env` where the home folder is not writable and the package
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
    """Catalogue: "Plan cache (... TravTrack-v1 via config key plan_cache_dir): a read-only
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
    """Catalogue: "CLI output paths: ... `--json` or `--plot` under ... an unwritable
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
    """Catalogue: "Files the package writes are created with the user's umask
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


# -- the plan cache of TravTrack-v1 -----------------------------------------------------------


@pytest.mark.parametrize("where", ["file", "file/plans"])
def test_a_plan_cache_dir_that_is_a_file_warns_once_and_plans(tmp_path, where):
    """Catalogue: "Plan cache ...: a `plan_cache_dir` that is a file ...: the env warns once
    and plans without caching, never raises." """
    (tmp_path / "file").write_text("not a folder")
    StraightPlanner.calls = 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = make_track(tmp_path / where, scenario="random")
        env.reset(seed=0)
        env.step(env.action_space.sample())
        env.reset(seed=1)
    messages = runtime_warnings(caught)
    assert len(messages) == 1 and "not usable" in messages[0] and "file" in messages[0]
    assert StraightPlanner.calls == 2
    assert (tmp_path / "file").read_text() == "not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def _only_entry(folder: Path) -> Path:
    entries = list(folder.glob("*.npz"))
    assert len(entries) == 1, entries
    return entries[0]


def test_a_folder_where_an_entry_should_be_warns_once_and_plans(tmp_path):
    """Catalogue: "Plan cache ...: a folder where an entry should be: the env warns once and
    plans without caching, never raises." """
    make_track(tmp_path, scenario="random").reset(seed=0)
    entry = _only_entry(tmp_path)
    entry.unlink()
    entry.mkdir()
    StraightPlanner.calls = 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = make_track(tmp_path, scenario="random")
        env.reset(seed=0)  # the entry that is a folder
        env.step(env.action_space.sample())
        env.reset(seed=1)  # another scenario: the disk is not tried again
    messages = runtime_warnings(caught)
    assert len(messages) == 1 and "not usable" in messages[0], messages
    assert StraightPlanner.calls == 2 and env.unwrapped.reference is not None
    assert entry.is_dir() and list(tmp_path.glob("*.npz")) == [entry]  # left as it was


def test_an_entry_whose_metadata_is_not_an_object_is_replaced(tmp_path):
    """Catalogue: "Plan cache ...: an entry whose metadata is not an object ...: never
    raises" (a bad entry is a miss: planned again and replaced by a valid one)."""
    env = make_track(tmp_path)
    env.reset(seed=0)
    entry = _only_entry(tmp_path)
    request = env.unwrapped.plan_request()
    np.savez(
        entry, meta=np.array("[1, 2, 3]"), t=np.zeros(3), X=np.zeros((3, 3)), U=np.zeros((3, 2))
    )
    StraightPlanner.calls = 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fresh = make_track(tmp_path)
        fresh.reset(seed=0)
    assert StraightPlanner.calls == 1
    key = plan_key(request, StraightPlanner().settings)
    stored = PlanStore(tmp_path).get(key, request)
    assert stored is not None and stored.X.tobytes() == fresh.unwrapped.reference.X.tobytes()


@pytest.mark.parametrize("poison", ["start", "goal", "horizon", "dynamics"])
def test_a_poisoned_entry_is_replaced_not_served(tmp_path, poison):
    """Catalogue: "A cached plan is checked against the scenario it claims to serve before
    use; a poisoned entry is replaced, not served." """
    env = make_track(tmp_path)
    env.reset(seed=0)
    true_reference = env.unwrapped.reference
    entry = _only_entry(tmp_path)
    plan, meta = PlanResult.load(entry)
    defect = plan_defect(plan)
    if poison == "start":
        plan.X[0, :2] += 0.5
    elif poison == "goal":
        plan.X[-1, :2] -= 0.5
    elif poison == "horizon":
        plan.t = plan.t * 1.25
    else:  # bent between the ends, with the old defect on record
        plan.X[10, :2] += 0.3
    plan.save(entry, key=meta["key"], defect=defect if poison == "dynamics" else plan_defect(plan))
    StraightPlanner.calls = 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fresh = make_track(tmp_path)
        fresh.reset(seed=0)
    assert StraightPlanner.calls == 1  # planned again, the entry not served
    assert fresh.unwrapped.reference.X.tobytes() == true_reference.X.tobytes()
    replaced, _ = PlanResult.load(entry)
    assert replaced.X.tobytes() == true_reference.X.tobytes()


def test_orphan_temp_files_of_a_killed_writer_are_removed_at_make(tmp_path):
    """Catalogue: "Orphan temp files from a killed writer are cleaned up." """
    orphan, live = tmp_path / ".abc.npz.x1.tmp", tmp_path / ".abd.npz.x2.tmp"
    for path in (orphan, live):
        path.write_bytes(b"half a plan")
    os.utime(orphan, (time.time() - 3600, time.time() - 3600))
    make_track(tmp_path)
    assert not orphan.exists() and live.exists()  # a fresh one may be a live writer's


def test_the_cache_size_bound_has_a_documented_default_and_is_configurable(tmp_path):
    """Catalogue: "The cache has a size bound (oldest entries evicted; documented default,
    configurable)." """
    option = TRAVTRACK_SCHEMA.options["plan_cache_max_mb"]
    assert option.default * 2**20 == DEFAULT_MAX_BYTES == 256 * 2**20
    assert "plan_cache_max_mb" in TRAVTRACK_SCHEMA.describe() and "oldest" in option.doc
    with pytest.raises(ValueError, match="plan_cache_max_mb"):
        make_track(tmp_path, plan_cache_max_mb=0.0)
    probe = make_track(tmp_path / "probe", scenario="random")
    probe.reset(seed=0)
    size = _only_entry(tmp_path / "probe").stat().st_size
    bound = 2.5 * size
    env = make_track(tmp_path / "bounded", scenario="random", plan_cache_max_mb=bound / 2**20)
    order = []
    for seed in range(5):
        env.reset(seed=seed)
        key = plan_key(env.unwrapped.plan_request(), StraightPlanner().settings)
        os.utime(tmp_path / "bounded" / f"{key}.npz", (1e9 + seed, 1e9 + seed))
        order.append(key)
    files = list((tmp_path / "bounded").glob("*.npz"))
    assert sum(p.stat().st_size for p in files) <= bound
    assert {p.stem for p in files} == set(order[-2:])  # the oldest evicted


# -- TraversabilityMap.load -------------------------------------------------------------------


@pytest.fixture(scope="module")
def map_bytes(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("map") / "good.npz"
    TraversabilityMap.perlin(octaves=3, seed=8, h=0.25, bounds=SMALL)[0].save(path)
    return path.read_bytes()


def _load_error(path: Path) -> str:
    with pytest.raises(ValueError) as info:
        TraversabilityMap.load(path)
    assert path.name in str(info.value)
    return str(info.value)


def test_load_truncated_archives_name_the_file(tmp_path, map_bytes):
    """Catalogue: "`TraversabilityMap.load`: truncated ... archives ...: a ValueError naming
    the file." """
    for cut in sorted({0, 1, 30, 100, *range(0, len(map_bytes), len(map_bytes) // 9)[1:]}):
        path = tmp_path / f"cut{cut}.npz"
        path.write_bytes(map_bytes[:cut])
        _load_error(path)
    path = tmp_path / "last.npz"
    path.write_bytes(map_bytes[:-1])
    _load_error(path)


def test_load_corrupt_archives_name_the_file(tmp_path, map_bytes):
    """Catalogue: "`TraversabilityMap.load`: ... corrupt archives ...: a ValueError naming the
    file." (every byte of the zip directory, and the data of a stored and a deflated archive:
    zipfile's own NotImplementedError, RuntimeError and zlib.error included)"""
    path = tmp_path / "corrupt.npz"

    def flipped(data: bytes, at: int, mask: int) -> Path:
        changed = bytearray(data)
        changed[at] ^= mask
        path.write_bytes(bytes(changed))
        return path

    for at in range(map_bytes.index(b"PK\x01\x02"), len(map_bytes)):  # directory, end record
        for mask in (0xFF, 0x01):
            try:
                TraversabilityMap.load(flipped(map_bytes, at, mask))
            except ValueError as err:  # some bytes (a date, a comment length) do no harm
                assert path.name in str(err), (at, mask, err)
    data_of_t = map_bytes.index(b"\x93NUMPY", map_bytes.index(b"T.npy")) + 200  # T's values
    _load_error(flipped(map_bytes, data_of_t, 0xFF))  # the CRC tells
    small = TraversabilityMap.perlin(octaves=3, seed=8, h=0.25, bounds=SMALL)[0]
    arrays = {"x": small.x, "y": small.y, "T": np.array(small.values), "params": np.array("{}")}
    np.savez_compressed(tmp_path / "deflated.npz", **arrays)
    deflated = (tmp_path / "deflated.npz").read_bytes()
    TraversabilityMap.load(tmp_path / "deflated.npz")  # readable as it is
    name_length, extra_length = struct.unpack("<HH", deflated[26:30])
    stream = 30 + name_length + extra_length
    for at in (stream, stream + 1, stream + 5):
        _load_error(flipped(deflated, at, 0xFF))


def test_load_an_npy_instead_of_an_npz(tmp_path):
    """Catalogue: "`TraversabilityMap.load`: ... a `.npy` instead of `.npz` ...: a ValueError
    naming the file." """
    np.save(tmp_path / "map.npy", np.zeros((5, 5)))
    assert "not an .npz archive" in _load_error(tmp_path / "map.npy")
    shutil.copy(tmp_path / "map.npy", tmp_path / "renamed.npz")
    assert "not an .npz archive" in _load_error(tmp_path / "renamed.npz")


def _npy_header(shape: tuple[int, ...], descr: str = "<f8") -> bytes:
    text = repr({"descr": descr, "fortran_order": False, "shape": shape}).encode()
    text += b" " * (63 - (len(text) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text


@pytest.mark.parametrize(
    "shape", [(10**6, 10**6), (2**62, 2**62), (2**61 + 1, 8), (2**32, 2**32, 2**32)]
)
def test_load_a_header_that_declares_a_huge_array(tmp_path, shape):
    """Catalogue: "`TraversabilityMap.load`: ... a header that declares a huge array: a
    ValueError naming the file." (products that wrap around int64 included)"""
    path = tmp_path / "huge.npz"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("T.npy", _npy_header(shape))
        archive.writestr("x.npy", _npy_header((4,)))
        archive.writestr("y.npy", _npy_header((4,)))
    message = _load_error(path)
    assert "declare" in message and "over the limit" in message, message


# -- config: values, limits, types ------------------------------------------------------------


def test_the_paper_scenario_with_other_bounds_is_rejected():
    """Catalogue: "Config ...: `scenario="paper"` with other `bounds` rejected." """
    with pytest.raises(ValueError, match=r"bounds=\(-5.0, 5.0, -5.0, 5.0\).*scenario='paper'"):
        gym.make(NAV, scenario="paper", bounds=(-5.0, 5.0, -5.0, 5.0))
    with pytest.raises(ValueError, match="scenario='paper'"):
        gym.make(NAV, scenario="paper", bounds=(-7.5, 7.5, -7.5, 7.0))
    env = gym.make(NAV, scenario="paper", bounds=(-7.5, 7.5, -7.5, 7.5))  # its own: fine
    env.reset(seed=0)


INF_VALUES = [
    ("final_time", 1e300),
    ("max_speed", 1e300),
    ("omega_max", 1e300),
    ("speed_gain", 1e300),
    ("time_limit", 1e300),
    ("patch_spacing", 1e300),
    ("coarse_patch_spacing", 1e300),
    ("goal_tolerance", 1e300),
    ("steering_bias", 1e300),
] + [
    (key, 1e308)
    for key in (
        "control_cost",
        "traversability_cost",
        "speed_excess_cost",
        "progress_reward",
        "success_reward",
        "nta_penalty",
        "out_of_bounds_penalty",
        "timeout_penalty",
    )
]


@pytest.mark.parametrize("key, value", INF_VALUES)
def test_values_that_would_make_spaces_or_rewards_inf_are_rejected(key, value):
    """Catalogue: "Config ...: values so large that spaces or rewards become inf
    (`final_time=1e300`, `max_speed=1e300`, weights 1e308) ...: documented upper limits
    checked at make ..." """
    with pytest.raises(ValueError, match=rf"invalid config {key}={value!r}".replace("+", r"\+")):
        gym.make(NAV, **{key: value})


@pytest.mark.parametrize(
    "key", ["tracking_cost", "heading_cost", "early_end_penalty", "tracking_clip", "grace_time"]
)
def test_travtrack_weights_that_would_make_rewards_inf_are_rejected(tmp_path, key):
    """Catalogue: "Config ...: weights 1e308 ...: documented upper limits checked at make." """
    with pytest.raises(ValueError, match=key):
        make_track(tmp_path, **{key: 1e308})
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("obs_mode", ["vector", "goal"])
def test_at_the_documented_limits_spaces_and_rewards_stay_finite(obs_mode):
    """Catalogue: "Config ...: values so large that spaces or rewards become inf ...:
    documented upper limits" (the limits themselves keep everything finite)."""
    weights = {
        key: TRAVNAV_SCHEMA.options[key].check.limits[1]
        for key, value in INF_VALUES
        if value == 1e308
    }
    config = {
        "final_time": 1000.0,
        "num_intervals": 10_000,
        "time_limit": 1e5,
        "max_speed": 100.0,
        "omega_max": 100.0,
        "speed_gain": 1000.0,
        "patch_size": 64,
        "patch_spacing": 100.0,
        "coarse_patch_size": 64,
        "coarse_patch_spacing": 100.0,
        **weights,
    }
    for key, value in config.items():  # they are the limits
        limits = getattr(TRAVNAV_SCHEMA.options[key].check, "limits", None)
        assert limits is not None and limits[1] == value, key
    env = gym.make(NAV, obs_mode=obs_mode, **config)
    spaces = (
        env.observation_space.spaces.values() if obs_mode == "goal" else [env.observation_space]
    )
    for space in spaces:
        assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    for _ in range(30):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        assert math.isfinite(reward) and env.observation_space.contains(obs)
        if terminated or truncated:
            break


def test_the_largest_random_bounds_keep_the_spaces_finite():
    """Catalogue: "Config ...: values so large that spaces ... become inf ...: checked at
    make" (bounds: the Perlin range is checked at make, and what passes stays finite)."""
    b = 1.6e10  # octaves 1 at scale 1000 m: the lattice coordinate stays below 2^24
    env = gym.make(NAV, bounds=(-b, b, -b, b), h=b / 50, octaves=1, terrain_scale=1000.0)
    assert np.all(np.isfinite(env.observation_space.low))
    assert np.all(np.isfinite(env.observation_space.high))
    env.reset(seed=0)
    _, reward, *_ = env.step(env.action_space.sample())
    assert math.isfinite(reward)
    for bounds in ((-1e39, 1e39, -1e39, 1e39), (-1e300, 1e300, -1e300, 1e300)):
        with pytest.raises(ValueError, match=r"bounds \(-1e\+(39|300)") as info:
            gym.make(NAV, bounds=bounds, h=bounds[1] / 50)
        assert "NaN" not in str(info.value) and " inf" not in str(info.value)


@pytest.mark.parametrize(
    "key, value, match",
    [
        ("h", 1e-3, "MAX_GRID_NODES"),
        ("patch_size", 10**5, "at most 64"),
        ("coarse_patch_size", 10**5, "at most 64"),
        ("render_size", 20000, r"in \[16, 4096\]"),
        ("num_intervals", 10**7, "at most 10000"),
        ("episode_pool", 10**12, "at most 1e+07"),
        ("terrain_bank", 10**6, "at most 100000"),
        ("octaves", 150, "at most 12"),
        ("time_limit", 1e6, "at most 100000"),
    ],
)
def test_sizes_that_exhaust_memory_or_time_are_rejected_at_make(key, value, match):
    """Catalogue: "Config ...: sizes that exhaust memory or time (`h=1e-3`,
    `patch_size=10**5`, `render_size=20000` ...): documented upper limits checked at make
    ..." """
    started = time.perf_counter()
    with pytest.raises(ValueError, match=rf"{key}={value!r}.*{match}".replace("+", r"\+")):
        gym.make(NAV, **{key: value})
    assert time.perf_counter() - started < 2.0


@pytest.mark.parametrize("key, value", [("preview_steps", 10**6), ("preview_stride", 10**6)])
def test_travtrack_sizes_are_rejected_at_make(tmp_path, key, value):
    """Catalogue: "Config ...: sizes that exhaust memory or time ...: documented upper
    limits checked at make." """
    with pytest.raises(ValueError, match=rf"{key}={value}.*at most 100"):
        make_track(tmp_path, **{key: value})


def test_planner_substeps_have_a_documented_upper_limit(tmp_path):
    """Catalogue: "Config ...: planner `substeps=10**7`: documented upper limits checked at
    make ..." """
    for build in (
        lambda: SCvxPlanner(substeps=10**7),
        lambda: IpoptConfig(substeps=10**7),
        lambda: gym.make(TRACK, planner={"substeps": 10**7}, plan_cache_dir=str(tmp_path)),
    ):
        started = time.perf_counter()
        with pytest.raises(ValueError, match=r"substeps must be .*1000.*got 10000000"):
            build()
        assert time.perf_counter() - started < 5.0
    for bad in (0, -3, 2.5, True, "10"):
        with pytest.raises(ValueError, match="substeps"):
            SCvxPlanner(substeps=bad)
    assert MAX_SUBSTEPS == 1000
    assert SCvxPlanner(substeps=MAX_SUBSTEPS).config.substeps == MAX_SUBSTEPS
    assert SCvxPlanner(substeps=np.int64(12)).config.substeps == 12
    assert IpoptConfig(substeps=MAX_SUBSTEPS).substeps == MAX_SUBSTEPS


def test_numpy_scalars_are_accepted_where_a_float_or_int_is(tmp_path):
    """Catalogue: "`np.float32`/`np.int64` values are accepted where a float or int is." """
    config = {
        "final_time": np.float32(8.0),
        "num_intervals": np.int64(40),
        "max_speed": np.float32(5.0),
        "omega_max": np.float64(1.0),
        "h": np.float32(0.25),
        "octaves": np.int64(3),
        "terrain_scale": np.float32(4.0),
        "terrain_seeds": [np.int64(3), np.uint32(9)],
        "bounds": np.array([-5.0, 5.0, -5.0, 5.0], np.float32),
        "tau0": np.float32(0.25),
        "control_cost": np.float32(0.5),
        "patch_size": np.int64(7),
        "render_size": np.int32(64),
        "min_distance": np.int64(4),
        "time_limit": np.float32(12.0),
    }
    env = gym.make(NAV, render_mode="rgb_array", **config)
    c = env.unwrapped.config
    for key in config:
        value = c[key]
        if isinstance(value, (int, float)):
            assert type(value) in (int, float), (key, type(value))
    assert c["num_intervals"] == 40 and type(c["num_intervals"]) is int
    assert c["bounds"] == (-5.0, 5.0, -5.0, 5.0) and c["terrain_seeds"] == [3, 9]
    json.dumps({k: v for k, v in c.items() if k != "terrain_seeds"})  # plain Python values
    env.reset(seed=0)
    _, reward, *_ = env.step(np.array([0.5, 0.0], np.float32))
    assert math.isfinite(reward) and env.render().shape == (64, 64, 3)
    track = make_track(
        tmp_path,
        preview_steps=np.int64(3),
        grace_time=np.float32(1.0),
        plan_cache_max_mb=np.float32(1.0),
        plan_cache_disk=np.bool_(True),
    )
    track.reset(seed=0)
    assert track.unwrapped.config["preview_steps"] == 3


@pytest.mark.parametrize(
    "config, match",
    [
        ({"tau0": 0.0}, "tau0=0.0"),
        ({"border_margin": 7.4, "min_distance": 0.0}, "border_margin=7.4"),
        ({"border_margin": 7.5, "min_distance": 0.0}, "border_margin=7.5"),
        # the corners of the inner region are no grid nodes: 3.39 m apart at most, not 4.24
        (
            {"bounds": (-2.0, 2.0, -2.0, 2.0), "h": 0.4, "border_margin": 0.5, "min_distance": 4.0},
            "min_distance=4.0",
        ),
        ({"min_distance": 100.0}, "min_distance=100.0"),
        ({"bounds": (0.0, 1e20, 0.0, 1e20), "h": 1e18}, "bounds"),
        ({"bounds": (-1e5, 1e5, -1e5, 1e5), "h": 2000.0, "octaves": 12}, "octaves=12"),
    ],
)
def test_impossible_random_scenario_settings_raise_at_make(config, match):
    """Catalogue: "Impossible random-scenario settings raise ValueError at make, not
    RuntimeError at reset." """
    with pytest.raises(ValueError, match=match) as info:
        gym.make(NAV, **config)
    assert "no random scenario" in str(info.value) or "random terrains" in str(info.value)


def test_possible_random_scenario_settings_at_the_edge_are_accepted():
    """Catalogue: "Impossible random-scenario settings raise ValueError at make" (and only
    the impossible ones)."""
    env = gym.make(NAV, bounds=(-2.0, 2.0, -2.0, 2.0), h=0.4, border_margin=0.5, min_distance=2.0)
    env.reset(seed=0)
    gym.make(NAV, tau0=1e-3)  # a tiny tau0 may be unlucky, but it is not impossible
    gym.make(NAV, scenario="paper", tau0=0.0).reset(seed=0)  # the paper's draws nothing


@pytest.mark.parametrize(
    "seeds",
    [
        [2**63],
        [0, 2**64],
        (0, 2**63 + 1),
        (2**63, 2**63 + 2),
        range(2**63 - 1, 2**63 + 1),
        [np.uint64(2**63)],
        [-1],
        range(-1, 5),
    ],
)
def test_terrain_seeds_beyond_the_seed_range(seeds):
    """Catalogue: "`terrain_seeds` beyond the seed range [0, 2^63) ...: clear errors." """
    with pytest.raises(ValueError, match=r"invalid config terrain_seeds=.*2\^63"):
        gym.make(NAV, terrain_seeds=seeds)


def test_the_last_seed_of_the_range_works():
    """Catalogue: "`terrain_seeds` beyond the seed range [0, 2^63)" (its last seed is in)."""
    assert make_config({"terrain_seeds": (2**63 - 2, 2**63)})["terrain_seeds"] == range(
        2**63 - 2, 2**63
    )
    env = gym.make(NAV, terrain_seeds=[2**63 - 1])
    env.reset(seed=0)
    assert env.unwrapped.scenario.name == f"random-{2**63 - 1}"


@pytest.mark.parametrize("options", [[("start", (0, 0, 0))], "abc", ("start",), 3, b"{}"])
def test_reset_options_that_are_not_a_mapping(options):
    """Catalogue: "`reset(options=[...])` that is not a mapping ...: clear errors." """
    env = gym.make(NAV, scenario="paper")
    env.reset(seed=0)
    with pytest.raises(
        ValueError, match=f"reset options must be a mapping, got {type(options).__name__}"
    ):
        env.reset(seed=0, options=options)
    env.reset(seed=0, options={})  # still usable


@pytest.mark.parametrize("key", ["start", "goal"])
@pytest.mark.parametrize("value", ["abc", "1 2 3", [1, "2", 3], None, {"x": 1}])
def test_reset_endpoints_that_are_not_numbers_name_the_value(key, value):
    """Catalogue: "Errors that name the bad value: ... `start="abc"`." """
    env = gym.make(NAV, scenario="paper")
    env.reset(seed=0)
    with pytest.raises(ValueError) as info:
        env.reset(seed=0, options={key: value})
    assert str(info.value) == f"{key} must be 3 finite numbers (x, y, theta), got {value!r}"


@pytest.mark.parametrize(
    "action",
    [
        np.array([0.5 + 1j, 0.0]),
        np.array([0.5, 0.0], np.complex64),
        [0.5 + 0j, 0.0],
        np.array([0.5, 0.0], dtype=object),
        np.array([object(), 0.0], dtype=object),
        np.array(["0.5", "0"]),
        None,
        {"speed": 1.0},
    ],
    ids=["complex", "complex64", "py-complex", "object-floats", "object", "str", "None", "dict"],
)
def test_actions_that_are_complex_or_object_arrays(action):
    """Catalogue: "an action that is complex or an object array: clear errors." """
    env = gym.make(NAV, scenario="paper")
    env.reset(seed=0)
    state = env.unwrapped.state
    with pytest.raises(ValueError, match=r"action must be 2 finite real numbers.*got ") as info:
        env.step(action)
    assert "dtype" in str(info.value)
    np.testing.assert_array_equal(env.unwrapped.state, state)  # nothing moved
    assert env.unwrapped.time == 0.0
    env.step(np.array([0.5, 0.0], np.float32))  # and the env goes on


# -- step after the end -----------------------------------------------------------------------


def _run_to_the_end(env) -> None:
    for _ in range(10_000):
        *_, terminated, truncated, _ = env.step(np.array([1.0, 1.0], np.float32))
        if terminated or truncated:
            return
    raise AssertionError("the episode did not end")


@pytest.mark.parametrize("env_id", [NAV, TRACK])
def test_step_after_the_episode_ended_raises(env_id, tmp_path):
    """Catalogue: "`step` after an episode ended without `reset`: raises RuntimeError." """
    env = make_track(tmp_path) if env_id == TRACK else gym.make(env_id, scenario="paper")
    env.reset(seed=0)
    _run_to_the_end(env)
    end_state, end_time = env.unwrapped.state, env.unwrapped.time
    for _ in range(2):
        with pytest.raises(RuntimeError, match=r"episode has ended.*reset\(\)"):
            env.step(np.array([1.0, 0.0], np.float32))
    np.testing.assert_array_equal(env.unwrapped.state, end_state)
    assert env.unwrapped.time == end_time
    env.reset(seed=0)
    env.step(np.array([1.0, 0.0], np.float32))  # a reset starts a new episode


# -- errors that name the bad value -----------------------------------------------------------


@pytest.mark.parametrize("octaves", [150, 151, 1000, 5000])
def test_too_many_octaves_name_the_value(octaves, capsys):
    """Catalogue: "Errors that name the bad value: `octaves >= 150` ... (not "values contain
    NaN")." """
    for build in (
        lambda: PerlinTerrain(octaves=octaves, bounds=SMALL, h=0.25),
        lambda: TraversabilityMap.perlin(octaves=octaves, h=0.25, bounds=SMALL),
    ):
        with pytest.raises(ValueError, match=f"octaves={octaves}") as info:
            build()
        assert "NaN" not in str(info.value)
    assert main(["map", "--octaves", str(octaves), "--h", "0.5"]) == 2
    err = one_line_error(capsys, "map")
    assert f"octaves={octaves}" in err and "NaN" not in err


@pytest.mark.parametrize("extent", [1e20, 1e300])
def test_huge_bounds_name_the_value(extent, capsys):
    """Catalogue: "Errors that name the bad value: ... huge bounds (not "values contain
    NaN")." """
    bounds = (0.0, extent, 0.0, extent)
    with pytest.raises(ValueError, match=f"{extent:g}".replace("+", r"\+")) as info:
        TraversabilityMap.perlin(octaves=4, h=extent / 100, bounds=bounds)
    assert "NaN" not in str(info.value)
    argv = ["map", "--bounds", "0", repr(extent), "0", repr(extent), "--h", repr(extent / 100)]
    assert main(argv) == 2
    err = one_line_error(capsys, "map")
    assert f"{extent:g}" in err and "NaN" not in err
    assert main(["map", "--bounds", "0", repr(extent), "0", repr(extent)]) == 2
    err = one_line_error(capsys, "map")
    assert f"{extent:g}" in err and "NaN" not in err
