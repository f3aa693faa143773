"""The command line's hardening: output paths checked before any work, upper limits,
clear one-line errors, Ctrl-C, and files written atomically with the user's umask."""

from __future__ import annotations

import errno
import os
import signal
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

import trav_env.training.cli as cli
from trav_env import fileio
from trav_env.fileio import atomic_savefig, atomic_write, check_writable_file, check_writable_folder
from trav_env.maps import MAX_GRID_NODES, TraversabilityMap, elevation_to_traversability
from trav_env.scenarios import check_endpoint
from trav_env.training.cli import build_parser, main

REPO = Path(__file__).resolve().parents[1]
SMALL_MAP = ["map", "--h", "0.25", "--bounds", "-2", "2", "-1.5", "1.5", "--oversample", "1"]
QUICK_PLAN = ["plan", "--tf", "8", "--num-intervals", "10"]
PLAN_4 = ["plan", "--tf", "8", "9", "10", "11"]  # seconds of planning: time to press Ctrl-C


def one_line_error(capsys, command: str) -> str:
    """The captured stderr, checked to be one ``trav-env <command>: error: ...`` line."""
    captured = capsys.readouterr()
    err = captured.err
    assert err.startswith(f"trav-env {command}: error: ") and err.endswith("\n"), err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def png_header(width: int, height: int) -> bytes:
    """A grayscale PNG that declares ``width x height`` pixels and holds no pixel data: the
    size is readable from its header, decoding it fails."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b""))
        + chunk(b"IEND", b"")
    )


@pytest.fixture
def umask_027():
    old = os.umask(0o027)
    try:
        yield
    finally:
        os.umask(old)


# -- 1. output paths, checked before any work ------------------------------------------------


@pytest.fixture
def places(tmp_path):
    """A file, a folder, and a folder with a folder where a demo figure goes."""
    (tmp_path / "file.txt").write_text("keep me")
    (tmp_path / "folder").mkdir()
    (tmp_path / "taken" / "maps.png").mkdir(parents=True)
    return tmp_path


@pytest.mark.parametrize(
    "argv, command, match",
    [
        (["plan", "--json", "folder"], "plan", "'folder' is a folder"),
        (["plan", "--json", "file.txt/out.json"], "plan", "'file.txt' is a file, not a folder"),
        (["plan", "--plot", "file.txt"], "plan", "'file.txt' is a file; give a folder"),
        (["plan", "--plot", "file.txt/figs"], "plan", "'file.txt' is a file, not a folder"),
        (["map", "--out", "file.txt/m.npz"], "map", "'file.txt' is a file, not a folder"),
        (["map", "--out", "folder"], "map", "'folder' is a folder"),
        (["map", "--plot", "file.txt/m.png"], "map", "'file.txt' is a file, not a folder"),
        (["map", "--plot", "folder/a/b/m.png", "--out", "file.txt/x.npz"], "map", "file.txt"),
        (["rollout", "--plot", "file.txt/r.png"], "rollout", "'file.txt' is a file, not a folder"),
        (["demo", "--out", "file.txt"], "demo", "file.txt"),
        (["demo", "--out", "file.txt/sub"], "demo", "'file.txt' is a file, not a folder"),
        (["demo", "--out", "taken"], "demo", "maps.png' is a folder"),
    ],
)
def test_bad_output_paths_fail_before_any_work(argv, command, match, places, monkeypatch, capsys):
    monkeypatch.chdir(places)
    before = sorted(p.relative_to(places) for p in places.rglob("*"))
    assert main(argv) == 2
    err = one_line_error(capsys, command)
    assert match in err
    assert sorted(p.relative_to(places) for p in places.rglob("*")) == before
    assert (places / "file.txt").read_text() == "keep me"


def test_device_output_is_refused(capsys):
    if not Path("/dev/null").exists():
        pytest.skip("no /dev/null")
    assert main([*SMALL_MAP, "--out", "/dev/null"]) == 2
    assert "not a regular file" in one_line_error(capsys, "map")
    assert Path("/dev/null").is_char_device()


def test_unwritable_folder_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    real_access = os.access
    # root may write anywhere: simulate the permission check's answer for this folder
    monkeypatch.setattr(
        fileio.os,
        "access",
        lambda path, mode, **kw: False if Path(path) == locked else real_access(path, mode, **kw),
    )
    for argv, command in (
        (["plan", "--json", str(locked / "plans.json")], "plan"),
        (["plan", "--plot", str(locked / "figs")], "plan"),
        (["plan", "--plot", str(locked)], "plan"),
        (["map", "--out", str(locked / "m.npz")], "map"),
        (["demo", "--out", str(locked)], "demo"),
    ):
        assert main(argv) == 2
        assert "is not writable" in one_line_error(capsys, command)
    assert list(locked.iterdir()) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_really_read_only_folder(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    try:
        assert main([*SMALL_MAP, "--out", str(locked / "m.npz")]) == 2
        assert "not writable" in one_line_error(capsys, "map")
    finally:
        locked.chmod(0o700)


def test_check_writable_helpers(tmp_path):
    (tmp_path / "f").write_text("x")
    assert check_writable_file(tmp_path / "new" / "deeper" / "a.json", "--json").name == "a.json"
    assert check_writable_file(tmp_path / "f", "--json") == tmp_path / "f"  # replaced on write
    assert check_writable_folder(tmp_path / "new" / "figs", "--plot") == tmp_path / "new" / "figs"
    assert check_writable_folder(tmp_path, "--plot") == tmp_path
    with pytest.raises(ValueError, match=r"--json .* is a folder"):
        check_writable_file(tmp_path, "--json")
    with pytest.raises(ValueError, match="is a file, not a folder"):
        check_writable_file(tmp_path / "f" / "a.json", "--json")
    with pytest.raises(ValueError, match=r"--plot .* is a file; give a folder"):
        check_writable_folder(tmp_path / "f", "--plot")
    with pytest.raises(ValueError, match="is a file, not a folder"):
        check_writable_folder(tmp_path / "f" / "figs", "--plot")
    # nothing was created by the checks
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]


# -- errors while writing: one line naming the path, the old file intact ---------------------


def test_failing_write_keeps_the_old_file_and_names_the_path(tmp_path, monkeypatch, capsys):
    out = tmp_path / "map.npz"
    out.write_bytes(b"the previous map")

    def disk_full(handle, **arrays):
        handle.write(b"half a map")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", disk_full)
    assert main([*SMALL_MAP, "--out", str(out)]) == 2
    err = one_line_error(capsys, "map")
    assert f"{str(out)!r}: No space left on device" in err
    assert out.read_bytes() == b"the previous map"
    assert [p.name for p in tmp_path.iterdir()] == ["map.npz"]  # no temporary left


def test_failing_figure_keeps_the_old_file(tmp_path, monkeypatch, capsys):
    png = tmp_path / "map.png"
    png.write_bytes(b"the previous figure")
    real_savefig = Figure.savefig

    def breaks_half_way(self, fname, **kwargs):
        if isinstance(fname, (str, os.PathLike)):  # a direct write would clobber the file
            Path(fname).write_bytes(b"half a figure")
        else:
            fname.write(b"half a figure")
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(Figure, "savefig", breaks_half_way)
    assert main([*SMALL_MAP, "--plot", str(png)]) == 2
    assert f"{str(png)!r}: Input/output error" in one_line_error(capsys, "map")
    assert png.read_bytes() == b"the previous figure"
    assert [p.name for p in tmp_path.iterdir()] == ["map.png"]
    monkeypatch.setattr(Figure, "savefig", real_savefig)
    assert main([*SMALL_MAP, "--plot", str(png)]) == 0
    with Image.open(png) as image:
        assert image.format == "PNG"


def test_failing_json_write_after_planning_keeps_the_old_file(tmp_path, monkeypatch, capsys):
    out = tmp_path / "plans.json"
    out.write_text("[]")

    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(fileio.os, "fsync", no_space)
    assert main([*QUICK_PLAN, "--json", str(out)]) == 2
    assert f"{str(out)!r}: No space left on device" in capsys.readouterr().err
    assert out.read_text() == "[]"
    assert [p.name for p in tmp_path.iterdir()] == ["plans.json"]


def test_interrupted_write_keeps_the_old_file(tmp_path, monkeypatch, capsys):
    out = tmp_path / "map.npz"
    out.write_bytes(b"old")

    def interrupted(handle, **arrays):
        handle.write(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez", interrupted)
    assert main([*SMALL_MAP, "--out", str(out)]) == 130
    assert capsys.readouterr().err == "trav-env map: interrupted\n"
    assert out.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["map.npz"]


def test_oserror_in_any_command_is_one_line(monkeypatch, capsys):
    import trav_env.training.commands.plan as plan

    def denied(args):
        raise PermissionError(errno.EACCES, "Permission denied", "/somewhere/plans.json")

    monkeypatch.setattr(plan, "run", denied)
    assert main(["plan"]) == 2
    assert "'/somewhere/plans.json': Permission denied" in one_line_error(capsys, "plan")


# -- 2. Ctrl-C -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, module, name",
    [(["plan"], "plan", "plan"), (["bench", "spline"], "bench_spline", "bench spline")],
)
def test_keyboard_interrupt_exits_130(argv, module, name, monkeypatch, capsys):
    import importlib

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(
        importlib.import_module(f"trav_env.training.commands.{module}"), "run", interrupted
    )
    assert main(argv) == 130
    assert capsys.readouterr().err == f"trav-env {name}: interrupted\n"


def test_sigint_during_planning_exits_130_without_traceback(tmp_path):
    out = tmp_path / "plans.json"
    out.write_text("[]")
    process = subprocess.Popen(
        [sys.executable, "-u", "-m", "trav_env.training.cli", *PLAN_4, "--json", str(out)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a shell's background job ignores SIGINT, and a child would inherit that
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        for line in process.stdout:
            if line.startswith("tf [s]"):  # the table's header: planning starts now
                break
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 130
    assert err == "trav-env plan: interrupted\n"
    assert out.read_text() == "[]"  # nothing half-written
    assert [p.name for p in tmp_path.iterdir()] == ["plans.json"]


# -- 3. --solver -----------------------------------------------------------------------------


def test_unknown_solver_is_rejected_at_parse_time(capsys):
    with pytest.raises(SystemExit) as info:
        main(["plan", "--solver", "FOO"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "--solver" in err and "'FOO'" in err and "CLARABEL" in err and "ECOS" in err
    assert build_parser(["plan"]).parse_args(["plan", "--solver", "ecos"]).solver == "ECOS"
    assert build_parser(["plan"]).parse_args(["plan", "--solver", "Clarabel"]).solver == "CLARABEL"


# -- 4. and 5. limits and values, checked before any work ------------------------------------


@pytest.mark.parametrize(
    "argv, match",
    [
        (["map", "--h", "0.003"], "MAX_GRID_NODES = 4194304"),
        (["map", "--h", "nan"], "--h must be a finite number"),
        (["map", "--scenario", "paper", "--h", "0.003"], "MAX_GRID_NODES"),
        (["map", "--oversample", "65"], "--oversample must be <= 64"),
        (["map", "--oversample", "0"], "--oversample must be >= 1, got 0"),
        (["map", "--h", "0.01", "--oversample", "8"], "MAX_DENSE_POINTS = 16777216"),
        (["map", "--seed", "-1"], "--seed must be a non-negative integer, got -1"),
        (["map", "--scale", "inf"], "--scale must be a finite number, got inf"),
        (["map", "--height-range", "nan", "1"], "--height-range"),
        (["map", "--octaves", *map(str, range(1, 26))], "at most 24 maps"),
        (["map", "--out", "m.png", "--plot", "./m.png"], "name the same file"),
        (["spline-error", "--h", "0.5", "0.25", "--oversample", "1000000"], "<= 64"),
        (["spline-error", "--h", "0.02", "0.01", "--oversample", "8"], "MAX_DENSE_POINTS"),
        (["spline-error", "--h", "0.5", "0.25", "--seed", "-2"], "--seed"),
        (["spline-error", "--h", "0.5", "0.25", "--scale", "nan"], "--scale"),
        (["plan", "--smoothing", "1e9"], "--smoothing must be <= 15 m"),
        (["plan", "--smoothing", "nan"], "--smoothing must be a finite number"),
        (["plan", "--smoothing", "-0.5"], "--smoothing must be >= 0 m, got -0.5"),
        (["plan", "--tf", "nan"], "--tf values must be positive finite seconds, got nan"),
        (["plan", "--tf", "8", "inf"], "got inf"),
        (["plan", "--tf", "0"], "got 0"),
        (["plan", "--seed", "-1"], "--seed must be a non-negative integer, got -1"),
        (["plan", "--num-intervals", "1"], "--num-intervals must be >= 2, got 1"),
        (["plan", "--num-intervals", "100000"], "--num-intervals must be <= 1000"),
        (["plan", "--verify-substeps", "0"], "--verify-substeps must be >= 1, got 0"),
        (["plan", "--verify-substeps", "1000000"], "--verify-substeps must be <= 1000"),
        (["rollout", "--tf", "nan"], "--tf"),
        (["rollout", "--tf", "inf"], "--tf"),
        (["demo", "--episodes", "0"], "--episodes must be >= 1, got 0"),
        (["bench", "spline", "--points", "100000000"], "--points must be <= 10000000"),
        (["bench", "spline", "--repeats", "0"], "--repeats must be >= 1"),
        (["bench", "spline", "--repeats", "100000"], "--repeats must be <= 1000"),
        (["bench", "spline", "--seed", "-1"], "--seed must be >= 0, got -1"),
        (["bench", "env", "--steps", "10000000"], "--steps must be <= 1000000"),
        (["bench", "env", "--rounds", "0"], "--rounds must be >= 1"),
        (["bench", "env", "--rounds", "1000"], "--rounds must be <= 100"),
        (["bench", "env", "--resets", "1000000"], "--resets must be <= 10000"),
        (["bench", "env", "--seed", "-1"], "--seed must be >= 0"),
        (["bench", "planner", "--repeats", "100000"], "--repeats must be <= 1000"),
        (["bench", "planner", "--robustness", "-1"], "--robustness must be >= 0"),
        (["bench", "planner", "--robustness", "100000"], "--robustness must be <= 1000"),
        (["bench", "fidelity", "--reference-step", "0"], "--reference-step must be >= 1e-05 s"),
        (["bench", "fidelity", "--reference-step", "-0.001"], "--reference-step must be >= 1e-05"),
        (["bench", "fidelity", "--reference-step", "1"], "--reference-step must be <= 0.01 s"),
        (["bench", "fidelity", "--reference-step", "nan"], "--reference-step must be a finite"),
        (["bench", "fidelity", "--reference-step", "3e-3"], "divide the control period 0.2 s"),
        (["bench", "fidelity", "--seed", "-1"], "--seed must be >= 0, got -1"),
        (["bench", "fidelity", "--episodes", "0"], "--episodes must be >= 1, got 0"),
        (["bench", "fidelity", "--episodes", "10000000"], "--episodes must be <= 1000000"),
    ],
)
def test_limits_and_bad_values(argv, match, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    command = " ".join(argv[:2]) if argv[0] == "bench" else argv[0]
    assert main(argv) == 2
    assert match in one_line_error(capsys, command)
    assert list(tmp_path.iterdir()) == []


def test_limit_messages_name_the_limit(capsys):
    assert main(["plan", "--smoothing", "1e9"]) == 2
    err = one_line_error(capsys, "plan")
    assert "the size of the domain" in err and "1e+09" in err
    assert main(["spline-error", "--h", "0.5", "0.25", "--oversample", "1000000"]) == 2
    err = one_line_error(capsys, "spline-error")
    assert "MAX_OVERSAMPLE" in err and "1000000" in err


def test_huge_image_is_refused_from_its_header(tmp_path, capsys):
    big = tmp_path / "big.png"
    big.write_bytes(png_header(12000, 12000))  # 144 M pixels, a few bytes on disk
    with pytest.raises(ValueError, match=r"12000 x 12000 image .* MAX_GRID_NODES"):
        TraversabilityMap.from_image(big, (0, 1, 0, 1))
    side = int(np.sqrt(MAX_GRID_NODES)) + 1  # just over the limit
    (tmp_path / "over.png").write_bytes(png_header(side, side))
    with pytest.raises(ValueError, match="MAX_GRID_NODES"):
        TraversabilityMap.from_image(tmp_path / "over.png", (0, 1, 0, 1), kind="dem")
    assert main(["map", "--image", str(big), "--bounds", "0", "1", "0", "1"]) == 2
    assert "12000 x 12000" in one_line_error(capsys, "map")
    # beyond PIL's own bomb limit too (it raises at open)
    (tmp_path / "bomb.png").write_bytes(png_header(20000, 20000))
    with pytest.raises(ValueError, match="MAX_GRID_NODES"):
        TraversabilityMap.from_image(tmp_path / "bomb.png", (0, 1, 0, 1))


def test_image_arguments_and_elevation_limits(tmp_path):
    Image.fromarray(np.zeros((5, 5), np.uint8)).save(tmp_path / "ok.png")
    with pytest.raises(ValueError, match="height_range must be 2 finite heights"):
        TraversabilityMap.from_image(tmp_path / "ok.png", (0, 1, 0, 1), "dem", (0.0, np.nan))
    with pytest.raises(ValueError, match="height_range"):
        TraversabilityMap.from_image(tmp_path / "ok.png", (0, 1, 0, 1), "dem", "ab")
    with pytest.raises(ValueError, match="unknown DEM limits \\['slope'\\]"):
        TraversabilityMap.from_image(tmp_path / "ok.png", (0, 1, 0, 1), "dem", slope=0.3)
    with pytest.raises(ValueError, match="MAX_GRID_NODES"):
        elevation_to_traversability(np.zeros((2049, 2049)), 0.1)
    with pytest.raises(ValueError, match=r"h must be a positive number of metres, got '0\.1'"):
        elevation_to_traversability(np.zeros((4, 4)), "0.1")
    with pytest.raises(ValueError, match="heights must be a 2-D grid of numbers"):
        elevation_to_traversability([[0, 1], [0]], 0.1)
    with pytest.raises(ValueError, match="2 NaN or infinite"):
        elevation_to_traversability(np.array([[0, np.nan], [np.inf, 0]]), 0.1)


class _FlatTerrain:
    bounds = (-1.0, 1.0, -1.0, 1.0)

    def value_at(self, x: float, y: float) -> float:
        return 0.0


@pytest.mark.parametrize(
    "point",
    ["abc", "1 2 3", b"123", None, [1, 2], [1, 2, 3, 4], [[1, 2, 3]], [[1, 2], 3],
     ["1", "2", "3"], [1, 2, None], {"x": 1}, [np.nan, 0, 0], [0, np.inf, 0], 5.0],
)  # fmt: skip
def test_check_endpoint_names_the_bad_value(point):
    with pytest.raises(ValueError) as info:
        check_endpoint(point, _FlatTerrain(), _FlatTerrain.bounds, 0.9, "start")
    assert str(info.value) == f"start must be 3 finite numbers (x, y, theta), got {point!r}"


def test_check_endpoint_message_for_a_string_and_good_points():
    with pytest.raises(
        ValueError, match=r"^goal must be 3 finite numbers \(x, y, theta\), got 'abc'$"
    ):
        check_endpoint("abc", _FlatTerrain(), _FlatTerrain.bounds, 0.9, "goal")
    for good in ([0, 0, 0], (0.5, -0.5, 3.0), np.array([0.1, 0.2, 0.3], np.float32)):
        p = check_endpoint(good, _FlatTerrain(), _FlatTerrain.bounds, 0.9, "start")
        assert p.dtype == np.float64 and p.shape == (3,)
    with pytest.raises(ValueError, match="outside the map bounds"):
        check_endpoint([5, 0, 0], _FlatTerrain(), _FlatTerrain.bounds, 0.9, "start")


# -- 6. and 7. every file through an atomic write, with the user's umask ---------------------


def test_map_outputs_follow_the_umask(tmp_path, umask_027):
    out, png = tmp_path / "m.npz", tmp_path / "figs" / "m.png"
    assert main([*SMALL_MAP, "--out", str(out), "--plot", str(png)]) == 0
    assert out.stat().st_mode & 0o777 == 0o640
    assert png.stat().st_mode & 0o777 == 0o640
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["figs", "m.npz", "m.png"]


def test_rollout_and_demo_figures_follow_the_umask(tmp_path, umask_027, capsys):
    png = tmp_path / "rollout.png"
    png.write_bytes(b"old")
    png.chmod(0o600)
    assert main(["rollout", "--agent", "straight", "--plot", str(png)]) == 0
    with Image.open(png) as image:
        assert image.format == "PNG"
    assert png.stat().st_mode & 0o777 == 0o640  # a new file replaced the old one
    demo = tmp_path / "demo"
    argv = ["demo", "--agents", "straight", "--episodes", "1", "--workers", "1", "--out"]
    assert main([*argv, str(demo)]) == 0
    written = [p for p in demo.rglob("*") if p.is_file()]
    assert {"maps.png", "plans.json", "fig2_trajectories.png", "summary.md"} <= {
        p.name for p in written
    }
    for path in written:
        assert path.stat().st_mode & 0o777 == 0o640, path


def test_plan_json_follows_the_umask_and_comes_before_the_figures(tmp_path, umask_027, capsys):
    out = tmp_path / "plans.json"
    assert main([*QUICK_PLAN, "--json", str(out)]) == 0
    assert out.stat().st_mode & 0o777 == 0o640
    text = capsys.readouterr().out
    assert f"plans: {out}" in text


def test_atomic_savefig(tmp_path, umask_027):
    fig = Figure(figsize=(2, 2))
    fig.add_subplot().plot([0, 1], [1, 0])
    for name in ("a.png", "a.svg", "a.pdf"):
        atomic_savefig(fig, tmp_path / "sub" / name, dpi=50)
        assert (tmp_path / "sub" / name).stat().st_mode & 0o777 == 0o640
    assert (tmp_path / "sub" / "a.svg").read_bytes().lstrip().startswith(b"<?xml")
    with pytest.raises(ValueError, match="suffix"):
        atomic_savefig(fig, tmp_path / "nosuffix")
    # a symbolic link survives: its target is written
    target = tmp_path / "target.png"
    target.write_bytes(b"old")
    (tmp_path / "link.png").symlink_to(target)
    atomic_savefig(fig, tmp_path / "link.png", dpi=50)
    assert (tmp_path / "link.png").is_symlink()
    with Image.open(target) as image:
        assert image.format == "PNG"


def test_atomic_write_refuses_folders_and_devices(tmp_path):
    with pytest.raises(IsADirectoryError):
        atomic_write(tmp_path, lambda handle: handle.write(b"x"))
    if Path("/dev/null").exists():
        with pytest.raises(ValueError, match="not a regular file"):
            atomic_write("/dev/null", lambda handle: handle.write(b"x"))
    assert list(tmp_path.iterdir()) == []


def test_check_helpers_of_the_cli():
    assert cli.check_int(5, "--n", 1, 10) == 5
    assert cli.check_int(np.int64(5), "--n", 1) == 5 and cli.check_number(np.float32(2), "--x") == 2
    with pytest.raises(ValueError, match="--n must be <= 10 \\(why\\), got 11"):
        cli.check_int(11, "--n", 1, 10, "why")
    with pytest.raises(ValueError, match="--n must be an integer, got True"):
        cli.check_int(True, "--n", 0)
    assert cli.check_number(0.5, "--x", low=0, high=1) == 0.5
    with pytest.raises(ValueError, match="--x must be positive, got 0 m"):
        cli.check_number(0.0, "--x", positive=True, unit="m")
    with pytest.raises(ValueError, match="finite"):
        cli.check_number(float("-inf"), "--x")
