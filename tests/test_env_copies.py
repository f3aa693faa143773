"""Copies of the envs (pickle, deepcopy): single envs of both ids, wrapped as gym.make
returns them, and the native vector envs, continue bitwise as their originals."""

from __future__ import annotations

import copy
import pickle
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import trav_env
import trav_env.baselines  # noqa: F401  (registers TravTrack-v1)
from trav_env.baselines.references import (
    FallbackPlanner,
    make_travtrack_env,
    make_travtrack_vector_env,
)
from trav_env.envs.vector import TravNavVectorEnv

STEPS = 200

COPIES: dict[str, Callable[[Any], Any]] = {
    "pickle": lambda env: pickle.loads(pickle.dumps(env)),
    "deepcopy": copy.deepcopy,
}


def assert_same(a: Any, b: Any, where: str = "") -> None:
    """``a`` and ``b`` bitwise equal: arrays by ``np.array_equal`` (and dtype), floats by
    ``==``, dicts, tuples and lists entry by entry."""
    assert type(a) is type(b), f"{where}: {type(a)} != {type(b)}"
    if isinstance(a, np.ndarray) and a.dtype == object:  # SameStep's final_obs
        assert a.shape == b.shape, f"{where}: shapes {a.shape} != {b.shape}"
        for k, (x, y) in enumerate(zip(a.ravel(), b.ravel(), strict=True)):
            assert_same(x, y, f"{where}[{k}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b), f"{where}: {a} != {b}"
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), f"{where}: keys {a.keys()} != {b.keys()}"
        for key in a:
            assert_same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b), f"{where}: lengths {len(a)} != {len(b)}"
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{k}]")
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def step_together(original: gym.Env, twin: gym.Env, rng: np.random.Generator) -> int:
    """Step both with the same ``STEPS`` actions (resetting both, unseeded, at an episode's
    end), asserting every output equal; the number of episode ends."""
    ends = 0
    for k in range(STEPS):
        # slow speeds: episodes last long enough to test the state, and still end
        action = np.array([rng.uniform(-1.0, 0.0), rng.uniform(-1.0, 1.0)], np.float32)
        a, b = original.step(action), twin.step(action)
        assert_same(a, b, f"step {k}")
        assert not np.isnan(a[1])
        if a[2] or a[3]:
            ends += 1
            assert_same(original.reset(), twin.reset(), f"reset after step {k}")
    return ends


def make_env(env_id: str, tmp_path) -> gym.Env:
    if env_id == "TravNav-v1":
        return gym.make("trav_env:TravNav-v1")
    # plans go through one store, so the twin's resets read the original's plans
    return gym.make(
        "trav_env.baselines:TravTrack-v1",
        terrain_seeds=[3, 4],
        reference_time_budget=0.5,
        plan_cache_dir=str(tmp_path / "plans"),
    )


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("env_id", ["TravNav-v1", "TravTrack-v1"])
def test_a_copy_of_a_running_env_steps_bitwise_like_it(env_id, how, tmp_path):
    env = make_env(env_id, tmp_path)
    env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(7):
        env.step(np.array([rng.uniform(-1, 0), rng.uniform(-1, 1)], np.float32))
    twin = COPIES[how](env)
    assert twin.unwrapped is not env.unwrapped
    assert np.array_equal(twin.unwrapped.state, env.unwrapped.state)
    ends = step_together(env, twin, rng)
    assert ends >= 2  # the copies' episodes end, and their resets agree too


@pytest.mark.parametrize("how", sorted(COPIES))
def test_a_copy_made_before_reset_steps_bitwise_like_the_original(how):
    env = gym.make("trav_env:TravNav-v1", obs_mode="goal", coarse_patch_size=3)
    twin = COPIES[how](env)
    assert_same(env.reset(seed=11), twin.reset(seed=11), "reset")
    step_together(env, twin, np.random.default_rng(1))


def test_a_copy_is_independent_of_its_original():
    env = gym.make("trav_env:TravNav-v1")
    env.reset(seed=2)
    twin = copy.deepcopy(env)
    before = twin.unwrapped.state
    for _ in range(5):
        env.step(np.array([1.0, 0.0], np.float32))
    assert np.array_equal(twin.unwrapped.state, before)  # the original moved, not the copy
    assert not np.array_equal(env.unwrapped.state, before)


def test_a_rendering_env_pickles_and_renders_the_same_frames():
    env = gym.make("trav_env:TravNav-v1", render_mode="rgb_array", render_size=64)
    env.reset(seed=4)
    env.step(np.array([0.5, 0.2], np.float32))
    env.render()  # a renderer exists: the copy makes its own
    twin = pickle.loads(pickle.dumps(env))
    for _ in range(3):
        env.step(np.array([0.5, 0.2], np.float32))
        twin.step(np.array([0.5, 0.2], np.float32))
    assert np.array_equal(env.render(), twin.render())


def vector_step_together(original: Any, twin: Any, num_envs: int, rng: np.random.Generator):
    ends = 0
    for k in range(STEPS):
        actions = np.column_stack(
            [rng.uniform(-1.0, 0.0, num_envs), rng.uniform(-1.0, 1.0, num_envs)]
        ).astype(np.float32)
        a, b = original.step(actions), twin.step(actions)
        assert_same(a, b, f"step {k}")
        ends += int(np.sum(a[2] | a[3]))
    return ends


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("autoreset_mode", ["NextStep", "SameStep"])
def test_a_copied_vector_env_steps_bitwise_like_it(how, autoreset_mode):
    vector = TravNavVectorEnv(3, autoreset_mode=autoreset_mode, coarse_patch_size=3)
    rng = np.random.default_rng(3)
    early = COPIES[how](vector)  # before its first reset
    assert_same(vector.reset(seed=8), early.reset(seed=8), "reset")
    for _ in range(9):
        vector.step(rng.uniform(-1, 1, (3, 2)).astype(np.float32))
        early.step(rng.uniform(-1, 1, (3, 2)).astype(np.float32))
    twin = COPIES[how](vector)
    for sub, original in zip(twin.envs, vector.envs, strict=True):
        assert np.shares_memory(sub.unwrapped._work, twin._work)  # the copy's own rows
        assert not np.shares_memory(sub.unwrapped._work, original.unwrapped._work)
    assert vector_step_together(vector, twin, 3, rng) >= 3


def test_a_pickled_travtrack_vector_env_steps_bitwise_like_it(tmp_path):
    vector = make_travtrack_vector_env(
        2, scenario="paper", plan_cache_dir=str(tmp_path / "plans"), reference_time_budget=1.0
    )
    vector.reset(seed=0)
    rng = np.random.default_rng(4)
    for _ in range(4):
        vector.step(rng.uniform(-1, 1, (2, 2)).astype(np.float32))
    twin = pickle.loads(pickle.dumps(vector))
    assert vector_step_together(vector, twin, 2, rng) >= 2


@pytest.mark.parametrize("how", sorted(COPIES))
def test_a_copied_reference_planner_plans_bitwise_like_the_original(how):
    # TravTrack's planner after it has planned (its compiled subproblems and Clarabel's
    # settings cached): the copy remakes what does not pickle and plans the same
    env = make_travtrack_env(scenario="paper", plan_cache_disk=False)
    env.reset()
    request = env.plan_request()
    planner = FallbackPlanner()
    planner.plan(request)
    twin = COPIES[how](planner)
    a, b = planner.plan(request), twin.plan(request)
    assert a.status is b.status
    for name in ("t", "X", "U"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert a.cost == b.cost
