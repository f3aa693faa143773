"""Where episodes run: this process, local worker processes, or a Ray cluster.

:func:`map_tasks` applies a picklable function to every task and returns the results in
the tasks' order, whatever the backend and the number of workers: a task carries
everything its result depends on (an episode's index fixes its scenario), so results do
not depend on where or in which order tasks ran.

* ``local``: ``workers = 1`` runs in this process; more uses a pool of spawned processes.
* ``ray``: tasks are Ray remote calls, in chunks. Without an address, Ray starts on this
  machine with ``num_cpus`` CPUs; with ``address`` (or ``$RAY_ADDRESS``) it joins a running
  cluster, whose address is first checked to answer within ``connect_timeout`` seconds (Ray's
  own connection retries take many minutes to give up). The environments are registered in
  each Ray worker by importing the package there. Ray is an optional extra:
  ``pip install trav-env[ray]``.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import socket
from collections.abc import Callable, Iterator, Sequence
from typing import TypeVar

from tqdm import tqdm

import trav_env  # noqa: F401  (registers the environments in every worker that imports this)
from trav_env.training.extras import require

__all__ = ["BACKENDS", "check_address", "map_tasks"]

T = TypeVar("T")
R = TypeVar("R")

#: The backends :func:`map_tasks` knows.
BACKENDS = ("local", "ray")


def check_address(address: str, timeout: float = 10.0) -> tuple[str, int]:
    """``(host, port)`` of a Ray cluster address ``host:port`` if a TCP connection to it
    succeeds within ``timeout`` seconds; ValueError naming it otherwise."""
    host, _, port_text = address.rpartition(":")
    if address.startswith("ray://"):
        raise ValueError(f"{address!r}: Ray Client addresses (ray://) are not supported")
    if not host or not port_text.isdigit():
        raise ValueError(f"a Ray address is host:port, got {address!r}")
    port = int(port_text)
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except OSError as err:
        raise ValueError(
            f"no Ray cluster answers at {address!r} within {timeout:g} s ({err}); start one "
            "with `ray start --head` or check the address"
        ) from None
    return host, port


def _chunks(items: Sequence[T], size: int) -> Iterator[list[T]]:
    for start in range(0, len(items), size):
        yield list(items[start : start + size])


def _run_chunk(function: Callable[[T], R], chunk: list[T]) -> list[R]:
    return [function(task) for task in chunk]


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
    connect_timeout: float = 10.0,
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
        progress: show a progress bar (stderr).
        description: the progress bar's label.
        connect_timeout: seconds to wait for a Ray address to answer.

    Raises:
        ValueError: for an unknown backend, ``workers < 1``, an address that does not
            answer, or Ray missing.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; backends are {list(BACKENDS)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    tasks = list(tasks)
    if not tasks:
        return []
    parallel = workers if backend == "local" else max(num_cpus or os.cpu_count() or 1, 1)
    size = chunk_size or max(1, len(tasks) // (4 * parallel))
    chunks = list(_chunks(tasks, size))
    bar = tqdm(total=len(tasks), desc=description, unit="ep", disable=not progress, leave=False)
    results: list[list[R] | None] = [None] * len(chunks)
    try:
        if backend == "local" and workers == 1:
            for k, chunk in enumerate(chunks):
                results[k] = _run_chunk(function, chunk)
                bar.update(len(chunk))
        elif backend == "local":
            context = multiprocessing.get_context("spawn")
            with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context) as pool:
                futures = {pool.submit(_run_chunk, function, c): k for k, c in enumerate(chunks)}
                for future in concurrent.futures.as_completed(futures):
                    k = futures[future]
                    results[k] = future.result()
                    bar.update(len(chunks[k]))
        else:
            results = _map_ray(function, chunks, address, num_cpus, connect_timeout, bar)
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
) -> list[list[R] | None]:
    require("ray", "the ray backend")
    import ray  # the optional extra, imported only for this backend

    address = address or os.environ.get("RAY_ADDRESS") or None
    started_here = False
    if not ray.is_initialized():
        if address and address not in ("auto", "local"):
            check_address(address, connect_timeout)
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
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
        return results
    finally:
        if started_here:
            ray.shutdown()


def _ray_chunk(function: Callable[[T], R], chunk: list[T]) -> list[R]:
    """A chunk in a Ray worker (which imports this module, hence registers the envs)."""
    return _run_chunk(function, chunk)
