"""ClarabelDirect against cvxpy's own paths: ``apply_parameters`` and ``Problem.solve``."""

from __future__ import annotations

from importlib.metadata import requires, version

import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp
from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet
from test_scvx_generic import GOAL, START, AvoidObstacle

from trav_env.baselines.scvx import SCvxPlanner, SCvxSettings, SCvxSolver
from trav_env.baselines.scvx.direct import CVXPY_TESTED, ClarabelDirect
from trav_env.baselines.scvx.discretization import Discretizer
from trav_env.scenarios import paper_scenario
from trav_env.spline import BSplineSurface


def _traversability_subproblem():
    scenario = paper_scenario()
    spline = BSplineSurface.from_map(scenario.map)
    planner = SCvxPlanner()
    problem = planner.problem(spline, scenario.start, scenario.goal, 9.0, 40)
    X, U = planner.initial_trajectories(problem, scenario.map)
    return planner._solver.subproblem(problem), problem, X, U


def _double_integrator_subproblem():
    problem = AvoidObstacle()
    s = np.linspace(0.0, 1.0, problem.num_intervals + 1)[:, None]
    X = (1 - s) * START + s * GOAL
    X[1:-1, 1] += 0.05
    U = np.zeros((problem.num_intervals + 1, 2))
    return SCvxSolver(SCvxSettings()).subproblem(problem), problem, X, U


@pytest.fixture(scope="module", params=["traversability", "double_integrator"])
def case(request):
    if request.param == "traversability":
        return _traversability_subproblem()
    return _double_integrator_subproblem()


def _set_reference(sub, problem, X, U, radius):
    disc = Discretizer(problem.model, problem.final_time / problem.num_intervals)
    sub.set_bounds(problem)
    sub.set_reference(problem, X, U, disc.linearize(X, U))
    sub.set_radius(radius)
    sub.push_values()  # cvxpy's own values, for ClarabelDirect(sub.problem) and cvxpy's solve


def _cvxpy_data(problem):
    """cvxpy's own problem data for the current values, in Clarabel's form."""
    data, _, _ = problem.get_problem_data(cp.CLARABEL)
    P, q, d, A, b = data[cp.settings.PARAM_PROB].apply_parameters(quad_obj=True, keep_zeros=True)
    return sp.triu(P).tocsc(), q, d, (-A).tocsc(), b


def test_problem_data_match_apply_parameters_for_random_parameters(case):
    sub, problem, X, U = case
    _set_reference(sub, problem, X, U, 0.5)
    direct = ClarabelDirect(sub.problem)
    rng = np.random.default_rng(1)
    for _ in range(3):
        for parameter in sub.problem.parameters():
            value = rng.normal(size=parameter.shape)
            parameter.value = np.abs(value) if parameter.is_nonneg() else value
        P, q, d, A, b = direct.problem_data()
        P_ref, q_ref, d_ref, A_ref, b_ref = _cvxpy_data(sub.problem)
        scale = 1.0 + max(abs(A_ref).max(), np.abs(b_ref).max(), np.abs(q_ref).max())
        assert abs(P - P_ref).max() <= 1e-12 * scale
        assert abs(A - A_ref).max() <= 1e-12 * scale
        assert np.abs(q - q_ref).max() <= 1e-12 * scale
        assert np.abs(b - b_ref).max() <= 1e-12 * scale
        assert d == pytest.approx(d_ref, rel=1e-12, abs=1e-12)
        # the fixed sparsity pattern Clarabel is updated in is cvxpy's (keep_zeros)
        P.sort_indices()
        for mine, ref in ((P, P_ref), (A, A_ref)):
            assert np.array_equal(mine.indptr, ref.indptr)
            assert np.array_equal(mine.indices, ref.indices)


def test_solves_updated_in_place_match_cvxpy_solve(case):
    """Three references in turn (the solver updated in place twice): each solution is
    optimal and feasible, read back in its place (variables, slacks, multipliers), with
    the optimum of cvxpy's ``Problem.solve(solver=CLARABEL)`` on the same values."""
    sub, problem, X, U = case
    rng = np.random.default_rng(2)
    for radius in (1.0, 0.3, 0.1):
        X_ref = X.copy()
        X_ref[1:-1] += rng.normal(scale=0.05, size=X_ref[1:-1].shape)
        _set_reference(sub, problem, X_ref, U, radius)
        direct = sub.solve(("CLARABEL",), "direct")
        assert direct.solver == "CLARABEL"
        assert direct.multipliers.shape == (problem.num_intervals, problem.model.state_dim)
        # cvxpy evaluates the objective and the constraints at the values written back
        assert float(sub.problem.objective.value) == pytest.approx(direct.objective, rel=1e-7)
        assert max(float(np.max(con.violation())) for con in sub.problem.constraints) < 1e-6
        slack_norm = sum(float(np.abs(v.value).sum()) for v in sub.terms.slacks)
        assert direct.slack_norm == pytest.approx(slack_norm, abs=1e-12)
        with_cvxpy = sub.solve(("CLARABEL",), "cvxpy")
        assert direct.objective == pytest.approx(with_cvxpy.objective, rel=1e-6)
        # the costs are strictly convex in U (X and V need not be unique: L1 terms)
        assert np.allclose(direct.U, with_cvxpy.U, atol=1e-4)
        scale = 1.0 + np.abs(with_cvxpy.multipliers).max()
        assert np.abs(direct.multipliers - with_cvxpy.multipliers).max() <= 1e-4 * scale


