"""The reference-plan cache: keys, memory LRU, disk round trip, corrupt files, two processes."""

from __future__ import annotations

import math
import multiprocessing
import os
from pathlib import Path

import numpy as np
import pytest

from baselines.result import IterationRecord, PlanResult, PlanStatus
from trav_env.envs.plan_cache import PlanCache, default_cache_dir, plan_key
from trav_env.maps import TraversabilityMap


def make_plan(seed: int = 0, num_intervals: int = 12) -> PlanResult:
    """A plan with arbitrary (random, full-precision) contents: what matters is the round trip."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 8.0, num_intervals + 1)
    record = IterationRecord(1, 3.5, 0.2, 0.1, 0.5, 1.0, 1e-9, math.nan, True, 0.01, "CLARABEL")
    return PlanResult(
        status=PlanStatus.CONVERGED,
        planner="scvx",
        t=t,
        X=rng.normal(size=(num_intervals + 1, 3)),
        U=rng.normal(size=(num_intervals + 1, 2)),
        cost=float(rng.normal()),
        iterations=7,
        solve_time_s=0.25,
        iteration_times_s=[0.1, 0.15],
        history=[record],
        margins={"nta": rng.normal(size=num_intervals + 1)},
        initial_X=rng.normal(size=(num_intervals + 1, 3)),
        initial_U=rng.normal(size=(num_intervals + 1, 2)),
        settings={"final_time": 8.0, "solvers": ["CLARABEL"]},
    )


def assert_same_plan(a: PlanResult, b: PlanResult) -> None:
    for name in ("t", "X", "U", "initial_X", "initial_U"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()
    assert a.status is b.status and a.cost == b.cost and a.iterations == b.iterations
    assert a.settings == b.settings and a.iteration_times_s == b.iteration_times_s
    assert set(a.margins) == set(b.margins)
    np.testing.assert_array_equal(a.margins["nta"], b.margins["nta"])
    assert len(a.history) == len(b.history)
    assert a.history[0].cost == b.history[0].cost and math.isnan(b.history[0].slack_norm)


@pytest.fixture
def small_map() -> TraversabilityMap:
    x = np.linspace(0.0, 1.0, 6)
    return TraversabilityMap(np.random.default_rng(1).uniform(size=(6, 6)), x, x)


class Counter:
    """``make_plan`` that counts its calls."""

    def __init__(self, seed: int = 0) -> None:
        self.calls = 0
        self.seed = seed

    def __call__(self) -> PlanResult:
        self.calls += 1
        return make_plan(self.seed)


def test_key_depends_on_every_input(small_map):
    start, goal, settings = [0.1, 0.2, 0.0], [0.9, 0.8, 1.0], {"tf": 8.0, "n": 40}
    key = plan_key(small_map, start, goal, settings)
    assert key == plan_key(small_map, start, goal, {"n": 40, "tf": 8.0})  # order-free
    values = np.array(small_map.values)
    values[2, 3] = np.nextafter(values[2, 3], 2.0)  # one ulp on one node
    changed_map = TraversabilityMap(values, small_map.x, small_map.y)
    others = {
        plan_key(changed_map, start, goal, settings),
        plan_key(small_map, [0.1, 0.2, 1e-12], goal, settings),
        plan_key(small_map, start, [0.9, 0.8, 1.5], settings),
        plan_key(small_map, start, goal, {"tf": 9.0, "n": 40}),
    }
    assert key not in others and len(others) == 4
    with pytest.raises(ValueError, match="JSON"):
        plan_key(small_map, start, goal, {"bad": object()})


def test_memory_then_disk_round_trip_is_bitwise(tmp_path, small_map):
    key = plan_key(small_map, [0, 0, 0], [1, 1, 0], {})
    cache = PlanCache(tmp_path)
    make = Counter()
    first = cache.get_or_plan(key, make)
    second = cache.get_or_plan(key, make)
    assert make.calls == 1 and cache.stats.memory_hits == 1
    assert_same_plan(first, make_plan(0))
    assert_same_plan(second, first)
    second.X[0, 0] = 1e9  # a returned plan is a copy: the cache is not changed through it
    assert_same_plan(cache.get(key), first)
    fresh = PlanCache(tmp_path)  # a new process, in effect: memory empty, disk kept
    assert_same_plan(fresh.get_or_plan(key, make), first)
    assert make.calls == 1 and fresh.stats.disk_hits == 1


def test_lru_drops_the_least_recently_used(tmp_path):
    cache = PlanCache(tmp_path, max_entries=2, disk=False)
    for name, seed in (("a", 0), ("b", 1), ("c", 2)):
        cache.get_or_plan(name, Counter(seed))
    assert cache.get("a") is None and cache.get("c") is not None
    assert not any(tmp_path.iterdir())  # disk=False writes nothing


@pytest.mark.parametrize(
    "garbage", [b"", b"not a zip file at all", b"PK\x03\x04 truncated zip header"]
)
def test_corrupt_file_replans_and_rewrites(tmp_path, small_map, garbage):
    key = plan_key(small_map, [0, 0, 0], [1, 1, 0], {"case": len(garbage)})
    cache = PlanCache(tmp_path)
    cache.path(key).parent.mkdir(parents=True, exist_ok=True)
    cache.path(key).write_bytes(garbage)
    make = Counter(seed=3)
    plan = cache.get_or_plan(key, make)
    assert make.calls == 1 and cache.stats.unreadable_files >= 1
    assert_same_plan(plan, make_plan(3))
    assert_same_plan(PlanCache(tmp_path).get(key), plan)  # the file was rewritten valid


def test_file_of_another_layout_is_a_miss(tmp_path):
    cache = PlanCache(tmp_path)
    key = "ab" * 32
    np.savez(cache.path(key), t=np.zeros(3))  # readable npz, but not a plan
    assert cache.get(key) is None and cache.stats.unreadable_files == 1


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="max_entries"):
        PlanCache(tmp_path, max_entries=0)
    with pytest.raises(ValueError, match="lock_timeout"):
        PlanCache(tmp_path, lock_timeout=0)
    with pytest.raises(ValueError, match="hex digest"):
        PlanCache(tmp_path).path("../etc/passwd")
    with pytest.raises(ValueError, match="PlanResult"):
        PlanCache(tmp_path).put("ab", "not a plan")  # type: ignore[arg-type]


def test_default_directory_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("TRAV_ENV_CACHE_DIR", str(tmp_path / "explicit"))
    assert default_cache_dir() == tmp_path / "explicit"
    monkeypatch.delenv("TRAV_ENV_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "trav-env" / "plans"
    assert PlanCache().directory == tmp_path / "xdg" / "trav-env" / "plans"


# --- two processes -----------------------------------------------------------------------


def _writer(directory: str, key: str, seed: int, rounds: int) -> None:
    cache = PlanCache(directory)
    for _ in range(rounds):
        cache.put(key, make_plan(seed))


class _LoggedSlowPlan:
    """``make_plan`` that appends its pid to a log and takes a while (to overlap the processes)."""

    def __init__(self, log: str) -> None:
        self.log = log

    def __call__(self) -> PlanResult:
        with open(self.log, "a") as handle:
            handle.write(f"{os.getpid()}\n")
        import time

        time.sleep(0.5)
        return make_plan(5)


def _planner(directory: str, key: str, log: str, barrier) -> None:
    barrier.wait()
    PlanCache(directory).get_or_plan(key, _LoggedSlowPlan(log))


def test_two_processes_writing_at_once_leave_a_valid_file(tmp_path):
    key = "cd" * 32
    context = multiprocessing.get_context("spawn")
    workers = [
        context.Process(target=_writer, args=(str(tmp_path), key, seed, 30)) for seed in (0, 1)
    ]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(120)
        assert worker.exitcode == 0
    plan = PlanCache(tmp_path).get(key)
    assert plan is not None  # a whole file, from one writer or the other
    assert any(plan.X.tobytes() == make_plan(seed).X.tobytes() for seed in (0, 1)), (
        "the file mixes the two writers"
    )
    assert not list(Path(tmp_path).glob("*.tmp"))  # no temporary file left behind


def test_two_processes_missing_at_once_plan_once(tmp_path):
    key = "ef" * 32
    log = tmp_path / "calls.log"
    context = multiprocessing.get_context("spawn")
    barrier = context.Barrier(2)
    workers = [
        context.Process(target=_planner, args=(str(tmp_path), key, str(log), barrier))
        for _ in range(2)
    ]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(120)
        assert worker.exitcode == 0
    assert len(log.read_text().split()) == 1  # the second waited for the lock, then read
    assert_same_plan(PlanCache(tmp_path).get(key), make_plan(5))
