"""Software prefetch: compiled, harmless, and invisible in the vector step's results."""

from __future__ import annotations

import gymnasium as gym
import numba
import numpy as np
import pytest
from numba.core import errors

import trav_env  # noqa: F401  (registers the envs)
from trav_env.envs import kernel
from trav_env.prefetch import prefetch, prefetch_range
from trav_env.training.commands.bench_vec import _step_rows_unpipelined


@numba.njit
def _sum_with_prefetch(values, ahead):
    total = 0.0
    for k in range(values.size):
        prefetch(values, k + ahead)  # past the end too: a prefetch never faults
        total += values[k]
    prefetch_range(values, 0, values.size)
    return total


def test_prefetching_changes_no_value_and_never_faults():
    values = np.random.default_rng(0).random(1000)
    assert _sum_with_prefetch(values, 64) == _sum_with_prefetch(values, 0)
    assert _sum_with_prefetch(values, 10**9) == pytest.approx(values.sum())


def test_a_strided_array_is_refused_at_compile_time():
    @numba.njit
    def strided(values):
        prefetch(values[::2], 0)

    with pytest.raises(errors.TypingError, match="C-contiguous"):
        strided(np.zeros(8))


@pytest.mark.parametrize("parallel", [False, True])
def test_the_pipelined_batch_step_is_step_row_by_row_bitwise(parallel):
    """Rows with holes in ``active`` (resetting sub-envs) and a batch longer than a thread's
    chunk: the pipelined step leaves every row as :func:`kernel.step` does."""
    m = 150
    vec = gym.make_vec("trav_env:TravNav-v1", num_envs=m, vectorization_mode="vector_entry_point")
    vec.reset(seed=11)
    env = vec.unwrapped
    rng = np.random.default_rng(3)
    batch_step = kernel.step_batch_parallel if parallel else kernel.step_batch
    for _ in range(12):
        actions = rng.uniform(-1.0, 1.0, (m, 2)).astype(np.float32)
        active = rng.random(m) < 0.8
        works, obs = env._work.copy(), env._obs.copy()
        rows = np.flatnonzero(active)  # the active rows, one after the other
        stepped, observed = works[rows], obs[rows]
        _step_rows_unpipelined(env._episodes, env._terrains, stepped, observed, actions[rows], rows)
        works[rows], obs[rows] = stepped, observed
        batch_step(env._episodes, env._terrains, env._work, env._obs, actions, active)
        assert np.array_equal(env._work, works)
        assert np.array_equal(env._obs, obs)
    vec.close()
