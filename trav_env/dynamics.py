"""Vehicle models: the Dubins car of Example 1 and the interface a planner needs.

State ``(x, y, theta)``: position in metres, heading in radians (0 along +x,
counter-clockwise positive). Control ``(u1, u2)``: linear speed in m/s and
angular speed in rad/s. Continuous dynamics::

    dx/dt = u1 cos(theta),   dy/dt = u1 sin(theta),   dtheta/dt = u2

Every function takes arrays of any leading shape (``(..., 3)`` states and
``(..., 2)`` controls) and broadcasts them; the environment, the planners and
the evaluation all integrate through this module.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal, Protocol, runtime_checkable

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DubinsCar",
    "VehicleModel",
    "dubins_arc",
    "dubins_exact_step",
    "nearest_turn",
    "rk4_step",
    "wrap_angle",
]

Integrator = Literal["exact", "rk4"]
Hold = Literal["foh", "zoh"]


@runtime_checkable
class VehicleModel(Protocol):
    """What a planner needs from a vehicle: continuous dynamics and their Jacobians."""

    state_dim: int
    control_dim: int

    def derivative(self, state: ArrayLike, control: ArrayLike) -> NDArray[np.float64]:
        """``f(x, u)``, shape ``(..., state_dim)``."""
        ...

    def jacobians(
        self, state: ArrayLike, control: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(df/dx (..., n, n), df/du (..., n, m))``."""
        ...


@numba.njit(cache=True)
def dubins_arc(theta: float, turn_rate: float, dt: float) -> tuple[float, float, float]:
    """The exact Dubins arc over ``dt`` seconds per unit speed: ``(dx / v, dy / v, theta')``.

    Under constant ``(v, turn_rate)`` the car moves by ``v`` times the returned offsets and
    ends with heading ``theta'``; ``sinc``-style expressions stay exact as
    ``turn_rate -> 0``. The single implementation of the Dubins flow: every exact step of
    the package (the env's physics, :func:`dubins_exact_step`) is built on it.
    """
    dtheta = turn_rate * dt
    half = 0.5 * dtheta
    # chord length of the arc per unit speed: dt * sin(half) / half, with sin(half)/half -> 1
    factor = 1.0 - half * half / 6.0 if abs(half) < 1e-6 else np.sin(half) / half
    chord = dt * factor
    mid = theta + half
    return chord * np.cos(mid), chord * np.sin(mid), theta + dtheta


@numba.njit(cache=True)
def dubins_exact_step(
    x: float, y: float, theta: float, speed: float, turn_rate: float, dt: float
) -> tuple[float, float, float]:
    """Exact Dubins flow over ``dt`` seconds under constant ``(speed, turn_rate)``
    (:func:`dubins_arc` times ``speed``); :meth:`DubinsCar.step` is its array form."""
    ax, ay, heading = dubins_arc(theta, turn_rate, dt)
    return x + speed * ax, y + speed * ay, heading


@numba.njit(cache=True)
def _exact_step_batch(
    states: NDArray[np.float64], controls: NDArray[np.float64], dt: float
) -> NDArray[np.float64]:
    out = np.empty_like(states)
    for k in range(states.shape[0]):
        x, y, th = dubins_exact_step(
            states[k, 0], states[k, 1], states[k, 2], controls[k, 0], controls[k, 1], dt
        )
        out[k, 0] = x
        out[k, 1] = y
        out[k, 2] = th
    return out


@numba.njit(cache=True)
def _dubins_rates(
    theta: float, speed: float, turn_rate: float
) -> tuple[float, float, float, float, float, float, float]:
    """The Dubins maths, once: ``f = (fx, fy, ftheta)`` and the non-constant Jacobian entries.

    Returns ``(fx, fy, ftheta, A02, A12, B00, B10)``; the other entries of ``A = df/dx``
    are zero and those of ``B = df/du`` are zero except ``B21 = 1``.
    """
    cos_t = np.cos(theta)
    sin_t = np.sin(theta)
    return speed * cos_t, speed * sin_t, turn_rate, -speed * sin_t, speed * cos_t, cos_t, sin_t


