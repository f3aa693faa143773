"""SCvx on the paper's paper, checked independently (solve_ivp, scipy's NdBSpline, eq. (9))."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from trav_env.baselines.scvx import ParameterValues, SCvxConfig, SCvxPlanner
from trav_env.baselines.scvx.discretization import Discretizer
from trav_env.dynamics import DubinsCar
from trav_env.maps import TraversabilityMap
from trav_env.paper import PAPER
from trav_env.plans import PlanStatus
from trav_env.robot import RobotLimits
from trav_env.scenarios import random_scenario
from trav_env.spline import BSplineSurface

EPSILON = PAPER.epsilon
LIMITS = RobotLimits()
TOL = 1e-6


@pytest.fixture(scope="module")
def planner():
    return SCvxPlanner()


@pytest.fixture(scope="module")
def paper_plans(planner, paper, paper_spline):
    return {
        tf: planner.plan(
            paper_spline, paper.start, paper.goal, final_time=tf, traversability_map=paper.map
        )
        for tf in PAPER.final_times
    }


def _flow_defects(result) -> np.ndarray:
    """Integrate each interval under the FOH controls with scipy, from the plan's node."""
    t, X, U = result.t, result.X, result.U

    def rhs(time, state, k):
        s = (time - t[k]) / (t[k + 1] - t[k])
        u1, u2 = (1.0 - s) * U[k] + s * U[k + 1]
        return [u1 * math.cos(state[2]), u1 * math.sin(state[2]), u2]

    out = np.empty((result.num_intervals, 3))
    for k in range(result.num_intervals):
        sol = solve_ivp(
            rhs, (t[k], t[k + 1]), X[k], args=(k,), rtol=1e-12, atol=1e-13, method="DOP853"
        )
        out[k] = sol.y[:, -1] - X[k + 1]
    return out


def _speed_limit(traversability: np.ndarray) -> np.ndarray:
    """Eq. (9) written out here, independently of RobotLimits."""
    excess = np.maximum(traversability - LIMITS.tau0, 0.0)
    return LIMITS.max_speed / (1.0 + LIMITS.speed_gain * excess)


def _check_node_constraints(result, paper_spline) -> np.ndarray:
    """Dynamics (scipy integration), (13), (14), signs, turn rate and bounds at every node;
    returns the map values at the nodes (scipy's NdBSpline of the same coefficients)."""
    X, U = result.X, result.U
    # dynamics: independent fine integration of the FOH controls
    assert np.abs(_flow_defects(result)).max() < 1e-6
    t_nodes = paper_spline.to_scipy()(X[:, :2])
    assert np.all(t_nodes <= LIMITS.tau1 - EPSILON + TOL)  # (13) with alpha = 0
    assert np.all(U[:, 0] <= _speed_limit(t_nodes + EPSILON) + TOL)  # (14)
    assert np.all(U[:, 0] >= -TOL)
    assert np.all(np.abs(U[:, 1]) <= LIMITS.omega_max + TOL)
    b = PAPER.bounds
    assert np.all((X[:, 0] >= b[0] - TOL) & (X[:, 0] <= b[1] + TOL))
    assert np.all((X[:, 1] >= b[2] - TOL) & (X[:, 1] <= b[3] + TOL))
    # the planner's own margins agree with this independent check
    assert all(float(np.min(m)) >= -TOL for m in result.margins.values())
    return t_nodes


