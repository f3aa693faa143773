"""Atomic writes (:mod:`trav_env.fileio`): the temporary files a killed writer leaves are
removed by the next process that writes into the folder (the re-run), a live writer's and
other files are kept, and errors name the user's path."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from trav_env import fileio
from trav_env.fileio import atomic_write, remove_stale_temporaries
from trav_env.training.cli import main

REPO = Path(__file__).resolve().parents[1]


def dead_pid() -> int:
    """The id of a process that has ended (and been reaped)."""
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait(timeout=60)
    return process.pid


def age(path: Path, seconds: float) -> None:
    then = time.time() - seconds
    os.utime(path, (then, then))


def temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


@pytest.fixture(autouse=True)
def _new_process(monkeypatch):
    """Each test writes as a new process would: no folder cleaned yet."""
    monkeypatch.setattr(fileio, "_CLEANED", set())


def test_a_write_uses_a_temporary_file_that_names_its_process(tmp_path, monkeypatch):
    seen = []
    real = tempfile.mkstemp

    def spy(**kwargs):
        fd, name = real(**kwargs)
        seen.append(Path(name).name)
        return fd, name

    monkeypatch.setattr(fileio.tempfile, "mkstemp", spy)
    atomic_write(tmp_path / "a.png", lambda h: h.write(b"x"))
    (name,) = seen
    assert name.startswith(f".a.png.{os.getpid()}.") and name.endswith(".tmp")
    assert temporaries(tmp_path) == []


def test_a_sigkilled_writer_s_temporary_is_removed_by_the_next_write(tmp_path):
    """A writer killed with SIGKILL in the middle of a write leaves its temporary file;
    the next process's write into the folder removes it."""
    target = tmp_path / "paths_test_3.png"
    ready = tmp_path / "ready"
    code = (
        "import sys, time, pathlib\n"
        "from trav_env.fileio import atomic_write\n"
        "def write(handle):\n"
        "    handle.write(b'half a figure')\n"
        "    handle.flush()\n"
        "    pathlib.Path(sys.argv[2]).write_text('x')\n"
        "    time.sleep(600)\n"
        "atomic_write(sys.argv[1], write)\n"
    )
    process = subprocess.Popen([sys.executable, "-c", code, str(target), str(ready)], cwd=REPO)
    try:
        deadline = time.monotonic() + 120
        while not ready.exists():
            assert process.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=60)
    finally:
        process.kill()
    (left,) = temporaries(tmp_path)
    assert left.startswith(f".paths_test_3.png.{process.pid}.")
    atomic_write(target, lambda h: h.write(b"a whole figure"))
    assert temporaries(tmp_path) == [] and target.read_bytes() == b"a whole figure"


def test_stale_temporaries_are_removed_and_live_ones_kept(tmp_path):
    dead, live = dead_pid(), os.getppid()
    (tmp_path / "old.png").write_bytes(b"png")
    stale = [
        f".out.png.{dead}.abc_1234.tmp",  # its writer is gone
        f".other.csv.{dead}.k1ll3d00.tmp",  # another file's, its writer gone too
        ".old.png.q7x_k2ab.tmp",  # an earlier version's, an hour old, its file there
        f".out.png.{live}.old12345.tmp",  # a running process, a day old: the id was reused
    ]
    kept = [
        f".out.png.{live}.fresh123.tmp",  # a running writer's
        f".out.png.{os.getpid()}.mine1234.tmp",  # this process's
        ".old.png.r8y_m3cd.tmp",  # an earlier version's, fresh: maybe a live writer's
        ".gone.png.q7x_k2ab.tmp",  # an earlier version's, old, but no file gone.png here
        ".notes.tmp",  # a hidden file of the user's, old: not a temporary file of ours
        f".out.png.{dead}.short.tmp",  # not mkstemp's 8 random characters
        "out.png.tmp",  # not hidden
    ]
    for name in stale + kept:
        (tmp_path / name).write_bytes(b"half")
    for name in (stale[2], kept[3], kept[4], kept[5], kept[6]):
        age(tmp_path / name, 3600)
    age(tmp_path / stale[3], 2 * 86400)
    atomic_write(tmp_path / "out.png", lambda h: h.write(b"png"))
    assert temporaries(tmp_path) == sorted(kept)
    assert (tmp_path / "out.png").read_bytes() == b"png"
    assert remove_stale_temporaries(tmp_path) == 0  # nothing stale is left


def test_a_process_cleans_a_folder_at_its_first_write_only(tmp_path):
    """Listing a folder of many files at every write would cost more than the write: a
    process cleans a folder once, at its first write there."""
    atomic_write(tmp_path / "a.npz", lambda h: h.write(b"a"))
    late = tmp_path / f".b.npz.{dead_pid()}.abcdefgh.tmp"  # left after the first write
    late.write_bytes(b"half")
    atomic_write(tmp_path / "b.npz", lambda h: h.write(b"b"))
    assert late.exists()
    fileio._CLEANED.clear()  # the next process
    atomic_write(tmp_path / "c.npz", lambda h: h.write(b"c"))
    assert not late.exists()


def test_a_folder_that_cannot_be_listed_is_no_error(tmp_path):
    assert remove_stale_temporaries(tmp_path / "missing") == 0


def test_evaluate_again_removes_what_a_killed_run_left_in_its_folder(tmp_path, capsys):
    """``evaluate --out DIR`` killed while writing a plot left ``.<plot>.<pid>.<x>.tmp``;
    the same command again (a new process) removes it."""
    out = tmp_path / "eval"
    argv = ["evaluate", "--agents", "straight", "--episodes", "1", "--out", str(out)]
    assert main(argv) == 0
    plots = sorted(p.name for p in out.glob("*.png"))
    assert plots
    planted = [out / f".{name}.{dead_pid()}.k1ll3d_0.tmp" for name in plots]
    for path in planted:
        path.write_bytes(b"half a figure")
    fileio._CLEANED.clear()  # the re-run is a new process
    assert main(argv) == 0
    capsys.readouterr()
    assert temporaries(out) == []
    assert sorted(p.name for p in out.glob("*.png")) == plots


def test_an_error_of_the_temporary_file_names_the_user_s_path(tmp_path, monkeypatch):
    def refused(**kwargs):
        name = os.path.join(kwargs["dir"], f"{kwargs['prefix']}x1y2z3{kwargs['suffix']}")
        raise OSError(errno.EROFS, "Read-only file system", name)

    monkeypatch.setattr(fileio.tempfile, "mkstemp", refused)
    with pytest.raises(OSError) as info:
        atomic_write(tmp_path / "plans.json", lambda h: h.write(b"[]"))
    assert info.value.filename == str(tmp_path / "plans.json")
    assert info.value.errno == errno.EROFS


def test_an_output_under_proc_is_an_error_naming_the_path_given(capsys):
    if not Path("/proc/self").is_dir():
        pytest.skip("no /proc here")
    assert main(["plan", "--tf", "8", "--num-intervals", "10", "--json", "/proc/x.json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("trav-env plan: error: '/proc/x.json'") and err.count("\n") == 1, err
    assert ".tmp" not in err
