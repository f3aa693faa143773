"""A cache of reference plans, in memory (LRU) and on disk, safe for several processes.

A plan is keyed by :func:`plan_key`: a SHA-256 of the map's values and axes, the start,
the goal and the planner's settings (everything the plan depends on). :class:`PlanCache`
looks a key up in memory, then on disk; on a miss it plans, and writes the plan to
``<directory>/<key>.npz`` atomically (:func:`trav_env.maps.atomic_write`), under a
:class:`filelock.FileLock` so that two processes that miss the same key at once plan it
once. A file that cannot be read back (corrupt, truncated,
from another version) counts as a miss: the plan is recomputed and the file rewritten,
never an exception.

The directory is, in this order: the ``directory`` argument, the ``TRAV_ENV_CACHE_DIR``
environment variable, ``$XDG_CACHE_HOME/trav-env/plans``, ``~/.cache/trav-env/plans``.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import zipfile
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from filelock import FileLock
from numpy.typing import ArrayLike

from baselines.result import IterationRecord, PlanResult, PlanStatus
from trav_env.maps import TraversabilityMap, atomic_write

__all__ = [
    "CacheStats",
    "PlanCache",
    "cached_plan",
    "default_cache_dir",
    "plan_key",
    "planner_settings",
]

#: Bumped when the file layout changes; older files are then misses.
FORMAT_VERSION = 1


def default_cache_dir() -> Path:
    """``$TRAV_ENV_CACHE_DIR``, else ``$XDG_CACHE_HOME/trav-env/plans``, else ``~/.cache/...``."""
    explicit = os.environ.get("TRAV_ENV_CACHE_DIR")
    if explicit:
        return Path(explicit).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "trav-env" / "plans"


def plan_key(
    traversability_map: TraversabilityMap,
    start: ArrayLike,
    goal: ArrayLike,
    settings: Mapping[str, Any],
) -> str:
    """Hex SHA-256 of the map values and axes, start, goal and planner ``settings``.

    ``settings`` must be JSON-serialisable (planner constants, ``final_time``,
    ``num_intervals``, the spline fit...); key order does not matter.
    """
    digest = hashlib.sha256()
    digest.update(f"trav-env-plan-v{FORMAT_VERSION}".encode())
    for array in (
        traversability_map.values,
        traversability_map.x,
        traversability_map.y,
        np.asarray(start, dtype=float),
        np.asarray(goal, dtype=float),
    ):
        arr = np.ascontiguousarray(array, dtype="<f8")
        digest.update(str(arr.shape).encode())
        digest.update(arr.tobytes())
    try:
        digest.update(json.dumps(dict(settings), sort_keys=True, default=_json_default).encode())
    except (TypeError, ValueError) as err:
        raise ValueError(f"planner settings must be JSON-serialisable: {err}") from None
    return digest.hexdigest()


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (tuple, set)):
        return list(value)
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def _to_arrays(plan: PlanResult) -> dict[str, np.ndarray]:
    meta = {
        "format": FORMAT_VERSION,
        "status": plan.status.value,
        "planner": plan.planner,
        "cost": plan.cost,
        "iterations": plan.iterations,
        "solve_time_s": plan.solve_time_s,
        "iteration_times_s": list(plan.iteration_times_s),
        "history": [asdict(record) for record in plan.history],
        "margins": sorted(plan.margins),
        "settings": plan.settings,
    }
    arrays = {
        "meta": np.array(json.dumps(meta, default=_json_default)),
        "t": plan.t,
        "X": plan.X,
        "U": plan.U,
    }
    if plan.initial_X is not None and plan.initial_U is not None:
        arrays["initial_X"] = plan.initial_X
        arrays["initial_U"] = plan.initial_U
    for name, margin in plan.margins.items():
        arrays[f"margin:{name}"] = margin
    return arrays


def _from_file(path: Path) -> PlanResult:
    """Read a plan written by :meth:`PlanCache._write`; raises on anything malformed."""
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        if meta.get("format") != FORMAT_VERSION:
            raise ValueError(f"format {meta.get('format')!r} != {FORMAT_VERSION}")
        t, X, U = (np.array(data[k], dtype=np.float64) for k in ("t", "X", "U"))
        if t.ndim != 1 or X.shape != (t.size, 3) or U.shape != (t.size, 2):
            raise ValueError(f"inconsistent shapes t {t.shape}, X {X.shape}, U {U.shape}")
        initial = (
            (np.array(data["initial_X"]), np.array(data["initial_U"]))
            if "initial_X" in data.files
            else (None, None)
        )
        margins = {name: np.array(data[f"margin:{name}"]) for name in meta["margins"]}
    return PlanResult(
        status=PlanStatus(meta["status"]),
        planner=str(meta["planner"]),
        t=t,
        X=X,
        U=U,
        cost=float(meta["cost"]),
        iterations=int(meta["iterations"]),
        solve_time_s=float(meta["solve_time_s"]),
        iteration_times_s=[float(v) for v in meta["iteration_times_s"]],
        history=[IterationRecord(**record) for record in meta["history"]],
        margins=margins,
        initial_X=initial[0],
        initial_U=initial[1],
        settings=dict(meta["settings"]),
    )


@dataclass
class CacheStats:
    """Counts of look-ups since the cache was made."""

    memory_hits: int = 0
    disk_hits: int = 0
    misses: int = 0
    unreadable_files: int = 0


class PlanCache:
    """In-memory LRU plus on-disk cache of :class:`~baselines.result.PlanResult` s.

    Args:
        directory: folder of the ``.npz`` files (see the module doc for the default).
        max_entries: plans kept in memory (least recently used dropped first).
        disk: ``False`` keeps the cache in memory only.
        lock_timeout: seconds to wait for another process planning the same key.

    Plans are returned as deep copies: changing one never changes the cache.
    """

    def __init__(
        self,
        directory: str | os.PathLike[str] | None = None,
        max_entries: int = 64,
        disk: bool = True,
        lock_timeout: float = 600.0,
    ) -> None:
        if isinstance(max_entries, bool) or not isinstance(max_entries, int) or max_entries < 1:
            raise ValueError(f"max_entries must be a positive integer, got {max_entries!r}")
        if not lock_timeout > 0:
            raise ValueError(f"lock_timeout must be positive seconds, got {lock_timeout!r}")
        self.directory = Path(directory).expanduser() if directory else default_cache_dir()
        self.max_entries = max_entries
        self.disk = bool(disk)
        self.lock_timeout = float(lock_timeout)
        self.stats = CacheStats()
        self._memory: OrderedDict[str, PlanResult] = OrderedDict()

    def path(self, key: str) -> Path:
        """The file of ``key``."""
        if not key or not all(c in "0123456789abcdef" for c in key):
            raise ValueError(f"a plan key is a lowercase hex digest, got {key!r}")
        return self.directory / f"{key}.npz"

    def _remember(self, key: str, plan: PlanResult) -> None:
        self._memory[key] = plan
        self._memory.move_to_end(key)
        while len(self._memory) > self.max_entries:
            self._memory.popitem(last=False)

    def _read(self, key: str) -> PlanResult | None:
        path = self.path(key)
        if not path.exists():
            return None
        try:
            return _from_file(path)
        except (OSError, EOFError, ValueError, KeyError, TypeError, zipfile.BadZipFile):
            self.stats.unreadable_files += 1
            return None

    def _write(self, key: str, plan: PlanResult) -> None:
        arrays = _to_arrays(plan)
        atomic_write(self.path(key), lambda handle: np.savez(handle, **arrays))

    def get(self, key: str) -> PlanResult | None:
        """The cached plan of ``key`` (memory, then disk), or ``None``."""
        plan = self._memory.get(key)
        if plan is not None:
            self._memory.move_to_end(key)
            self.stats.memory_hits += 1
            return copy.deepcopy(plan)
        if self.disk:
            plan = self._read(key)
            if plan is not None:
                self.stats.disk_hits += 1
                self._remember(key, plan)
                return copy.deepcopy(plan)
        return None

    def put(self, key: str, plan: PlanResult) -> None:
        """Store ``plan`` under ``key`` in memory and (atomically, locked) on disk."""
        if not isinstance(plan, PlanResult):
            raise ValueError(f"plan must be a PlanResult, got {type(plan).__name__}")
        self._remember(key, copy.deepcopy(plan))
        if self.disk:
            self.directory.mkdir(parents=True, exist_ok=True)
            with FileLock(str(self.path(key)) + ".lock", timeout=self.lock_timeout):
                self._write(key, plan)

    def get_or_plan(self, key: str, make_plan: Callable[[], PlanResult]) -> PlanResult:
        """The plan of ``key``, calling ``make_plan()`` once on a miss (across processes)."""
        plan = self.get(key)
        if plan is not None:
            return plan
        if not self.disk:
            self.stats.misses += 1
            plan = make_plan()
            self._remember(key, copy.deepcopy(plan))
            return plan
        self.directory.mkdir(parents=True, exist_ok=True)
        with FileLock(str(self.path(key)) + ".lock", timeout=self.lock_timeout):
            plan = self._read(key)  # another process may have planned it while we waited
            if plan is not None:
                self.stats.disk_hits += 1
            else:
                self.stats.misses += 1
                plan = make_plan()
                if not isinstance(plan, PlanResult):
                    raise ValueError(f"make_plan must return a PlanResult, got {type(plan)}")
                self._write(key, plan)
        self._remember(key, copy.deepcopy(plan))
        return plan


def planner_settings(planner: Any) -> dict[str, Any]:
    """The JSON-able settings of an :class:`~baselines.scvx.SCvxPlanner` (its config)."""
    return dict(planner.config.as_dict())


def cached_plan(
    cache: PlanCache | None,
    planner: Any,
    scenario: Any,
    spline: Any,
    *,
    final_time: float,
    num_intervals: int,
) -> PlanResult:
    """SCvx's plan of ``scenario`` on ``spline`` for ``(final_time, num_intervals)``, from
    ``cache`` (planned and stored on a miss; planned directly without a cache).

    The key covers the map, start, goal, the planner's settings, ``final_time``,
    ``num_intervals``, the spline's fit and the package version (a new release replans).
    """

    def plan() -> PlanResult:
        return planner.plan(
            spline,
            scenario.start,
            scenario.goal,
            final_time=float(final_time),
            num_intervals=int(num_intervals),
            traversability_map=scenario.map,
        )

    if cache is None:
        return plan()
    from trav_env import __version__

    settings = {
        "version": __version__,
        "planner": planner_settings(planner),
        "final_time": float(final_time),
        "num_intervals": int(num_intervals),
        "fit": spline.fit,
    }
    key = plan_key(scenario.map, scenario.start, scenario.goal, settings)
    return cache.get_or_plan(key, plan)