@pytest.mark.parametrize("tf", PAPER.final_times)
def test_paper_plans_converge_and_satisfy_every_constraint(tf, paper_plans, paper, paper_spline):
    result = paper_plans[tf]
    assert result.status is PlanStatus.CONVERGED, result.settings.get("message")
    X, U = result.X, result.U
    assert X.shape == (41, 3) and U.shape == (41, 2)
    assert np.allclose(result.t, np.linspace(0.0, tf, 41))
    t_nodes = _check_node_constraints(result, paper_spline)
    assert np.allclose(X[0], paper.start, atol=TOL)
    assert np.allclose(X[-1, :2], paper.goal[:2], atol=TOL)
    assert math.cos(X[-1, 2] - paper.goal[2]) == pytest.approx(1.0, abs=1e-12)
    assert np.allclose(U[0], 0.0, atol=TOL) and np.allclose(U[-1], 0.0, atol=TOL)
    # the reported cost is the paper's objective, recomputed here
    expected = float(np.sum(U[:-1] ** 2) + np.sum(t_nodes[:-1]))
    assert result.cost == pytest.approx(expected, rel=1e-9)
    assert len(result.history) == result.iterations == len(result.iteration_times_s)


def test_paper_plans_stop_as_documented(paper_plans, planner):
    c = planner.config
    # issue 3's target, the paper's 15 iterations at tf = 8 s
    assert paper_plans[8.0].iterations <= 15
    for result in paper_plans.values():
        last, before = result.history[-1], result.history[-2]
        assert last.accepted
        # the last step was predicted to gain at most the tolerance (relative to the cost
        # at its reference): what stops these plans (the other rule, a step of at most
        # step_tolerance, needs a far smaller predicted gain)
        assert last.predicted_reduction <= c.predicted_reduction_tolerance * (1 + before.cost)
        # no virtual control nor slack, to the convex solver's accuracy
        assert last.virtual_control_norm < 1e-4 and last.slack_norm < 1e-4


def _speed_of_position(paper_spline, x, y):
    """(x, y) -> eq. (9) at T~ + epsilon, with scipy's NdBSpline for T~."""
    return _speed_limit(paper_spline.to_scipy()(np.column_stack([x, y])) + EPSILON)


def test_subproblem_curvatures_match_finite_differences(paper_plans, paper, paper_spline):
    """The convex curvature terms of the cost and of (14), against finite-difference
    Hessians of scipy's paper_spline and of eq. (9) written out here."""
    import cvxpy as cp

    planner = SCvxPlanner()
    problem = planner.problem(paper_spline, paper.start, paper.goal, 8.0, 40)
    X, U = paper_plans[8.0].X, paper_plans[8.0].U
    p = ParameterValues(problem.build(cp.Variable((41, 3)), cp.Variable((41, 2))).parameters)
    problem.assign(p, X, U)
    h = 1e-4
    x, y = X[:, 0], X[:, 1]

    def hessian(f):
        fxx = (f(x + h, y) - 2 * f(x, y) + f(x - h, y)) / h**2
        fyy = (f(x, y + h) - 2 * f(x, y) + f(x, y - h)) / h**2
        fxy = (f(x + h, y + h) - f(x + h, y - h) - f(x - h, y + h) + f(x - h, y - h)) / (4 * h**2)
        return np.stack([np.stack([fxx, fxy], -1), np.stack([fxy, fyy], -1)], -2)

    # (14): c_k = max(0, -lambda_min) of the speed limit's Hessian, away from its kink
    level = paper_spline.to_scipy()(X[:, :2]) + EPSILON
    away = np.abs(level - LIMITS.tau0) > 0.02
    assert away.sum() > 10
    expected = np.maximum(
        -np.linalg.eigvalsh(hessian(lambda a, b: _speed_of_position(paper_spline, a, b)))[:, 0], 0.0
    )
    c = 2.0 * p["speed_curvature"] ** 2
    assert np.allclose(c[away], expected[away], rtol=1e-3, atol=1e-3)
    assert np.all(c[level < LIMITS.tau0 - 0.02] == 0.0)  # flat limit, no curvature
    # cost: (r . d)^2 + w . d^2 = 1/2 d^T H+ d with H+ the PSD part of T~'s Hessian (k < N)
    values, vectors = np.linalg.eigh(
        hessian(lambda a, b: paper_spline.to_scipy()(np.column_stack([a, b])))
    )
    psd = np.einsum("kij,kj,klj->kil", vectors, np.maximum(values, 0.0), vectors)
    d = np.random.default_rng(0).normal(size=(41, 2))
    rank_one = p["cost_curvature_x"] * d[:, 0] + p["cost_curvature_y"] * d[:, 1]
    model = rank_one**2 + np.sum(p["cost_curvature_weight"][:, :2] * d**2, axis=1)
    expected = 0.5 * np.einsum("ki,kij,kj->k", d, psd, d)
    assert np.allclose(model[:40], expected[:40], rtol=1e-4, atol=1e-6)


