"""The paper's problem (10) with the safety form (13)-(14): a Dubins car on a B-spline map.

The map enters only through :class:`~trav_env.spline.BSplineSurface` values and
gradients at the reference nodes. With ``T~`` the spline, ``(.)^p`` the reference
(previous iterate) and ``epsilon`` the approximation margin of eq. (15):

- cost ``sum_{k<N} u1_k^2 + u2_k^2 + T~(x_k, y_k)``, ``T~`` linearised about the reference
  plus ``1/2 d_k^T H+_k d_k``, ``d_k = (x_k - x_k^p, y_k - y_k^p)`` and ``H+_k`` the
  positive semidefinite part of ``T~``'s Hessian at the reference (its negative
  eigenvalues set to zero): the convex part of the second-order model of the cost;
- (13) ``T~^p + dT~/dx^p (x - x^p) + dT~/dy^p (y - y^p) <= tau1 - epsilon + alpha_k``,
  ``alpha_k >= 0``;
- (14) ``0 <= u1_k <= v^p_k + dv^p_k (T~_lin(x_k, y_k) - T~^p_k) - c_k / 2 |d_k|^2 + beta_k``,
  ``beta_k >= 0``, with ``v^p_k = speed_limit(T~(x_k^p, y_k^p) + epsilon)``, ``dv^p_k`` its
  slope in ``T`` and ``c_k`` the most negative curvature (sign flipped, 0 if none) of
  ``(x, y) -> speed_limit(T~(x, y) + epsilon)`` at the reference;
- ``|u2_k| <= omega_max``, ``x_0 = start``, ``x_N = goal``, ``u_0 = initial_control``
  (the paper's ``u_0 = 0`` by default; a re-plan from a moving car passes the control it
  is applying), ``u_N = 0``, box bounds on ``x, y`` (the map's bounds): declared as
  :attr:`~TraversabilityProblem.state_bounds` and
  :attr:`~TraversabilityProblem.control_bounds`, which the algorithm merges into its
  trust region.

The slacks ``alpha`` and ``beta`` are penalised (L1, weight ``slack_weight``), so the
subproblem is always feasible inside the trust region; at a converged plan they are
zero and (13)-(14) hold with the plan's own map values. The speed-limit slack is an
addition to the paper's (14): without it the subproblem is infeasible whenever the
reference moves into ground with a lower limit than the trust region lets the speed
follow. So is the first-order term ``dv^p_k (...)``: the paper keeps only the
reference value ``v^p_k``; with it the model of the speed limit is exact to first
order in the step and a converged plan satisfies (14) with its own map values. So is the
curvature term ``- c_k / 2 |d_k|^2``: it makes the linearised (14) a convex *restriction*
of the true one to second order (a step that satisfies it satisfies (14) up to the
change of curvature across the step). Without it a step along a speed-limited stretch
violates (14) by ``~ c eta^2`` at every node riding its limit, the L1 penalty of that
violation outweighs the step's gain, and the trust region must shrink until
``eta ~ 1e-3`` before a plan is feasible to 1e-6 (28 iterations on the paper's tf = 8 s,
against 15 with it). Both terms vanish at the reference, so the fixed points (converged
plans) are those of the paper's linearisation. ``dv`` and the curvature come from
central differences of :meth:`RobotLimits.speed_limit` (the one implementation of eq.
(9)) and from :meth:`BSplineSurface.hessian`.
"""

from __future__ import annotations

import math
from typing import Any

import cvxpy as cp
import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from trav_env.baselines.scvx.discretization import Discretizer, Hold
from trav_env.baselines.scvx.problem import ParameterValues, SubproblemTerms
from trav_env.dynamics import DubinsCar, VehicleModel, nearest_turn
from trav_env.robot import RobotLimits
from trav_env.scenarios import check_endpoint
from trav_env.spline import BSplineSurface

__all__ = ["TraversabilityProblem", "path_initial", "straight_line_initial"]

