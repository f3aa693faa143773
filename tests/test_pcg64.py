"""The compiled first draws of ``numpy.random.default_rng(seed)`` against numpy itself."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from trav_env.pcg64 import uniforms

EDGE_SEEDS = [0, 1, 255, 256, 2**31 - 1, 2**31, 2**32 - 1, 2**32, 2**33, 2**33 + 2**24, 2**63 - 1]


@pytest.mark.parametrize("seed", EDGE_SEEDS)
def test_edge_seeds_give_numpys_draws_bitwise(seed):
    out = np.empty(7)
    uniforms(seed, out)
    assert np.array_equal(out, np.random.default_rng(seed).uniform(0.0, 1.0, size=7))


def test_random_seeds_of_every_magnitude_give_numpys_draws_bitwise():
    rng = np.random.default_rng(2026)
    values, shifts = rng.integers(0, 2**63, 500), rng.integers(0, 63, 500)
    seeds = [int(v) >> int(b) for v, b in zip(values, shifts, strict=True)]
    out = np.empty(2)
    for seed in seeds:
        uniforms(seed, out)
        assert np.array_equal(out, np.random.default_rng(seed).uniform(0.0, 1.0, size=2)), seed


def test_callable_from_numba_code():
    @numba.njit
    def offsets(seeds):
        out = np.empty((seeds.size, 2))
        for k in range(seeds.size):
            uniforms(seeds[k], out[k])
        return out

    seeds = np.array([3, 2**40 + 7])
    expected = [np.random.default_rng(int(s)).uniform(0.0, 1.0, size=2) for s in seeds]
    assert np.array_equal(offsets(seeds), np.array(expected))


def test_an_empty_output_draws_nothing():
    uniforms(5, np.empty(0))  # no error, nothing written