def test_verify_integrates_on_the_true_terrain(paper_plans, paper):
    result = paper_plans[8.0]
    report = result.verify(paper.terrain, LIMITS, substeps=20)
    # the dense integration follows the plan's nodes
    assert report.max_state_error < 1e-4
    # the true terrain along the continuous path, sampled here independently at the nodes
    node_values = paper.terrain(result.X[:, 0], result.X[:, 1])
    assert report.max_traversability >= node_values.max() - 1e-3
    assert report.enters_nta == (report.max_traversability > LIMITS.tau1)
    assert report.samples == 2 * 20 * result.num_intervals + 1
    with pytest.raises(ValueError, match="substeps"):
        result.verify(paper.terrain, LIMITS, substeps=0)


def test_subproblem_is_dpp_and_cached_per_size(paper, paper_spline):
    planner = SCvxPlanner(max_iterations=2)
    for tf in (9.0, 10.0):
        planner.plan(paper_spline, paper.start, paper.goal, final_time=tf)
    cache = planner._solver._cache
    assert len(cache) == 1
    (sub,) = cache.values()
    assert sub.problem.is_dpp()
    planner.plan(paper_spline, paper.start, paper.goal, final_time=9.0, num_intervals=20)
    assert len(cache) == 2


@pytest.mark.parametrize("initial_control", [None, (1.5, -0.4)])
def test_direct_clarabel_matches_cvxpy(initial_control, paper, paper_spline):
    planner = SCvxPlanner()
    problem = planner.problem(paper_spline, paper.start, paper.goal, 9.0, 40, initial_control)
    X, U = planner.initial_trajectories(problem, paper.map)
    sub = planner._solver.subproblem(problem)
    disc = Discretizer(problem.model, problem.final_time / 40)
    sub.set_bounds(problem)
    sub.set_reference(problem, X, U, disc.linearize(X, U))
    sub.set_radius(0.3)
    direct = sub.solve(("CLARABEL",), "direct")
    through_cvxpy = sub.solve(("CLARABEL",), "cvxpy")
    assert direct.objective == pytest.approx(through_cvxpy.objective, rel=1e-6)
    assert np.allclose(direct.X, through_cvxpy.X, atol=1e-5)
    assert np.allclose(direct.U, through_cvxpy.U, atol=1e-5)
    expected_control = np.zeros(2) if initial_control is None else np.array(initial_control)
    assert np.allclose(direct.U[0], expected_control, atol=1e-7)
    # the dynamics multipliers read from Clarabel's duals are cvxpy's dual values
    assert direct.multipliers.shape == (40, 3)
    assert np.allclose(direct.multipliers, through_cvxpy.multipliers, rtol=1e-4, atol=1e-3)
    with pytest.raises(ValueError, match="shape"):
        sub.linear_values["A"] = np.zeros((3, 3))
    with pytest.raises(ValueError, match="unknown parameter"):
        sub.linear_values["D"] = np.zeros((3, 3))
    with pytest.raises(ValueError, match="nonneg"):
        sub.problem_values["speed_curvature"] = -np.ones(41)


def test_solver_fallback_and_failure_end_in_a_result(paper, paper_spline):
    fallback = SCvxPlanner(solvers=("NOT_A_SOLVER", "CLARABEL"), max_iterations=3)
    result = fallback.plan(paper_spline, paper.start, paper.goal, final_time=9.0)
    assert result.status is PlanStatus.MAX_ITERATIONS
    assert all(h.solver == "CLARABEL" for h in result.history)
    failing = SCvxPlanner(solvers=("NOT_A_SOLVER",), backend="cvxpy")
    result = failing.plan(paper_spline, paper.start, paper.goal, final_time=9.0)
    assert result.status is PlanStatus.SOLVER_ERROR
    assert "NOT_A_SOLVER" in result.settings["message"]


