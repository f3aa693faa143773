"""The direct IPOPT baseline: CasADi twins of the core maths, a plan checked independently,
its set-ups (one RK4 step, limited-memory Hessian, JIT), bad input."""

from __future__ import annotations

import math
import sys

import casadi
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from trav_env.baselines.ipopt import (
    IpoptPlanner,
    casadi_bspline,
    casadi_dubins_derivative,
    casadi_foh_step,
)
from trav_env.dynamics import DubinsCar
from trav_env.maps import TraversabilityMap
from trav_env.plans import PlanStatus
from trav_env.robot import RobotLimits
from trav_env.spline import BSplineSurface

LIMITS = RobotLimits()
EPSILON = 0.05


HILL = (0.0, -0.15)


def bump_map(centre=HILL, bounds=(-3.0, 3.0, -2.0, 2.0), h=0.2) -> TraversabilityMap:
    """Flat ground with one non-traversable round hill (peak T = 1) at ``centre``."""
    x = np.linspace(bounds[0], bounds[1], round((bounds[1] - bounds[0]) / h) + 1)
    y = np.linspace(bounds[2], bounds[3], round((bounds[3] - bounds[2]) / h) + 1)
    gx, gy = np.meshgrid(x, y, indexing="ij")
    r2 = (gx - centre[0]) ** 2 + (gy - centre[1]) ** 2
    return TraversabilityMap(0.05 + 0.95 * np.exp(-r2 / 0.8**2), x, y)


START = np.array([-2.4, 0.0, 0.0])
GOAL = np.array([2.4, 0.0, 0.0])
FINAL_TIME = 3.0
N = 15


def foh_flow(x0, u_a, u_b, dt):
    """Independent reference: the Dubins ODE under the linear control, by solve_ivp."""

    def rhs(t, x):
        u = u_a + (u_b - u_a) * t / dt
        return [u[0] * math.cos(x[2]), u[0] * math.sin(x[2]), u[1]]

    sol = solve_ivp(rhs, (0.0, dt), x0, method="DOP853", rtol=1e-12, atol=1e-12)
    return sol.y[:, -1]


# -- CasADi twins of the core -------------------------------------------------------------


def test_casadi_dynamics_equal_dubins_car():
    rng = np.random.default_rng(1)
    states = rng.uniform(-4.0, 4.0, (50, 3))
    controls = rng.uniform(-3.0, 6.0, (50, 2))
    expected = DubinsCar().derivative(states, controls)
    x = casadi.SX.sym("x", 3)
    u = casadi.SX.sym("u", 2)
    f = casadi.Function("f", [x, u], [casadi_dubins_derivative(x, u)])
    got = np.array(f.map(50)(states.T, controls.T)).T
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-14)


def test_foh_step_matches_exact_flow_and_scvx_discretisation():
    from trav_env.baselines.scvx import Discretizer

    rng = np.random.default_rng(2)
    dt = 0.2
    step = casadi_foh_step(10)
    X = rng.uniform(-2.0, 2.0, (9, 3))
    U = np.column_stack([rng.uniform(0.0, 5.5, 9), rng.uniform(-1.0, 1.0, 9)])
    got = np.array(step.map(8)(X[:-1].T, U[:-1].T, U[1:].T, dt)).T
    exact = np.array([foh_flow(X[k], U[k], U[k + 1], dt) for k in range(8)])
    # RK4 with 10 substeps of 0.02 s: flow error ~1e-8 m, far below the 1e-6 defect target
    np.testing.assert_allclose(got, exact, rtol=0, atol=1e-7)
    scvx = Discretizer(DubinsCar(), dt, "foh", 10).propagate(X, U)
    np.testing.assert_allclose(got, scvx, rtol=0, atol=1e-12)


