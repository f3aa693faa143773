"""Direct NLP baseline: the OCP of eq. (10) transcribed for IPOPT through CasADi.

The same problem as :mod:`trav_env.baselines.scvx` (eq. 10 with the safety margins of
eqs. 13-14), but handed whole, non-convex, to an interior-point NLP solver::

    min   sum_{k<N} u1_k^2 + u2_k^2 + S(x_k, y_k)
    s.t.  X_{k+1} = Phi(X_k, U_k, U_{k+1}, dt)                 (first-order hold, RK4)
          S(x_k, y_k) <= tau1 - epsilon                        (NTA, eq. 13 unlinearised)
          0 <= u1_k <= max_speed / (1 + K max(S(x_k, y_k) + epsilon - tau0, 0))   (eq. 14)
          |u2_k| <= omega_max,   X_0 = start,   X_N = goal,   U_0 = U_N = 0,
          x_min <= x_k <= x_max,   y_min <= y_k <= y_max,      k = 0 .. N

with ``dt = tf / N`` and ``S`` the :class:`~trav_env.spline.BSplineSurface` of the
map, rebuilt in CasADi (:func:`casadi.bspline`) from the surface's own knots and
control points. The speed limit is written exactly, without smoothing the ``max``,
through one auxiliary variable per node::

    u1_k (1 + K s_k) <= max_speed,   s_k >= S(x_k, y_k) + epsilon - tau0,   s_k >= 0,

whose feasible set in ``(X, U)`` is that of eq. (14) (``s_k`` can always sit at
``max(S + epsilon - tau0, 0)``).

The NLP (:func:`casadi.nlpsol`) is built once per ``(N, map shape)`` (the substeps are
the planner's) and reused: the control points, the grid origin and spacing, ``tf`` and
the robot limits are NLP parameters, while the start, the goal, the box and
``omega_max`` are variable bounds (IPOPT removes fixed variables). The warm time of a
plan therefore excludes building. CasADi is an optional extra: ``pip install trav-env[ipopt]``.

Set-ups (:class:`IpoptConfig`): ``substeps`` RK4 steps per interval (10, SCvx's, plans
exact to about 1e-8 m; 1 makes a coarser NLP, exact to about 1e-4 m on the paper's
scenario, at about half the time), the Hessian (exact or L-BFGS), IPOPT's barrier update
and CasADi's JIT compilation. The dynamics are SX functions with exact derivatives; the
map's B-spline, whose coefficients are parameters, exists only in MX, so the NLP is MX
(``expand`` does not apply). ``trav-env bench planner`` times the set-ups against SCvx.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trav_env.baselines.scvx.algorithm import MAX_SUBSTEPS
from trav_env.baselines.scvx.planner import (
    Init,
    InitialTrajectories,
    SCvxConfig,
    initial_trajectory,
)
from trav_env.baselines.scvx.traversability import TraversabilityProblem
from trav_env.maps import TraversabilityMap
from trav_env.paper import PAPER
from trav_env.plans import PlanResult, PlanStatus
from trav_env.robot import RobotLimits
from trav_env.spline import BSplineSurface

if TYPE_CHECKING:
    from types import ModuleType


__all__ = [
    "IpoptConfig",
    "IpoptPlanner",
    "casadi_bspline",
    "casadi_dubins_derivative",
    "casadi_foh_step",
]

#: IPOPT return statuses that count as a converged plan.
_CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
_MAX_ITERATIONS = (
    "Maximum_Iterations_Exceeded",
    "Maximum_CpuTime_Exceeded",
    "Maximum_WallTime_Exceeded",
)
_INFEASIBLE = ("Infeasible_Problem_Detected",)
#: margins of equality constraints, measured as ``feasibility_tolerance - |error|``
_EQUALITY_MARGINS = ("dynamics", "boundary")


def _casadi() -> ModuleType:
    """Import CasADi, or explain which extra provides it."""
    try:
        import casadi
    except ImportError as err:  # pragma: no cover - exercised only without the extra
        raise ModuleNotFoundError(
            'the IPOPT baseline needs CasADi: pip install "trav-env[ipopt]"', name="casadi"
        ) from err
    return casadi


@dataclass(frozen=True)
class IpoptConfig:
    """Settings of :class:`IpoptPlanner`; the problem's defaults are the paper's section V and
    the shared ones equal :class:`~trav_env.baselines.scvx.SCvxConfig`'s.

    Attributes:
        final_time: default ``tf`` in seconds (paper: 8 to 11). 8.0.
        num_intervals: default ``N`` (``N + 1`` nodes; paper: 40). 40.
        epsilon: margin of eqs. (13)-(14), traversability units (paper: 0.05). 0.05.
        limits: speed and turn-rate limits, ``K``, ``tau0``, ``tau1``.
        init: initial guess when none is given, ``"astar"`` or ``"straight"`` (SCvx's). "astar".
        astar_length_weight: A*'s cost per metre on top of ``T`` per metre (SCvx's). 1.0.
        substeps: RK4 steps per interval of the first-order-hold integration (SCvx's), at
            most :data:`~trav_env.baselines.scvx.algorithm.MAX_SUBSTEPS` (1000). 10.
        max_iterations: IPOPT ``max_iter``. 1000.
        tolerance: IPOPT ``tol`` (scaled NLP error). 1e-8.
        constraint_tolerance: IPOPT ``constr_viol_tol`` (absolute). 1e-8.
        feasibility_tolerance: a converged plan whose defects, boundary errors or inequality
            violations exceed this is reported ``infeasible`` (SCvx's). 1e-6.
        hessian_approximation: IPOPT ``hessian_approximation``, ``"exact"`` (CasADi's
            exact Hessian of the Lagrangian) or ``"limited-memory"`` (L-BFGS). "exact".
        mu_strategy: IPOPT ``mu_strategy``, ``"monotone"`` or ``"adaptive"``. "monotone".
        jit: compile the NLP's functions to C when the NLP is built (CasADi's JIT through
            the ``gcc`` command, ``-O3``, its files in the temporary folder while the
            planner lives): a build takes 10-30 s longer, a warm plan of the paper scenario
            10-25 % less time. False.
    """

    final_time: float = PAPER.final_time
    num_intervals: int = PAPER.num_intervals
    epsilon: float = PAPER.epsilon
    limits: RobotLimits = field(default_factory=RobotLimits)
    init: Init = SCvxConfig.init
    astar_length_weight: float = SCvxConfig.astar_length_weight
    substeps: int = SCvxConfig.substeps
    max_iterations: int = 1000
    tolerance: float = 1e-8
    constraint_tolerance: float = 1e-8
    feasibility_tolerance: float = 1e-6
    hessian_approximation: Literal["exact", "limited-memory"] = "exact"
    mu_strategy: Literal["monotone", "adaptive"] = "monotone"
    jit: bool = False

    def __post_init__(self) -> None:
        for name in ("substeps", "max_iterations"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.substeps > MAX_SUBSTEPS:
            raise ValueError(
                f"substeps must be at most {MAX_SUBSTEPS} (MAX_SUBSTEPS), got {self.substeps!r}"
            )
        for name in ("tolerance", "constraint_tolerance", "feasibility_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if self.init not in ("astar", "straight"):
            raise ValueError(f"init must be 'astar' or 'straight', got {self.init!r}")
        if self.hessian_approximation not in ("exact", "limited-memory"):
            raise ValueError(
                "hessian_approximation must be 'exact' or 'limited-memory', got "
                f"{self.hessian_approximation!r}"
            )
        if self.mu_strategy not in ("monotone", "adaptive"):
            raise ValueError(
                f"mu_strategy must be 'monotone' or 'adaptive', got {self.mu_strategy!r}"
            )
        if not isinstance(self.jit, bool):
            raise ValueError(f"jit must be True or False, got {self.jit!r}")

    def as_dict(self) -> dict[str, Any]:
        values = asdict(self)
        values["limits"] = self.limits.as_dict()
        return values


def casadi_dubins_derivative(state: Any, control: Any) -> Any:
    """The Dubins car ``f(x, u) = (u1 cos theta, u1 sin theta, u2)`` on CasADi symbols.

    ``state`` is a 3-vector, ``control`` a 2-vector (SX, MX or DM); the numerical twin of
    :meth:`trav_env.dynamics.DubinsCar.derivative`.
    """
    ca = _casadi()
    return ca.vertcat(control[0] * ca.cos(state[2]), control[0] * ca.sin(state[2]), control[1])


def casadi_foh_step(substeps: int) -> Any:
    """``Phi(x, u_a, u_b, dt)``: the state after ``dt`` seconds of a first-order-hold control.

    The control goes linearly from ``u_a`` (at 0) to ``u_b`` (at ``dt``); the flow is
    integrated with ``substeps`` classical RK4 steps. A :class:`casadi.Function`
    ``(3,), (2,), (2,), scalar -> (3,)``.
    """
    ca = _casadi()
    x = ca.SX.sym("x", 3)
    ua = ca.SX.sym("u_a", 2)
    ub = ca.SX.sym("u_b", 2)
    dt = ca.SX.sym("dt")
    h = dt / substeps

    def control_at(fraction: Any) -> Any:
        return ua + fraction * (ub - ua)

    state = x
    for i in range(substeps):
        t0 = i / substeps
        mid = (i + 0.5) / substeps
        t1 = (i + 1) / substeps
        k1 = casadi_dubins_derivative(state, control_at(t0))
        k2 = casadi_dubins_derivative(state + 0.5 * h * k1, control_at(mid))
        k3 = casadi_dubins_derivative(state + 0.5 * h * k2, control_at(mid))
        k4 = casadi_dubins_derivative(state + h * k3, control_at(t1))
        state = state + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return ca.Function("foh_step", [x, ua, ub, dt], [state], ["x", "u_a", "u_b", "dt"], ["x_next"])


def _bspline_expression(
    point: Any, coefficients: Any, origin: Any, h: Any, shape: tuple[int, int]
) -> Any:
    """``S(point)`` as an MX expression (see :func:`casadi_bspline` for the arguments)."""
    ca = _casadi()
    nx, ny = shape
    knots = [
        [float(v) for v in range(-3, nx + 3)],
        [float(v) for v in range(-3, ny + 3)],
    ]
    return ca.bspline((point - origin) / h, coefficients, knots, [3, 3], 1, {})


def casadi_bspline(shape: tuple[int, int]) -> Any:
    """The cubic B-spline surface of a map with ``shape = (nx, ny)`` nodes, in CasADi.

    A :class:`casadi.Function` ``T(point (2,), coefficients ((nx+2)(ny+2),), origin (2,),
    h) -> S`` where ``point`` is in metres, ``origin`` is the first node ``(x[0], y[0])``,
    ``h`` the grid step, and ``coefficients`` is
    ``BSplineSurface.coefficients.ravel(order="F")`` (CasADi's column-major order). The
    knots are those of :attr:`BSplineSurface.knots` in grid units, so one function serves
    every map of that shape. Valid on the node rectangle (CasADi's spline is zero beyond
    the knots, where the core surface extrapolates).
    """
    ca = _casadi()
    point = ca.MX.sym("point", 2)
    coefficients = ca.MX.sym("coefficients", (shape[0] + 2) * (shape[1] + 2))
    origin = ca.MX.sym("origin", 2)
    h = ca.MX.sym("h")
    return ca.Function(
        "traversability",
        [point, coefficients, origin, h],
        [_bspline_expression(point, coefficients, origin, h, shape)],
        ["point", "coefficients", "origin", "h"],
        ["T"],
    )


class _Transcription:
    """The NLP of one size ``(N, nx, ny, substeps)``: the solver and its variable layout.

    Decision vector ``w = [vec(X), vec(U), s]`` with ``X`` of shape ``(3, N+1)``, ``U``
    ``(2, N+1)`` and ``s`` ``(N+1,)`` (column-major, so node ``k``'s state is
    ``w[3k : 3k+3]``). Constraints ``g = [dynamics defects (3N), NTA (N+1), speed
    (N+1), slack (N+1)]``. Parameters ``p = [tf, x0, y0, h, max_speed, K, tau0, tau1,
    epsilon, coefficients]``.
    """

    def __init__(self, num_intervals: int, shape: tuple[int, int], config: IpoptConfig) -> None:
        ca = _casadi()
        n = num_intervals
        nodes = n + 1
        self.num_intervals = n
        self.foh_step = casadi_foh_step(config.substeps)
        num_variables = 6 * nodes
        p = ca.MX.sym("p", 9 + (shape[0] + 2) * (shape[1] + 2))
        tf, origin, h = p[0], p[1:3], p[3]
        max_speed, gain, tau0, tau1, epsilon = p[4], p[5], p[6], p[7], p[8]
        coefficients = p[9:]

        # Dynamics defects in SX (cheap exact derivatives), called from the MX graph.
        w_sx = ca.SX.sym("w", num_variables)
        tf_sx = ca.SX.sym("tf")
        X_sx = ca.reshape(w_sx[: 3 * nodes], 3, nodes)
        U_sx = ca.reshape(w_sx[3 * nodes : 5 * nodes], 2, nodes)
        flow = self.foh_step.map(n)(X_sx[:, :-1], U_sx[:, :-1], U_sx[:, 1:], tf_sx / n)
        defects_sx = ca.vec(flow - X_sx[:, 1:])
        defects = ca.Function("defects", [w_sx, tf_sx], [defects_sx])
        defects_jacobian = ca.Function(
            "defects_jacobian", [w_sx, tf_sx], [ca.jacobian(defects_sx, w_sx)]
        )

        # Map terms in MX: the spline inlined at each node, derivatives built with common
        # subexpression elimination so that the coefficients of the spline's derivatives
        # are computed once per evaluation, not once per node (10-20x faster).
        w = ca.MX.sym("w", num_variables)
        X = ca.reshape(w[: 3 * nodes], 3, nodes)
        U = ca.reshape(w[3 * nodes : 5 * nodes], 2, nodes)
        s = w[5 * nodes :]
        T = ca.vertcat(
            *[_bspline_expression(X[:2, k], coefficients, origin, h, shape) for k in range(nodes)]
        )
        cost = ca.sumsqr(U[:, :-1]) + ca.sum1(T[:-1])
        g_map = ca.vertcat(
            T - (tau1 - epsilon),
            U[0, :].T * (1.0 + gain * s) - max_speed,
            T + epsilon - tau0 - s,
        )
        g = ca.vertcat(defects(w, tf), g_map)
        jacobian = ca.vertcat(defects_jacobian(w, tf), ca.jacobian(g_map, w))
        function_options: dict[str, Any] = {"cse": True}
        if config.jit:
            function_options |= {
                "jit": True,
                "compiler": "shell",
                "jit_options": {"flags": ["-O3"], "directory": tempfile.gettempdir() + os.sep},
            }
        options = {
            "grad_f": ca.Function("grad_f", [w, p], [cost, ca.gradient(cost, w)], function_options),
            "jac_g": ca.Function("jac_g", [w, p], [g, jacobian], function_options),
            "print_time": False,
            # no multipliers of the parameters (one more derivative evaluation, unused)
            "calc_lam_p": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            # keep the iterates inside the bounds (no relaxation): margins stay >= 0
            "ipopt.bound_relax_factor": 0.0,
            "ipopt.max_iter": int(config.max_iterations),
            "ipopt.tol": float(config.tolerance),
            "ipopt.constr_viol_tol": float(config.constraint_tolerance),
            "ipopt.hessian_approximation": config.hessian_approximation,
            "ipopt.mu_strategy": config.mu_strategy,
        }
        if config.hessian_approximation == "exact":
            lam_sx = ca.SX.sym("lam", 3 * n)
            defects_hessian = ca.Function(
                "defects_hessian",
                [w_sx, tf_sx, lam_sx],
                [ca.triu(ca.hessian(ca.dot(lam_sx, defects_sx), w_sx)[0])],
            )
            lam_f = ca.MX.sym("lam_f")
            lam_g = ca.MX.sym("lam_g", g.shape[0])
            hessian = ca.triu(
                ca.hessian(lam_f * cost + ca.dot(lam_g[3 * n :], g_map), w)[0]
            ) + defects_hessian(w, tf, lam_g[: 3 * n])
            options["hess_lag"] = ca.Function(
                "hess_lag", [w, p, lam_f, lam_g], [hessian], function_options
            )
        self.solver = ca.nlpsol("trajectory", "ipopt", {"x": w, "p": p, "f": cost, "g": g}, options)
        self.lbg = np.concatenate([np.zeros(3 * n), np.full(3 * nodes, -np.inf)])
        self.ubg = np.zeros(g.shape[0])

    def unpack(self, w: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
        """``(X (N+1, 3), U (N+1, 2), s (N+1,))`` from a decision vector."""
        nodes = self.num_intervals + 1
        X = w[: 3 * nodes].reshape(nodes, 3)
        U = w[3 * nodes : 5 * nodes].reshape(nodes, 2)
        return X, U, w[5 * nodes :]

    def pack(self, X: NDArray, U: NDArray, s: NDArray) -> NDArray[np.float64]:
        return np.concatenate([X.reshape(-1), U.reshape(-1), s])


class IpoptPlanner:
    """The OCP of eq. (10) solved directly by IPOPT; the same API and result as SCvx's.

    Validation, initial guesses (``"astar"`` or ``"straight"``), the goal's turn
    (``goal + 2 pi k``), the cost and the inequality margins are those of
    :class:`~trav_env.baselines.scvx.SCvxPlanner` and
    :class:`~trav_env.baselines.scvx.TraversabilityProblem`, so both planners solve and report
    the same problem.

    Args:
        config: settings; ``None`` for the defaults.
        **overrides: fields of :class:`IpoptConfig` to replace, e.g. ``final_time=9``.
    """

    def __init__(self, config: IpoptConfig | None = None, **overrides: Any) -> None:
        _casadi()
        self.config = replace(config or IpoptConfig(), **overrides)
        c = self.config
        if c.jit and shutil.which("gcc") is None:
            raise ValueError("jit=True compiles with gcc, which is not on the PATH")
        #: the initial guesses SCvx starts from (its A* graph kept per map)
        self.initial_trajectories = InitialTrajectories(c.init, c.astar_length_weight)
        self._transcriptions: dict[tuple[int, int, int], _Transcription] = {}

    def _transcription(self, num_intervals: int, shape: tuple[int, int]) -> _Transcription:
        key = (num_intervals, *shape)
        if key not in self._transcriptions:
            self._transcriptions[key] = _Transcription(num_intervals, shape, self.config)
        return self._transcriptions[key]

    def plan(
        self,
        spline: BSplineSurface,
        start: ArrayLike,
        goal: ArrayLike,
        *,
        final_time: float | None = None,
        num_intervals: int | None = None,
        initial: tuple[ArrayLike, ArrayLike] | None = None,
        traversability_map: TraversabilityMap | None = None,
    ) -> PlanResult:
        """Plan from ``start`` to ``goal`` (``(x, y, theta)``, metres and radians) on ``spline``.

        Args:
            final_time: ``tf`` in seconds (default ``config.final_time``).
            num_intervals: ``N`` (default ``config.num_intervals``).
            initial: initial guess ``(X (N+1, 3), U (N+1, 2))``, e.g. a previous plan; its
                final heading sets the goal's turn. Default: ``config.init``.
            traversability_map: the grid searched by ``init="astar"`` (default: the spline
                sampled at its nodes).

        Returns:
            A :class:`PlanResult` with ``planner="ipopt"``: ``iterations`` are IPOPT's (not
            timed one by one: ``history`` and ``iteration_times_s`` stay empty, and
            ``settings`` carry ``solver_time_s``, ``build_time_s`` and ``ipopt_status``).
            ``converged`` means IPOPT's optimality test passed and no constraint is
            violated beyond ``feasibility_tolerance``. A failed solve ends in a status,
            never an exception.

        Raises:
            ValueError: on bad input (the checks of SCvx), before any solve.
        """
        wall_start = time.perf_counter()
        config, limits = self.config, self.config.limits
        problem = TraversabilityProblem(
            spline,
            start,
            goal,
            config.final_time if final_time is None else final_time,
            config.num_intervals if num_intervals is None else num_intervals,
            limits=limits,
            epsilon=config.epsilon,
        )
        X0, U0, init_name = initial_trajectory(
            problem, self.initial_trajectories, initial, traversability_map
        )
        n, tf = problem.num_intervals, problem.final_time

        build_start = time.perf_counter()
        transcription = self._transcription(n, (spline.x.size, spline.y.size))
        build_s = time.perf_counter() - build_start
        parameters = np.concatenate(
            [
                [
                    tf,
                    spline.x[0],
                    spline.y[0],
                    spline.h,
                    limits.max_speed,
                    limits.speed_gain,
                    limits.tau0,
                    limits.tau1,
                    config.epsilon,
                ],
                spline.coefficients.ravel(order="F"),
            ]
        )
        lower, upper = _variable_bounds(problem)
        slack0 = np.maximum(spline.value(X0[:, 0], X0[:, 1]) + config.epsilon - limits.tau0, 0.0)
        w0 = transcription.pack(X0, U0, slack0)

        solve_start = time.perf_counter()
        try:
            solution = transcription.solver(
                x0=w0,
                p=parameters,
                lbx=lower,
                ubx=upper,
                lbg=transcription.lbg,
                ubg=transcription.ubg,
            )
            stats = transcription.solver.stats()
            w = np.asarray(solution["x"], dtype=float).ravel()
            return_status = str(stats.get("return_status", "unknown"))
            iterations = int(stats.get("iter_count", 0))
        except RuntimeError as err:  # CasADi raises on evaluation errors
            w, return_status, iterations = w0, f"error: {err}", 0
        solve_s = time.perf_counter() - solve_start

        X, U, _ = transcription.unpack(w)
        X, U = X.copy(), U.copy()
        margins = problem.plan_margins(X, U, config.feasibility_tolerance, "foh", config.substeps)
        status = _status(return_status)
        if status is PlanStatus.CONVERGED and _violates(margins, config.feasibility_tolerance):
            status = PlanStatus.INFEASIBLE
        return PlanResult(
            status=status,
            planner="ipopt",
            t=np.linspace(0.0, tf, n + 1),
            X=X,
            U=U,
            cost=problem.cost(X, U),
            iterations=iterations,
            solve_time_s=time.perf_counter() - wall_start,
            margins=margins,
            initial_X=X0,
            initial_U=U0,
            settings={
                **config.as_dict(),
                **problem.settings(),
                "init": init_name,
                "ipopt_status": return_status,
                "build_time_s": build_s,
                "solver_time_s": solve_s,
                "map_bounds": list(spline.bounds),
            },
        )


def _violates(margins: dict[str, NDArray[np.float64]], tolerance: float) -> bool:
    """Whether a constraint is violated beyond ``tolerance``: an inequality margin below
    ``-tolerance``, or an equality margin (which already includes the tolerance) below 0."""
    return any(
        float(margin.min()) < (0.0 if name in _EQUALITY_MARGINS else -tolerance)
        for name, margin in margins.items()
    )


def _status(return_status: str) -> PlanStatus:
    if return_status in _CONVERGED:
        return PlanStatus.CONVERGED
    if return_status in _MAX_ITERATIONS:
        return PlanStatus.MAX_ITERATIONS
    if return_status in _INFEASIBLE:
        return PlanStatus.INFEASIBLE
    return PlanStatus.SOLVER_ERROR


def _variable_bounds(
    problem: TraversabilityProblem,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(lbx, ubx)`` of ``w = (X, U, s)``: the problem's state and control bounds (the box,
    the boundary states and controls, the turn rate, ``u1 >= 0``) and ``s >= 0``."""
    nodes = problem.num_intervals + 1
    lower_X, upper_X = problem.state_bounds
    lower_U, upper_U = problem.control_bounds
    lower = np.concatenate([lower_X.ravel(), lower_U.ravel(), np.zeros(nodes)])
    upper = np.concatenate([upper_X.ravel(), upper_U.ravel(), np.full(nodes, np.inf)])
    return lower, upper
