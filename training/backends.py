"""Where episodes run: this process, local worker processes, or a Ray cluster.

:func:`map_tasks` applies a picklable function to every task and returns the results in
the tasks' order, whatever the backend and the number of workers: a task carries
everything its result depends on (an episode's index fixes its scenario), so results do
not depend on where or in which order tasks ran.

* ``local``: ``workers = 1`` runs in this process; more uses a pool of spawned processes.
  The workers ignore Ctrl-C (SIGINT), from their start: the interrupt is this process's,
  which then ends the workers and raises :class:`KeyboardInterrupt` (no traceback of a
  worker is printed).
* ``ray``: tasks are Ray remote calls, in chunks. Without an address, Ray starts on this
  machine with ``num_cpus`` CPUs; with ``address`` (or ``$RAY_ADDRESS``) it joins a running
  cluster, whose address is first checked to answer as a Ray cluster within
  ``connect_timeout`` seconds (:func:`check_address`; Ray's own connection retries take
  minutes to give up, or hang on a server that is not Ray's). The environments are
  registered in each Ray worker by importing the package. Ray is an optional extra:
  ``pip install trav-env[ray]``.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import multiprocessing
import os
import signal
import socket
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from typing import TypeVar

from tqdm import tqdm

import trav_env  # noqa: F401  (registers the environments in every worker that imports this)
from trav_env.training.extras import require

__all__ = ["BACKENDS", "CONNECT_TIMEOUT_S", "check_address", "check_backend", "map_tasks"]

T = TypeVar("T")
R = TypeVar("R")

#: The backends :func:`map_tasks` knows.
BACKENDS = ("local", "ray")
#: Seconds a Ray address has to answer (:func:`check_address`): with the command's own
#: start, an address where no cluster answers is an error within 10 s.
CONNECT_TIMEOUT_S = 8.0


#: The call :func:`check_address` makes: the first one a Ray driver makes of the cluster's
#: GCS (its request message has no fields, so its encoding is empty).
_GCS_PROBE = "/ray.rpc.NodeInfoGcsService/GetClusterId"


def check_address(address: str, timeout: float = CONNECT_TIMEOUT_S) -> tuple[str, int]:
    """``(host, port)`` of a Ray cluster address ``host:port`` if a Ray cluster answers
    there within ``timeout`` seconds; ValueError naming it otherwise.

    The check is a gRPC call to the cluster's GCS (the service at a head's ``--port``) with
    a deadline of ``timeout``: a closed port, a host that does not resolve, a server that
    is not gRPC (garbage, or silence) or a gRPC server that is not Ray's all fail within
    it. With Ray's TLS on (``$RAY_USE_TLS``) only a TCP connection is checked. The check
    uses ``grpcio``, which Ray installs.
    """
    host, _, port_text = address.rpartition(":")
    if address.startswith("ray://"):
        raise ValueError(f"{address!r}: Ray Client addresses (ray://) are not supported")
    if not host or not port_text.isdigit():
        raise ValueError(f"a Ray address is host:port, got {address!r}")
    port = int(port_text)
    started = time.monotonic()
    try:
        with socket.create_connection((host.strip("[]"), port), timeout=timeout):
            pass
    except OSError as err:
        _no_cluster(address, timeout, str(err))
    if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
        return host, port
    reason = _grpc_probe(address, max(timeout - (time.monotonic() - started), 0.1))
    if reason is not None:
        _no_cluster(address, timeout, reason)
    return host, port


def _no_cluster(address: str, timeout: float, reason: str) -> None:
    raise ValueError(
        f"no Ray cluster answers at {address!r} within {timeout:g} s ({reason}); start one "
        "with `ray start --head` or check the address"
    )


def _grpc_probe(address: str, timeout: float) -> str | None:
    """Why the Ray GCS at ``address`` does not answer :data:`_GCS_PROBE` within
    ``timeout`` seconds, or None if it answers."""
    import grpc  # installed with the ray extra

    # as Ray's own channels: no HTTP proxy unless Ray's variable (its spelling) says so
    variable = "RAY_grpc_enable_http_proxy"
    proxy = os.environ.get(variable, "0").lower() in ("1", "true")
    channel = grpc.insecure_channel(address, options=[("grpc.enable_http_proxy", int(proxy))])
    try:
        call = channel.unary_unary(_GCS_PROBE, request_serializer=None, response_deserializer=None)
        call(b"", timeout=timeout)
    except grpc.RpcError as err:
        code = err.code() if callable(getattr(err, "code", None)) else None
        if code == grpc.StatusCode.DEADLINE_EXCEEDED:
            return "a server accepts connections there but gives no gRPC answer"
        if code == grpc.StatusCode.UNAVAILABLE:
            return "the server there does not speak gRPC (not a Ray cluster's GCS)"
        if code == grpc.StatusCode.UNIMPLEMENTED:
            return "a gRPC server answers there, but not a Ray cluster's GCS"
        return None  # Ray's GCS refusing this call (authentication...): Ray says why
    finally:
        channel.close()
    return None


def check_backend(
    backend: str,
    workers: int = 1,
    address: str | None = None,
    connect_timeout: float = CONNECT_TIMEOUT_S,
) -> None:
    """What :func:`map_tasks` checks, for a caller to check before any work: the backend
    and the worker count, and for ``ray`` the extra and the address (``address``, else
    ``$RAY_ADDRESS``; not when this process has a Ray session, which is used as it is).

    Raises:
        ValueError: for an unknown backend, ``workers < 1``, an address where no Ray
            cluster answers (:func:`check_address`), or Ray missing.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; backends are {list(BACKENDS)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if backend == "ray":
        require("ray", "the ray backend")
        joining = _joined_address(address)
        if joining is not None:
            check_address(joining, connect_timeout)


def _joined_address(address: str | None) -> str | None:
    """The cluster address Ray would join (``address``, else ``$RAY_ADDRESS``), or None:
    a Ray started here, or this process's Ray session, used as it is."""
    address = address or os.environ.get("RAY_ADDRESS") or None
    loaded = sys.modules.get("ray")
    if address in (None, "auto", "local") or (loaded is not None and loaded.is_initialized()):
        return None
    return address


def _chunks(items: Sequence[T], size: int) -> Iterator[list[T]]:
    for start in range(0, len(items), size):
        yield list(items[start : start + size])


def _run_chunk(function: Callable[[T], R], chunk: list[T]) -> list[R]:
    return [function(task) for task in chunk]


def _ignore_interrupts() -> None:
    """A local worker's initializer: Ctrl-C is the parent's to handle. The worker was
    started with SIGINT blocked (:func:`_interrupts_blocked`), so none reached it before."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


@contextlib.contextmanager
def _interrupts_blocked() -> Iterator[None]:
    """SIGINT blocked in this thread for the block: processes started in it inherit the
    mask and receive no SIGINT until :func:`_ignore_interrupts` (one pressed meanwhile
    waits, and reaches this process when the block ends)."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _report(
    on_result: Callable[[T, R], None] | None, chunk: list[T], results: list[R] | None
) -> None:
    """``on_result(task, result)`` for each task of a finished chunk."""
    if on_result is not None:
        for task, result in zip(chunk, results or [], strict=True):
            on_result(task, result)