@pytest.mark.parametrize("fit", ["paper", "interpolate"])
def test_casadi_bspline_equals_surface(fit):
    rng = np.random.default_rng(3)
    x = -1.3 + 0.25 * np.arange(14)
    y = 0.7 + 0.25 * np.arange(11)
    spline = BSplineSurface(rng.uniform(0.0, 1.0, (14, 11)), x, y, fit=fit)
    function = casadi_bspline((14, 11))
    point = casadi.MX.sym("point", 2)
    coefficients = casadi.MX.sym("c", function.size1_in(1))
    value = function(point, coefficients, [x[0], y[0]], spline.h)
    evaluate = casadi.Function("S", [point, coefficients], [value, casadi.jacobian(value, point)])
    b = spline.bounds
    px = np.concatenate([rng.uniform(b[0], b[1], 200), [b[0], b[1], b[0], b[1]]])
    py = np.concatenate([rng.uniform(b[2], b[3], 200), [b[2], b[2], b[3], b[3]]])
    flat = spline.coefficients.ravel(order="F")
    values, gradients = [], []
    for xk, yk in zip(px, py, strict=True):
        v, g = evaluate([xk, yk], flat)
        values.append(float(v))
        gradients.append(np.array(g).ravel())
    gx, gy = spline.gradient(px, py)
    np.testing.assert_allclose(values, spline.value(px, py), rtol=0, atol=1e-10)
    np.testing.assert_allclose(np.array(gradients), np.column_stack([gx, gy]), rtol=0, atol=1e-10)


# -- a plan, checked independently --------------------------------------------------------


@pytest.fixture(scope="module")
def planner():
    return IpoptPlanner(num_intervals=N, final_time=FINAL_TIME)


@pytest.fixture(scope="module")
def bump():
    traversability_map = bump_map()
    return traversability_map, BSplineSurface.from_map(traversability_map)


def check_plan(result, spline, start, goal, tf):
    """Every constraint of (10) with (13)-(14) at every node, recomputed independently."""
    X, U = result.X, result.U
    n = X.shape[0] - 1
    dt = tf / n
    np.testing.assert_allclose(result.t, np.linspace(0.0, tf, n + 1))
    for k in range(n):
        np.testing.assert_allclose(X[k + 1], foh_flow(X[k], U[k], U[k + 1], dt), atol=1e-6)
    T = spline.to_scipy()(np.column_stack([X[:, 0], X[:, 1]]))
    assert T.max() <= LIMITS.tau1 - EPSILON + 1e-7
    excess = np.maximum(T + EPSILON - LIMITS.tau0, 0.0)
    assert np.all(U[:, 0] <= LIMITS.max_speed / (1.0 + LIMITS.speed_gain * excess) + 1e-7)
    assert np.all(U[:, 0] >= -1e-9)
    assert np.all(np.abs(U[:, 1]) <= LIMITS.omega_max + 1e-9)
    b = spline.bounds
    assert np.all((X[:, 0] >= b[0] - 1e-9) & (X[:, 0] <= b[1] + 1e-9))
    assert np.all((X[:, 1] >= b[2] - 1e-9) & (X[:, 1] <= b[3] + 1e-9))
    np.testing.assert_allclose(X[0], start, atol=1e-9)
    np.testing.assert_allclose(X[-1, :2], goal[:2], atol=1e-9)
    turns = (X[-1, 2] - goal[2]) / (2.0 * math.pi)
    assert abs(turns - round(turns)) < 1e-9
    np.testing.assert_allclose(U[[0, -1]], 0.0, atol=1e-9)
    cost = np.sum(U[:n] ** 2) + np.sum(T[:n])
    assert result.cost == pytest.approx(cost, rel=1e-9)
    return T


@pytest.mark.parametrize("init", ["astar", "straight"])
def test_plan_converges_and_satisfies_every_constraint(planner, bump, init):
    traversability_map, spline = bump
    # the straight line crosses the NTA: the constraints are not idle
    line = np.linspace(START[:2], GOAL[:2], 50)
    assert spline.value(line[:, 0], line[:, 1]).max() > LIMITS.tau1
    run = IpoptPlanner(planner.config, init=init)
    result = run.plan(spline, START, GOAL, traversability_map=traversability_map)
    assert result.status is PlanStatus.CONVERGED, result.settings["ipopt_status"]
    assert result.planner == "ipopt"
    assert result.iterations > 0
    assert result.X.shape == (N + 1, 3) and result.U.shape == (N + 1, 2)
    T = check_plan(result, spline, START, GOAL, FINAL_TIME)
    assert T.max() > LIMITS.tau0  # the plan drives through constrained ground near the hill
    assert set(result.margins) >= {"nta", "speed_limit", "turn_rate", "dynamics", "boundary"}
    for name, margin in result.margins.items():
        assert margin.shape == (N + 1,)
        assert margin.min() >= -1e-9, name


