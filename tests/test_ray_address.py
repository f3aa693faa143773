"""``--backend ray --address HOST:PORT`` where no Ray cluster answers: an error naming the
address within the documented bound, before any work, for servers that accept TCP but
are not Ray (garbage, or silence). Local servers on 127.0.0.1 only; no Ray is started."""

from __future__ import annotations

import contextlib
import importlib.util
import socket
import threading
import time
from collections.abc import Iterator

import pytest

from trav_env.training.backends import CONNECT_TIMEOUT_S, check_address, check_backend
from trav_env.training.cli import main
from trav_env.training.datasets import datasets_root

pytest.importorskip("grpc")  # installed with the ray extra, which these commands need
pytestmark = pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="no ray extra")

#: The documented promise: an address that does not answer is an error within 10 s.
PROMISE_S = 10.0
#: What the command adds to the check's own bound, s (arguments, agents; on a loaded machine)
MARGIN_S = 2.0


def _serve(mode: str) -> Iterator[str]:
    """A TCP server on 127.0.0.1 that accepts connections and then sends ``garbage`` or
    nothing (``silent``); yields its ``host:port``."""
    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(0.2)
    stop = threading.Event()
    accepted: list[socket.socket] = []

    def loop() -> None:
        while not stop.is_set():
            try:
                connection, _ = server.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            accepted.append(connection)
            if mode == "garbage":
                with contextlib.suppress(OSError):
                    connection.sendall(b"SSH-2.0-OpenSSH_9.6 not a Ray cluster\r\n" * 8)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        yield f"127.0.0.1:{server.getsockname()[1]}"
    finally:
        stop.set()
        thread.join(timeout=5)
        server.close()
        for connection in accepted:
            connection.close()


@pytest.fixture(params=["garbage", "silent"])
def not_ray(request) -> Iterator[str]:
    yield from _serve(request.param)


def test_the_bound_keeps_the_documented_promise():
    assert CONNECT_TIMEOUT_S + MARGIN_S <= PROMISE_S


def test_check_address_refuses_a_server_that_is_not_ray(not_ray):
    started = time.monotonic()
    with pytest.raises(ValueError, match=f"no Ray cluster answers at '{not_ray}' within 3 s"):
        check_address(not_ray, timeout=3.0)
    assert time.monotonic() - started < 3.0 + MARGIN_S


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--agents", "straight", "--episodes", "1"],
        ["plan", "--suite", "train", "--episodes", "1"],
        ["dataset", "--agent", "straight", "--episodes", "2", "--id", "ab/x-v0"],
    ],
    ids=["evaluate", "plan", "dataset"],
)
def test_the_command_fails_within_the_bound_with_one_line(
    argv, not_ray, tmp_path, monkeypatch, capsys
):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))
    if argv[0] == "plan":
        argv = [*argv, "--out", str(tmp_path / "store")]
    started = time.monotonic()
    code = main([*argv, "--backend", "ray", "--address", not_ray])
    elapsed = time.monotonic() - started
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith(f"trav-env {argv[0]}: error: no Ray cluster answers at '{not_ray}'")
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert elapsed < CONNECT_TIMEOUT_S + MARGIN_S, elapsed
    assert not (tmp_path / "store").exists()
    root = datasets_root()
    assert not root.exists() or not any(root.rglob("*"))  # refused before any work


def test_ray_address_from_the_environment_is_checked_before_any_work(
    not_ray, tmp_path, monkeypatch
):
    monkeypatch.setenv("RAY_ADDRESS", not_ray)
    with pytest.raises(ValueError, match=f"no Ray cluster answers at '{not_ray}'"):
        check_backend("ray", 1, None, connect_timeout=2.0)
    check_backend("local", 2, None)  # the address is Ray's only
