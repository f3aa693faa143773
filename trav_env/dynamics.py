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

from collections.abc import Callable
from typing import Literal, Protocol, runtime_checkable

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DubinsCar",
    "VehicleModel",
    "dubins_exact_step",
    "rk4_step",
]

Integrator = Literal["exact", "rk4"]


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


@numba.njit(cache=True, fastmath=False)
def dubins_exact_step(
    x: float, y: float, theta: float, speed: float, turn_rate: float, dt: float
) -> tuple[float, float, float]:
    """Exact Dubins flow over ``dt`` seconds under constant ``(speed, turn_rate)``.

    Scalar kernel (compiled with numba); :meth:`DubinsCar.step` is its array form.
    Uses ``sinc``-style expressions that stay exact as ``turn_rate -> 0``.
    """
    dtheta = turn_rate * dt
    half = 0.5 * dtheta
    # chord length of the arc: speed * dt * sin(half) / half, with sin(half)/half -> 1
    factor = 1.0 - half * half / 6.0 if abs(half) < 1e-6 else np.sin(half) / half
    chord = speed * dt * factor
    mid = theta + half
    return x + chord * np.cos(mid), y + chord * np.sin(mid), theta + dtheta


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
        state, control = _state_and_control(state, control)
        theta, speed = state[..., 2], control[..., 0]
        return np.stack(
            np.broadcast_arrays(speed * np.cos(theta), speed * np.sin(theta), control[..., 1]),
            axis=-1,
        )

    def jacobians(
        self, state: ArrayLike, control: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``A = df/dx`` of shape ``(..., 3, 3)`` and ``B = df/du`` of shape ``(..., 3, 2)``."""
        state, control = _state_and_control(state, control)
        shape = np.broadcast_shapes(state.shape[:-1], control.shape[:-1])
        cos_t = np.broadcast_to(np.cos(state[..., 2]), shape)
        sin_t = np.broadcast_to(np.sin(state[..., 2]), shape)
        speed = np.broadcast_to(control[..., 0], shape)
        a = np.zeros((*shape, 3, 3))
        a[..., 0, 2] = -speed * sin_t
        a[..., 1, 2] = speed * cos_t
        b = np.zeros((*shape, 3, 2))
        b[..., 0, 0] = cos_t
        b[..., 1, 0] = sin_t
        b[..., 2, 1] = 1.0
        return a, b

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
