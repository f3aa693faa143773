"""TravTrack's plan store on a damaged disk: a cache path that is a file, folders where
entries should be, metadata that is not an object, poisoned entries, orphan temporary
files of a killed writer, and the size bound."""

from __future__ import annotations

import os
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import trav_env  # noqa: F401  (registers the environments)
from trav_env.envs.travtrack import TRAVTRACK_SCHEMA
from trav_env.plan_store import DEFAULT_MAX_BYTES, PlanStore, plan_key
from trav_env.plans import PlanResult, plan_defect

from support import StraightPlanner, make_track, runtime_warnings

# -- the plan cache of TravTrack-v1 -----------------------------------------------------------


@pytest.mark.parametrize("where", ["file", "file/plans"])
def test_a_plan_cache_dir_that_is_a_file_warns_once_and_plans(tmp_path, where):
    """ "Plan cache ...: a `plan_cache_dir` that is a file ...: the env warns once
    and plans without caching, never raises." """
    (tmp_path / "file").write_text("not a folder")
    StraightPlanner.calls = 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = make_track(tmp_path / where, scenario="random")
        env.reset(seed=0)
        env.step(env.action_space.sample())
        env.reset(seed=1)
    messages = runtime_warnings(caught)
    assert len(messages) == 1 and "not usable" in messages[0] and "file" in messages[0]
    assert StraightPlanner.calls == 2
    assert (tmp_path / "file").read_text() == "not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def _only_entry(folder: Path) -> Path:
    entries = list(folder.glob("*.npz"))
    assert len(entries) == 1, entries
    return entries[0]


def test_a_folder_where_an_entry_should_be_warns_once_and_plans(tmp_path):
    """ "Plan cache ...: a folder where an entry should be: the env warns once and
    plans without caching, never raises." """
    make_track(tmp_path, scenario="random").reset(seed=0)
    entry = _only_entry(tmp_path)
    entry.unlink()
    entry.mkdir()
    StraightPlanner.calls = 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = make_track(tmp_path, scenario="random")
        env.reset(seed=0)  # the entry that is a folder
        env.step(env.action_space.sample())
        env.reset(seed=1)  # another scenario: the disk is not tried again
    messages = runtime_warnings(caught)
    assert len(messages) == 1 and "not usable" in messages[0], messages
    assert StraightPlanner.calls == 2 and env.unwrapped.reference is not None
    assert entry.is_dir() and list(tmp_path.glob("*.npz")) == [entry]  # left as it was


def test_an_entry_whose_metadata_is_not_an_object_is_replaced(tmp_path):
    """ "Plan cache ...: an entry whose metadata is not an object ...: never
    raises" (a bad entry is a miss: planned again and replaced by a valid one)."""
    env = make_track(tmp_path)
    env.reset(seed=0)
    entry = _only_entry(tmp_path)
    request = env.unwrapped.plan_request(env.unwrapped.config["reference_time_budget"])
    np.savez(
        entry, meta=np.array("[1, 2, 3]"), t=np.zeros(3), X=np.zeros((3, 3)), U=np.zeros((3, 2))
    )
    StraightPlanner.calls = 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fresh = make_track(tmp_path)
        fresh.reset(seed=0)
    assert StraightPlanner.calls == 1
    key = plan_key(request, StraightPlanner().settings)
    stored = PlanStore(tmp_path).get(key, request)
    assert stored is not None and stored.X.tobytes() == fresh.unwrapped.reference.X.tobytes()


@pytest.mark.parametrize("poison", ["start", "goal", "horizon", "dynamics"])
def test_a_poisoned_entry_is_replaced_not_served(tmp_path, poison):
    """ "A cached plan is checked against the scenario it claims to serve before
    use; a poisoned entry is replaced, not served." """
    env = make_track(tmp_path)
    env.reset(seed=0)
    true_reference = env.unwrapped.reference
    entry = _only_entry(tmp_path)
    plan, meta = PlanResult.load(entry)
    defect = plan_defect(plan)
    if poison == "start":
        plan.X[0, :2] += 0.5
    elif poison == "goal":
        plan.X[-1, :2] -= 0.5
    elif poison == "horizon":
        plan.t = plan.t * 1.25
    else:  # bent between the ends, with the old defect on record
        plan.X[10, :2] += 0.3
    plan.save(entry, key=meta["key"], defect=defect if poison == "dynamics" else plan_defect(plan))
    StraightPlanner.calls = 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fresh = make_track(tmp_path)
        fresh.reset(seed=0)
    assert StraightPlanner.calls == 1  # planned again, the entry not served
    assert fresh.unwrapped.reference.X.tobytes() == true_reference.X.tobytes()
    replaced, _ = PlanResult.load(entry)
    assert replaced.X.tobytes() == true_reference.X.tobytes()


def test_orphan_temp_files_of_a_killed_writer_are_removed_at_make(tmp_path):
    """ "Orphan temp files from a killed writer are cleaned up." """
    orphan, live = tmp_path / ".abc.npz.x1.tmp", tmp_path / ".abd.npz.x2.tmp"
    for path in (orphan, live):
        path.write_bytes(b"half a plan")
    os.utime(orphan, (time.time() - 3600, time.time() - 3600))
    make_track(tmp_path)
    assert not orphan.exists() and live.exists()  # a fresh one may be a live writer's


def test_the_cache_size_bound_has_a_documented_default_and_is_configurable(tmp_path):
    """ "The cache has a size bound (oldest entries evicted; documented default,
    configurable)." """
    option = TRAVTRACK_SCHEMA.options["plan_cache_max_mb"]
    assert option.default * 2**20 == DEFAULT_MAX_BYTES == 256 * 2**20
    assert "plan_cache_max_mb" in TRAVTRACK_SCHEMA.describe() and "oldest" in option.doc
    with pytest.raises(ValueError, match="plan_cache_max_mb"):
        make_track(tmp_path, plan_cache_max_mb=0.0)
    probe = make_track(tmp_path / "probe", scenario="random")
    probe.reset(seed=0)
    size = _only_entry(tmp_path / "probe").stat().st_size
    bound = 2.5 * size
    env = make_track(tmp_path / "bounded", scenario="random", plan_cache_max_mb=bound / 2**20)
    order = []
    for seed in range(5):
        env.reset(seed=seed)
        budget = env.unwrapped.config["reference_time_budget"]  # the request the env made
        key = plan_key(env.unwrapped.plan_request(budget), StraightPlanner().settings)
        os.utime(tmp_path / "bounded" / f"{key}.npz", (1e9 + seed, 1e9 + seed))
        order.append(key)
    files = list((tmp_path / "bounded").glob("*.npz"))
    assert sum(p.stat().st_size for p in files) <= bound
    assert {p.stem for p in files} == set(order[-2:])  # the oldest evicted
