"""Plans kept on disk: a size-bounded :class:`PlanStore`, and :class:`CachedPlanner`.

A plan is keyed by :func:`plan_key`: a SHA-256 of the map's values and axes, the
spline's control points and knots, the request's scalars (start, goal, limits, margin,
horizon, spline fit, the planner's time budget), the planner's own declared ``settings``
(for SCvx: the solvers, tolerances, iteration limits...) and the package version: a plan
made under one setting never serves a request of another. :class:`PlanStore` keeps one
``<key>.npz`` per plan (:meth:`~trav_env.plans.PlanResult.save`), written atomically;
each file records the request it serves and the plan's dynamics defect, and a read
checks both (:meth:`~trav_env.plans.PlanRequest.check_serves`), so a stale, corrupt or
poisoned entry is a miss (and is replaced), never a wrong reference. The store holds at
most ``max_bytes`` (oldest files evicted first); temporary files left by a killed writer
are removed when a store is opened. Processes planning the same key wait for the first
(a lock per key's first hexadecimal digit: at most :data:`LOCK_STRIPES` lock files in the
folder, which stay, as locks on a shared folder must).

:class:`CachedPlanner` wraps any :class:`~trav_env.plans.ReferencePlanner`: memory (LRU),
then the store, then the planner, whose plan is stored. If the store's folder cannot be
used (read-only, another user's, a file in its place), it warns once and plans without
the disk. The folder is, in this order: the ``directory`` argument,
``$TRAV_ENV_CACHE_DIR``, ``$XDG_CACHE_HOME/trav-env/plans``, ``~/.cache/trav-env/plans``.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import time
import warnings
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np
from filelock import FileLock, Timeout

from trav_env.fileio import STALE_TEMPORARY_AGE_S, remove_stale_temporaries
from trav_env.plans import PlanRequest, PlanResult, ReferencePlanner, plan_defect

__all__ = [
    "DEFAULT_MAX_BYTES",
    "LOCK_STRIPES",
    "CacheStats",
    "CachedPlanner",
    "PlanStore",
    "default_cache_dir",
    "plan_key",
]

#: Default size bound of a store, bytes (a plan file is about 10 to 20 kB).
DEFAULT_MAX_BYTES = 256 * 2**20
#: A temporary file that names no writer and is older than this (seconds) was left by a
#: killed writer.
ORPHAN_AGE_S = STALE_TEMPORARY_AGE_S
#: Lock files a store's folder can hold: keys share the lock of their first hex digit.
LOCK_STRIPES = 16


def default_cache_dir() -> Path:
    """``$TRAV_ENV_CACHE_DIR``, else ``$XDG_CACHE_HOME/trav-env/plans``, else ``~/.cache/...``."""
    explicit = os.environ.get("TRAV_ENV_CACHE_DIR")
    if explicit:
        return Path(explicit).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "trav-env" / "plans"


def plan_key(request: PlanRequest, settings: Mapping[str, Any]) -> str:
    """Hex SHA-256 of ``request`` (map and spline arrays, scalars with the time budget),
    the planner's ``settings`` (JSON-able; key order does not matter) and the package
    version."""
    digest = hashlib.sha256(f"trav-env-plan {_package_version()}".encode())
    m, spline = request.scenario.map, request.spline
    for array in (m.values, m.x, m.y, spline.coefficients, spline.x, spline.y):
        arr = np.ascontiguousarray(array, dtype="<f8")
        digest.update(str(arr.shape).encode())
        digest.update(arr.tobytes())
    try:
        text = json.dumps(
            {"request": request.key_fields(), "planner": dict(settings)},
            sort_keys=True,
            default=_json_default,
        )
    except (TypeError, ValueError) as err:
        raise ValueError(f"planner settings must be JSON-serialisable: {err}") from None
    digest.update(text.encode())
    return digest.hexdigest()


@functools.cache
def _package_version() -> str:
    return version("trav-env")  # reads the installed metadata: once per process


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def _check_key(key: str) -> str:
    if not key or not all(c in "0123456789abcdef" for c in key):
        raise ValueError(f"a plan key is a lowercase hex digest, got {key!r}")
    return key


class PlanStore:
    """A folder of plan files, bounded in size.

    Args:
        directory: the folder (created on the first write).
        max_bytes: bound on the files' total size; the oldest are evicted past it.

    Raises:
        ValueError: for a ``max_bytes`` below 1 or a ``directory`` that is a file.

    I/O errors of writes (a read-only or foreign folder) propagate as :class:`OSError`;
    :class:`CachedPlanner` turns them into one warning.
    """

    def __init__(self, directory: str | os.PathLike[str], max_bytes: int = DEFAULT_MAX_BYTES):
        if isinstance(max_bytes, bool) or not isinstance(max_bytes, (int, np.integer)):
            raise ValueError(f"max_bytes must be a positive integer, got {max_bytes!r}")
        if max_bytes < 1:
            raise ValueError(f"max_bytes must be a positive integer, got {max_bytes!r}")
        self.directory = Path(directory).expanduser()
        if self.directory.exists() and not self.directory.is_dir():
            raise ValueError(f"plan store {str(self.directory)!r} is a file, not a folder")
        self.max_bytes = int(max_bytes)
        self._bytes: int | None = None  # running total, measured on first need
        self.remove_orphans()

    def path(self, key: str) -> Path:
        """The file of ``key``."""
        return self.directory / f"{_check_key(key)}.npz"

    def keys(self) -> list[str]:
        """Keys of the plans in the store."""
        if not self.directory.is_dir():
            return []
        return sorted(p.stem for p in self.directory.glob("*.npz") if p.is_file())

    def __len__(self) -> int:
        return len(self.keys())

    def remove_orphans(self, age_s: float = ORPHAN_AGE_S) -> int:
        """Remove the temporary files of killed writers: those that name a process that
        is gone (:func:`~trav_env.fileio.remove_stale_temporaries`), and any hidden
        ``.tmp`` file older than ``age_s`` seconds (the store's folder holds plans only);
        their count."""
        removed = remove_stale_temporaries(self.directory, age_s)
        if not self.directory.is_dir():
            return removed
        now = time.time()
        for tmp in self.directory.glob(".*.tmp"):
            try:
                if now - tmp.stat().st_mtime > age_s:
                    tmp.unlink()
                    removed += 1
            except OSError:
                continue
        return removed

    def get(self, key: str, request: PlanRequest) -> PlanResult | None:
        """The stored plan of ``key`` if it serves ``request``, else ``None`` (missing,
        unreadable, another key's, or failing :meth:`~trav_env.plans.PlanRequest.check_serves`
        or its recorded dynamics defect)."""
        path = self.path(key)
        if not path.is_file():
            return None
        try:
            plan, meta = PlanResult.load(path)
        except (OSError, ValueError):
            return None
        if meta.get("key") != key or request.check_serves(plan) is not None:
            return None
        recorded = meta.get("defect")
        if not isinstance(recorded, (int, float)) or plan_defect(plan) > recorded + 1e-9:
            return None
        return plan

    def put(self, key: str, plan: PlanResult) -> None:
        """Store ``plan`` under ``key`` (atomically), then evict past ``max_bytes``."""
        if not isinstance(plan, PlanResult):
            raise ValueError(f"plan must be a PlanResult, got {type(plan).__name__}")
        path = self.path(key)
        plan.save(path, key=key, defect=plan_defect(plan))
        if self._bytes is not None:
            self._bytes += path.stat().st_size
        if self._total_bytes() > self.max_bytes:
            self.evict()

    def size_bytes(self) -> int:
        """The plan files' total size, bytes (measured now)."""
        return sum(size for _, size, _ in self._files()) if self.directory.is_dir() else 0

    def _total_bytes(self) -> int:
        if self._bytes is None:
            self._bytes = sum(size for _, size, _ in self._files())
        return self._bytes

    def _files(self) -> list[tuple[float, int, Path]]:
        """``(mtime, size, path)`` of every plan file, oldest first."""
        files = []
        for path in self.directory.glob("*.npz"):
            try:
                stat = path.stat()
            except OSError:
                continue
            files.append((stat.st_mtime, stat.st_size, path))
        return sorted(files)

    def evict(self) -> int:
        """Remove the oldest files until the store holds at most ``max_bytes``; their count."""
        files = self._files()
        total = sum(size for _, size, _ in files)
        removed = 0
        for _, size, path in files:
            if total <= self.max_bytes:
                break
            path.unlink(missing_ok=True)
            total -= size
            removed += 1
        self._bytes = total
        return removed


@dataclass
class CacheStats:
    """Counts of look-ups since the cache was made."""

    memory_hits: int = 0
    disk_hits: int = 0
    misses: int = 0


class CachedPlanner:
    """A :class:`~trav_env.plans.ReferencePlanner` that remembers ``planner``'s plans.

    Args:
        planner: any reference planner.
        store: the disk layer (``None``: memory only).
        max_entries: plans kept in memory (least recently used dropped first).
        lock_timeout: seconds to wait for another process planning the same key.

    Plans are returned as deep copies: changing one never changes the cache.
    """

    def __init__(
        self,
        planner: ReferencePlanner,
        store: PlanStore | None = None,
        max_entries: int = 64,
        lock_timeout: float = 600.0,
    ) -> None:
        if isinstance(max_entries, bool) or not isinstance(max_entries, int) or max_entries < 1:
            raise ValueError(f"max_entries must be a positive integer, got {max_entries!r}")
        if not lock_timeout > 0:
            raise ValueError(f"lock_timeout must be positive seconds, got {lock_timeout!r}")
        self.planner = planner
        self.store = store
        self.max_entries = max_entries
        self.lock_timeout = float(lock_timeout)
        self.stats = CacheStats()
        self._memory: OrderedDict[str, PlanResult] = OrderedDict()

    @property
    def settings(self) -> Mapping[str, Any]:
        """The wrapped planner's settings."""
        return self.planner.settings

    def _remember(self, key: str, plan: PlanResult) -> None:
        self._memory[key] = plan.copy()
        self._memory.move_to_end(key)
        while len(self._memory) > self.max_entries:
            self._memory.popitem(last=False)

    def _disable_disk(self, err: BaseException) -> None:
        assert self.store is not None
        warnings.warn(
            f"plan cache folder {str(self.store.directory)!r} is not usable ({err}); "
            "planning without the disk cache",
            RuntimeWarning,
            stacklevel=3,
        )
        self.store = None

    def plan(self, request: PlanRequest) -> PlanResult:
        """The plan of ``request``: from memory, the store, or ``planner`` (then stored)."""
        key = plan_key(request, self.planner.settings)
        plan = self._memory.get(key)
        if plan is not None:
            self._memory.move_to_end(key)
            self.stats.memory_hits += 1
            return plan.copy()
        if self.store is not None:
            try:
                plan = self._plan_with_store(key, request)
            except (OSError, Timeout) as err:  # before planning: the lock or the folder
                self._disable_disk(err)
        if plan is None:
            self.stats.misses += 1
            plan = self.planner.plan(request)
        self._remember(key, plan)
        return plan

    def _plan_with_store(self, key: str, request: PlanRequest) -> PlanResult:
        """Read ``key`` from the store, else plan it once across processes and store it."""
        assert self.store is not None
        plan = self.store.get(key, request)
        if plan is not None:
            self.stats.disk_hits += 1
            return plan
        self.store.directory.mkdir(parents=True, exist_ok=True)
        lock = self.store.directory / f".{key[0]}.lock"  # one of LOCK_STRIPES
        with FileLock(str(lock), timeout=self.lock_timeout):
            plan = self.store.get(key, request)  # another process may have planned it
            if plan is not None:
                self.stats.disk_hits += 1
                return plan
            self.stats.misses += 1
            plan = self.planner.plan(request)
            if not isinstance(plan, PlanResult):
                raise ValueError(f"the planner returned a {type(plan).__name__}, not a PlanResult")
            try:
                self.store.put(key, plan)
            except OSError as err:  # planned already: keep the plan, drop the disk
                self._disable_disk(err)
        return plan
