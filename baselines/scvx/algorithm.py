"""Generic successive convexification (SCvx, Algorithm 1 of the paper; Mao, Szmuk and Acikmese).

The algorithm knows nothing of cars or maps: it is handed an
:class:`~trav_env.baselines.scvx.problem.SCPProblem`. Each iteration

1. linearises the dynamics about the reference ``(X_ref, U_ref)`` with the exact
   FOH/ZOH discretisation (:class:`~trav_env.baselines.scvx.discretization.Discretizer`)
   and lets the problem set its parameters (its linearised non-convex constraints);
2. solves the convex subproblem::

       min  L = cost_lin(X, U) + w_vc ||V||_1 + penalty_lin(slacks)
       s.t. X[k+1] = A_k X[k] + B_k U[k] + C_k U[k+1] + z_k + V[k]     (E = I)
            the problem's constraints,
            |X - X_ref| <= eta * state_scale,  |U - U_ref| <= eta * control_scale,
            the problem's bounds on X and U (if it declares any)

   (a box trust region of radius ``eta`` in scaled units, merged with the bounds into
   one box: two rows per entry, one equality for an entry the bounds fix), to the
   solver's feasibility and gap tolerance ``solver_tolerance``; its solution is projected
   onto the bounds, which then hold exactly;
3. compares the actual reduction of the penalised nonlinear cost
   ``J = cost + w ||defects||_1 + penalty`` with the reduction ``J(ref) - L``
   predicted by the subproblem: ``rho = actual / predicted``. The merit weight ``w`` of
   the defects is ``min(w_vc, merit_weight_factor * max |lambda|)``, ``lambda`` the
   subproblem's multipliers of its dynamics (``L`` is re-weighted alike): any weight
   above ``max |lambda|`` makes the penalty exact, and a weight far above it (``w_vc``
   must be large for the *subproblem* to be exact from any reference) turns the
   second-order defects of a good step into a rejection (the Maratos effect). The step
   is rejected if ``rho < rho0``, and the trust region shrinks if ``rho < rho1`` (to
   ``min(eta, |step|) / shrink_factor``: a step that stopped short of the boundary
   shrinks it at once, rather than being recomputed unchanged) and grows if
   ``rho >= rho2``;
4. stops with ``converged`` when an accepted step lands on a *feasible* point (largest
   nonlinear defect at most ``defect_tolerance``, largest non-convex violation at most
   ``constraint_tolerance``) and either moved the trajectory by at most
   ``step_tolerance`` (scaled, max norm) or was predicted to gain at most
   ``predicted_reduction_tolerance * (1 + |J|)``: a feasible plan that the convex model
   cannot improve by more than that fraction of its cost (Mao et al.'s test on the
   predicted reduction, made relative). A step predicted to gain that little from an
   infeasible point is accepted, and the radius capped at the step that brings its
   second-order defects and violations to a quarter of their tolerances
   (``step / (2 sqrt(excess))``), so the next iterate is feasible. From a feasible
   reference, such a step is rejected unless it lands on a feasible point, and a rejected
   step predicted to gain that little ends in ``converged`` (the reference is returned).
   A predicted reduction at most ``stall_tolerance * (1 + |J|)`` ends the plan
   (``infeasible`` if the reference is not feasible), and so does a collapsed trust
   region; else ``max_iterations``.

The subproblem is built once per (structure key, hold, weights) and cached in the
:class:`SCvxSolver`; it is DPP, and is solved by Clarabel directly from cvxpy's
canonicalised data (``backend="direct"``, :class:`~trav_env.baselines.scvx.direct.ClarabelDirect`:
cvxpy stays the modelling layer, its per-solve overhead is skipped) or through
``Problem.solve`` (``backend="cvxpy"``), trying each solver of ``solvers`` in turn.
:meth:`SCvxSolver.solve` takes per-solve ``settings`` (the planner's continuation runs
its first phase with looser stopping tolerances on the same built subproblem).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field, fields
from typing import Any, Literal

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray

from trav_env.baselines.scvx.direct import TOLERANCE_SETTINGS, ClarabelDirect
from trav_env.baselines.scvx.discretization import DiscreteLinearization, Discretizer, Hold
from trav_env.baselines.scvx.problem import (
    ParameterValues,
    SCPProblem,
    SubproblemTerms,
    variable_bounds,
)
from trav_env.plans import IterationRecord, PlanStatus

__all__ = ["SCvxOutcome", "SCvxRun", "SCvxSettings", "SCvxSolver", "SubproblemSolution"]

Backend = Literal["direct", "cvxpy"]

#: Largest :attr:`SCvxSettings.substeps` (as ``trav-env plan --verify-substeps``): each
#: iteration integrates ``N x substeps`` RK4 steps of the variational system.
MAX_SUBSTEPS = 1000

#: the options of a solver that :attr:`SCvxSettings.solver_tolerance` sets
_TOLERANCE_OPTIONS: dict[str, tuple[str, ...]] = {
    "CLARABEL": TOLERANCE_SETTINGS,
    "ECOS": ("abstol", "reltol", "feastol"),
}


@dataclass
class SCvxSettings:
    """Constants of the SCvx algorithm, with their defaults.

    Attributes:
        max_iterations: outer iterations before giving up (status ``max_iterations``). 60.
        virtual_control_weight: ``w_vc``, the L1 weight of the virtual control ``V`` in the
            subproblem and of the nonlinear defects in ``J``; must exceed the dynamics'
            multipliers for the penalty to be exact. 1e3.
        trust_radius_init: initial radius ``eta`` (scaled units). 1.0.
        trust_radius_min: the trust region is not shrunk below this; reaching it ends the
            plan (the reference is as good as the model can make it). 1e-6.
        trust_radius_max: the trust region is not grown above this. 1.0 (one
            characteristic magnitude of every state and control; on the paper's problem
            larger radii were only ever rejected, each rejection costing an iteration).
        rho0: steps with ``rho < rho0`` are rejected. 0.0.
        rho1: accepted steps with ``rho < rho1`` shrink ``eta``. 0.25.
        rho2: accepted steps with ``rho >= rho2`` grow ``eta``. 0.9.
        shrink_factor: ``eta <- min(eta, |step|) / shrink_factor`` on shrink. 2.0.
        growth_factor: ``eta <- eta * growth_factor`` on growth. 2.0.
        step_tolerance: ``converged`` when an accepted step to a feasible point moves no
            scaled state or control by more than this (the problem's ``state_scale``,
            ``control_scale`` units). 1e-3.
        predicted_reduction_tolerance: ``converged`` when an accepted step to a feasible
            point was predicted to reduce ``J`` by at most ``tol * (1 + |J(ref)|)``. 1e-3:
            converged costs within 0.2 % of the fixed point that tighter tolerances reach
            (on the paper's scenario), every constraint holding to the tolerances below.
        stall_tolerance: a predicted reduction at most ``tol * (1 + |J(ref)|)`` ends the
            plan, ``infeasible`` if the reference is not feasible. 1e-10.
        merit_weight_factor: the defects' weight in the ratio test is
            ``min(w_vc, factor * max |lambda|)`` (None: always ``w_vc``). 2.0.
        defect_tolerance: largest nonlinear dynamics defect (state units) of a feasible
            point. 1e-6.
        constraint_tolerance: largest non-convex constraint violation of a feasible point
            (the problem's units). 1e-6.
        hold: control interpolation of the discretisation, ``"foh"`` or ``"zoh"``. "foh".
        substeps: RK4 steps per interval of the discretisation, 1 to
            :data:`MAX_SUBSTEPS` (1000). 10.
        solver_tolerance: feasibility and duality-gap tolerances of the convex solves
            (Clarabel's ``tol_feas``, ``tol_gap_abs``, ``tol_gap_rel``; ECOS's ``feastol``,
            ``abstol``, ``reltol``; other solvers keep their own). The solutions are
            projected onto the problem's bounds, and every acceptance and convergence test
            evaluates the nonlinear problem itself, so a looser tolerance costs accuracy only
            in the steps, never in what ``converged`` guarantees. 1e-4 (Clarabel's default is
            1e-8): about 10 interior-point iterations a solve instead of 14, with as many
            SCvx iterations, the same statuses and costs within 0.04 % of 1e-8's.
        solvers: convex solvers tried in order until one succeeds. ("CLARABEL", "ECOS").
        backend: ``"direct"`` (Clarabel from canonicalised data; other solvers through
            cvxpy) or ``"cvxpy"`` (``Problem.solve`` for every solver). "direct".
    """

    max_iterations: int = 60
    virtual_control_weight: float = 1e3
    trust_radius_init: float = 1.0
    trust_radius_min: float = 1e-6
    trust_radius_max: float = 1.0
    rho0: float = 0.0
    rho1: float = 0.25
    rho2: float = 0.9
    shrink_factor: float = 2.0
    growth_factor: float = 2.0
    step_tolerance: float = 1e-3
    predicted_reduction_tolerance: float = 1e-3
    stall_tolerance: float = 1e-10
    merit_weight_factor: float | None = 2.0
    defect_tolerance: float = 1e-6
    constraint_tolerance: float = 1e-6
    hold: Hold = "foh"
    substeps: int = 10
    solver_tolerance: float = 1e-4
    solvers: tuple[str, ...] = ("CLARABEL", "ECOS")
    backend: Backend = "direct"

    def validate(self) -> None:
        """Raise :class:`ValueError` naming the first inconsistent constant."""
        if (
            isinstance(self.max_iterations, bool)
            or int(self.max_iterations) != self.max_iterations
            or self.max_iterations < 1
        ):
            raise ValueError(
                f"max_iterations must be a positive integer, got {self.max_iterations!r}"
            )
        for name in (
            "virtual_control_weight",
            "trust_radius_init",
            "trust_radius_min",
            "trust_radius_max",
            "step_tolerance",
            "predicted_reduction_tolerance",
            "stall_tolerance",
            "defect_tolerance",
            "constraint_tolerance",
            "solver_tolerance",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not self.trust_radius_min <= self.trust_radius_init <= self.trust_radius_max:
            raise ValueError(
                "need trust_radius_min <= trust_radius_init <= trust_radius_max, got "
                f"{self.trust_radius_min!r}, {self.trust_radius_init!r}, {self.trust_radius_max!r}"
            )
        if not self.rho0 <= self.rho1 <= self.rho2 < 1.0:
            raise ValueError(
                f"need rho0 <= rho1 <= rho2 < 1, got {self.rho0!r}, {self.rho1!r}, {self.rho2!r}"
            )
        if not (self.shrink_factor > 1 and self.growth_factor > 1):
            raise ValueError(
                f"shrink_factor and growth_factor must exceed 1, got {self.shrink_factor!r}, "
                f"{self.growth_factor!r}"
            )
        factor = self.merit_weight_factor
        if factor is not None and not (np.isfinite(factor) and factor >= 1.0):
            raise ValueError(f"merit_weight_factor must be None or at least 1, got {factor!r}")
        substeps = self.substeps
        if (
            isinstance(substeps, bool)
            or not isinstance(substeps, (int, np.integer))
            or not 1 <= substeps <= MAX_SUBSTEPS
        ):
            raise ValueError(
                f"substeps must be an integer in [1, {MAX_SUBSTEPS}] (MAX_SUBSTEPS), got "
                f"{substeps!r}"
            )
        if self.hold not in ("foh", "zoh"):
            raise ValueError(f"hold must be 'foh' or 'zoh', got {self.hold!r}")
        if not self.solvers:
            raise ValueError("solvers must name at least one cvxpy solver")
        if self.backend not in ("direct", "cvxpy"):
            raise ValueError(f"backend must be 'direct' or 'cvxpy', got {self.backend!r}")

    def as_dict(self) -> dict[str, Any]:
        """The constants by name (JSON-able: tuples as lists; a subclass converts its other
        fields)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in values.items()}


@dataclass
class SubproblemSolution:
    """A solved convex subproblem: its trajectory, virtual control, objective ``L`` and the
    multipliers ``(N, n)`` of its dynamics constraints."""

    X: NDArray[np.float64]
    U: NDArray[np.float64]
    V: NDArray[np.float64]
    objective: float
    slack_norm: float
    solver: str
    multipliers: NDArray[np.float64] | None = None


@dataclass
class SCvxOutcome:
    """What :meth:`SCvxSolver.solve` returns (the planner wraps it in a ``PlanResult``)."""

    status: PlanStatus
    X: NDArray[np.float64]
    U: NDArray[np.float64]
    iterations: int
    history: list[IterationRecord]
    iteration_times_s: list[float]
    solve_time_s: float
    message: str = ""


class _Box:
    """The trust region of one variable merged with the problem's bounds on it.

    Entries whose bounds are equal are fixed by one equality (``fixed``, a parameter);
    every other entry lies in ``[max(ref - radius, lower), min(ref + radius, upper)]``
    (``lower``, ``upper``: parameters), two rows per entry, with ``ref`` the reference
    clipped into the bounds, so that the box is never empty. :attr:`values` holds the
    parameters' values.
    """

    def __init__(
        self,
        variable: cp.Variable,
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
        name: str,
    ) -> None:
        self.shape = variable.shape
        self.is_fixed = lower == upper
        flat_fixed = self.is_fixed.ravel(order="F")
        self._fixed = np.flatnonzero(flat_fixed)
        self._free = np.flatnonzero(~flat_fixed)
        entries = cp.vec(variable, order="F")
        self.constraints: list[cp.Constraint] = []
        parameters: dict[str, cp.Parameter] = {}
        if self._free.size:
            parameters["lower"] = cp.Parameter(self._free.size, name=f"{name}_lower")
            parameters["upper"] = cp.Parameter(self._free.size, name=f"{name}_upper")
            free = entries[self._free]
            self.constraints += [parameters["lower"] <= free, free <= parameters["upper"]]
        if self._fixed.size:
            parameters["fixed"] = cp.Parameter(self._fixed.size, name=f"{name}_fixed")
            self.constraints.append(entries[self._fixed] == parameters["fixed"])
        self.values = ParameterValues(parameters)
        self._reference = self._lower_bound = self._upper_bound = np.zeros(self._free.size)
        self._scale = np.ones(self._free.size)
        self._bounds = (np.full(self.shape, -np.inf), np.full(self.shape, np.inf))

    def set_bounds(self, lower: NDArray[np.float64], upper: NDArray[np.float64], name: str) -> None:
        """Set the problem's bounds (once per solve) and the fixed values.

        Raises:
            ValueError: if the bounds fix other entries than those the box was built for.
        """
        if not np.array_equal(lower == upper, self.is_fixed):
            raise ValueError(
                f"the problem's {name} fix other entries than those of the built subproblem "
                "(problems of equal structure_key must fix the same entries)"
            )
        self._bounds = (lower, upper)
        lower, upper = lower.ravel(order="F"), upper.ravel(order="F")
        if self._fixed.size:
            self.values["fixed"] = lower[self._fixed]
        self._lower_bound, self._upper_bound = lower[self._free], upper[self._free]

    def project(self, value: NDArray[np.float64]) -> NDArray[np.float64]:
        """``value`` (the variable's shape) clipped into the problem's bounds: a solver's
        solution violates them by up to its tolerance, the fixed entries included."""
        lower, upper = self._bounds
        return np.minimum(np.maximum(value, lower), upper)  # np.clip, without its overhead

    def set_reference(self, reference: NDArray[np.float64]) -> None:
        """Store the reference, clipped into the bounds."""
        entries = np.asarray(reference, dtype=float).ravel(order="F")[self._free]
        self._reference = np.minimum(np.maximum(entries, self._lower_bound), self._upper_bound)

    def set_scale(self, scale: NDArray[np.float64]) -> None:
        """Set the trust region's units, one per column (``state_scale``,
        ``control_scale``; once per solve)."""
        self._scale = np.broadcast_to(scale, self.shape).ravel(order="F")[self._free]

    def set_radius(self, eta: float) -> None:
        """Set the box for the trust radius ``eta`` (in :meth:`set_scale` units)."""
        if self._free.size:
            r = eta * self._scale
            self.values["lower"] = np.maximum(self._reference - r, self._lower_bound)
            self.values["upper"] = np.minimum(self._reference + r, self._upper_bound)


class _Subproblem:
    """The convex subproblem of one problem structure, built once (DPP)::

        min  cost + weight * ||V||_1 + penalty
        s.t. X[k+1] = A_k X[k] + B_k U[k] + C_k U[k+1] + z_k + V[k]   (C for FOH only),
             X, U = the problem's bounds on the entries where these are equal,
             max(X_ref - eta * state_scale, X_lower) <= X <= min(X_ref + eta * state_scale,
             X_upper) on the other entries, and alike for U (:class:`_Box`),
             the problem's constraints.

    The problem's bounds (:func:`~trav_env.baselines.scvx.problem.variable_bounds`) and the trust
    region make one box, two rows per entry, and the fixed entries (boundary conditions)
    have no trust rows: the same optimum as separate bound rows and a trust region on
    every entry, in fewer rows. Parameter values live in :class:`ParameterValues` (the
    dynamics', the boxes' and the problem's), from which the solvers read them.
    """

    def __init__(self, problem: SCPProblem, weight: float, hold: Hold) -> None:
        n, m, num = problem.model.state_dim, problem.model.control_dim, problem.num_intervals
        self.X = cp.Variable((num + 1, n), name="X")
        self.U = cp.Variable((num + 1, m), name="U")
        self.V = cp.Variable((num, n), name="V")
        linear = {
            "A": cp.Parameter((num, n * n), name="A"),
            "B": cp.Parameter((num, n * m), name="B"),
            "C": cp.Parameter((num, n * m), name="C"),
            "z": cp.Parameter((num, n), name="z"),
        }
        self.linear_values = ParameterValues(linear)
        self.hold = hold
        X, U = self.X, self.U
        A, B, C, z = linear["A"], linear["B"], linear["C"], linear["z"]
        dynamics = []
        for i in range(n):
            rhs = z[:, i] + self.V[:, i]
            for j in range(n):
                rhs = rhs + cp.multiply(A[:, i * n + j], X[:-1, j])
            for j in range(m):
                rhs = rhs + cp.multiply(B[:, i * m + j], U[:-1, j])
                if hold == "foh":
                    rhs = rhs + cp.multiply(C[:, i * m + j], U[1:, j])
            dynamics.append(X[1:, i] == rhs)
        X_lower, X_upper, U_lower, U_upper = variable_bounds(problem)
        self._X_box = _Box(X, X_lower, X_upper, "X")
        self._U_box = _Box(U, U_lower, U_upper, "U")
        self.terms: SubproblemTerms = problem.build(X, U)
        self.problem_values = ParameterValues(self.terms.parameters)
        self._stores = (
            self.linear_values,
            self._X_box.values,
            self._U_box.values,
            self.problem_values,
        )
        self.virtual_control_norm = cp.sum(cp.abs(self.V))
        objective = self.terms.cost + weight * self.virtual_control_norm + self.terms.penalty
        constraints = dynamics + self._X_box.constraints + self._U_box.constraints
        self.problem = cp.Problem(
            cp.Minimize(objective), constraints + list(self.terms.constraints)
        )
        if not self.problem.is_dpp():
            raise ValueError("the SCvx subproblem is not DPP: check the problem's build()")
        self._dynamics = dynamics
        self._multipliers: NDArray[np.float64] | None = None
        # the direct backend, built on its first solve (cvxpy compiles with parameter values)
        self._direct: ClarabelDirect | None = None
        self._direct_columns: list[tuple[cp.Variable, slice]] = []
        self._dynamics_rows: NDArray[np.intp] = np.zeros((0, n), dtype=np.intp)
        self._value_by_id: dict[int, NDArray[np.float64]] = {}

    def set_bounds(self, problem: SCPProblem) -> None:
        """Set ``problem``'s bounds, fixed entries and trust-region units (once per solve,
        before :meth:`set_reference`).

        Raises:
            ValueError: if the problem's bounds fix other entries than the built
                subproblem's.
        """
        X_lower, X_upper, U_lower, U_upper = variable_bounds(problem)
        self._X_box.set_bounds(X_lower, X_upper, "state_bounds")
        self._U_box.set_bounds(U_lower, U_upper, "control_bounds")
        self._X_box.set_scale(problem.state_scale)
        self._U_box.set_scale(problem.control_scale)

    def set_reference(
        self,
        problem: SCPProblem,
        X: NDArray[np.float64],
        U: NDArray[np.float64],
        lin: DiscreteLinearization,
    ) -> None:
        """Set the linearised dynamics and the problem's parameters for the reference
        ``(X, U)``; :meth:`set_radius` sets the trust region about it."""
        num = lin.A.shape[0]
        values = self.linear_values
        values["A"] = lin.A.reshape(num, -1)
        values["B"] = lin.B.reshape(num, -1)
        values["C"] = lin.C.reshape(num, -1)
        values["z"] = lin.z
        self._X_box.set_reference(X)
        self._U_box.set_reference(U)
        problem.assign(self.problem_values, X, U)

    def set_radius(self, eta: float) -> None:
        """Set the trust region of radius ``eta`` (in the problem's ``state_scale`` and
        ``control_scale`` units, set by :meth:`set_bounds`) about the reference."""
        self._X_box.set_radius(eta)
        self._U_box.set_radius(eta)

    # -- solving -------------------------------------------------------------------------

    def _value_of(self, parameter: cp.Parameter) -> NDArray[np.float64]:
        return self._value_by_id[parameter.id]

    def new_run(self) -> None:
        """Start a run: Clarabel's solver is made anew at its first solve (an updated solver
        keeps state of earlier problems, so a plan would depend on the plans before it)."""
        if self._direct is not None:
            self._direct.new_solver()

    def push_values(self) -> None:
        """Set cvxpy's parameter values from the stores (for cvxpy's compile or solve)."""
        for store in self._stores:
            store.push()

    def _solve_direct_clarabel(self, tolerance: float | None) -> tuple[bool, float]:
        """Clarabel on cvxpy's canonicalised data, updated in place
        (:class:`~trav_env.baselines.scvx.direct.ClarabelDirect`); the solution is written back
        into the variables (without cvxpy's validation: cvxpy's own solve does the same)."""
        self._value_by_id = {}
        for store in self._stores:
            self._value_by_id.update(store.by_id())
        if self._direct is None:
            self.push_values()  # cvxpy compiles the problem with its parameters' values
            direct = ClarabelDirect(self.problem, values=self._value_of)
            self._direct_columns = [(var, direct.columns(var)) for var in self.problem.variables()]
            rows = [direct.rows(con) for con in self._dynamics]
            self._dynamics_rows = np.column_stack([np.arange(r.start, r.stop) for r in rows])
            self._direct = direct
        solution = self._direct.solve(tolerance)
        if solution is None:
            return False, float("nan")
        x = solution.x
        for var, columns in self._direct_columns:
            var.save_value(x[columns].reshape(var.shape, order="F"))
        self._multipliers = solution.z[self._dynamics_rows]
        return True, solution.objective

    def _solve_cvxpy(self, solver: str, tolerance: float | None) -> tuple[bool, float]:
        names = _TOLERANCE_OPTIONS.get(solver.upper(), ()) if tolerance is not None else ()
        options = dict.fromkeys(names, tolerance)
        self.push_values()
        with warnings.catch_warnings():
            # an inaccurate solution is reported by the status, checked below
            warnings.simplefilter("ignore", UserWarning)
            self.problem.solve(solver=solver, warm_start=True, **options)
        if self.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return False, float("nan")
        self._multipliers = np.column_stack([con.dual_value for con in self._dynamics])
        return True, float(self.problem.value)

    def solve(
        self, solvers: tuple[str, ...], backend: Backend, tolerance: float | None = None
    ) -> SubproblemSolution | str:
        """Solve with each solver in turn, with feasibility and gap tolerances ``tolerance``
        (Clarabel and ECOS; None: the solvers' defaults); a message naming every failure if
        none succeeds. The solution is projected onto the problem's bounds
        (:meth:`_Box.project`)."""
        failures = []
        for name in solvers:
            try:
                if backend == "direct" and name.upper() == "CLARABEL":
                    ok, objective = self._solve_direct_clarabel(tolerance)
                else:
                    ok, objective = self._solve_cvxpy(name, tolerance)
            except Exception as err:  # any solver failure: try the next one, never raise
                failures.append(f"{name}: {err}")
                continue
            if not ok or self.X.value is None:
                failures.append(f"{name}: no solution")
                continue
            return SubproblemSolution(
                X=self._X_box.project(self.X.value),
                U=self._U_box.project(self.U.value),
                V=np.array(self.V.value),
                objective=objective,
                slack_norm=sum(float(np.abs(v.value).sum()) for v in self.terms.slacks),
                solver=name,
                multipliers=self._multipliers,
            )
        return "; ".join(failures)


@dataclass
class SCvxRun:
    """The state of one run of Algorithm 1 (:meth:`SCvxSolver.start`, :meth:`SCvxSolver.step`).

    Attributes:
        problem: the problem being solved.
        settings: the constants of this run.
        X, U: the reference (the last accepted iterate), ``(N+1, n)`` and ``(N+1, m)``.
        lin: the linearisation about the reference.
        cost: ``J`` at the reference (with the merit weight of its acceptance).
        defect_norm: L1 norm of the reference's nonlinear defects.
        feasible: whether the reference is feasible to the tolerances.
        radius: the trust radius of the next subproblem (scaled units).
        iteration: iterations taken.
        relinearize: whether the next subproblem is linearised about a new reference.
        status: how the run ended (``None`` while it goes on).
        message: why it ended, when that is not obvious from the status.
        history, iteration_times_s: per-iteration records and wall times.
        started: ``time.perf_counter()`` at the start.
        deadline: ``time.perf_counter()`` value past which no iteration starts (``None``:
            none).
    """

    problem: SCPProblem
    settings: SCvxSettings
    subproblem: _Subproblem
    discretizer: Discretizer
    X: NDArray[np.float64]
    U: NDArray[np.float64]
    lin: DiscreteLinearization
    cost: float
    defect_norm: float
    feasible: bool
    radius: float
    started: float
    deadline: float | None = None
    iteration: int = 0
    relinearize: bool = True
    status: PlanStatus | None = None
    message: str = ""
    history: list[IterationRecord] = field(default_factory=list)
    iteration_times_s: list[float] = field(default_factory=list)

    @property
    def done(self) -> bool:
        """Whether the run has ended."""
        return self.status is not None

    def outcome(self) -> SCvxOutcome:
        """What :meth:`SCvxSolver.solve` returns for this run."""
        status = self.status if self.status is not None else PlanStatus.MAX_ITERATIONS
        message = self.message
        if status is PlanStatus.INFEASIBLE and not message:
            message = "stationary at a point violating the dynamics or the constraints"
        return SCvxOutcome(
            status=status,
            X=self.X,
            U=self.U,
            iterations=self.iteration,
            history=self.history,
            iteration_times_s=self.iteration_times_s,
            solve_time_s=time.perf_counter() - self.started,
            message=message,
        )


def merit_weight(settings: SCvxSettings, solution: SubproblemSolution) -> float:
    """The defects' weight in the ratio test: ``min(w_vc, merit_weight_factor * max
    |lambda|)`` with ``lambda`` the subproblem's dynamics multipliers (``w_vc`` without
    them, or with ``merit_weight_factor=None``)."""
    weight = settings.virtual_control_weight
    if settings.merit_weight_factor is None or solution.multipliers is None:
        return weight
    return min(weight, settings.merit_weight_factor * float(np.abs(solution.multipliers).max()))


class SCvxSolver:
    """Runs Algorithm 1 on any :class:`~trav_env.baselines.scvx.problem.SCPProblem`.

    The convex subproblem of each problem structure is built on first use and cached
    here: keep one solver to reuse it across plans of the same size. :meth:`solve` runs
    a whole plan; :meth:`start` and :meth:`step` run it one iteration at a time.
    """

    def __init__(self, settings: SCvxSettings | None = None) -> None:
        self.settings = settings if settings is not None else SCvxSettings()
        self.settings.validate()
        self._cache: dict[tuple[Any, ...], _Subproblem] = {}

    def subproblem(self, problem: SCPProblem, settings: SCvxSettings | None = None) -> _Subproblem:
        """The cached convex subproblem for ``problem``'s structure and ``settings``' hold and
        virtual-control weight (default the solver's settings; built on first use)."""
        s = self.settings if settings is None else settings
        key = (problem.structure_key, s.hold, s.virtual_control_weight)
        if key not in self._cache:
            self._cache[key] = _Subproblem(problem, s.virtual_control_weight, s.hold)
        return self._cache[key]

    @staticmethod
    def _penalized_cost(
        problem: SCPProblem,
        settings: SCvxSettings,
        lin: DiscreteLinearization,
        X: NDArray[np.float64],
        U: NDArray[np.float64],
        weight: float,
    ) -> tuple[float, float, float]:
        """``J(X, U)`` with defect weight ``weight``, the L1 norm of the defects, and the
        infeasibility relative to the tolerances: the larger of the largest defect over
        ``defect_tolerance`` and the largest violation over ``constraint_tolerance`` (at
        most 1 when feasible). ``lin`` is the linearisation about ``(X, U)`` (its flow gives
        the defects; an accepted point is linearised about next)."""
        defects = np.abs(lin.defects(X))
        defect_norm = float(defects.sum())
        penalty, largest = problem.violations(X, U)
        J = problem.cost(X, U) + weight * defect_norm + penalty
        excess = max(
            float(defects.max()) / settings.defect_tolerance,
            largest / settings.constraint_tolerance,
        )
        return J, defect_norm, excess

    def start(
        self,
        problem: SCPProblem,
        X_init: NDArray[np.float64],
        U_init: NDArray[np.float64],
        trust_radius: float | None = None,
        settings: SCvxSettings | None = None,
        deadline: float | None = None,
        fresh_solver: bool = True,
    ) -> SCvxRun:
        """A run of Algorithm 1 from ``(X_init, U_init)``, before its first iteration
        (arguments as :meth:`solve`)."""
        if settings is not None:
            settings.validate()
        s = self.settings if settings is None else settings
        started = time.perf_counter()
        sub = self.subproblem(problem, s)
        if fresh_solver:
            sub.new_run()
        sub.set_bounds(problem)
        disc = Discretizer(
            problem.model, problem.final_time / problem.num_intervals, s.hold, s.substeps
        )
        X = np.array(X_init, dtype=float)
        U = np.array(U_init, dtype=float)
        lin = disc.linearize(X, U)
        J, defect_norm, excess = self._penalized_cost(
            problem, s, lin, X, U, s.virtual_control_weight
        )
        eta = s.trust_radius_init if trust_radius is None else float(trust_radius)
        return SCvxRun(
            problem=problem,
            settings=s,
            subproblem=sub,
            discretizer=disc,
            X=X,
            U=U,
            lin=lin,
            cost=J,
            defect_norm=defect_norm,
            feasible=excess <= 1.0,
            radius=min(max(eta, s.trust_radius_min), s.trust_radius_max),
            started=started,
            deadline=deadline,
        )

    def step(self, run: SCvxRun) -> None:
        """One iteration of Algorithm 1 on ``run`` (see the module doc): solve the
        subproblem about the reference, test the step, move the reference and the trust
        radius, and set ``run.status`` when the run ends."""
        s, sub, problem = run.settings, run.subproblem, run.problem
        if run.iteration >= s.max_iterations:
            run.status = PlanStatus.MAX_ITERATIONS
            return
        if run.deadline is not None and time.perf_counter() >= run.deadline:
            run.status, run.message = PlanStatus.TIME_LIMIT, "time budget spent"
            return
        run.iteration += 1
        t0 = time.perf_counter()
        if run.relinearize:
            sub.set_reference(problem, run.X, run.U, run.lin)
        sub.set_radius(run.radius)
        solution = sub.solve(s.solvers, s.backend, s.solver_tolerance)
        if isinstance(solution, str):
            run.iteration_times_s.append(time.perf_counter() - t0)
            run.status, run.message = PlanStatus.SOLVER_ERROR, solution
            return
        # the ratio test in the merit weight (module doc): J and the model's L re-weighted
        w = s.virtual_control_weight
        merit = merit_weight(s, solution)
        lin_new = run.discretizer.linearize(solution.X, solution.U)
        J_new, defect_new, excess = self._penalized_cost(
            problem, s, lin_new, solution.X, solution.U, merit
        )
        feasible_new = excess <= 1.0
        J_merit_ref = run.cost - (w - merit) * run.defect_norm
        model = solution.objective - (w - merit) * float(np.abs(solution.V).sum())
        predicted = J_merit_ref - model
        actual = J_merit_ref - J_new
        J_new += (w - merit) * defect_new
        scale = 1.0 + abs(run.cost)
        small = predicted <= s.predicted_reduction_tolerance * scale
        stalled = predicted <= s.stall_tolerance * scale
        rho = actual / predicted if predicted > 0 else float("nan")
        # from a feasible reference, a step predicted to gain that little is only worth
        # taking if it lands on a feasible point: else the reference is the answer
        accepted = (
            (not stalled) and rho >= s.rho0 and not (small and run.feasible and not feasible_new)
        )
        step = max(
            float(np.max(np.abs(solution.X - run.X) / problem.state_scale)),
            float(np.max(np.abs(solution.U - run.U) / problem.control_scale)),
        )
        radius = run.radius
        if accepted:
            run.X, run.U, run.lin = solution.X, solution.U, lin_new
            run.cost, run.defect_norm, run.feasible = J_new, defect_new, feasible_new
            run.relinearize = True
            if rho < s.rho1:
                run.radius = max(min(run.radius, step) / s.shrink_factor, s.trust_radius_min)
            elif rho >= s.rho2:
                run.radius = min(run.radius * s.growth_factor, s.trust_radius_max)
            if run.feasible and (small or step <= s.step_tolerance):
                run.status = PlanStatus.CONVERGED
            elif small:
                # near-stationary but not yet feasible: the defects and violations are
                # second order in the step, so cap the radius at the step that brings
                # them to a quarter of their tolerances
                run.radius = max(min(run.radius, 0.5 * step / np.sqrt(excess)), s.trust_radius_min)
        elif stalled or (small and run.feasible):
            # the model cannot improve on the reference: a stationary point
            run.status = PlanStatus.CONVERGED if run.feasible else PlanStatus.INFEASIBLE
        else:
            run.relinearize = False
            if run.radius <= s.trust_radius_min:
                run.status = PlanStatus.CONVERGED if run.feasible else PlanStatus.INFEASIBLE
                run.message = "trust region collapsed"
            run.radius = max(min(run.radius, step) / s.shrink_factor, s.trust_radius_min)
        run.iteration_times_s.append(time.perf_counter() - t0)
        run.history.append(
            IterationRecord(
                iteration=run.iteration,
                cost=run.cost,
                predicted_reduction=predicted,
                actual_reduction=actual,
                ratio=rho,
                trust_radius=radius,
                virtual_control_norm=float(np.abs(solution.V).sum()),
                slack_norm=solution.slack_norm,
                accepted=accepted,
                solve_time_s=run.iteration_times_s[-1],
                solver=solution.solver,
            )
        )
        if run.status is None and run.iteration >= s.max_iterations:
            run.status = PlanStatus.MAX_ITERATIONS

    def solve(
        self,
        problem: SCPProblem,
        X_init: NDArray[np.float64],
        U_init: NDArray[np.float64],
        trust_radius: float | None = None,
        settings: SCvxSettings | None = None,
        deadline: float | None = None,
        fresh_solver: bool = True,
    ) -> SCvxOutcome:
        """Algorithm 1 from ``(X_init, U_init)`` (shapes ``(N+1, n)``, ``(N+1, m)``), with the
        initial radius ``trust_radius`` (default ``trust_radius_init``), clipped to
        ``[trust_radius_min, trust_radius_max]``. ``settings`` replaces the solver's for this
        solve (e.g. looser stopping tolerances for a first phase); the built subproblems
        are shared when its ``hold`` and ``virtual_control_weight`` are the solver's. No
        iteration starts after ``deadline`` (a ``time.perf_counter()`` value): the run then
        ends with status ``time_limit`` and its reference so far. ``fresh_solver=False``
        keeps the convex solver of the previous run (for a run that continues another of
        the same plan, as a continuation's second phase: the plan still depends on its own
        inputs only); True starts it anew."""
        run = self.start(problem, X_init, U_init, trust_radius, settings, deadline, fresh_solver)
        while not run.done:
            self.step(run)
        return run.outcome()