#: half-step in T of the central difference giving the slope of the speed limit
_SLOPE_STEP = 1e-6
#: step in T of the central differences giving the curvature of the speed limit
_CURVATURE_STEP = 1e-4


class TraversabilityProblem:
    """Problem (10) with (13)-(14) for :class:`~trav_env.baselines.scvx.algorithm.SCvxSolver`.

    Args:
        spline: the map ``T~``.
        start: ``(x, y, theta)`` in metres and radians.
        goal: ``(x, y, theta)``; its heading is used as given (pass ``goal + 2 pi k`` to
            choose the turn direction).
        final_time: ``tf`` in seconds.
        num_intervals: ``N >= 2``.
        limits: the robot's speed and turn-rate limits and ``tau0``, ``tau1``, ``K``.
        epsilon: margin of (13)-(14), in traversability units.
        slack_weight: L1 weight of the slacks ``alpha``, ``beta`` (and of the nonlinear
            violations in the penalised cost).
        bounds: ``(x_min, x_max, y_min, y_max)`` in metres; default the spline's.
        initial_control: ``(u1, u2)`` at node 0, m/s and rad/s; default ``(0, 0)``, the
            paper's boundary condition. A parameter of the subproblem either way, so
            problems with and without it share one built subproblem.

    Raises:
        ValueError: naming the bad value, for a start or goal out of bounds or with
            ``T~ > tau1 - epsilon``, ``N < 2``, ``tf <= 0``, a goal farther than
            ``max_speed * tf``, or an ``initial_control`` that is not finite or outside
            ``0 <= u1 <= max_speed``, ``|u2| <= omega_max``.
    """

    def __init__(
        self,
        spline: BSplineSurface,
        start: ArrayLike,
        goal: ArrayLike,
        final_time: float,
        num_intervals: int,
        limits: RobotLimits | None = None,
        epsilon: float = 0.05,
        slack_weight: float = 1e3,
        bounds: ArrayLike | None = None,
        initial_control: ArrayLike | None = None,
    ) -> None:
        self.limits = limits if limits is not None else RobotLimits()
        self.initial_control = self._check_initial_control(initial_control)
        if (
            isinstance(num_intervals, bool)
            or not isinstance(num_intervals, (int, np.integer))
            or num_intervals < 2
        ):
            raise ValueError(f"num_intervals (N) must be an integer >= 2, got {num_intervals!r}")
        if not (
            isinstance(final_time, (int, float)) and math.isfinite(final_time) and final_time > 0
        ):
            raise ValueError(
                f"final_time (tf) must be a positive number of seconds, got {final_time!r}"
            )
        if not (math.isfinite(epsilon) and 0 <= epsilon < self.limits.tau1):
            raise ValueError(f"epsilon must lie in [0, tau1), got {epsilon!r}")
        if not (math.isfinite(slack_weight) and slack_weight > 0):
            raise ValueError(f"slack_weight must be positive, got {slack_weight!r}")
        self.bounds = tuple(float(b) for b in (spline.bounds if bounds is None else bounds))
        if len(self.bounds) != 4 or not (
            self.bounds[0] < self.bounds[1] and self.bounds[2] < self.bounds[3]
        ):
            raise ValueError(f"bounds must be (x_min, x_max, y_min, y_max), got {bounds!r}")
        self.nta_bound = self.limits.tau1 - epsilon
        self.start = self._check_endpoint(spline, start, "start")
        self.goal = self._check_endpoint(spline, goal, "goal")
        distance = float(np.hypot(*(self.goal[:2] - self.start[:2])))
        if distance > self.limits.max_speed * final_time:
            raise ValueError(
                f"goal is {distance:.3g} m from start, farther than max_speed * tf = "
                f"{self.limits.max_speed:.3g} m/s * {final_time:g} s"
            )
        self.spline = spline
        self.final_time = float(final_time)
        self.num_intervals = int(num_intervals)
        self.epsilon = float(epsilon)
        self.slack_weight = float(slack_weight)
        self.model: VehicleModel = DubinsCar()
        #: trust-region units: 1 m, 1 m, 1 rad; max_speed, omega_max
        self.state_scale = np.array([1.0, 1.0, 1.0])
        self.control_scale = np.array([self.limits.max_speed, self.limits.omega_max])
        self._memo: tuple[BSplineSurface, NDArray[np.float64], tuple[NDArray[np.float64], ...]]
        self._memo = (spline, np.empty((0, 3)), ())

    def _check_initial_control(self, control: ArrayLike | None) -> NDArray[np.float64]:
        if control is None:
            return np.zeros(2)
        try:
            u = np.array(control, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"initial_control must be (u1, u2) numbers, got {control!r}") from None
        if u.shape != (2,) or not np.all(np.isfinite(u)):
            raise ValueError(f"initial_control must be finite (u1, u2), got {control!r}")
        if not (0.0 <= u[0] <= self.limits.max_speed):
            raise ValueError(
                f"initial_control speed u1 = {u[0]:g} m/s must lie in [0, max_speed = "
                f"{self.limits.max_speed:g}]"
            )
        if not abs(u[1]) <= self.limits.omega_max:
            raise ValueError(
                f"initial_control turn rate u2 = {u[1]:g} rad/s exceeds omega_max = "
                f"{self.limits.omega_max:g}"
            )
        return u

    def _check_endpoint(
        self, spline: BSplineSurface, point: ArrayLike, label: str
    ) -> NDArray[np.float64]:
        p = check_endpoint(point, spline, self.bounds, self.limits.tau1, label)
        t = spline.value_at(float(p[0]), float(p[1]))
        if t > self.nta_bound:
            raise ValueError(
                f"{label} ({p[0]:g}, {p[1]:g}) violates the NTA margin (13): T~ = {t:.3f} > "
                f"tau1 - epsilon = {self.nta_bound:g}"
            )
        return p

    @property
    def structure_key(self) -> tuple[Any, ...]:
        return ("dubins-traversability", self.num_intervals, self.slack_weight)

    # -- the convex subproblem ------------------------------------------------------------

    @property
    def state_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(lower, upper)``, shape ``(N + 1, 3)``: the box ``bounds`` on ``x, y`` (``theta``
        free), ``x_0 = start`` and ``x_N = goal`` (lower = upper); metres, radians. The
        algorithm merges them into its trust region
        (:func:`~trav_env.baselines.scvx.problem.variable_bounds`)."""
        num, b = self.num_intervals, self.bounds
        lower = np.tile([b[0], b[2], -np.inf], (num + 1, 1))
        upper = np.tile([b[1], b[3], np.inf], (num + 1, 1))
        lower[0] = upper[0] = self.start
        lower[num] = upper[num] = self.goal
        return lower, upper

    @property
    def control_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(lower, upper)``, shape ``(N + 1, 2)``: ``u1 >= 0``, ``|u2| <= omega_max``,
        ``u_0 = initial_control`` and ``u_N = 0``; m/s, rad/s."""
        num, omega_max = self.num_intervals, self.limits.omega_max
        lower = np.tile([0.0, -omega_max], (num + 1, 1))
        upper = np.tile([np.inf, omega_max], (num + 1, 1))
        lower[0] = upper[0] = self.initial_control
        lower[num] = upper[num] = 0.0
        return lower, upper

    def clip_to_bounds(
        self, X: NDArray[np.float64], U: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Copies of ``X (N + 1, 3)`` and ``U (N + 1, 2)`` clipped into
        :attr:`state_bounds` and :attr:`control_bounds`: a reference the trust region can
        be centred on (outside them, the box around it may exclude every feasible point)."""
        return np.clip(X, *self.state_bounds), np.clip(U, *self.control_bounds)

    def build(self, X: cp.Variable, U: cp.Variable) -> SubproblemTerms:
        """Parameters, slacks, linearised cost and constraints (13)-(14) on ``X, U``.

        The boundary conditions, the box on ``x, y`` and the bounds on ``u1`` and ``u2``
        are not built here: they are :attr:`state_bounds` and :attr:`control_bounds`. The
        terms are written so that cvxpy's canonical form needs few auxiliary variables and
        rows: ``sum_{k<N} |u_k|^2`` as weighted squares of the variable ``U`` itself (no
        auxiliary variable); ``1/2 d^T H+ d`` as one square of ``r . d`` (an auxiliary
        variable per node) plus weighted squares of ``X`` itself (:func:`_curvature_terms`);
        and (14), ``u1 <= v_lin - r^2 |d|^2 + beta``, as one second-order cone per node,
        ``||(2 r d, s - 1)|| <= s + 1`` with ``s = v_lin + beta - u1`` (``|r d|^2 <= s``, a
        rotated cone, no auxiliary variable).
        """
        num = self.num_intervals
        p = {
            "nta_bound": cp.Parameter(name="nta_bound"),
            "t_offset": cp.Parameter(num + 1, name="t_offset"),
            "grad_x": cp.Parameter(num + 1, name="grad_x"),
            "grad_y": cp.Parameter(num + 1, name="grad_y"),
            # the convex part of T~'s Hessian, 1/2 d^T H+ d = (r . d)^2 + w |d_q|^2 (LDL^T with
            # pivoting: :func:`_curvature_terms`), r . d = r . (x, y) - offset
            "cost_curvature_x": cp.Parameter(num + 1, name="cost_curvature_x"),
            "cost_curvature_y": cp.Parameter(num + 1, name="cost_curvature_y"),
            "cost_curvature_offset": cp.Parameter(num + 1, name="cost_curvature_offset"),
            # w |d_q|^2 = w X_q^2 - 2 w X_q^p X_q + w (X_q^p)^2 on the variable X itself
            "cost_curvature_weight": cp.Parameter(
                (num + 1, 3), nonneg=True, name="cost_curvature_weight"
            ),
            "cost_curvature_linear": cp.Parameter((num + 1, 3), name="cost_curvature_linear"),
            "cost_curvature_constant": cp.Parameter(name="cost_curvature_constant"),
            "speed_offset": cp.Parameter(num + 1, name="speed_offset"),
            "speed_grad_x": cp.Parameter(num + 1, name="speed_grad_x"),
            "speed_grad_y": cp.Parameter(num + 1, name="speed_grad_y"),
            "speed_curvature": cp.Parameter(num + 1, nonneg=True, name="speed_curvature"),
            "speed_curvature_x": cp.Parameter(num + 1, name="speed_curvature_x"),
            "speed_curvature_y": cp.Parameter(num + 1, name="speed_curvature_y"),
        }
        alpha = cp.Variable(num + 1, name="alpha")
        beta = cp.Variable(num + 1, name="beta")
        # T~ linearised about the reference: t_offset + grad . (x, y)
        t_lin = (
            p["t_offset"] + cp.multiply(p["grad_x"], X[:, 0]) + cp.multiply(p["grad_y"], X[:, 1])
        )
        # (14): u1 <= speed_offset + grad . (x, y) - |r_k d_k|^2 + beta, a convex restriction
        # of the speed limit (r_k = sqrt(c_k / 2), d_k = (x - x^p, y - y^p)): with s the
        # margin before the curvature term, |r d|^2 <= s, i.e. ||(2 r d, s - 1)|| <= s + 1
        margin = (
            p["speed_offset"]
            + cp.multiply(p["speed_grad_x"], X[:, 0])
            + cp.multiply(p["speed_grad_y"], X[:, 1])
            + beta
            - U[:, 0]
        )
        curvature_step = [
            2.0 * (cp.multiply(p["speed_curvature"], X[:, i]) - p[f"speed_curvature_{c}"])
            for i, c in enumerate("xy")
        ]
        constraints = [
            t_lin <= p["nta_bound"] + alpha,  # (13)
            cp.SOC(margin + 1.0, cp.vstack([*curvature_step, margin - 1.0]), axis=0),  # (14)
            alpha >= 0,
            beta >= 0,
        ]
        slack = cp.sum(alpha) + cp.sum(beta)
        curvature = (
            cp.sum_squares(
                cp.multiply(p["cost_curvature_x"][:num], X[:num, 0])
                + cp.multiply(p["cost_curvature_y"][:num], X[:num, 1])
                - p["cost_curvature_offset"][:num]
            )
            + cp.sum(cp.multiply(p["cost_curvature_weight"], cp.square(X)))
            + cp.sum(cp.multiply(p["cost_curvature_linear"], X))
            + p["cost_curvature_constant"]
        )
        # sum_{k<N} u1_k^2 + u2_k^2: node N weighted 0
        control_weights = np.ones(U.shape)
        control_weights[num] = 0.0
        control_cost = cp.sum(cp.multiply(control_weights, cp.square(U)))
        cost = control_cost + cp.sum(t_lin[:num]) + curvature
        return SubproblemTerms(
            cost=cost,
            penalty=self.slack_weight * slack,
            constraints=constraints,
            parameters=p,
            slacks=(alpha, beta),
        )

    def assign(
        self, values: ParameterValues, X: NDArray[np.float64], U: NDArray[np.float64]
    ) -> None:
        """Set the map's values, gradients and curvatures at the reference ``X``."""
        del U
        x, y = X[:, 0], X[:, 1]
        t, gx, gy, hxx, hxy, hyy = self._map_at(X)
        speed, slope, curvature = self._speed_limit_derivatives(t)
        grad_dot_ref = gx * x + gy * y
        values["nta_bound"] = self.nta_bound
        values["t_offset"] = t - grad_dot_ref
        values["grad_x"] = gx
        values["grad_y"] = gy
        values["speed_offset"] = speed - slope * grad_dot_ref
        values["speed_grad_x"] = slope * gx
        values["speed_grad_y"] = slope * gy
        r, weight, root = _curvature_terms(hxx, hxy, hyy, slope, curvature, gx, gy)
        values["cost_curvature_x"] = r[:, 0]
        values["cost_curvature_y"] = r[:, 1]
        values["cost_curvature_offset"] = r[:, 0] * x + r[:, 1] * y
        weights = np.zeros(X.shape)
        weights[: self.num_intervals, :2] = weight[: self.num_intervals]  # the cost's k < N
        values["cost_curvature_weight"] = weights
        values["cost_curvature_linear"] = -2.0 * weights * X
        values["cost_curvature_constant"] = float(np.sum(weights * X**2))
        values["speed_curvature"] = root  # non-negative, as required
        values["speed_curvature_x"] = root * x
        values["speed_curvature_y"] = root * y

    def _speed_limit_derivatives(
        self, t: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``v = speed_limit(t + epsilon)`` (m/s), its slope ``v'`` and curvature ``v''`` in
        ``T``, from one call of :meth:`RobotLimits.speed_limit` (the one implementation of
        eq. (9)): ``v'`` by a central difference of half-step ``_SLOPE_STEP``; ``v''`` by a
        central difference of step ``_CURVATURE_STEP`` on the decreasing branch (zero where
        ``t + epsilon <= tau0``, where the limit is flat)."""
        level = t + self.epsilon
        on_branch = level > self.limits.tau0
        at = np.maximum(level, self.limits.tau0 + 2.0 * _CURVATURE_STEP)
        values = self.limits.speed_limit(
            np.stack(
                [
                    level,
                    level + _SLOPE_STEP,
                    level - _SLOPE_STEP,
                    at - _CURVATURE_STEP,
                    at,
                    at + _CURVATURE_STEP,
                ]
            )
        )
        slope = (values[1] - values[2]) / (2.0 * _SLOPE_STEP)
        second = (values[5] - 2.0 * values[4] + values[3]) / _CURVATURE_STEP**2
        return values[0], slope, np.where(on_branch, second, 0.0)

    def _map_at(self, X: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """``T~`` and its derivatives at ``X``'s nodes (:meth:`BSplineSurface.derivatives`),
        kept for the last ``X`` and spline: SCvx evaluates a candidate's cost and violations,
        then linearises about it if accepted, all at the same nodes."""
        spline, nodes, values = self._memo
        if spline is self.spline and nodes.shape == X.shape and (nodes == X).all():
            return values
        values = self.spline.derivatives(X[:, 0], X[:, 1])
        self._memo = (self.spline, np.array(X, dtype=float), values)
        return values

    # -- the nonlinear problem ------------------------------------------------------------

    def cost(self, X: NDArray[np.float64], U: NDArray[np.float64]) -> float:
        """The paper's objective ``sum_{k<N} u1^2 + u2^2 + T~(x_k, y_k)``."""
        num = self.num_intervals
        t = self._map_at(X)[0][:num]
        return float(np.sum(U[:num] ** 2) + np.sum(t))

    def violations(self, X: NDArray[np.float64], U: NDArray[np.float64]) -> tuple[float, float]:
        """``(penalty, largest)`` at ``(X, U)``: ``slack_weight`` times the L1 violation of
        (13) and (14), and the largest violation of either, with the map's values at ``X``."""
        t = self._map_at(X)[0]
        nta = np.maximum(t - self.nta_bound, 0.0)
        speed = np.maximum(U[:, 0] - self.limits.speed_limit(t + self.epsilon), 0.0)
        penalty = self.slack_weight * float(nta.sum() + speed.sum())
        return penalty, float(max(nta.max(), speed.max()))

    def margins(
        self, X: NDArray[np.float64], U: NDArray[np.float64]
    ) -> dict[str, NDArray[np.float64]]:
        """Per-node margin of every inequality of (10) with (13)-(14), non-negative where it
        holds, evaluated with the plan's own spline values (shapes ``(N + 1,)``)."""
        t = self.spline.value(X[:, 0], X[:, 1])
        b = self.bounds
        return {
            "nta": self.nta_bound - t,
            "speed_limit": self.limits.speed_limit(t + self.epsilon) - U[:, 0],
            "speed_nonnegative": U[:, 0].copy(),
            "turn_rate": self.limits.omega_max - np.abs(U[:, 1]),
            "x_bounds": np.minimum(X[:, 0] - b[0], b[1] - X[:, 0]),
            "y_bounds": np.minimum(X[:, 1] - b[2], b[3] - X[:, 1]),
        }

    def plan_margins(
        self,
        X: NDArray[np.float64],
        U: NDArray[np.float64],
        tolerance: float,
        hold: Hold = "foh",
        substeps: int = 10,
    ) -> dict[str, NDArray[np.float64]]:
        """:meth:`margins` and the equality constraints' margins, measured against
        ``tolerance`` (so that every margin is non-negative where it holds): ``dynamics``,
        ``tolerance`` minus each interval's largest defect of the exact ``hold`` flow
        (:class:`~trav_env.baselines.scvx.discretization.Discretizer`; 0 defect at node N), and
        ``boundary``, ``tolerance`` minus the error in the boundary states and controls at
        nodes 0 and N (``tolerance`` between them)."""
        num = self.num_intervals
        margins = self.margins(X, U)
        disc = Discretizer(self.model, self.final_time / num, hold, substeps)
        defects = np.abs(disc.defects(X, U)).max(axis=1)
        margins["dynamics"] = tolerance - np.append(defects, 0.0)
        boundary = np.full(num + 1, tolerance)
        boundary[0] -= np.abs(X[0] - self.start).max() + np.abs(U[0] - self.initial_control).max()
        boundary[-1] -= np.abs(X[-1] - self.goal).max() + np.abs(U[-1]).max()
        margins["boundary"] = boundary
        return margins

    def warm_start(
        self, initial: tuple[ArrayLike, ArrayLike]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """A given initial trajectory ``(X (N+1, 3), U (N+1, 2))`` (e.g. a previous plan) as
        copies with the problem's boundary states and controls at both ends, the goal's
        heading turned (``goal + 2 pi k``) to the one nearest the trajectory's last.

        Raises:
            ValueError: if the arrays are not finite or not of those shapes.
        """
        num = self.num_intervals
        X0 = np.array(initial[0], dtype=float)
        U0 = np.array(initial[1], dtype=float)
        if (
            X0.shape != (num + 1, 3)
            or U0.shape != (num + 1, 2)
            or not (np.all(np.isfinite(X0)) and np.all(np.isfinite(U0)))
        ):
            raise ValueError(
                f"initial must be finite arrays of shapes ({num + 1}, 3) and ({num + 1}, 2), "
                f"got {X0.shape} and {U0.shape}"
            )
        final_heading = float(X0[-1, 2])
        X0[0], X0[-1] = self.start, self.goal
        X0[-1, 2] = nearest_turn(float(self.goal[2]), final_heading)
        U0[0], U0[-1] = self.initial_control, 0.0
        return X0, U0

    def settings(self) -> dict[str, Any]:
        """The problem's parameters (JSON-able)."""
        return {
            "start": self.start.tolist(),
            "goal": self.goal.tolist(),
            "initial_control": self.initial_control.tolist(),
            "final_time": self.final_time,
            "num_intervals": self.num_intervals,
            "epsilon": self.epsilon,
            "slack_weight": self.slack_weight,
            "bounds": list(self.bounds),
            "limits": self.limits.as_dict(),
            "fit": self.spline.fit,
        }


@numba.njit(cache=True)
def _curvature_terms(
    hxx: NDArray[np.float64],
    hxy: NDArray[np.float64],
    hyy: NDArray[np.float64],
    slope: NDArray[np.float64],
    curvature: NDArray[np.float64],
    gx: NDArray[np.float64],
    gy: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The curvature terms of the subproblem at each node ``k``, from ``T~``'s Hessian
    ``H = [[hxx, hxy], [hxy, hyy]]`` (1/m^2), gradient ``g = (gx, gy)`` (1/m) and the speed
    limit's slope ``v'`` and curvature ``v''`` in ``T``.

    Returns:
        ``r (K, 2)`` and ``w (K, 2)``: ``M = 1/2 H+ = r r^T + diag(w)``, ``H+`` the positive
        semidefinite part of ``H`` (in closed form: with eigenvalues ``high >= low``, ``H``
        if ``low >= 0``, zero if ``high <= 0``, else ``high (H - low I) / (high - low)``);
        ``r`` the pivot column of ``M`` (its larger diagonal entry) over the square root of
        that entry, ``w`` the Schur complement on the other coordinate (zero at the pivot).
        ``root (K,)``: ``sqrt(c / 2)``, ``c = max(0, -lambda_min)`` of the Hessian in
        ``(x, y)`` of ``v(T~(x, y) + epsilon)``, ``v'' g g^T + v' H``; 1/(m s).
    """
    count = hxx.size
    r = np.zeros((count, 2))
    weight = np.zeros((count, 2))
    root = np.zeros(count)
    for k in range(count):
        a, b, c = hxx[k], hxy[k], hyy[k]
        mean = 0.5 * (a + c)
        radius = math.hypot(0.5 * (a - c), b)
        high, low = mean + radius, mean - radius
        if low >= 0.0:
            factor, shift = 0.5, 0.0
        elif high <= 0.0:
            factor, shift = 0.0, 0.0
        else:  # indefinite: radius > 0
            factor, shift = 0.5 * high / (2.0 * radius), low
        m_xx, m_yy, m_xy = factor * (a - shift), factor * (c - shift), factor * b
        pivot = 0 if m_xx >= m_yy else 1
        m_pp, m_qq = (m_xx, m_yy) if pivot == 0 else (m_yy, m_xx)
        # M_pp = 0 only for M = 0 (positive semidefinite, M_pp the larger diagonal entry)
        if m_pp > 0.0:
            scale = 1.0 / math.sqrt(m_pp)
            r[k, pivot] = m_pp * scale
            r[k, 1 - pivot] = m_xy * scale
            weight[k, 1 - pivot] = max(m_qq - (m_xy * scale) ** 2, 0.0)
        sa = curvature[k] * gx[k] * gx[k] + slope[k] * a
        sb = curvature[k] * gx[k] * gy[k] + slope[k] * b
        sc = curvature[k] * gy[k] * gy[k] + slope[k] * c
        lowest = 0.5 * (sa + sc) - math.hypot(0.5 * (sa - sc), sb)
        root[k] = math.sqrt(0.5 * max(-lowest, 0.0))
    return r, weight, root


def _controls_for(
    headings: NDArray[np.float64], length: float, final_time: float, limits: RobotLimits
) -> NDArray[np.float64]:
    """Node controls: zero at both ends, constant speed covering ``length`` in ``tf`` (FOH
    area), turn rates from the heading differences; clipped to the limits."""
    num = headings.size - 1
    dt = final_time / num
    U = np.zeros((num + 1, 2))
    U[1:num, 0] = min(length / (dt * (num - 1)), limits.max_speed)
    rates = np.gradient(headings, dt)
    U[1:num, 1] = np.clip(rates[1:num], -limits.omega_max, limits.omega_max)
    return U


def straight_line_initial(
    start: NDArray[np.float64],
    goal: NDArray[np.float64],
    final_time: float,
    num_intervals: int,
    limits: RobotLimits,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The paper's initial trajectory: states interpolated linearly from start to goal.

    Returns ``(X (N+1, 3), U (N+1, 2))``; ``X[N]``'s heading is the goal's
    heading shifted by ``2 pi k`` to the turn closest to the start heading.
    """
    goal_heading = nearest_turn(float(goal[2]), float(start[2]))
    s = np.linspace(0.0, 1.0, num_intervals + 1)[:, None]
    end = np.array([goal[0], goal[1], goal_heading])
    X = (1.0 - s) * start[None, :] + s * end[None, :]
    length = float(np.hypot(*(goal[:2] - start[:2])))
    return X, _controls_for(X[:, 2], length, final_time, limits)


def path_initial(
    path: NDArray[np.float64],
    start: NDArray[np.float64],
    goal: NDArray[np.float64],
    final_time: float,
    num_intervals: int,
    limits: RobotLimits,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A waypoint path ``(K, 2)`` resampled to ``N + 1`` nodes by arc length, headings from its
    tangent (start and goal headings at the ends), speeds from its length over ``tf``.

    Returns ``(X, U)`` like :func:`straight_line_initial`, ``X[N]``'s heading
    being the turn closest to the path's final tangent.
    """
    points = np.vstack([start[:2], np.asarray(path, dtype=float), goal[:2]])
    seg = np.hypot(*np.diff(points, axis=0).T)
    points = points[np.concatenate([[True], seg > 1e-12])]
    if points.shape[0] < 2:
        return straight_line_initial(start, goal, final_time, num_intervals, limits)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    s = np.linspace(0.0, arc[-1], num_intervals + 1)
    xy = np.column_stack([np.interp(s, arc, points[:, 0]), np.interp(s, arc, points[:, 1])])
    tangent = np.gradient(xy, axis=0)
    raw = np.arctan2(tangent[:, 1], tangent[:, 0])
    headings = np.unwrap(raw)
    headings += nearest_turn(float(headings[0]), float(start[2])) - headings[0]
    goal_heading = nearest_turn(float(goal[2]), float(headings[-1]))
    headings[0], headings[-1] = float(start[2]), goal_heading
    X = np.column_stack([xy, headings])
    return X, _controls_for(headings, float(arc[-1]), final_time, limits)