@pytest.mark.parametrize("overrides", [{"solvers": ("ECOS",)}, {"hold": "zoh"}])
def test_ecos_and_zoh_are_selectable(overrides, paper, paper_spline):
    result = SCvxPlanner(**overrides).plan(paper_spline, paper.start, paper.goal, final_time=10.0)
    assert result.converged, result.settings.get("message")
    hold = overrides.get("hold", "foh")
    defects = Discretizer(DubinsCar(), 10.0 / 40, hold).defects(result.X, result.U)
    assert np.abs(defects).max() < 1e-6
    assert all(h.solver == overrides.get("solvers", ("CLARABEL",))[0] for h in result.history)


@pytest.mark.parametrize("tf", [8.0, 9.0])
def test_warm_start_from_a_plan(tf, paper_plans, planner, paper, paper_spline):
    previous = paper_plans[tf]
    result = planner.plan(
        paper_spline, paper.start, paper.goal, final_time=tf, initial=(previous.X, previous.U)
    )
    assert result.converged
    assert result.iterations <= 3
    assert result.history[0].trust_radius == planner.config.warm_start_trust_radius
    # the same plan: a converged plan is a fixed point to the tolerances
    assert result.cost == pytest.approx(previous.cost, rel=1e-4)
    assert np.abs(result.X - previous.X).max() < 1e-2
    assert np.abs(result.U - previous.U).max() < 1e-2
    assert all(float(np.min(m)) >= -TOL for m in result.margins.values())
    assert result.settings["init"] == "warm"


def test_bad_input_raises_before_any_solve(paper, paper_spline):
    planner = SCvxPlanner()
    values = paper.map.values
    i, j = np.unravel_index(np.argmax(values), values.shape)
    in_nta = (paper.map.x[i], paper.map.y[j], 0.0)
    cases = [
        ({"start": in_nta}, "non-traversable|NTA margin"),
        ({"goal": in_nta}, "non-traversable|NTA margin"),
        ({"start": (9.0, 0.0, 0.0)}, "outside the map bounds"),
        ({"goal": (0.0, -8.0, 0.0)}, "outside the map bounds"),
        ({"num_intervals": 1}, "num_intervals"),
        ({"final_time": 0.0}, "final_time"),
        ({"final_time": -2.0}, "final_time"),
        ({"final_time": 2.0}, "farther than max_speed"),
        ({"initial": (np.zeros((3, 3)), np.zeros((3, 2)))}, "initial"),
        ({"initial_control": (math.nan, 0.0)}, "initial_control"),
        ({"initial_control": (-0.1, 0.0)}, "initial_control speed"),
        ({"initial_control": (LIMITS.max_speed + 0.1, 0.0)}, "initial_control speed"),
        ({"initial_control": (1.0, -LIMITS.omega_max - 0.1)}, "initial_control turn rate"),
        ({"initial_control": (1.0, 0.0, 0.0)}, "initial_control"),
        ({"initial_control": "fast"}, "initial_control"),
    ]
    for kwargs, message in cases:
        args = {"start": paper.start, "goal": paper.goal, **kwargs}
        start, goal = args.pop("start"), args.pop("goal")
        with pytest.raises(ValueError, match=message):
            planner.plan(paper_spline, start, goal, **args)
    assert planner._solver._cache == {}, "no subproblem is built for bad input"
    with pytest.raises(ValueError, match="init"):
        SCvxPlanner(init="bogus")
    with pytest.raises(ValueError, match="rho0 <= rho1 <= rho2"):
        SCvxPlanner(rho1=0.9, rho2=0.5)
    with pytest.raises(ValueError, match="warm_start_trust_radius"):
        SCvxPlanner(warm_start_trust_radius=5.0)
    with pytest.raises(ValueError, match="merit_weight_factor"):
        SCvxPlanner(merit_weight_factor=0.5)
    with pytest.raises(ValueError, match="continuation_smoothing"):
        SCvxPlanner(continuation_smoothing=-0.1)
    with pytest.raises(ValueError, match="continuation_tolerance"):
        SCvxPlanner(continuation_tolerance=0.0)
    for name in ("solver_tolerance", "continuation_solver_tolerance"):
        for bad in (0.0, -1e-6, math.nan):
            with pytest.raises(ValueError, match=name):
                SCvxPlanner(**{name: bad})
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="continuation_max_iterations"):
            SCvxPlanner(continuation_max_iterations=bad)
    with pytest.raises(TypeError):
        SCvxPlanner(not_a_field=1)
    assert SCvxConfig().as_dict()["limits"]["tau1"] == LIMITS.tau1


