"""Dubins car: exact step vs RK4 vs scipy, Jacobians vs finite differences, shapes, errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from trav_env.dynamics import DubinsCar, VehicleModel, dubins_exact_step, rk4_step

CAR = DubinsCar()

# (speed m/s, turn rate rad/s): straight, tiny, moderate, large and negative turn rates
CONTROLS = [
    (2.0, 0.0),
    (1.5, 1e-9),
    (3.0, -1e-7),
    (5.5, 0.4),
    (1.0, -np.pi / 3),
    (4.0, 12.0),
    (0.0, 2.0),
    (-1.0, 0.7),
]


def reference_step(state, control, dt):
    def rhs(_t, s):
        return [control[0] * np.cos(s[2]), control[0] * np.sin(s[2]), control[1]]

    sol = solve_ivp(rhs, (0.0, dt), state, method="DOP853", rtol=1e-13, atol=1e-13)
    return sol.y[:, -1]


def test_protocol():
    assert isinstance(CAR, VehicleModel)
    assert (CAR.state_dim, CAR.control_dim) == (3, 2)


@pytest.mark.parametrize("control", CONTROLS)
def test_exact_step_matches_rk4_and_solve_ivp(control):
    state = np.array([0.3, -1.2, 0.8])
    dt = 0.7
    exact = CAR.step(state, control, dt, method="exact")
    np.testing.assert_allclose(exact, reference_step(state, control, dt), rtol=0, atol=1e-10)
    rk4 = CAR.step(state, control, dt, method="rk4", substeps=400)
    np.testing.assert_allclose(exact, rk4, rtol=0, atol=1e-9)
    # the exact flow is a flow: two half steps equal one step
    half = CAR.step(CAR.step(state, control, dt / 2), control, dt / 2)
    np.testing.assert_allclose(exact, half, rtol=0, atol=1e-12)
    np.testing.assert_allclose(CAR.step(state, control, dt, substeps=7), exact, atol=1e-12)


def test_rk4_is_fourth_order():
    state, control, dt = np.array([0.0, 0.0, 0.2]), np.array([3.0, 2.5]), 1.0
    exact = CAR.step(state, control, dt)
    errors = [
        np.abs(CAR.step(state, control, dt, method="rk4", substeps=n) - exact).max()
        for n in (4, 8, 16)
    ]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    np.testing.assert_allclose(orders, 4.0, atol=0.3)


def test_scalar_kernel_matches_closed_form():
    x, y, theta, speed, turn, dt = 1.0, 2.0, 0.3, 2.0, 0.9, 0.5
    got = dubins_exact_step(x, y, theta, speed, turn, dt)
    radius = speed / turn
    expected = (
        x + radius * (np.sin(theta + turn * dt) - np.sin(theta)),
        y - radius * (np.cos(theta + turn * dt) - np.cos(theta)),
        theta + turn * dt,
    )
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-14)
    # across the small-angle switch the step is continuous
    below = np.array(dubins_exact_step(x, y, theta, speed, 1.999e-6 / dt, dt))
    above = np.array(dubins_exact_step(x, y, theta, speed, 2.001e-6 / dt, dt))
    np.testing.assert_allclose(below, above, rtol=0, atol=1e-8)
    straight = dubins_exact_step(x, y, theta, speed, 0.0, dt)
    np.testing.assert_allclose(
        straight,
        (x + speed * dt * np.cos(theta), y + speed * dt * np.sin(theta), theta),
        atol=1e-15,
    )


def test_generic_rk4_step():
    # dx/dt = -x: one step of RK4 is the degree-4 Taylor polynomial of exp(-dt)
    dt = 0.3
    got = rk4_step(lambda s, u: -s, np.array([1.0, 2.0]), np.zeros(1), dt)
    taylor = 1 - dt + dt**2 / 2 - dt**3 / 6 + dt**4 / 24
    np.testing.assert_allclose(got, [taylor, 2 * taylor], rtol=1e-14)


def test_derivative():
    state = np.array([1.0, 2.0, 0.4])
    np.testing.assert_allclose(
        CAR.derivative(state, [3.0, -0.5]), [3 * np.cos(0.4), 3 * np.sin(0.4), -0.5], atol=1e-15
    )


def test_derivative_and_jacobians_equal_the_closed_form_over_broadcast_shapes():
    rng = np.random.default_rng(5)
    states = rng.uniform(-4, 4, (6, 1, 3))
    controls = rng.uniform(-2, 5, (7, 2))
    theta = np.broadcast_to(states[..., 2], (6, 7))
    speed = np.broadcast_to(controls[:, 0], (6, 7))
    f = CAR.derivative(states, controls)
    np.testing.assert_allclose(f[..., 0], speed * np.cos(theta), rtol=0, atol=1e-14)
    np.testing.assert_allclose(f[..., 1], speed * np.sin(theta), rtol=0, atol=1e-14)
    np.testing.assert_allclose(f[..., 2], np.broadcast_to(controls[:, 1], (6, 7)), atol=0)
    a, b = CAR.jacobians(states, controls)
    expected_a = np.zeros((6, 7, 3, 3))
    expected_a[..., 0, 2], expected_a[..., 1, 2] = -speed * np.sin(theta), speed * np.cos(theta)
    expected_b = np.zeros((6, 7, 3, 2))
    expected_b[..., 0, 0], expected_b[..., 1, 0] = np.cos(theta), np.sin(theta)
    expected_b[..., 2, 1] = 1.0
    np.testing.assert_allclose(a, expected_a, rtol=0, atol=1e-14)
    np.testing.assert_allclose(b, expected_b, rtol=0, atol=1e-14)
    # a single state and control give unbatched shapes
    assert CAR.derivative(np.zeros(3), [1.0, 0.0]).shape == (3,)
    assert [m.shape for m in CAR.jacobians(np.zeros(3), [1.0, 0.0])] == [(3, 3), (3, 2)]


@pytest.mark.parametrize("control", CONTROLS)
def test_held_flow_under_zoh_is_the_exact_step(control):
    # with the control held constant the RK4 flow of the fast path converges to the exact arc
    rng = np.random.default_rng(3)
    states = rng.uniform(-2, 2, (4, 3))
    controls = np.tile(control, (4, 1)).astype(float)
    flow, sens = CAR.held_flow(states, controls, 0.4, 200, "zoh", sensitivities=False)
    assert sens is None
    np.testing.assert_allclose(flow, CAR.step(states[:-1], control, 0.4), rtol=0, atol=1e-9)
    flow_too, sens = CAR.held_flow(states, controls, 0.4, 200, "zoh", sensitivities=True)
    np.testing.assert_array_equal(flow_too, flow)
    assert sens.shape == (3, 3, 7)


def test_jacobians_match_finite_differences():
    rng = np.random.default_rng(2)
    states = rng.uniform(-3, 3, (20, 3))
    controls = rng.uniform(-2, 5, (20, 2))
    a, b = CAR.jacobians(states, controls)
    assert a.shape == (20, 3, 3) and b.shape == (20, 3, 2)
    eps = 1e-6
    for k in range(3):
        d = np.zeros(3)
        d[k] = eps
        fd = (CAR.derivative(states + d, controls) - CAR.derivative(states - d, controls)) / (
            2 * eps
        )
        np.testing.assert_allclose(a[:, :, k], fd, atol=1e-8)
    for k in range(2):
        d = np.zeros(2)
        d[k] = eps
        fd = (CAR.derivative(states, controls + d) - CAR.derivative(states, controls - d)) / (
            2 * eps
        )
        np.testing.assert_allclose(b[:, :, k], fd, atol=1e-8)


def test_broadcasting_shapes():
    rng = np.random.default_rng(4)
    states = rng.uniform(-1, 1, (4, 1, 3))
    controls = rng.uniform(0, 2, (5, 2))
    assert CAR.derivative(states, controls).shape == (4, 5, 3)
    a, b = CAR.jacobians(states, controls)
    assert a.shape == (4, 5, 3, 3) and b.shape == (4, 5, 3, 2)
    for method in ("exact", "rk4"):
        out = CAR.step(states, controls, 0.2, method=method, substeps=3)
        assert out.shape == (4, 5, 3)
        np.testing.assert_allclose(
            out[2, 3],
            CAR.step(states[2, 0], controls[3], 0.2, method=method, substeps=3),
            atol=1e-15,
        )
    assert CAR.step(np.zeros(3), [1.0, 0.0], 1.0).shape == (3,)
    np.testing.assert_allclose(CAR.step(np.zeros(3), [1.0, 0.0], 1.0), [1.0, 0.0, 0.0])
    # the inputs are not modified
    before = states.copy()
    CAR.step(states, controls, 0.2)
    np.testing.assert_array_equal(states, before)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: CAR.step(np.zeros(3), [1.0, 0.0], 0.1, method="euler"), "method"),
        (lambda: CAR.step(np.zeros(3), [1.0, 0.0], 0.1, substeps=0), "substeps"),
        (lambda: CAR.step(np.zeros(3), [1.0, 0.0], 0.1, substeps=2.0), "substeps"),
        (lambda: CAR.step(np.zeros(3), [1.0, 0.0], np.nan), "dt"),
        (lambda: CAR.step(np.zeros(4), [1.0, 0.0], 0.1), "state"),
        (lambda: CAR.step(np.zeros(3), [1.0], 0.1), "control"),
        (lambda: CAR.step(np.zeros((2, 3)), np.zeros((3, 2)), 0.1), "broadcast"),
        (lambda: CAR.derivative(np.zeros(2), [1.0, 0.0]), "state"),
        (lambda: CAR.jacobians(np.zeros(3), 1.0), "control"),
    ],
)
def test_errors(call, match):
    with pytest.raises(ValueError, match=match):
        call()
