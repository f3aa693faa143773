"""Exact discretisation of ``dx/dt = f(x, u)`` about a reference trajectory (FOH or ZOH).

On a uniform grid ``t_k = k dt``, ``k = 0..N``, the control between nodes is
either linear (first-order hold, FOH: ``u(t) = (1 - s) u_k + s u_{k+1}`` with
``s = (t - t_k)/dt``) or constant (zero-order hold, ZOH: ``u(t) = u_k``). About a
reference ``(X_ref, U_ref)`` the flow over interval ``k`` is linearised as::

    x_{k+1} ~= A_k x_k + B_k u_k + C_k u_{k+1} + z_k

with ``A_k = dx(t_{k+1})/dx_k``, ``B_k = dx(t_{k+1})/du_k``, ``C_k =
dx(t_{k+1})/du_{k+1}`` (zero for ZOH) and ``z_k`` the affine remainder. The
sensitivities come from the augmented variational system (forward sensitivity
equations)::

    dx/dt = f,   dPhi/dt = A(t) Phi,   dS_B/dt = A(t) S_B + B(t) lambda_B(t),
    dS_C/dt = A(t) S_C + B(t) lambda_C(t)

with ``Phi(0) = I``, ``S(0) = 0``, ``lambda_B = 1 - s`` and ``lambda_C = s``
(FOH) or ``lambda_B = 1``, ``lambda_C = 0`` (ZOH), integrated by classical RK4
with ``substeps`` steps per interval, vectorised over all ``N`` intervals at once.
A model may provide a compiled fast path of the same scheme, a method
``held_flow(states, controls, dt, substeps, hold, sensitivities) -> (flow (N, n),
[Phi | S_B | S_C] (N, n, n + 2m) or None)`` (as :class:`~trav_env.dynamics.DubinsCar`
does); other models go through the generic numpy integrator here. These matrices
are what a TVLQR needs "from the same linearisation".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from trav_env.dynamics import Hold, VehicleModel

__all__ = ["DiscreteLinearization", "Discretizer", "Hold"]


@dataclass(frozen=True)
class DiscreteLinearization:
    """Per-interval discrete linear model about a reference, for ``k = 0..N-1``.

    Attributes:
        A: ``dx_{k+1}/dx_k``, shape ``(N, n, n)``.
        B: ``dx_{k+1}/du_k``, shape ``(N, n, m)``.
        C: ``dx_{k+1}/du_{k+1}``, shape ``(N, n, m)`` (zeros for ZOH).
        z: affine term, shape ``(N, n)``, so that ``x_{k+1} = A x_k + B u_k + C u_{k+1} + z``
            holds exactly at the reference's propagated states.
        propagated: the nonlinear flow of ``(X_ref[k], U_ref[k], U_ref[k+1])`` at ``t_{k+1}``,
            shape ``(N, n)``.
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    z: NDArray[np.float64]
    propagated: NDArray[np.float64]

    def defects(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """Nonlinear defects ``X[k+1] - flow_k`` of the reference ``X (N+1, n)`` this
        linearisation is about, shape ``(N, n)`` (:meth:`Discretizer.defects`)."""
        return X[1:] - self.propagated


class Discretizer:
    """FOH (default) or ZOH discretisation of a :class:`~trav_env.dynamics.VehicleModel`.

    Args:
        model: continuous dynamics ``f`` and Jacobians.
        dt: interval length in seconds (``tf / N``).
        hold: ``"foh"`` (linear control between nodes) or ``"zoh"`` (piecewise constant).
        substeps: RK4 steps per interval (default 10: the flow error of the Dubins car at
            the paper's speeds is below 1e-8 m per interval, against 1.3e-7 with 5 substeps;
            measured against solve_ivp on the converged tf = 8 s plan).
    """

    def __init__(
        self, model: VehicleModel, dt: float, hold: Hold = "foh", substeps: int = 10
    ) -> None:
        if hold not in ("foh", "zoh"):
            raise ValueError(f"hold must be 'foh' or 'zoh', got {hold!r}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        if (
            isinstance(substeps, bool)
            or not isinstance(substeps, (int, np.integer))
            or substeps < 1
        ):
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        self.model = model
        self.dt = float(dt)
        self.hold: Hold = hold
        self.substeps = int(substeps)
        self._held_flow = getattr(model, "held_flow", None)

    def _trajectory(
        self, X: NDArray[np.float64], U: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(X (N+1, n), U (N+1, m))`` as float arrays, checked, with ``N >= 1``."""
        X = np.asarray(X, dtype=float)
        U = np.asarray(U, dtype=float)
        n, m = self.model.state_dim, self.model.control_dim
        if X.ndim != 2 or X.shape[0] < 2 or X.shape[1] != n:
            raise ValueError(f"X must have shape (N+1, {n}) with N >= 1, got {X.shape}")
        if U.shape != (X.shape[0], m):
            raise ValueError(f"U must have shape ({X.shape[0]}, {m}) to match X, got {U.shape}")
        return X, U

    def _control(
        self, u_start: NDArray[np.float64], u_end: NDArray[np.float64], s: float
    ) -> NDArray[np.float64]:
        w_start, w_end = self._weights(s)
        return w_start * u_start + w_end * u_end

    def _weights(self, s: float) -> tuple[float, float]:
        return (1.0, 0.0) if self.hold == "zoh" else (1.0 - s, s)

    def propagate(self, X: NDArray[np.float64], U: NDArray[np.float64]) -> NDArray[np.float64]:
        """Nonlinear flow from each node ``X[k]`` under the held controls, shape ``(N, n)``."""
        X, U = self._trajectory(X, U)
        if self._held_flow is not None:
            flow, _ = self._held_flow(X, U, self.dt, self.substeps, self.hold, False)
            return flow
        x = X[:-1].copy()
        u0, u1 = U[:-1], U[1:]
        h = self.dt / self.substeps
        f = self.model.derivative
        for i in range(self.substeps):
            s0 = i / self.substeps
            ua = self._control(u0, u1, s0)
            um = self._control(u0, u1, s0 + 0.5 / self.substeps)
            ub = self._control(u0, u1, s0 + 1.0 / self.substeps)
            k1 = f(x, ua)
            k2 = f(x + 0.5 * h * k1, um)
            k3 = f(x + 0.5 * h * k2, um)
            k4 = f(x + h * k3, ub)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x

    def defects(self, X: NDArray[np.float64], U: NDArray[np.float64]) -> NDArray[np.float64]:
        """Nonlinear defects ``X[k+1] - flow(X[k], U[k], U[k+1])``, shape ``(N, n)``."""
        X, U = self._trajectory(X, U)
        return X[1:] - self.propagate(X, U)

    def linearize(self, X: NDArray[np.float64], U: NDArray[np.float64]) -> DiscreteLinearization:
        """Discrete matrices of every interval about ``(X (N+1, n), U (N+1, m))``."""
        X, U = self._trajectory(X, U)
        n, m = X.shape[1], U.shape[1]
        u0, u1 = U[:-1], U[1:]
        if self._held_flow is not None:
            propagated, sens = self._held_flow(X, U, self.dt, self.substeps, self.hold, True)
        else:
            propagated, sens = self._integrate_sensitivities(X, U)
        A = np.ascontiguousarray(sens[:, :, :n])
        B = np.ascontiguousarray(sens[:, :, n : n + m])
        C = np.ascontiguousarray(sens[:, :, n + m :])
        # z = flow - A x_k - B u_k - C u_{k+1}, the three products as one
        z = propagated - np.einsum("kij,kj->ki", sens, np.hstack([X[:-1], u0, u1]))
        return DiscreteLinearization(A=A, B=B, C=C, z=z, propagated=propagated)

    def _integrate_sensitivities(
        self, X: NDArray[np.float64], U: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Generic numpy RK4 of the augmented system: flow ``(N, n)``, ``[Phi|S_B|S_C]``."""
        num, n = X.shape[0] - 1, X.shape[1]
        m = U.shape[1]
        u0, u1 = U[:-1], U[1:]
        h = self.dt / self.substeps

        def rhs(
            x: NDArray[np.float64], sens: NDArray[np.float64], s: float
        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
            # sens = [Phi | S_B | S_C], shape (N, n, n + 2m): one batched product per call
            u = self._control(u0, u1, s)
            a, b = self.model.jacobians(x, u)
            wb, wc = self._weights(s)
            d_sens = a @ sens
            d_sens[:, :, n : n + m] += wb * b
            if wc:
                d_sens[:, :, n + m :] += wc * b
            return self.model.derivative(x, u), d_sens

        x = X[:-1].copy()
        sens = np.zeros((num, n, n + 2 * m))
        sens[:, :, :n] = np.eye(n)
        for i in range(self.substeps):
            s0 = i / self.substeps
            sm = s0 + 0.5 / self.substeps
            s1 = s0 + 1.0 / self.substeps
            f1, g1 = rhs(x, sens, s0)
            f2, g2 = rhs(x + 0.5 * h * f1, sens + 0.5 * h * g1, sm)
            f3, g3 = rhs(x + 0.5 * h * f2, sens + 0.5 * h * g2, sm)
            f4, g4 = rhs(x + h * f3, sens + h * g3, s1)
            x = x + (h / 6.0) * (f1 + 2.0 * f2 + 2.0 * f3 + f4)
            sens = sens + (h / 6.0) * (g1 + 2.0 * g2 + 2.0 * g3 + g4)
        return x, sens
