"""The plan store and the cached planner: keys, memory LRU, disk round trip, what is served
(poisoned, corrupt or foreign files), unusable folders, the size bound, orphans, two
processes."""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import os
import stat
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from trav_env.fileio import umask
from trav_env.maps import TraversabilityMap
from trav_env.plan_store import (
    LOCK_STRIPES,
    CachedPlanner,
    PlanStore,
    default_cache_dir,
    plan_key,
)
from trav_env.plans import IterationRecord, PlanRequest, PlanResult, PlanStatus, plan_defect
from trav_env.robot import RobotLimits
from trav_env.scenarios import Scenario
from trav_env.spline import BSplineSurface


def make_request(
    start=(0.1, 0.2, 0.0),
    goal=(0.9, 0.8, 1.0),
    final_time=8.0,
    num_intervals=12,
    map_seed=1,
    time_budget_s=None,
) -> PlanRequest:
    x = np.linspace(0.0, 1.0, 6)
    m = TraversabilityMap(np.random.default_rng(map_seed).uniform(0, 0.5, (6, 6)), x, x)
    scenario = Scenario(m.terrain(), m, np.array(start, float), np.array(goal, float), "test")
    return PlanRequest(
        scenario=scenario,
        spline=BSplineSurface.from_map(m),
        limits=RobotLimits(),
        epsilon=0.05,
        final_time=final_time,
        num_intervals=num_intervals,
        time_budget_s=time_budget_s,
    )


def served_plan(request: PlanRequest, seed: int = 0) -> PlanResult:
    """A plan that serves ``request`` (its boundary states, times and control limits), with
    arbitrary full-precision interior nodes: what matters is the round trip."""
    rng = np.random.default_rng(seed)
    n = request.num_intervals
    s = np.linspace(0.0, 1.0, n + 1)[:, None]
    X = (1 - s) * request.scenario.start + s * request.scenario.goal
    X[1:-1] += 0.01 * rng.normal(size=(n - 1, 3))
    U = np.column_stack([rng.uniform(0, 1, n + 1), rng.uniform(-0.5, 0.5, n + 1)])
    record = IterationRecord(1, 3.5, 0.2, 0.1, 0.5, 1.0, 1e-9, math.nan, True, 0.01, "CLARABEL")
    return PlanResult(
        status=PlanStatus.CONVERGED,
        planner="test",
        t=np.linspace(0.0, request.final_time, n + 1),
        X=X,
        U=U,
        cost=float(rng.normal()),
        iterations=7,
        solve_time_s=0.25,
        iteration_times_s=[0.1, 0.15],
        history=[record],
        margins={"nta": rng.normal(size=n + 1)},
        initial_X=rng.normal(size=(n + 1, 3)),
        initial_U=rng.normal(size=(n + 1, 2)),
        settings={"final_time": request.final_time, "solvers": ["CLARABEL"]},
    )