def _map_pool(
    function: Callable[[T], R],
    chunks: list[list[T]],
    workers: int,
    results: list[list[R] | None],
    bar: tqdm,
    on_result: Callable[[T, R], None] | None = None,
) -> None:
    """The chunks on a pool of ``workers`` spawned processes, into ``results``. On any
    error or Ctrl-C the workers are ended at once (not waited for), then it propagates."""
    context = multiprocessing.get_context("spawn")
    pool = concurrent.futures.ProcessPoolExecutor(
        workers, mp_context=context, initializer=_ignore_interrupts
    )
    try:
        with _interrupts_blocked():  # the workers start here, as tasks are submitted
            futures = {pool.submit(_run_chunk, function, c): k for k, c in enumerate(chunks)}
        for future in concurrent.futures.as_completed(futures):
            k = futures[future]
            results[k] = future.result()
            bar.update(len(chunks[k]))
            _report(on_result, chunks[k], results[k])
    except BaseException:
        _terminate(pool)
        raise
    pool.shutdown()


def _terminate(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """End ``pool``'s workers now, and the pool."""
    # the executor keeps its processes and manager thread there (no public handle before
    # Python 3.14), and shutdown drops them
    processes = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(OSError, ValueError):
            process.terminate()
    for process in processes:
        with contextlib.suppress(OSError, ValueError, AssertionError):
            process.join(timeout=10)
    # the manager thread closes the pool's wake-up pipe as it ends: until then Python
    # 3.11's exit hook can write to the pipe as it closes ("Exception ignored ... Bad file
    # descriptor" after the interrupt's one line)
    if manager is not None:
        manager.join(timeout=10)


def map_tasks(
    function: Callable[[T], R],
    tasks: Sequence[T],
    *,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
    num_cpus: int | None = None,
    chunk_size: int | None = None,
    progress: bool = True,
    description: str = "episodes",
    connect_timeout: float = CONNECT_TIMEOUT_S,
    on_result: Callable[[T, R], None] | None = None,
) -> list[R]:
    """``[function(task) for task in tasks]``, run on ``backend`` (module doc).

    Args:
        function: a module-level (picklable) function of one task.
        tasks: picklable tasks.
        backend: ``"local"`` or ``"ray"``.
        workers: local worker processes (>= 1).
        address: a Ray cluster ``host:port`` (default ``$RAY_ADDRESS``; none: a local Ray).
        num_cpus: CPUs of a local Ray (default all).
        chunk_size: tasks per worker call (default: a few per worker).
        progress: show a progress bar (on stderr, when it is a terminal: none in logs).
        description: the progress bar's label.
        connect_timeout: seconds to wait for a Ray address to answer.
        on_result: called in this process with each task and its result, as its chunk
            finishes (in the order they finish).

    Raises:
        ValueError: for an unknown backend, ``workers < 1``, an address that does not
            answer, or Ray missing.
    """
    check_backend(backend, workers)
    tasks = list(tasks)
    if not tasks:
        return []
    parallel = workers if backend == "local" else max(num_cpus or os.cpu_count() or 1, 1)
    size = chunk_size or max(1, len(tasks) // (4 * parallel))
    chunks = list(_chunks(tasks, size))
    bar = tqdm(  # disable=None: no bar where stderr is not a terminal
        total=len(tasks),
        desc=description,
        unit="ep",
        disable=None if progress else True,
        leave=False,
    )
    results: list[list[R] | None] = [None] * len(chunks)
    try:
        if backend == "local" and workers == 1:
            for k, chunk in enumerate(chunks):
                results[k] = _run_chunk(function, chunk)
                bar.update(len(chunk))
                _report(on_result, chunk, results[k])
        elif backend == "local":
            _map_pool(function, chunks, workers, results, bar, on_result)
        else:
            results = _map_ray(function, chunks, address, num_cpus, connect_timeout, bar, on_result)
    finally:
        bar.close()
    return [result for chunk in results for result in (chunk or [])]


def _map_ray(
    function: Callable[[T], R],
    chunks: list[list[T]],
    address: str | None,
    num_cpus: int | None,
    connect_timeout: float,
    bar: tqdm,
    on_result: Callable[[T, R], None] | None = None,
) -> list[list[R] | None]:
    joining = _joined_address(address)
    if joining is not None:
        check_address(joining, connect_timeout)  # before importing Ray: within the bound
    import ray  # the optional extra, imported only for this backend

    started_here = False
    if not ray.is_initialized():
        if joining is not None:
            ray.init(address=joining, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
            started_here = True
    try:
        remote = ray.remote(_ray_chunk)
        pending = {remote.remote(function, chunk): k for k, chunk in enumerate(chunks)}
        results: list[list[R] | None] = [None] * len(chunks)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                k = pending.pop(ref)
                results[k] = ray.get(ref)
                bar.update(len(chunks[k]))
                _report(on_result, chunks[k], results[k])
        return results
    finally:
        if started_here:
            ray.shutdown()


def _ray_chunk(function: Callable[[T], R], chunk: list[T]) -> list[R]:
    """A chunk in a Ray worker (which imports this module, hence registers the envs)."""
    return _run_chunk(function, chunk)