def test_plan_with_an_initial_control(planner, paper, paper_spline):
    """A plan starting with a given control: it converges, starts with exactly that
    control and satisfies every node constraint (independent check)."""
    control = np.array([0.5, -1.0])  # slower than the speed limit (14) at the start
    assert control[0] < _speed_limit(paper_spline.to_scipy()(paper.start[:2]) + EPSILON)
    result = planner.plan(
        paper_spline,
        paper.start,
        paper.goal,
        final_time=9.0,
        traversability_map=paper.map,
        initial_control=control,
    )
    assert result.converged, result.settings.get("message")
    assert np.allclose(result.U[0], control, atol=TOL)
    assert np.allclose(result.U[-1], 0.0, atol=TOL)
    assert np.allclose(result.X[0], paper.start, atol=TOL)
    assert np.allclose(result.X[-1, :2], paper.goal[:2], atol=TOL)
    _check_node_constraints(result, paper_spline)
    assert result.settings["initial_control"] == control.tolist()
    # the boundary margin measures U[0] against the initial control, not against zero
    assert result.margins["boundary"][0] >= planner.config.defect_tolerance - TOL
    # one subproblem for plans with and without an initial control
    assert len(planner._solver._cache) == 1


def test_default_initial_control_is_the_papers_zero(planner, paper_plans, paper, paper_spline):
    explicit = planner.plan(
        paper_spline,
        paper.start,
        paper.goal,
        final_time=11.0,
        traversability_map=paper.map,
        initial_control=(0.0, 0.0),
    )
    default = paper_plans[11.0]
    assert explicit.iterations == default.iterations
    np.testing.assert_array_equal(explicit.X, default.X)
    np.testing.assert_array_equal(explicit.U, default.U)
    assert default.settings["initial_control"] == [0.0, 0.0]


@pytest.mark.parametrize("warm", [True, False])
def test_mid_course_replan_reproduces_the_tail(warm, paper_plans, planner, paper_spline, paper):
    """Re-planning from node k of a converged plan with initial_control = U[k] is the plan's
    own tail problem (same cost, same end conditions): warm-started from the tail it
    returns the tail at once; from the A* initial guess it converges to it closely."""
    tf, k = 8.0, 10
    plan = paper_plans[tf]
    tail_X, tail_U = plan.X[k:], plan.U[k:]
    result = planner.plan(
        paper_spline,
        plan.X[k],
        plan.X[-1],
        final_time=tf - plan.t[k],
        num_intervals=plan.num_intervals - k,
        initial=(tail_X, tail_U) if warm else None,
        traversability_map=paper.map,
        initial_control=plan.U[k],
    )
    assert result.converged, result.settings.get("message")
    assert np.allclose(result.U[0], plan.U[k], atol=TOL)
    _check_node_constraints(result, paper_spline)
    tail_cost = float(np.sum(tail_U[:-1] ** 2) + np.sum(paper_spline.to_scipy()(tail_X[:-1, :2])))
    if warm:
        assert result.iterations == 1
        assert np.abs(result.X - tail_X).max() < 1e-6
        assert np.abs(result.U - tail_U).max() < 1e-6
    else:
        assert np.abs(result.X - tail_X).max() < 0.03
        assert np.abs(result.U - tail_U).max() < 0.1
    assert result.cost == pytest.approx(tail_cost, rel=1e-3)


