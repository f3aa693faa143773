"""FOH / ZOH discretisation against scipy's solve_ivp and finite differences of it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from trav_env.baselines.scvx.discretization import Discretizer
from trav_env.dynamics import DubinsCar

DT = 0.3


class NumpyDubins:
    """The Dubins car from the protocol only (no compiled fast path), written here in numpy."""

    state_dim = 3
    control_dim = 2

    def derivative(self, state, control):
        theta, speed, turn = state[..., 2], control[..., 0], control[..., 1]
        return np.stack([speed * np.cos(theta), speed * np.sin(theta), turn], axis=-1)

    def jacobians(self, state, control):
        theta, speed = state[..., 2], control[..., 0]
        a = np.zeros((*theta.shape, 3, 3))
        a[..., 0, 2], a[..., 1, 2] = -speed * np.sin(theta), speed * np.cos(theta)
        b = np.zeros((*theta.shape, 3, 2))
        b[..., 0, 0], b[..., 1, 0], b[..., 2, 1] = np.cos(theta), np.sin(theta), 1.0
        return a, b


def _reference_rk4(x0, u0, u1, dt, substeps, hold):
    """Plain RK4 of the augmented variational system over one interval, scalar maths.

    Returns the flow (3,) and [Phi | S_B | S_C] (3, 7)."""

    def rhs(y, s):
        wb, wc = (1.0 - s, s) if hold == "foh" else (1.0, 0.0)
        speed, turn = wb * u0 + wc * u1
        theta = y[2]
        a = np.array([[0, 0, -speed * math.sin(theta)], [0, 0, speed * math.cos(theta)], [0, 0, 0]])
        b = np.array([[math.cos(theta), 0], [math.sin(theta), 0], [0, 1]])
        sens = y[3:].reshape(3, 7)
        d_sens = a @ sens + np.hstack([np.zeros((3, 3)), wb * b, wc * b])
        f = [speed * math.cos(theta), speed * math.sin(theta), turn]
        return np.concatenate([f, d_sens.ravel()])

    y = np.concatenate([x0, np.hstack([np.eye(3), np.zeros((3, 4))]).ravel()])
    h = dt / substeps
    for i in range(substeps):
        s0 = i / substeps
        k1 = rhs(y, s0)
        k2 = rhs(y + 0.5 * h * k1, s0 + 0.5 / substeps)
        k3 = rhs(y + 0.5 * h * k2, s0 + 0.5 / substeps)
        k4 = rhs(y + h * k3, s0 + 1.0 / substeps)
        y = y + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return y[:3], y[3:].reshape(3, 7)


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


@pytest.mark.parametrize("model", [DubinsCar(), NumpyDubins()], ids=["compiled", "generic"])
@pytest.mark.parametrize("hold", ["foh", "zoh"])
@pytest.mark.parametrize("substeps", [1, 3, 10])
def test_discretization_equals_a_plain_rk4_of_the_variational_system(model, hold, substeps):
    # the compiled fast path of DubinsCar and the generic numpy integrator (a model
    # without ``held_flow``) both carry out exactly this RK4 scheme
    rng = np.random.default_rng(substeps)
    X = rng.normal(scale=3.0, size=(12, 3))
    U = np.column_stack([rng.uniform(0.0, 6.0, 12), rng.uniform(-1.1, 1.1, 12)])
    disc = Discretizer(model, DT, hold=hold, substeps=substeps)
    assert (disc._held_flow is not None) == isinstance(model, DubinsCar)
    lin = disc.linearize(X, U)
    for k in range(11):
        flow, sens = _reference_rk4(X[k], U[k], U[k + 1], DT, substeps, hold)
        np.testing.assert_allclose(lin.propagated[k], flow, rtol=0, atol=1e-12)
        np.testing.assert_allclose(lin.A[k], sens[:, :3], rtol=0, atol=1e-12)
        np.testing.assert_allclose(lin.B[k], sens[:, 3:5], rtol=0, atol=1e-12)
        np.testing.assert_allclose(lin.C[k], sens[:, 5:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(disc.propagate(X, U), lin.propagated, rtol=0, atol=1e-13)
    np.testing.assert_allclose(disc.defects(X, U), X[1:] - lin.propagated, rtol=0, atol=1e-13)
    for matrix in (lin.A, lin.B, lin.C, lin.z, lin.propagated):
        assert matrix.flags.c_contiguous


@pytest.mark.parametrize(
    "X, U, match",
    [
        (np.zeros((5, 4)), np.zeros((5, 2)), "X must"),
        (np.zeros((1, 3)), np.zeros((1, 2)), "X must"),
        (np.zeros(3), np.zeros(2), "X must"),
        (np.zeros((5, 3)), np.zeros((4, 2)), "U must"),
        (np.zeros((5, 3)), np.zeros((5, 3)), "U must"),
    ],
)
@pytest.mark.parametrize("model", [DubinsCar(), NumpyDubins()], ids=["compiled", "generic"])
def test_discretizer_rejects_bad_trajectories(X, U, match, model):
    disc = Discretizer(model, DT)
    for method in (disc.propagate, disc.defects, disc.linearize):
        with pytest.raises(ValueError, match=match):
            method(X, U)


def test_discretizer_rejects_bad_arguments():
    with pytest.raises(ValueError, match="hold"):
        Discretizer(DubinsCar(), DT, hold="cubic")
    with pytest.raises(ValueError, match="dt"):
        Discretizer(DubinsCar(), 0.0)
    with pytest.raises(ValueError, match="substeps"):
        Discretizer(DubinsCar(), DT, substeps=0)


@pytest.mark.parametrize("hold", ["foh", "zoh"])
def test_linearization_defects_are_the_discretizers(hold, trajectory):
    """The defects read from a linearisation's flow are those of Discretizer.defects."""
    X, U = trajectory
    disc = Discretizer(DubinsCar(), 0.2, hold)
    moved = X + 0.01 * np.random.default_rng(5).normal(size=X.shape)
    lin = disc.linearize(moved, U)
    assert np.array_equal(lin.defects(moved), disc.defects(moved, U))