def test_updated_solver_matches_a_fresh_one():
    sub, problem, X, U = _double_integrator_subproblem()
    _set_reference(sub, problem, X, U, 1.0)
    updated = ClarabelDirect(sub.problem)
    updated.solve()
    _set_reference(sub, problem, X + 0.1, U + 0.2, 0.4)
    again = updated.solve()
    fresh = ClarabelDirect(sub.problem).solve()
    assert again.objective == pytest.approx(fresh.objective, rel=1e-7)
    columns = updated.columns(sub.X)
    assert np.allclose(again.x[columns], fresh.x[columns], atol=1e-5)
    assert not again.retried and again.status in ("Solved", "AlmostSolved")


def _tiny_problem(infeasible: bool = False):
    x = cp.Variable(2, name="x")
    p = cp.Parameter(2, name="p")
    p.value = np.array([1.0, -2.0])
    constraints = [x >= p, cp.sum(x) == 3.0]
    if infeasible:
        constraints.append(x <= p - 1.0)
    return cp.Problem(cp.Minimize(cp.sum_squares(x) + x[0]), constraints), x, constraints


def test_failed_solve_is_retried_with_defaults_then_reported():
    problem, x, constraints = _tiny_problem()
    problem.solve(solver=cp.CLARABEL)
    # two interior-point iterations are not enough: the retry with the defaults is
    strict = ClarabelDirect(problem, {"max_iter": 2})
    solution = strict.solve()
    assert solution.retried
    assert solution.objective == pytest.approx(problem.value, rel=1e-7)
    assert np.allclose(solution.x[strict.columns(x)], x.value, atol=1e-7)
    rows = strict.rows(constraints[1])
    assert np.allclose(solution.z[rows], constraints[1].dual_value, atol=1e-6)
    infeasible, _, _ = _tiny_problem(infeasible=True)
    assert ClarabelDirect(infeasible).solve() is None


def test_bad_problems_raise():
    x = cp.Variable(2, name="x")
    p = cp.Parameter(2, name="p")
    with pytest.raises(ValueError, match="parameters without a value"):
        ClarabelDirect(cp.Problem(cp.Minimize(cp.sum(x)), [x >= p]))
    p.value = np.ones(2)
    with pytest.raises(ValueError, match="DPP"):
        ClarabelDirect(cp.Problem(cp.Minimize(cp.sum(cp.multiply(p, p) @ x)), [x >= 0]))
    y = cp.Variable(2, nonneg=True, name="y")
    with pytest.raises(ValueError, match="attributes"):
        ClarabelDirect(cp.Problem(cp.Minimize(cp.sum(y)), [y >= p]))
    problem, _, _ = _tiny_problem()
    with pytest.raises(ValueError, match="not_a_setting"):
        ClarabelDirect(problem, {"not_a_setting": 1})


def test_solve_tolerance_loosens_the_solve_and_is_restored():
    """A loose ``tolerance`` takes fewer interior-point iterations and lands within it of the
    accurate optimum; the settings' tolerance comes back with ``None``."""
    sub, problem, X, U = _double_integrator_subproblem()
    _set_reference(sub, problem, X, U, 1.0)
    direct = ClarabelDirect(sub.problem)
    accurate = direct.solve()
    loose = direct.solve(1e-3)
    assert loose.iterations < accurate.iterations
    assert loose.objective == pytest.approx(accurate.objective, rel=1e-2)
    again = direct.solve()
    assert again.iterations == accurate.iterations
    assert again.objective == pytest.approx(accurate.objective, rel=1e-9)
    # a fresh solver built with a tolerance solves alike
    assert ClarabelDirect(sub.problem).solve(1e-3).iterations == loose.iterations
    for bad in (0.0, -1e-3, float("nan")):
        with pytest.raises(ValueError, match="tolerance"):
            direct.solve(bad)


def test_loose_solutions_are_projected_onto_the_bounds():
    """The subproblem's solution satisfies the problem's bounds and fixed entries exactly,
    whatever the solver's tolerance."""
    sub, problem, X, U = _traversability_subproblem()
    _set_reference(sub, problem, X, U, 1.0)
    solution = sub.solve(("CLARABEL",), "direct", 1e-2)
    X_lower, X_upper = problem.state_bounds
    U_lower, U_upper = problem.control_bounds
    assert np.array_equal(np.clip(solution.X, X_lower, X_upper), solution.X)
    assert np.array_equal(np.clip(solution.U, U_lower, U_upper), solution.U)
    assert np.array_equal(solution.X[0], problem.start)
    assert np.array_equal(solution.X[-1], problem.goal)
    assert np.array_equal(solution.U[0], problem.initial_control)
    assert np.array_equal(solution.U[-1], np.zeros(2))


def test_cvxpy_is_pinned_to_the_tested_range():
    """The direct backend reads cvxpy internals: the package pins the range its tests run
    on, and the installed cvxpy lies in it."""
    pins = [Requirement(r) for r in requires("trav-env") if r.startswith("cvxpy")]
    assert len(pins) == 1 and pins[0].specifier == SpecifierSet(CVXPY_TESTED)
    assert version("cvxpy") in SpecifierSet(CVXPY_TESTED)
