"""The SCvx subproblem as built (bounds merged into the trust region, few auxiliary variables)
against the plain formulation written out here in cvxpy, and the problem-declared bounds."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from test_scvx_generic import GOAL, START, AvoidObstacle

from trav_env.baselines.scvx import SCvxPlanner, SCvxSettings, SCvxSolver
from trav_env.baselines.scvx.discretization import Discretizer
from trav_env.baselines.scvx.problem import variable_bounds
from trav_env.baselines.scvx.traversability import TraversabilityProblem
from trav_env.plans import PlanStatus

#: tight tolerances for the solutions compared entry by entry
TIGHT = {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9}


class PlainSubproblem:
    """The subproblem as first written: a variable ``V`` with dynamics equalities and
    ``abs(V)``, a two-sided trust region on every entry, separate bound rows, boundary
    equalities, the cost curvature as squares of ``r_i . d`` (``r_i`` from the eigenvectors
    of ``T~``'s Hessian) and (14) with ``cp.square``."""

    def __init__(self, problem: TraversabilityProblem, weight: float) -> None:
        num = problem.num_intervals
        self.X, self.U = cp.Variable((num + 1, 3)), cp.Variable((num + 1, 2))
        self.V = cp.Variable((num, 3))
        self.alpha, self.beta = cp.Variable(num + 1), cp.Variable(num + 1)
        vec = lambda size: cp.Parameter(size)  # noqa: E731
        self.p = {
            name: vec(num)
            for name in [f"A{i}{j}" for i in range(3) for j in range(3)]
            + [f"{c}{i}{j}" for c in "BC" for i in range(3) for j in range(2)]
            + [f"z{i}" for i in range(3)]
        }
        self.p.update(
            {
                name: cp.Parameter((num + 1, k), name=name)
                for name, k in (("X_ref", 3), ("U_ref", 2), ("X_radius", 3), ("U_radius", 2))
            }
        )
        node = ["t_offset", "grad_x", "grad_y", "speed_offset", "speed_grad_x", "speed_grad_y"]
        node += ["speed_curvature_x", "speed_curvature_y"]
        node += [f"r{i}_{c}" for i in range(2) for c in ("x", "y", "offset")]
        self.p.update({name: vec(num + 1) for name in node})
        self.p["speed_curvature"] = cp.Parameter(num + 1, nonneg=True)
        p, X, U, V = self.p, self.X, self.U, self.V
        self.dynamics = []
        for i in range(3):
            rhs = p[f"z{i}"] + V[:, i]
            for j in range(3):
                rhs = rhs + cp.multiply(p[f"A{i}{j}"], X[:-1, j])
            for j in range(2):
                rhs = rhs + cp.multiply(p[f"B{i}{j}"], U[:-1, j])
                rhs = rhs + cp.multiply(p[f"C{i}{j}"], U[1:, j])
            self.dynamics.append(X[1:, i] == rhs)
        t_lin = p["t_offset"] + cp.multiply(p["grad_x"], X[:, 0])
        t_lin = t_lin + cp.multiply(p["grad_y"], X[:, 1])
        speed_lin = (
            p["speed_offset"]
            + cp.multiply(p["speed_grad_x"], X[:, 0])
            + cp.multiply(p["speed_grad_y"], X[:, 1])
            - cp.square(cp.multiply(p["speed_curvature"], X[:, 0]) - p["speed_curvature_x"])
            - cp.square(cp.multiply(p["speed_curvature"], X[:, 1]) - p["speed_curvature_y"])
        )
        b, omega = problem.bounds, problem.limits.omega_max
        self.fixed = {
            "start": cp.Parameter(3),
            "goal": cp.Parameter(3),
            "initial_control": cp.Parameter(2),
        }
        constraints = [
            *self.dynamics,
            X - p["X_ref"] <= p["X_radius"],
            p["X_ref"] - X <= p["X_radius"],
            U - p["U_ref"] <= p["U_radius"],
            p["U_ref"] - U <= p["U_radius"],
            X[0] == self.fixed["start"],
            X[num] == self.fixed["goal"],
            U[0] == self.fixed["initial_control"],
            U[num] == 0,
            X[:, 0] >= b[0],
            X[:, 0] <= b[1],
            X[:, 1] >= b[2],
            X[:, 1] <= b[3],
            U[:, 0] >= 0,
            cp.abs(U[:, 1]) <= omega,
            t_lin <= problem.nta_bound + self.alpha,
            U[:, 0] <= speed_lin + self.beta,
            self.alpha >= 0,
            self.beta >= 0,
        ]
        self.slack = cp.sum(self.alpha) + cp.sum(self.beta)
        curvature = sum(
            cp.sum_squares(
                cp.multiply(p[f"r{i}_x"][:num], X[:num, 0])
                + cp.multiply(p[f"r{i}_y"][:num], X[:num, 1])
                - p[f"r{i}_offset"][:num]
            )
            for i in range(2)
        )
        cost = cp.sum_squares(U[:num]) + cp.sum(t_lin[:num]) + curvature
        objective = cost + weight * cp.sum(cp.abs(V)) + problem.slack_weight * self.slack
        self.problem = cp.Problem(cp.Minimize(objective), constraints)

    def set(self, problem, X, U, lin, radius, shared) -> None:
        """The reference's values: the linearisation, the radius, and the map's terms
        ``shared`` with the subproblem under test (its parameters of the same meaning); the
        cost curvature from the eigenvectors of the paper_spline's Hessian, computed here."""
        p = self.p
        for i in range(3):
            p[f"z{i}"].value = lin.z[:, i]
            for j in range(3):
                p[f"A{i}{j}"].value = lin.A[:, i, j]
            for j in range(2):
                p[f"B{i}{j}"].value = lin.B[:, i, j]
                p[f"C{i}{j}"].value = lin.C[:, i, j]
        p["X_ref"].value, p["U_ref"].value = X, U
        p["X_radius"].value = np.broadcast_to(radius * problem.state_scale, X.shape)
        p["U_radius"].value = np.broadcast_to(radius * problem.control_scale, U.shape)
        for name, parameter in p.items():
            if name in shared.parameters:
                parameter.value = shared[name]
        hxx, hxy, hyy = problem.spline.hessian(X[:, 0], X[:, 1])
        values, vectors = np.linalg.eigh(
            np.stack([np.stack([hxx, hxy], -1), np.stack([hxy, hyy], -1)], -2)
        )
        for i in range(2):
            r = np.sqrt(0.5 * np.maximum(values[:, i], 0.0))[:, None] * vectors[:, :, i]
            p[f"r{i}_x"].value, p[f"r{i}_y"].value = r[:, 0], r[:, 1]
            p[f"r{i}_offset"].value = r[:, 0] * X[:, 0] + r[:, 1] * X[:, 1]
        self.fixed["start"].value = problem.start
        self.fixed["goal"].value = problem.goal
        self.fixed["initial_control"].value = problem.initial_control


def _reference_in_bounds(planner, problem, traversability_map):
    """The A* initial trajectory, clipped into the bounds as the planner does."""
    X, U = planner.initial_trajectories(problem, traversability_map)
    problem.goal = X[-1].copy()
    return problem.clip_to_bounds(X, U)


@pytest.mark.parametrize(
    "bounds, initial_control",
    [(None, None), ((-4.3, 4.3, -7.3, 5.3), (1.5, -0.4))],
    ids=["paper", "tight-bounds-moving-start"],
)
def test_subproblem_has_the_plain_formulations_optimum(
    paper, paper_spline, bounds, initial_control
):
    """The A* trajectory and two iterates (each the previous reference's solution) at
    several trust radii: the same objective, trajectory, slacks and dynamics multipliers
    as the plain formulation, with the bounds and the trust region both active."""
    planner = SCvxPlanner()
    problem = TraversabilityProblem(
        paper_spline,
        paper.start,
        paper.goal,
        8.0,
        40,
        limits=planner.config.limits,
        epsilon=planner.config.epsilon,
        bounds=bounds,
        initial_control=initial_control,
    )
    X, U = _reference_in_bounds(planner, problem, paper.map)
    weight = planner.config.virtual_control_weight
    sub = SCvxSolver(planner.config).subproblem(problem)
    plain = PlainSubproblem(problem, weight)
    disc = Discretizer(problem.model, problem.final_time / problem.num_intervals)
    bound_active = trust_active = 0
    lower, upper, _, _ = variable_bounds(problem)
    sub.set_bounds(problem)
    for _ in range(3):
        lin = disc.linearize(X, U)
        sub.set_reference(problem, X, U, lin)
        for radius in (1.0, 0.3, 0.03):
            sub.set_radius(radius)
            plain.set(problem, X, U, lin, radius, sub.problem_values)
            plain.problem.solve(solver=cp.CLARABEL, **TIGHT)
            assert plain.problem.status == cp.OPTIMAL
            direct = sub.solve(("CLARABEL",), "direct")
            assert direct.objective == pytest.approx(plain.problem.value, rel=1e-6)
            sub.push_values()
            sub.problem.solve(solver=cp.CLARABEL, **TIGHT)
            assert sub.problem.value == pytest.approx(plain.problem.value, rel=1e-9)
            # U is unique (the cost is strictly convex in it); X and V are when V = 0 (X is
            # then U's flow), else only to the accuracy of the L1 terms' flat directions
            assert np.abs(sub.U.value - plain.U.value).max() < 1e-5
            tol = 1e-5 if np.abs(plain.V.value).max() < 1e-7 else 1e-4
            assert np.abs(sub.X.value - plain.X.value).max() < tol
            assert np.abs(sub.V.value - plain.V.value).max() < tol
            slack_norm = sum(float(np.abs(v.value).sum()) for v in sub.terms.slacks)
            assert slack_norm == pytest.approx(float(plain.slack.value), abs=1e-6)
            # the dynamics multipliers need not be unique (V = 0 at the kink of |V|): their
            # largest magnitude, the algorithm's merit weight, is
            multipliers = np.column_stack([con.dual_value for con in plain.dynamics])
            largest = np.abs(multipliers).max()
            assert np.abs(direct.multipliers).max() == pytest.approx(largest, rel=1e-4)
            x_free = plain.X.value[1:-1, :2]
            at_bound = np.any(np.minimum(x_free - lower[1:-1, :2], upper[1:-1, :2] - x_free) < 1e-7)
            at_bound |= np.any(np.abs(plain.U.value[1:-1, 1]) > problem.limits.omega_max - 1e-7)
            at_trust = np.abs(plain.X.value[1:-1] - X[1:-1]) > radius - 1e-7
            bound_active += int(at_bound)
            trust_active += int(at_trust.any() and at_bound)
        X, U = direct.X, direct.U
    assert bound_active >= 3 and trust_active >= 2


#: an acceleration limit that the double integrator's plan reaches, m/s^2
ACCEL_LIMIT = 0.5


class LimitedAvoidObstacle(AvoidObstacle):
    """The double integrator's problem with ``|a| <= ACCEL_LIMIT`` as a constraint."""

    def build(self, X, U):
        terms = super().build(X, U)
        terms.constraints[4] = cp.abs(U) <= ACCEL_LIMIT
        return terms


class BoundedAvoidObstacle(AvoidObstacle):
    """The same with its boundary conditions and ``|a| <= ACCEL_LIMIT`` declared as bounds
    instead of constraints."""

    def build(self, X, U):
        terms = super().build(X, U)
        terms.constraints = terms.constraints[-2:]  # the obstacle and its slack
        return terms

    @property
    def state_bounds(self):
        num = self.num_intervals
        lower, upper = np.full((num + 1, 4), -np.inf), np.full((num + 1, 4), np.inf)
        lower[0] = upper[0] = START
        lower[num] = upper[num] = GOAL
        return lower, upper

    @property
    def control_bounds(self):
        num = self.num_intervals
        lower, upper = np.full((num + 1, 2), -ACCEL_LIMIT), np.full((num + 1, 2), ACCEL_LIMIT)
        lower[0] = upper[0] = lower[num] = upper[num] = 0.0
        return lower, upper


def test_declared_bounds_give_the_constrained_problems_plan():
    as_constraints, as_bounds = LimitedAvoidObstacle(), BoundedAvoidObstacle()
    num = as_bounds.num_intervals
    s = np.linspace(0.0, 1.0, num + 1)[:, None]
    X0 = (1 - s) * START + s * GOAL
    X0[1:-1, 1] += 0.05
    U0 = np.zeros((num + 1, 2))
    # the two formulations have the same optimum: solved accurately, the same plan
    settings = SCvxSettings(step_tolerance=1e-6, solver_tolerance=1e-9)
    plans = [SCvxSolver(settings).solve(p, X0, U0) for p in (as_constraints, as_bounds)]
    assert all(plan.status is PlanStatus.CONVERGED for plan in plans)
    assert plans[1].iterations == plans[0].iterations
    assert np.abs(plans[1].X - plans[0].X).max() < 1e-5
    assert np.abs(plans[1].U - plans[0].U).max() < 1e-5
    assert np.abs(plans[1].U).max() == pytest.approx(ACCEL_LIMIT, abs=1e-6)  # active
    assert np.abs(plans[1].U[[0, -1]]).max() < 1e-9 and np.allclose(plans[1].X[-1], GOAL)
    # the declared bounds replace rows: fewer rows than the constrained problem's
    rows = [
        SCvxSolver(settings).subproblem(p).problem.get_problem_data(cp.CLARABEL)[0]["A"].shape[0]
        for p in (as_constraints, as_bounds)
    ]
    assert rows[1] < rows[0]


def test_bad_bounds_raise():
    problem = BoundedAvoidObstacle()
    num = problem.num_intervals
    good = problem.control_bounds
    bad_cases = {
        "shape": (np.zeros((num, 2)), np.zeros((num, 2))),
        "NaN": (np.full((num + 1, 2), np.nan), good[1]),
        "lower <= upper": (good[1] + 1.0, good[1]),
        "pair": 3.0,
    }
    for match, bounds in bad_cases.items():
        with pytest.raises(ValueError, match=match):
            variable_bounds(_WithControlBounds(bounds))
    # a problem without declared bounds: none
    lower_x, upper_x, lower_u, upper_u = variable_bounds(AvoidObstacle())
    assert np.all(lower_x == -np.inf) and np.all(upper_x == np.inf)
    assert lower_u.shape == (num + 1, 2) and np.all(upper_u == np.inf)


class _WithControlBounds(AvoidObstacle):
    def __init__(self, control_bounds):
        super().__init__()
        self.control_bounds = control_bounds


def test_bounds_fixing_other_entries_than_the_built_ones_raise():
    solver = SCvxSolver()
    built = BoundedAvoidObstacle()
    sub = solver.subproblem(built)
    other = BoundedAvoidObstacle()
    lower, upper = other.control_bounds
    lower[1] = upper[1] = 0.0  # one more fixed node, same structure_key

    class Other(BoundedAvoidObstacle):
        control_bounds = (lower, upper)

    with pytest.raises(ValueError, match="fix other entries"):
        sub.set_bounds(Other())
