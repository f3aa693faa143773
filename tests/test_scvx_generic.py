"""The generic SCvx on a second vehicle: a planar double integrator around a round obstacle.

The problem is defined here, from the protocol only; the algorithm's code is untouched.
"""

from __future__ import annotations

import inspect

import cvxpy as cp
import numpy as np

import trav_env.baselines.scvx.algorithm as algorithm
from trav_env.baselines.scvx import SCPProblem, SCvxSettings, SCvxSolver, SubproblemTerms
from trav_env.plans import PlanStatus

CENTER = np.array([0.0, 0.3])
RADIUS = 1.5
START = np.array([-5.0, 0.0, 0.0, 0.0])
GOAL = np.array([5.0, 0.0, 0.0, 0.0])
ACCEL_MAX = 2.0


class DoubleIntegrator:
    """State (px, py, vx, vy) in m and m/s, control (ax, ay) in m/s^2."""

    state_dim = 4
    control_dim = 2

    def derivative(self, state, control):
        state, control = np.asarray(state, float), np.asarray(control, float)
        return np.concatenate(np.broadcast_arrays(state[..., 2:], control), axis=-1)

    def jacobians(self, state, control):
        shape = np.broadcast_shapes(np.shape(state)[:-1], np.shape(control)[:-1])
        a = np.zeros((*shape, 4, 4))
        a[..., 0, 2] = a[..., 1, 3] = 1.0
        b = np.zeros((*shape, 4, 2))
        b[..., 2, 0] = b[..., 3, 1] = 1.0
        return a, b


class AvoidObstacle:
    """min sum |a_k|^2 s.t. double-integrator dynamics, |a| <= ACCEL_MAX, ||p - c|| >= r."""

    def __init__(self, num_intervals: int = 30, final_time: float = 10.0, weight: float = 1e3):
        self.model = DoubleIntegrator()
        self.num_intervals = num_intervals
        self.final_time = final_time
        self.weight = weight
        self.state_scale = np.ones(4)
        self.control_scale = np.ones(2)

    @property
    def structure_key(self):
        return ("double-integrator-obstacle", self.num_intervals)

    def build(self, X, U):
        num = self.num_intervals
        p = {name: cp.Parameter(num + 1, name=name) for name in ("nx", "ny", "offset")}
        slack = cp.Variable(num + 1)
        # linearised ||p - c|| >= r: n . p + offset >= r - slack, with n the reference's normal
        distance = cp.multiply(p["nx"], X[:, 0]) + cp.multiply(p["ny"], X[:, 1]) + p["offset"]
        constraints = [
            X[0] == START,
            X[num] == GOAL,
            U[0] == 0,
            U[num] == 0,
            cp.abs(U) <= ACCEL_MAX,
            distance >= RADIUS - slack,
            slack >= 0,
        ]
        return SubproblemTerms(
            cost=cp.sum_squares(U[:num]),
            penalty=self.weight * cp.sum(slack),
            constraints=constraints,
            parameters=p,
            slacks=(slack,),
        )

    def assign(self, values, X, U):
        offset = X[:, :2] - CENTER
        normal = offset / np.linalg.norm(offset, axis=1, keepdims=True)
        values["nx"] = normal[:, 0]
        values["ny"] = normal[:, 1]
        values["offset"] = -normal @ CENTER

    def _gaps(self, X):
        return np.maximum(RADIUS - np.linalg.norm(X[:, :2] - CENTER, axis=1), 0.0)

    def cost(self, X, U):
        return float(np.sum(U[:-1] ** 2))

    def violations(self, X, U):
        gaps = self._gaps(X)
        return self.weight * float(gaps.sum()), float(gaps.max())


def _exact_foh_flow(X, U, dt):
    """Closed form: with a(t) linear on the interval, p gains v dt + (2 a0 + a1) dt^2 / 6."""
    p, v = X[:-1, :2], X[:-1, 2:]
    a0, a1 = U[:-1], U[1:]
    return np.hstack([p + v * dt + (2 * a0 + a1) * dt**2 / 6, v + (a0 + a1) * dt / 2])


def test_the_protocol_is_satisfied_and_the_algorithm_is_generic():
    assert isinstance(AvoidObstacle(), SCPProblem)
    source = inspect.getsource(algorithm).lower()
    for word in ("dubins", "spline", "traversab", "speed_limit", "tau1"):
        assert word not in source, f"the algorithm mentions {word!r}"


def test_double_integrator_goes_around_the_obstacle():
    problem = AvoidObstacle()
    num, dt = problem.num_intervals, problem.final_time / problem.num_intervals
    s = np.linspace(0.0, 1.0, num + 1)[:, None]
    X0 = (1 - s) * START + s * GOAL  # straight through the obstacle
    X0[1:-1, 1] += 0.05  # off the symmetry axis
    U0 = np.zeros((num + 1, 2))
    outcome = SCvxSolver(SCvxSettings(step_tolerance=1e-6)).solve(problem, X0, U0)
    assert outcome.status is PlanStatus.CONVERGED, outcome.message
    X, U = outcome.X, outcome.U
    assert np.abs(_exact_foh_flow(X, U, dt) - X[1:]).max() < 1e-6
    assert np.linalg.norm(X[:, :2] - CENTER, axis=1).min() >= RADIUS - 1e-6
    assert np.abs(U).max() <= ACCEL_MAX + 1e-6
    assert np.allclose(X[0], START) and np.allclose(X[-1], GOAL, atol=1e-6)
    # it goes round on the side away from the centre's offset (y < 0 is shorter)
    assert X[num // 2, 1] < CENTER[1] - RADIUS + 1e-3
    # ZOH through the same algorithm code
    zoh = SCvxSolver(SCvxSettings(hold="zoh")).solve(problem, X0, U0)
    assert zoh.status is PlanStatus.CONVERGED