def test_nlp_is_built_once_and_parameters_change_the_solution(planner, bump):
    traversability_map, spline = bump
    first = planner.plan(spline, START, GOAL, traversability_map=traversability_map)
    moved_map = bump_map(centre=(0.3, 0.4))
    moved = BSplineSurface.from_map(moved_map)
    goal = np.array([2.4, -0.3, 0.5])
    second = planner.plan(moved, START, goal, final_time=3.5, traversability_map=moved_map)
    assert len(planner._transcriptions) == 1  # one NLP of this size, reused
    assert second.converged
    check_plan(second, moved, START, goal, 3.5)
    fresh = IpoptPlanner(num_intervals=N).plan(
        moved, START, goal, final_time=3.5, traversability_map=moved_map
    )
    np.testing.assert_allclose(second.X, fresh.X, atol=1e-6)
    assert np.abs(second.X - first.X).max() > 0.1
    # warm start from a previous plan: converges to the same plan
    warm = planner.plan(moved, START, goal, final_time=3.5, initial=(second.X, second.U))
    assert warm.settings["init"] == "warm"
    np.testing.assert_allclose(warm.X, second.X, atol=1e-5)


def rk4_foh_step(x, u_a, u_b, dt):
    """Independent reference: one classical RK4 step of the Dubins ODE under the linear
    control from ``u_a`` to ``u_b``."""

    def f(state, u):
        return np.array([u[0] * math.cos(state[2]), u[0] * math.sin(state[2]), u[1]])

    u_mid = 0.5 * (u_a + u_b)
    k1 = f(x, u_a)
    k2 = f(x + 0.5 * dt * k1, u_mid)
    k3 = f(x + 0.5 * dt * k2, u_mid)
    k4 = f(x + dt * k3, u_b)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def test_one_rk4_step_per_interval_meets_the_dynamics_at_the_substeps_cost(planner, bump):
    """substeps=1: the plan satisfies its own one-step RK4 dynamics to the feasibility
    tolerance, the exact flow to RK4's error, and costs what the 10-substep plan costs."""
    traversability_map, spline = bump
    fine = IpoptPlanner(planner.config, init="straight")
    coarse = IpoptPlanner(planner.config, init="straight", substeps=1)
    reference = fine.plan(spline, START, GOAL, traversability_map=traversability_map)
    result = coarse.plan(spline, START, GOAL, traversability_map=traversability_map)
    assert result.status is PlanStatus.CONVERGED, result.settings["ipopt_status"]
    assert result.settings["substeps"] == 1
    X, U = result.X, result.U
    dt = FINAL_TIME / N
    rk4 = np.array([rk4_foh_step(X[k], U[k], U[k + 1], dt) for k in range(N)])
    np.testing.assert_allclose(X[1:], rk4, rtol=0, atol=1e-6)
    exact = np.array([foh_flow(X[k], U[k], U[k + 1], dt) for k in range(N)])
    error = np.abs(X[1:] - exact).max()
    assert 1e-7 < error < 1e-3  # RK4's error at dt = 0.2 s: present, and small
    assert result.margins["dynamics"].min() >= 0.0
    assert result.cost == pytest.approx(reference.cost, rel=1e-4)
    np.testing.assert_allclose(result.X, reference.X, atol=1e-3)


def test_limited_memory_hessian_reaches_the_exact_hessians_plan(planner, bump):
    traversability_map, spline = bump
    exact = planner.plan(spline, START, GOAL, traversability_map=traversability_map)
    quasi = IpoptPlanner(planner.config, hessian_approximation="limited-memory").plan(
        spline, START, GOAL, traversability_map=traversability_map
    )
    assert quasi.converged and quasi.settings["hessian_approximation"] == "limited-memory"
    check_plan(quasi, spline, START, GOAL, FINAL_TIME)
    assert quasi.cost == pytest.approx(exact.cost, rel=1e-6)