def test_continuation_phases_are_reported_and_find_the_lower_basin(
    paper_plans, planner, paper, paper_spline
):
    """The default plan runs a first phase on the smoothed map; its iterations come first in
    the history, numbered on. Without it, SCvx from the same A* trajectory stops in a
    higher local optimum of the same problem (the map's grid-scale bumps); both are
    converged, checked independently."""
    plan = paper_plans[8.0]
    report = plan.settings["continuation"]
    assert report["used"] and report["status"] == "converged"
    assert report["smoothing_m"] == planner.config.continuation_smoothing
    assert 0 < report["iterations"] < plan.iterations
    assert [r.iteration for r in plan.history] == list(range(1, plan.iterations + 1))
    plain = SCvxPlanner(continuation_smoothing=0.0).plan(
        paper_spline, paper.start, paper.goal, final_time=8.0, traversability_map=paper.map
    )
    assert plain.converged and plain.settings["continuation"] is None
    _check_node_constraints(plain, paper_spline)
    assert plan.cost < 0.98 * plain.cost
    # a warm start is already near a solution: no continuation
    warm = planner.plan(paper_spline, paper.start, paper.goal, initial=(plan.X, plan.U))
    assert warm.settings["continuation"] is None and warm.iterations == 1


def test_solver_rejects_bad_settings_overrides(planner, paper, paper_spline):
    from trav_env.baselines.scvx import SCvxSettings, SCvxSolver

    problem = planner.problem(paper_spline, paper.start, paper.goal)
    X, U = planner.initial_trajectories(problem, paper.map)
    solver = SCvxSolver()
    for name in ("step_tolerance", "predicted_reduction_tolerance", "defect_tolerance"):
        for bad in (0.0, -1.0, math.nan):
            with pytest.raises(ValueError, match=name):
                solver.solve(problem, X, U, settings=SCvxSettings(**{name: bad}))
    assert solver._cache == {}


def test_clip_to_bounds_puts_a_reference_inside_every_bound(planner, paper, paper_spline):
    problem = planner.problem(paper_spline, paper.start, paper.goal, initial_control=(1.0, 0.2))
    rng = np.random.default_rng(3)
    X = rng.uniform(-12.0, 12.0, (problem.num_intervals + 1, 3))
    U = rng.uniform(-8.0, 8.0, (problem.num_intervals + 1, 2))
    Xc, Uc = problem.clip_to_bounds(X, U)
    b = PAPER.bounds
    assert np.all((Xc[:, 0] >= b[0]) & (Xc[:, 0] <= b[1]) & (Xc[:, 1] >= b[2]) & (Xc[:, 1] <= b[3]))
    assert np.array_equal(Xc[1:-1, 2], X[1:-1, 2])  # the heading is free between the ends
    assert np.array_equal(Xc[[0, -1]], np.stack([problem.start, problem.goal]))
    assert np.all(Uc[:, 0] >= 0) and np.all(np.abs(Uc[:, 1]) <= LIMITS.omega_max)
    assert np.array_equal(Uc[0], [1.0, 0.2]) and np.array_equal(Uc[-1], [0.0, 0.0])
    inside = (X[:, 0] > b[0]) & (X[:, 0] < b[1])
    assert np.array_equal(Xc[1:-1][inside[1:-1], 0], X[1:-1][inside[1:-1], 0])
    assert X.min() < b[0]  # the draw did leave the box: the test clips something


