"""Ctrl-C of a command with ``--workers 2`` while its worker processes start: exit 130 with
the command's one line, no traceback of a worker, no worker left running."""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from concurrent.futures.process import _threads_wakeups
from pathlib import Path

import pytest

from trav_env.plan_store import PlanStore
from trav_env.training.backends import _ignore_interrupts, _terminate

REPO = Path(__file__).resolve().parents[1]
PROC = Path("/proc")

pytestmark = pytest.mark.skipif(
    not (PROC / "self" / "stat").is_file() or not hasattr(os, "killpg"),
    reason="reads the process table from /proc and signals a process group",
)


def children(pid: int) -> dict[int, str]:
    """``{pid: command line}`` of the processes whose parent is ``pid``."""
    found = {}
    for entry in PROC.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:  # field 4, after the command name
            found[int(entry.name)] = cmdline
    return found


def workers(pid: int) -> list[int]:
    """The pool's worker processes of ``pid`` (multiprocessing's spawned processes; its
    resource tracker aside)."""
    return [child for child, cmd in children(pid).items() if "spawn_main" in cmd]


def importing(pid: int) -> bool:
    """Whether ``pid`` runs Python code already: numpy is loaded (Python has long set up its
    own SIGINT handler by then, and the worker is importing the package)."""
    try:
        return "numpy" in (PROC / str(pid) / "maps").read_text()
    except OSError:
        return False


def alive(pid: int) -> bool:
    try:
        stat = (PROC / str(pid) / "stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.parametrize("target", ["group", "parent"])
def test_ctrl_c_while_two_workers_start_is_one_line_and_exit_130(tmp_path, target):
    """``trav-env plan --suite ... --workers 2``: SIGINT as soon as both workers import the
    package (before they take a task), to the whole process group as a terminal's Ctrl-C
    sends it, or to the parent alone."""
    argv = ["plan", "--suite", "train", "--episodes", "40", "--workers", "2"]
    process = subprocess.Popen(
        [sys.executable, "-m", "trav_env.training.cli", *argv, "--out", str(tmp_path / "s")],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        # a shell's background job ignores SIGINT, and a child would inherit that
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    started: list[int] = []
    try:
        deadline = time.monotonic() + 300  # the imports, on a loaded machine
        while len(started) < 2 or not all(importing(pid) for pid in started):
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "the workers never started"
            started = workers(process.pid)
            time.sleep(0.01)
        if target == "group":
            os.killpg(process.pid, signal.SIGINT)
        else:
            os.kill(process.pid, signal.SIGINT)
        _, err = process.communicate(timeout=300)
    finally:
        with_group = process.poll() is None
        process.kill()
        if with_group:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130, err
    assert err.count("\n") == 1, err  # a progress bar redraws itself with "\r" only
    assert err.rsplit("\r", 1)[-1] == "trav-env plan: interrupted\n", err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    deadline = time.monotonic() + 60
    while any(alive(pid) for pid in started) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(pid) for pid in started)  # the parent ended its workers
    # ended, not waited for: the 40 plans were not all made after the interrupt
    assert len(PlanStore(tmp_path / "s")) < 40


def test_an_ended_pool_leaves_nothing_for_the_exit_hook_to_wake():
    """After a pool is ended on an interrupt, its manager thread has ended and closed its
    wake-up pipe, so Python's exit hook, which writes to every pool's pipe, cannot write to
    this one as it closes (a traceback after the command's one line)."""
    pool = concurrent.futures.ProcessPoolExecutor(
        2, mp_context=multiprocessing.get_context("spawn"), initializer=_ignore_interrupts
    )
    for _ in range(2):
        pool.submit(time.sleep, 60)
    manager, wakeup = pool._executor_manager_thread, pool._executor_manager_thread_wakeup
    assert _threads_wakeups[manager] is wakeup  # what the exit hook wakes
    deadline = time.monotonic() + 120
    while len(workers(os.getpid())) < 2:
        assert time.monotonic() < deadline, "the workers never started"
        time.sleep(0.01)
    _terminate(pool)
    assert not manager.is_alive() and wakeup._closed