def test_jit_plans_equal_the_interpreted_ones(planner, bump, tmp_path, monkeypatch):
    """jit=True compiles the NLP's functions (shared libraries in the temp folder while the
    planner lives, none left after, none in the working folder) and plans the same."""
    import gc
    import tempfile

    traversability_map, spline = bump
    work, temp = tmp_path / "work", tmp_path / "temp"
    work.mkdir()
    temp.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    interpreted = IpoptPlanner(planner.config, substeps=1)
    compiled = IpoptPlanner(planner.config, substeps=1, jit=True)
    kwargs = {"traversability_map": traversability_map}
    first = interpreted.plan(spline, START, GOAL, **kwargs)
    second = compiled.plan(spline, START, GOAL, **kwargs)
    assert any(path.suffix == ".so" for path in temp.iterdir())
    assert second.converged and second.iterations == first.iterations
    np.testing.assert_allclose(second.X, first.X, rtol=0, atol=1e-9)
    np.testing.assert_allclose(second.U, first.U, rtol=0, atol=1e-9)
    del compiled
    gc.collect()
    assert list(temp.iterdir()) == [] and list(work.iterdir()) == []


# -- bad input ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"start": [*HILL, 0.0]}, "start"),
        ({"goal": [9.0, 0.0, 0.0]}, "goal"),
        ({"num_intervals": 1}, "num_intervals"),
        ({"final_time": 0.0}, "final_time"),
        ({"final_time": 0.5}, "farther"),
        ({"initial": (np.zeros((4, 3)), np.zeros((4, 2)))}, "initial"),
    ],
)
def test_bad_input_raises_before_building(bump, kwargs, match):
    _, spline = bump
    planner = IpoptPlanner(num_intervals=N, final_time=FINAL_TIME)
    args = {"start": START, "goal": GOAL, **kwargs}
    start, goal = args.pop("start"), args.pop("goal")
    with pytest.raises(ValueError, match=match):
        planner.plan(spline, start, goal, **args)
    assert not planner._transcriptions


def test_bad_config_raises():
    with pytest.raises(ValueError, match="substeps"):
        IpoptPlanner(substeps=0)
    with pytest.raises(ValueError, match="init"):
        IpoptPlanner(init="zigzag")
    with pytest.raises(ValueError, match=r"hessian_approximation.*'bfgs'"):
        IpoptPlanner(hessian_approximation="bfgs")
    with pytest.raises(ValueError, match=r"mu_strategy.*'fast'"):
        IpoptPlanner(mu_strategy="fast")
    with pytest.raises(ValueError, match="jit must be True or False, got 'yes'"):
        IpoptPlanner(jit="yes")


def test_jit_without_gcc_is_a_clear_error(monkeypatch):
    import shutil

    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(ValueError, match="gcc"):
        IpoptPlanner(jit=True)
    IpoptPlanner()  # without JIT no compiler is needed


def test_missing_casadi_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "casadi", None)
    with pytest.raises(ImportError, match=r'pip install "trav-env\[ipopt\]"'):
        IpoptPlanner()


def test_scvx_reaches_the_cost_ipopt_reaches_on_the_paper_scenario():
    """Issue 3's cost target, on the paper's tf = 8 s: SCvx (default: A* start, continuation)
    within 2 % of IPOPT from the same initial trajectory; both converged."""
    from trav_env.baselines.scvx import SCvxPlanner
    from trav_env.scenarios import paper_scenario

    scenario = paper_scenario()
    spline = BSplineSurface.from_map(scenario.map)
    kwargs = {"final_time": 8.0, "traversability_map": scenario.map}
    scvx = SCvxPlanner().plan(spline, scenario.start, scenario.goal, **kwargs)
    ipopt = IpoptPlanner().plan(spline, scenario.start, scenario.goal, **kwargs)
    assert scvx.status is PlanStatus.CONVERGED and ipopt.status is PlanStatus.CONVERGED
    assert np.array_equal(scvx.initial_X, ipopt.initial_X)
    assert abs(scvx.cost - ipopt.cost) <= 0.02 * ipopt.cost
