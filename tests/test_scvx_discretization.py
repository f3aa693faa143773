"""FOH / ZOH discretisation against scipy's solve_ivp and finite differences of it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from baselines.scvx.discretization import Discretizer
from trav_env.dynamics import DubinsCar

DT = 0.3


def _flow(x0: np.ndarray, u0: np.ndarray, u1: np.ndarray, hold: str) -> np.ndarray:
    """The Dubins flow over one interval, integrated by scipy, controls held as ``hold``."""

    def rhs(t, s):
        w = t / DT if hold == "foh" else 0.0
        speed, turn = (1.0 - w) * u0 + w * u1
        return [speed * math.cos(s[2]), speed * math.sin(s[2]), turn]

    return solve_ivp(rhs, (0.0, DT), x0, rtol=1e-12, atol=1e-13, method="DOP853").y[:, -1]


@pytest.fixture
def trajectory():
    rng = np.random.default_rng(7)
    X = rng.normal(size=(5, 3))
    U = np.column_stack([rng.uniform(0.0, 5.0, 5), rng.uniform(-1.0, 1.0, 5)])
    return X, U


@pytest.mark.parametrize("hold", ["foh", "zoh"])
def test_propagation_matches_solve_ivp(hold, trajectory):
    X, U = trajectory
    disc = Discretizer(DubinsCar(), DT, hold=hold, substeps=10)
    expected = np.array([_flow(X[k], U[k], U[k + 1], hold) for k in range(4)])
    # RK4 with 10 substeps: O((DT / 10)^4) per interval, far below the 1e-6 defect tolerance
    assert np.abs(disc.propagate(X, U) - expected).max() < 1e-7
    assert np.allclose(disc.defects(X, U), X[1:] - expected, atol=1e-7)


@pytest.mark.parametrize("hold", ["foh", "zoh"])
def test_linearization_matches_finite_differences_of_the_true_flow(hold, trajectory):
    X, U = trajectory
    lin = Discretizer(DubinsCar(), DT, hold=hold).linearize(X, U)
    step = 1e-6
    for k in range(4):
        for j in range(3):
            e = np.eye(3)[j] * step
            column = _flow(X[k] + e, U[k], U[k + 1], hold) - _flow(X[k] - e, U[k], U[k + 1], hold)
            assert np.allclose(lin.A[k][:, j], column / (2 * step), atol=1e-6)
        for j in range(2):
            e = np.eye(2)[j] * step
            b = _flow(X[k], U[k] + e, U[k + 1], hold) - _flow(X[k], U[k] - e, U[k + 1], hold)
            c = _flow(X[k], U[k], U[k + 1] + e, hold) - _flow(X[k], U[k], U[k + 1] - e, hold)
            assert np.allclose(lin.B[k][:, j], b / (2 * step), atol=1e-6)
            assert np.allclose(lin.C[k][:, j], c / (2 * step), atol=1e-6)
    # the affine term reproduces the propagated reference exactly
    rebuilt = (
        np.einsum("kij,kj->ki", lin.A, X[:-1])
        + np.einsum("kij,kj->ki", lin.B, U[:-1])
        + np.einsum("kij,kj->ki", lin.C, U[1:])
        + lin.z
    )
    assert np.allclose(rebuilt, lin.propagated, atol=1e-12)
    if hold == "zoh":
        assert np.all(lin.C == 0.0)


def test_discretizer_rejects_bad_arguments():
    with pytest.raises(ValueError, match="hold"):
        Discretizer(DubinsCar(), DT, hold="cubic")
    with pytest.raises(ValueError, match="dt"):
        Discretizer(DubinsCar(), 0.0)
    with pytest.raises(ValueError, match="substeps"):
        Discretizer(DubinsCar(), DT, substeps=0)