def test_unconverged_first_phase_falls_back_to_the_initial_trajectory(paper, paper_spline):
    """A first phase cut short (one iteration cannot converge from the A* trajectory) hands
    the initial trajectory, not its unconverged plan, to the second phase: the plan is then
    the plain, continuation-free one."""
    kwargs = {"final_time": 9.0, "traversability_map": paper.map}
    # accurate convex solves, so that the two planners' subproblems agree to rounding
    tight = {"solver_tolerance": 1e-8, "continuation_solver_tolerance": 1e-8}
    cut = SCvxPlanner(continuation_max_iterations=1, **tight).plan(
        paper_spline, paper.start, paper.goal, **kwargs
    )
    plain = SCvxPlanner(continuation_smoothing=0.0, **tight).plan(
        paper_spline, paper.start, paper.goal, **kwargs
    )
    report = cut.settings["continuation"]
    assert report["iterations"] == 1 and not report["used"]
    assert report["status"] == "max_iterations"
    assert cut.converged and cut.iterations == plain.iterations + 1
    # equal to the solver's accuracy (Clarabel, updated in place, keeps the scaling of the
    # first subproblem it solved: two planners differ by ~1e-7)
    assert np.abs(cut.X - plain.X).max() < 1e-5 and np.abs(cut.U - plain.U).max() < 1e-5
    assert cut.cost == pytest.approx(plain.cost, rel=1e-7)


def test_planner_keeps_the_grid_search_of_the_last_map(paper, paper_spline):
    """The A* graph is built once per map (map values are read-only) and rebuilt for
    another map or another NTA bound; plans are the same either way."""
    planner = SCvxPlanner(max_iterations=1, continuation_smoothing=0.0)
    problem = planner.problem(paper_spline, paper.start, paper.goal)
    first = planner.initial_trajectories(problem, paper.map)
    search = planner.initial_trajectories._grid_search
    assert search is not None and search.map is paper.map
    again = planner.initial_trajectories(problem, paper.map)
    assert planner.initial_trajectories._grid_search is search
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))
    other = TraversabilityMap(np.array(paper.map.values), paper.map.x, paper.map.y)
    planner.initial_trajectories(problem, other)
    assert (
        planner.initial_trajectories._grid_search is not search
        and planner.initial_trajectories._grid_search.map is other
    )
    tighter = SCvxPlanner(epsilon=0.1, max_iterations=1)
    tighter.initial_trajectories._grid_search = planner.initial_trajectories._grid_search
    tighter.initial_trajectories(tighter.problem(paper_spline, paper.start, paper.goal), other)
    assert tighter.initial_trajectories._grid_search.forbidden_above == pytest.approx(
        LIMITS.tau1 - 0.1
    )


def test_map_values_follow_the_problems_spline(planner, paper, paper_spline):
    """The problem keeps the map's values at the last nodes it evaluated; a copy of the
    problem on another spline (the continuation's smoothed map) evaluates its own."""
    import copy

    problem = planner.problem(paper_spline, paper.start, paper.goal)
    X, U = planner.initial_trajectories(problem, paper.map)
    cost = problem.cost(X, U)
    smooth = copy.copy(problem)
    smooth.spline = paper_spline.smoothed(0.5)
    expected = float(np.sum(U[:-1] ** 2) + np.sum(smooth.spline.value(X[:-1, 0], X[:-1, 1])))
    assert smooth.cost(X, U) == pytest.approx(expected, rel=1e-12)
    assert smooth.cost(X, U) != pytest.approx(cost, rel=1e-6)
    moved = X.copy()
    moved[5, 0] += 0.3  # same array shape, other nodes: evaluated anew
    expected = float(np.sum(U[:-1] ** 2) + np.sum(paper_spline.value(moved[:-1, 0], moved[:-1, 1])))
    assert problem.cost(moved, U) == pytest.approx(expected, rel=1e-12)
    assert problem.cost(X, U) == pytest.approx(cost, rel=1e-15)