def assert_same_plan(a: PlanResult, b: PlanResult) -> None:
    for name in ("t", "X", "U", "initial_X", "initial_U"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()
    assert a.status is b.status and a.cost == b.cost and a.iterations == b.iterations
    assert a.settings == b.settings and a.iteration_times_s == b.iteration_times_s
    np.testing.assert_array_equal(a.margins["nta"], b.margins["nta"])
    assert a.history[0].cost == b.history[0].cost and math.isnan(b.history[0].slack_norm)


class CountingPlanner:
    """A reference planner that counts its calls and returns :func:`served_plan`."""

    def __init__(self, seed: int = 0, tag: str = "a") -> None:
        self.calls = 0
        self.seed = seed
        self.tag = tag

    @property
    def settings(self):
        return {"planner": "counting", "tag": self.tag}

    def plan(self, request: PlanRequest) -> PlanResult:
        self.calls += 1
        return served_plan(request, self.seed)


def test_key_depends_on_every_input():
    request, settings = make_request(), {"tf": 8.0, "n": 40}
    key = plan_key(request, settings)
    assert key == plan_key(request, {"n": 40, "tf": 8.0})  # order-free
    values = np.array(request.scenario.map.values)
    values[2, 3] = np.nextafter(values[2, 3], 2.0)  # one ulp on one node
    m = TraversabilityMap(values, request.scenario.map.x, request.scenario.map.y)
    changed_map = PlanRequest(
        Scenario(m.terrain(), m, request.scenario.start, request.scenario.goal),
        BSplineSurface.from_map(m),
        request.limits,
        request.epsilon,
        request.final_time,
        request.num_intervals,
    )
    others = {
        plan_key(changed_map, settings),
        plan_key(make_request(start=(0.1, 0.2, 1e-12)), settings),
        plan_key(make_request(goal=(0.9, 0.8, 1.5)), settings),
        plan_key(make_request(final_time=9.0), settings),
        plan_key(make_request(num_intervals=13), settings),
        plan_key(request, {"tf": 9.0, "n": 40}),
        plan_key(make_request(time_budget_s=1e-3), settings),
        plan_key(make_request(time_budget_s=60.0), settings),
        plan_key(_with_spline(request, BSplineSurface.from_map(m)), settings),
        plan_key(
            _with_spline(request, BSplineSurface.from_map(request.scenario.map, "interpolate")),
            settings,
        ),
    }
    assert key not in others and len(others) == 10
    assert plan_key(make_request(time_budget_s=60), settings) == plan_key(
        make_request(time_budget_s=60.0), settings
    )
    with pytest.raises(ValueError, match="JSON"):
        plan_key(request, {"bad": object()})


def _with_spline(request: PlanRequest, spline: BSplineSurface) -> PlanRequest:
    """``request`` with another spline over the same map (the plan is made on the spline)."""
    return PlanRequest(
        request.scenario,
        spline,
        request.limits,
        request.epsilon,
        request.final_time,
        request.num_intervals,
        request.time_budget_s,
    )


class BudgetPlanner(CountingPlanner):
    """A planner whose plan depends on the request's time budget, as SCvx's does: under a
    budget of less than 1 s it stops early (status ``time_limit``, another plan)."""

    def plan(self, request: PlanRequest) -> PlanResult:
        self.calls += 1
        budget = request.time_budget_s
        if budget is not None and budget < 1.0:
            return dataclasses.replace(served_plan(request, 7), status=PlanStatus.TIME_LIMIT)
        return served_plan(request, self.seed)


def test_a_plan_made_under_one_time_budget_never_serves_another(tmp_path):
    planner = BudgetPlanner()
    hurried = CachedPlanner(planner, PlanStore(tmp_path)).plan(make_request(time_budget_s=1e-3))
    assert hurried.status is PlanStatus.TIME_LIMIT and planner.calls == 1
    # another process, the same folder, a 60 s budget: planned, not served the 1 ms plan
    patient = CachedPlanner(planner, PlanStore(tmp_path))
    plan = patient.plan(make_request(time_budget_s=60.0))
    assert planner.calls == 2 and patient.stats.misses == 1 and patient.stats.disk_hits == 0
    assert_same_plan(plan, served_plan(make_request(time_budget_s=60.0)))
    # the same budget again is served from the disk, each budget its own plan
    for budget, expected in ((60.0, plan), (1e-3, hurried)):
        again = CachedPlanner(planner, PlanStore(tmp_path))
        assert_same_plan(again.plan(make_request(time_budget_s=budget)), expected)
        assert again.stats.disk_hits == 1
    assert planner.calls == 2 and len(PlanStore(tmp_path)) == 2


def test_travtrack_with_a_long_budget_is_not_served_a_plan_of_a_short_one(tmp_path):
    """The SCvx references of ``TravTrack-v1`` through one plan folder: an env with a 60 s
    budget gets the plan a fresh folder gives it, not the one made under 1 ms."""
    import gymnasium as gym

    import trav_env.baselines  # noqa: F401  (registers TravTrack-v1)

    def reference(folder, budget):
        env = gym.make(
            "trav_env.baselines:TravTrack-v1",
            plan_cache_dir=str(folder),
            reference_time_budget=budget,
        )
        env.reset(seed=3)
        return env.unwrapped.reference

    hurried = reference(tmp_path / "shared", 1e-3)
    assert hurried.status is PlanStatus.TIME_LIMIT
    served = reference(tmp_path / "shared", 60.0)
    fresh = reference(tmp_path / "fresh", 60.0)
    assert served.status is fresh.status is not PlanStatus.TIME_LIMIT
    assert served.X.tobytes() == fresh.X.tobytes() and served.cost == fresh.cost
    assert len(PlanStore(tmp_path / "shared")) == 2


def test_memory_then_disk_round_trip_is_bitwise(tmp_path):
    request = make_request()
    planner = CountingPlanner()
    cache = CachedPlanner(planner, PlanStore(tmp_path))
    first = cache.plan(request)
    second = cache.plan(request)
    assert planner.calls == 1 and cache.stats.memory_hits == 1
    assert_same_plan(first, served_plan(request))
    second.X[0, 0] = 1e9  # a returned plan is a copy: the cache is not changed through it
    assert_same_plan(cache.plan(request), first)
    fresh = CachedPlanner(planner, PlanStore(tmp_path))  # a new process, in effect
    assert_same_plan(fresh.plan(request), first)
    assert planner.calls == 1 and fresh.stats.disk_hits == 1
    other = CachedPlanner(CountingPlanner(tag="b"), PlanStore(tmp_path))
    other.plan(request)  # other settings, another key: planned
    assert other.stats.misses == 1


def test_the_lock_files_of_a_store_are_bounded_whatever_it_plans(tmp_path):
    """Forty plans leave forty entries and at most LOCK_STRIPES lock files, one per first
    hex digit of the keys."""
    cache = CachedPlanner(CountingPlanner(), PlanStore(tmp_path))
    keys = set()
    for k in range(40):
        request = make_request(final_time=8.0 + 0.1 * k)
        cache.plan(request)
        keys.add(plan_key(request, cache.settings))
    locks = sorted(p.name for p in tmp_path.glob(".*.lock"))
    assert len(PlanStore(tmp_path)) == 40
    assert locks == sorted({f".{key[0]}.lock" for key in keys})
    assert 1 < len(locks) <= LOCK_STRIPES


def test_lru_drops_the_least_recently_used():
    planner = CountingPlanner()
    cache = CachedPlanner(planner, None, max_entries=2)
    requests = [make_request(final_time=tf) for tf in (8.0, 9.0, 10.0)]
    for request in requests:
        cache.plan(request)
    cache.plan(requests[0])
    assert planner.calls == 4  # the first was dropped
    cache.plan(requests[2])
    assert planner.calls == 4


def _poison(store: PlanStore, key: str, request: PlanRequest, how: str) -> None:
    path = store.path(key)
    path.parent.mkdir(parents=True, exist_ok=True)
    if how == "empty":
        path.write_bytes(b"")
    elif how == "not-a-zip":
        path.write_bytes(b"not a zip file at all")
    elif how == "truncated":
        served_plan(request).save(path, key=key, defect=0.0)
        path.write_bytes(path.read_bytes()[:200])
    elif how == "meta-not-an-object":
        np.savez(
            path, meta=np.array("[1, 2, 3]"), t=np.zeros(3), X=np.zeros((3, 3)), U=np.zeros((3, 2))
        )
    elif how == "another-layout":
        np.savez(path, t=np.zeros(3))
    elif how == "folder":
        path.mkdir()
    elif how == "wrong-start":
        plan = served_plan(request)
        plan.X[0, 0] += 0.5
        plan.save(path, key=key, defect=plan_defect(plan))
    elif how == "wrong-horizon":
        other = make_request(final_time=9.0)
        plan = served_plan(other)
        plan.save(path, key=key, defect=plan_defect(plan))
    elif how == "another-key":
        plan = served_plan(request)
        plan.save(path, key="ab" * 32, defect=plan_defect(plan))
    elif how == "bent-dynamics":  # the recorded defect is not the plan's own
        plan = served_plan(request)
        defect = plan_defect(plan)
        plan.X[5, :2] += 0.3
        plan.save(path, key=key, defect=defect)
    else:
        raise AssertionError(how)


@pytest.mark.parametrize(
    "how",
    [
        "empty",
        "not-a-zip",
        "truncated",
        "meta-not-an-object",
        "another-layout",
        "wrong-start",
        "wrong-horizon",
        "another-key",
        "bent-dynamics",
    ],
)
def test_a_bad_or_poisoned_entry_is_replaced_not_served(tmp_path, how):
    request = make_request()
    planner = CountingPlanner(seed=3)
    store = PlanStore(tmp_path)
    key = plan_key(request, planner.settings)
    _poison(store, key, request, how)
    assert store.get(key, request) is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a bad entry is a miss, not a warning
        plan = CachedPlanner(planner, store).plan(request)
    assert planner.calls == 1
    assert_same_plan(plan, served_plan(request, 3))
    assert_same_plan(PlanStore(tmp_path).get(key, request), plan)  # replaced by a valid file


def test_a_folder_in_place_of_an_entry_warns_once_and_plans(tmp_path):
    request = make_request()
    planner = CountingPlanner()
    store = PlanStore(tmp_path)
    _poison(store, plan_key(request, planner.settings), request, "folder")
    cache = CachedPlanner(planner, store)
    with pytest.warns(RuntimeWarning, match="not usable"):
        plan = cache.plan(request)
    assert_same_plan(plan, served_plan(request))
    assert cache.store is None  # the disk is dropped, the plan kept
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cache.plan(make_request(final_time=9.0))  # no second warning


def test_a_folder_under_a_file_warns_once_and_plans(tmp_path):
    (tmp_path / "file").write_text("x")
    cache = CachedPlanner(CountingPlanner(), PlanStore(tmp_path / "file" / "plans"))
    with pytest.warns(RuntimeWarning, match="not usable"):
        cache.plan(make_request())
    assert cache.store is None


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_warns_once_and_plans(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        cache = CachedPlanner(CountingPlanner(), PlanStore(folder))
        with pytest.warns(RuntimeWarning, match="not usable"):
            cache.plan(make_request())
        assert cache.store is None
    finally:
        folder.chmod(0o755)


def test_a_store_path_that_is_a_file_raises(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="is a file"):
        PlanStore(tmp_path / "file")


def test_the_size_bound_evicts_the_oldest(tmp_path):
    planner = CountingPlanner()
    probe = PlanStore(tmp_path / "probe")
    probe.put("ab" * 32, served_plan(make_request()))
    size = probe.path("ab" * 32).stat().st_size
    store = PlanStore(tmp_path / "bounded", max_bytes=3 * size + size // 2)
    cache = CachedPlanner(planner, store)
    requests = [make_request(final_time=8.0 + k) for k in range(6)]
    for k, request in enumerate(requests):
        cache.plan(request)
        os.utime(store.path(plan_key(request, planner.settings)), (1e9 + k, 1e9 + k))
    files = list(store.directory.glob("*.npz"))
    assert sum(p.stat().st_size for p in files) <= store.max_bytes
    assert len(files) == 3
    kept = {plan_key(r, planner.settings) for r in requests[-3:]}
    assert {p.stem for p in files} == kept  # the newest three


def test_orphaned_temporary_files_are_removed(tmp_path):
    old = tmp_path / ".abc.npz.x1.tmp"
    new = tmp_path / ".abd.npz.x2.tmp"
    for path in (old, new):
        path.write_bytes(b"half a plan")
    os.utime(old, (time.time() - 3600, time.time() - 3600))
    PlanStore(tmp_path)
    assert not old.exists() and new.exists()  # a fresh one may be a live writer's


def test_written_files_follow_the_umask(tmp_path):
    request = make_request()
    store = PlanStore(tmp_path)
    store.put("ab" * 32, served_plan(request))
    mode = stat.S_IMODE(store.path("ab" * 32).stat().st_mode)
    assert mode == 0o666 & ~umask()


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="max_entries"):
        CachedPlanner(CountingPlanner(), None, max_entries=0)
    with pytest.raises(ValueError, match="lock_timeout"):
        CachedPlanner(CountingPlanner(), None, lock_timeout=0)
    with pytest.raises(ValueError, match="max_bytes"):
        PlanStore(tmp_path, max_bytes=0)
    with pytest.raises(ValueError, match="hex digest"):
        PlanStore(tmp_path).path("../etc/passwd")
    with pytest.raises(ValueError, match="PlanResult"):
        PlanStore(tmp_path).put("ab", "not a plan")  # type: ignore[arg-type]


def test_default_directory_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("TRAV_ENV_CACHE_DIR", str(tmp_path / "explicit"))
    assert default_cache_dir() == tmp_path / "explicit"
    monkeypatch.delenv("TRAV_ENV_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "trav-env" / "plans"


# --- two processes -----------------------------------------------------------------------


def _writer(directory: str, key: str, seed: int, rounds: int) -> None:
    store = PlanStore(directory)
    for _ in range(rounds):
        store.put(key, served_plan(make_request(), seed))


class _SlowLoggedPlanner(CountingPlanner):
    """Appends its pid to a log and takes a while (to overlap the processes)."""

    def __init__(self, log: str) -> None:
        super().__init__(seed=5)
        self.log = log

    def plan(self, request):
        with open(self.log, "a") as handle:
            handle.write(f"{os.getpid()}\n")
        time.sleep(0.5)
        return super().plan(request)


def _planner(directory: str, log: str, barrier) -> None:
    barrier.wait()
    CachedPlanner(_SlowLoggedPlanner(log), PlanStore(directory)).plan(make_request())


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
    plan, meta = PlanResult.load(PlanStore(tmp_path).path(key))  # a whole file
    assert any(plan.X.tobytes() == served_plan(make_request(), s).X.tobytes() for s in (0, 1))
    assert meta["key"] == key
    assert not list(Path(tmp_path).glob("*.tmp"))  # no temporary file left behind


def test_two_processes_missing_at_once_plan_once(tmp_path):
    log = tmp_path / "calls.log"
    context = multiprocessing.get_context("spawn")
    barrier = context.Barrier(2)
    workers = [
        context.Process(target=_planner, args=(str(tmp_path / "store"), str(log), barrier))
        for _ in range(2)
    ]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(120)
        assert worker.exitcode == 0
    assert len(log.read_text().split()) == 1  # the second waited for the lock, then read
    request = make_request()
    key = plan_key(request, _SlowLoggedPlanner(str(log)).settings)
    assert_same_plan(PlanStore(tmp_path / "store").get(key, request), served_plan(request, 5))