@numba.njit(cache=True)
def _dubins_rates_batch(
    states: NDArray[np.float64], controls: NDArray[np.float64], with_jacobians: bool
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``f (K, 3)`` and, if ``with_jacobians``, ``A (K, 3, 3)``, ``B (K, 3, 2)`` (else empty)."""
    count = states.shape[0]
    f = np.empty((count, 3))
    size = count if with_jacobians else 0
    a = np.zeros((size, 3, 3))
    b = np.zeros((size, 3, 2))
    for k in range(count):
        fx, fy, fth, a02, a12, b00, b10 = _dubins_rates(
            states[k, 2], controls[k, 0], controls[k, 1]
        )
        f[k, 0] = fx
        f[k, 1] = fy
        f[k, 2] = fth
        if with_jacobians:
            a[k, 0, 2] = a02
            a[k, 1, 2] = a12
            b[k, 0, 0] = b00
            b[k, 1, 0] = b10
            b[k, 2, 1] = 1.0
    return f, a, b


@numba.njit(cache=True)
def _dubins_variational_rhs(
    x: NDArray[np.float64],
    sens: NDArray[np.float64],
    u0: NDArray[np.float64],
    u1: NDArray[np.float64],
    s: float,
    foh: bool,
    with_sensitivities: bool,
    dx: NDArray[np.float64],
    dsens: NDArray[np.float64],
) -> None:
    """Right-hand side of the augmented system ``(f, A [Phi|S_B|S_C] + B [0|w_B I|w_C I])``
    at normalised time ``s`` of the interval, written into ``dx (3,)`` and ``dsens (3, 7)``."""
    w_b, w_c = (1.0 - s, s) if foh else (1.0, 0.0)
    speed = w_b * u0[0] + w_c * u1[0]
    turn_rate = w_b * u0[1] + w_c * u1[1]
    fx, fy, fth, a02, a12, b00, b10 = _dubins_rates(x[2], speed, turn_rate)
    dx[0] = fx
    dx[1] = fy
    dx[2] = fth
    if with_sensitivities:
        for j in range(7):
            dsens[0, j] = a02 * sens[2, j]
            dsens[1, j] = a12 * sens[2, j]
            dsens[2, j] = 0.0
        dsens[0, 3] += w_b * b00
        dsens[1, 3] += w_b * b10
        dsens[2, 4] += w_b
        dsens[0, 5] += w_c * b00
        dsens[1, 5] += w_c * b10
        dsens[2, 6] += w_c


@numba.njit(cache=True)
def _dubins_held_flow(
    states: NDArray[np.float64],
    controls: NDArray[np.float64],
    dt: float,
    substeps: int,
    foh: bool,
    with_sensitivities: bool,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """RK4 flow of every interval ``k`` from ``states[k]`` and, optionally, its sensitivities."""
    num = states.shape[0] - 1
    flow = np.empty((num, 3))
    sens_out = np.zeros((num if with_sensitivities else 0, 3, 7))
    h = dt / substeps
    x = np.empty(3)
    xs = np.empty(3)
    sens = np.zeros((3, 7))
    ss = np.zeros((3, 7))
    kx = np.empty((4, 3))
    ks = np.zeros((4, 3, 7))
    for k in range(num):
        u0 = controls[k]
        u1 = controls[k + 1]
        x[:] = states[k]
        sens[:] = 0.0
        for i in range(3):
            sens[i, i] = 1.0
        for i in range(substeps):
            s0 = i / substeps
            sm = s0 + 0.5 / substeps
            s1 = s0 + 1.0 / substeps
            for stage in range(4):
                if stage == 0:
                    xs[:] = x
                    if with_sensitivities:
                        ss[:] = sens
                    s = s0
                else:
                    step = h if stage == 3 else 0.5 * h
                    for r in range(3):
                        xs[r] = x[r] + step * kx[stage - 1, r]
                    if with_sensitivities:
                        for r in range(3):
                            for c in range(7):
                                ss[r, c] = sens[r, c] + step * ks[stage - 1, r, c]
                    s = s1 if stage == 3 else sm
                _dubins_variational_rhs(
                    xs, ss, u0, u1, s, foh, with_sensitivities, kx[stage], ks[stage]
                )
            for r in range(3):
                x[r] = x[r] + (h / 6.0) * (kx[0, r] + 2.0 * kx[1, r] + 2.0 * kx[2, r] + kx[3, r])
            if with_sensitivities:
                for r in range(3):
                    for c in range(7):
                        sens[r, c] = sens[r, c] + (h / 6.0) * (
                            ks[0, r, c] + 2.0 * ks[1, r, c] + 2.0 * ks[2, r, c] + ks[3, r, c]
                        )
        flow[k] = x
        if with_sensitivities:
            sens_out[k] = sens
    return flow, sens_out


def wrap_angle(angle: NDArray[np.float64] | float) -> NDArray[np.float64] | float:
    """Heading(s) wrapped to ``[-pi, pi)`` radians (a float for a float, else an array)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def nearest_turn(angle: float, reference: float) -> float:
    """The heading ``angle + 2 pi k`` (radians, integer ``k``) closest to ``reference``
    (radians); ``angle`` itself, exactly, when ``k = 0``."""
    return angle + 2.0 * math.pi * round((reference - angle) / (2.0 * math.pi))


def rk4_step(
    derivative: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]],
    state: ArrayLike,
    control: ArrayLike,
    dt: float,
) -> NDArray[np.float64]:
    """One classical Runge-Kutta step of ``dx/dt = derivative(x, u)`` with ``u`` held constant."""
    state = np.asarray(state, dtype=float)
    control = np.asarray(control, dtype=float)
    k1 = derivative(state, control)
    k2 = derivative(state + 0.5 * dt * k1, control)
    k3 = derivative(state + 0.5 * dt * k2, control)
    k4 = derivative(state + dt * k3, control)
    return state + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _state_and_control(
    state: ArrayLike, control: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(state, control)`` as float arrays, checked to be ``(..., 3)`` and ``(..., 2)``."""
    state = np.asarray(state, dtype=float)
    control = np.asarray(control, dtype=float)
    if state.ndim < 1 or state.shape[-1] != 3:
        raise ValueError(f"state must have shape (..., 3) = (x, y, theta), got {state.shape}")
    if control.ndim < 1 or control.shape[-1] != 2:
        raise ValueError(f"control must have shape (..., 2) = (u1, u2), got {control.shape}")
    try:
        np.broadcast_shapes(state.shape[:-1], control.shape[:-1])
    except ValueError:
        raise ValueError(
            f"state {state.shape} and control {control.shape} leading shapes do not broadcast"
        ) from None
    return state, control


class DubinsCar:
    """The kinematic Dubins car of the paper's Example 1 (a :class:`VehicleModel`)."""

    state_dim = 3
    control_dim = 2

    def derivative(self, state: ArrayLike, control: ArrayLike) -> NDArray[np.float64]:
        """``f(x, u) = (u1 cos theta, u1 sin theta, u2)``, shape ``(..., 3)``."""
        f, _, _, shape = self._rates(state, control, with_jacobians=False)
        return f.reshape(*shape, 3)

    def jacobians(
        self, state: ArrayLike, control: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``A = df/dx`` of shape ``(..., 3, 3)`` and ``B = df/du`` of shape ``(..., 3, 2)``."""
        _, a, b, shape = self._rates(state, control, with_jacobians=True)
        return a.reshape(*shape, 3, 3), b.reshape(*shape, 3, 2)

    @staticmethod
    def _rates(
        state: ArrayLike, control: ArrayLike, with_jacobians: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], tuple[int, ...]]:
        state, control = _state_and_control(state, control)
        shape = np.broadcast_shapes(state.shape[:-1], control.shape[:-1])
        states = np.ascontiguousarray(np.broadcast_to(state, (*shape, 3)).reshape(-1, 3))
        controls = np.ascontiguousarray(np.broadcast_to(control, (*shape, 2)).reshape(-1, 2))
        f, a, b = _dubins_rates_batch(states, controls, with_jacobians)
        return f, a, b, shape

    def held_flow(
        self,
        states: NDArray[np.float64],
        controls: NDArray[np.float64],
        dt: float,
        substeps: int,
        hold: Hold,
        sensitivities: bool,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """Compiled fast path of :class:`~trav_env.baselines.scvx.discretization.Discretizer`.

        For every interval ``k`` of ``states (N+1, 3)``, ``controls (N+1, 2)``, integrates
        from ``states[k]`` over ``dt`` seconds, with the control held between
        ``controls[k]`` and ``controls[k+1]`` as ``hold`` (``"foh"`` linear, ``"zoh"``
        constant), the augmented variational system by ``substeps`` classical RK4 steps.
        Returns the flow ``(N, 3)`` and, if ``sensitivities``, ``[Phi | S_B | S_C]`` of shape
        ``(N, 3, 7)`` (else ``None``). Inputs are not checked: the Discretizer does it.
        """
        flow, sens = _dubins_held_flow(
            np.ascontiguousarray(states, dtype=np.float64),
            np.ascontiguousarray(controls, dtype=np.float64),
            float(dt),
            int(substeps),
            hold == "foh",
            bool(sensitivities),
        )
        return flow, (sens if sensitivities else None)

    def step(
        self,
        state: ArrayLike,
        control: ArrayLike,
        dt: float,
        method: Integrator = "exact",
        substeps: int = 1,
    ) -> NDArray[np.float64]:
        """State after ``dt`` seconds of constant ``control``, shape ``(..., 3)``.

        ``method="exact"`` is the closed-form arc (``substeps`` is then irrelevant
        to accuracy); ``"rk4"`` takes ``substeps`` Runge-Kutta steps of ``dt/substeps``.
        """
        if method not in ("exact", "rk4"):
            raise ValueError(f"method must be 'exact' or 'rk4', got {method!r}")
        if (
            isinstance(substeps, bool)
            or not isinstance(substeps, (int, np.integer))
            or substeps < 1
        ):
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        if not np.isfinite(dt):
            raise ValueError(f"dt must be a finite number of seconds, got {dt!r}")
        state, control = _state_and_control(state, control)
        shape = np.broadcast_shapes(state.shape[:-1], control.shape[:-1])
        states = np.broadcast_to(state, (*shape, 3)).reshape(-1, 3)
        controls = np.ascontiguousarray(np.broadcast_to(control, (*shape, 2)).reshape(-1, 2))
        h = dt / substeps
        for _ in range(substeps):
            if method == "exact":
                states = _exact_step_batch(np.ascontiguousarray(states), controls, h)
            else:
                states = rk4_step(self.derivative, states, controls, h)
        return states.reshape(*shape, 3)