def test_cost_curvature_is_half_the_psd_part_of_the_hessian():
    """The closed-form split ``r r^T + diag(w)`` equals half the eigendecomposition's PSD part
    for definite, indefinite, negative definite, singular and zero Hessians."""
    from trav_env.baselines.scvx.traversability import _curvature_terms

    rng = np.random.default_rng(11)
    H = rng.normal(scale=3.0, size=(200, 2, 2))
    H = H + H.transpose(0, 2, 1)
    special = np.array(
        [
            [[2.0, 0.0], [0.0, 1.0]],  # definite, diagonal
            [[-2.0, 0.5], [0.5, -1.0]],  # negative definite
            [[1.0, 1.0], [1.0, 1.0]],  # singular
            [[0.0, 0.0], [0.0, 0.0]],  # zero
            [[-1.0, 0.0], [0.0, 3.0]],  # indefinite, diagonal
            [[0.0, 2.0], [2.0, 0.0]],  # indefinite, zero diagonal
        ]
    )
    H = np.concatenate([H, special])
    zeros = np.zeros(len(H))
    r, w, _ = _curvature_terms(H[:, 0, 0], H[:, 0, 1], H[:, 1, 1], zeros, zeros, zeros, zeros)
    model = np.einsum("ki,kj->kij", r, r) + np.einsum("ki,ij->kij", w, np.eye(2))
    values, vectors = np.linalg.eigh(H)
    expected = 0.5 * np.einsum("kij,kj,klj->kil", vectors, np.maximum(values, 0.0), vectors)
    assert np.allclose(model, expected, atol=1e-12, rtol=1e-12)
    assert np.all(w >= 0.0)


def test_a_plan_does_not_depend_on_the_plans_before_it(paper, paper_spline):
    """Bitwise the same plan planned first in a fresh planner or after other plans (the
    Clarabel solver is made anew per plan): datasets and evaluations do not depend on how
    episodes were spread over workers."""
    other = random_scenario(3)
    other_spline = BSplineSurface.from_map(other.map)

    def paper_plan(planner):
        return planner.plan(paper_spline, paper.start, paper.goal, final_time=8.0)

    fresh = paper_plan(SCvxPlanner())
    used = SCvxPlanner()
    used.plan(other_spline, other.start, other.goal, final_time=9.0)
    after = paper_plan(used)
    again = paper_plan(used)
    for plan in (after, again):
        assert plan.X.tobytes() == fresh.X.tobytes() and plan.U.tobytes() == fresh.U.tobytes()


def test_position_margin_keeps_the_plan_off_the_maps_edge():
    """On ground that is cheapest at the left edge, the plan runs along the edge; with a
    position margin its nodes keep that distance from it (the endpoints are farther)."""
    from trav_env.baselines.scvx.planner import _inner_bounds
    from trav_env.maps import TraversabilityMap
    from trav_env.spline import BSplineSurface

    axis = np.linspace(-10.0, 10.0, 101)
    values = np.clip((axis[:, None] + 10.0) / 0.6, 0.0, 1.0) * 0.5 + 0.0 * axis[None, :]
    terrain_map = TraversabilityMap(values, axis, axis.copy())
    spline = BSplineSurface.from_map(terrain_map)
    start, goal = np.array([-9.6, -6.0, np.pi / 2]), np.array([-9.6, 6.0, np.pi / 2])
    lowest = {}
    for margin in (0.0, 0.25):
        plan = SCvxPlanner(position_margin=margin, init="straight").plan(
            spline, start, goal, final_time=8.0, traversability_map=terrain_map
        )
        assert plan.converged
        lowest[margin] = float(plan.X[:, 0].min())
    assert lowest[0.0] < -10.0 + 0.15  # hugs the edge
    assert lowest[0.25] >= -10.0 + 0.25 - 1e-6
    # the box never cuts off an endpoint nearer the border than the margin
    assert _inner_bounds((-10, 10, -10, 10), 0.25, (-9.9, 0.0), (0.0, 9.95)) == (
        -9.9,
        9.75,
        -9.75,
        9.95,
    )
    with pytest.raises(ValueError, match="position_margin"):
        SCvxPlanner(position_margin=-1.0)
