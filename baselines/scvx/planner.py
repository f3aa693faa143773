"""SCvx planner for the Dubins car on a traversability map: :class:`SCvxPlanner`."""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trav_env.baselines.astar import GridSearch
from trav_env.baselines.scvx.algorithm import SCvxOutcome, SCvxSettings, SCvxSolver
from trav_env.baselines.scvx.traversability import (
    TraversabilityProblem,
    path_initial,
    straight_line_initial,
)
from trav_env.maps import TraversabilityMap
from trav_env.plans import PlanResult, PlanStatus
from trav_env.robot import RobotLimits
from trav_env.spline import BSplineSurface

__all__ = [
    "REVISION",
    "Init",
    "InitialTrajectories",
    "SCvxConfig",
    "SCvxPlanner",
    "initial_trajectory",
]

Init = Literal["astar", "straight"]

#: Changes whenever the same settings give other plans (plan caches key on it). 2: the
#: continuation's two phases share one Clarabel solver (plans move by under 1 mm).
REVISION = 2


@dataclass
class SCvxConfig(SCvxSettings):
    """All constants of the SCvx planner (the algorithm's of :class:`SCvxSettings` and these).

    What ``converged`` guarantees, with the defaults: at every node the nonlinear dynamics
    defect (exact FOH flow) is at most ``defect_tolerance`` = 1e-6 and (13), (14) hold with
    the plan's own map values to ``constraint_tolerance`` = 1e-6 (the convex constraints
    -- bounds, turn rate, boundary conditions -- hold exactly: each subproblem solution
    is projected onto them), and the
    plan is a fixed point of the iteration to ``predicted_reduction_tolerance`` = 1e-3: the
    convex model about it predicts less than 0.1 % improvement of the cost (re-planning
    from it returns it in one iteration). It is a local optimum. The map's grid-scale
    bumps make many: straight from the default A* initial trajectory, the paper's
    tf = 8 s ends at 192.72, 4 % above the 184.79 IPOPT finds from the same trajectory.
    Hence the default continuation (``continuation_smoothing``): a first phase on the
    map smoothed over 0.3 m ends in the broad basin, and the second, on the map itself,
    at 184.82 (13 iterations in all).

    Attributes:
        final_time: default ``tf`` in seconds (paper: 8 to 11). 8.0.
        num_intervals: default ``N`` (paper: 40). 40.
        epsilon: margin of (13)-(14) (paper: 0.05). 0.05.
        slack_weight: L1 weight of the slacks of (13)-(14). 1e3.
        init: initial trajectory, ``"astar"`` (grid A* path, cells above ``tau1 - epsilon``
            forbidden) or ``"straight"`` (the paper's straight line). "astar".
        astar_length_weight: A*'s cost per metre on top of ``T`` per metre. 1.0.
        continuation_smoothing: standard deviation, metres, of the Gaussian that smooths the
            map (:meth:`BSplineSurface.smoothed`) for a first SCvx phase; its plan starts the
            second phase, on the map itself. 0 disables the continuation. A plan warm-started
            with ``initial`` has none. 0.3 (1.5 cells of the paper's h = 0.2 m): the map's
            grid-scale bumps make local optima, through the speed limit (14) above all
            (smoothing the cost term alone does not remove them), that trap SCvx near its
            initial trajectory; on the paper's scenario at tf = 8 s the plan costs 184.82
            with the continuation and 192.72 without (IPOPT from the same start: 184.79).
        continuation_tolerance: ``predicted_reduction_tolerance`` (and ``step_tolerance``, if
            larger) of the first phase, whose plan is only a starting point. 3e-2.
        continuation_feasibility: ``defect_tolerance`` and ``constraint_tolerance`` of the
            first phase (if larger than the config's): its plan need not be feasible, the
            second phase makes it so on the map itself. 1e-1: fewer first-phase iterations
            than at 1e-3 (3.7 against 5.4 on average), with the same final statuses and
            costs within 0.3 %.
        continuation_solver_tolerance: ``solver_tolerance`` of the first phase (if larger
            than the config's): its convex solves need not be accurate. 1e-3 (about 10
            interior-point iterations a solve; final plans within 0.02 % in cost of those
            of the config's tolerance).
        continuation_max_iterations: iterations of the first phase (at most
            ``max_iterations``); one that has not converged by then hands the initial
            trajectory to the second phase. 25 (the first phase usually converges in at
            most 11).
        warm_start_trust_radius: initial trust radius (scaled units, like
            ``trust_radius_init``) of a plan warm-started with ``initial``: a previous plan
            is already close to a solution, and a small first step keeps the re-plan near
            it (a radius of 1 lets the first subproblem move every node by a metre). 0.2.
        position_margin: distance, metres, that the plan's nodes keep from the map's border:
            the box bounds of (10) shrunk by it on each side (no closer than the start and
            goal themselves). A tracking controller follows a plan with some error, and an
            env ends its episode when the car leaves the map. 0.0.
        limits: the robot (speed and turn limits, ``K``, ``tau0``, ``tau1``).
    """

    final_time: float = 8.0
    num_intervals: int = 40
    epsilon: float = 0.05
    slack_weight: float = 1e3
    init: Init = "astar"
    astar_length_weight: float = 1.0
    continuation_smoothing: float = 0.3
    continuation_tolerance: float = 3e-2
    continuation_feasibility: float = 1e-1
    continuation_solver_tolerance: float = 1e-3
    continuation_max_iterations: int = 25
    warm_start_trust_radius: float = 0.2
    position_margin: float = 0.0
    limits: RobotLimits = field(default_factory=RobotLimits)

    def validate(self) -> None:
        super().validate()
        radius = self.warm_start_trust_radius
        if not (np.isfinite(radius) and self.trust_radius_min <= radius <= self.trust_radius_max):
            raise ValueError(
                "warm_start_trust_radius must lie in [trust_radius_min, trust_radius_max], "
                f"got {radius!r}"
            )
        if not (np.isfinite(self.continuation_smoothing) and self.continuation_smoothing >= 0):
            raise ValueError(
                "continuation_smoothing must be a non-negative number of metres, got "
                f"{self.continuation_smoothing!r}"
            )
        for name in (
            "continuation_tolerance",
            "continuation_feasibility",
            "continuation_solver_tolerance",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        limit = self.continuation_max_iterations
        if isinstance(limit, bool) or not isinstance(limit, (int, np.integer)) or limit < 1:
            raise ValueError(
                f"continuation_max_iterations must be a positive integer, got {limit!r}"
            )
        if not (np.isfinite(self.position_margin) and self.position_margin >= 0):
            raise ValueError(
                "position_margin must be a non-negative number of metres, got "
                f"{self.position_margin!r}"
            )
        if self.init not in ("astar", "straight"):
            raise ValueError(f"init must be 'astar' or 'straight', got {self.init!r}")

    def as_dict(self) -> dict[str, Any]:
        values = super().as_dict()
        values["limits"] = self.limits.as_dict()
        return values


class SCvxPlanner:
    """Plans with SCvx on a :class:`~trav_env.spline.BSplineSurface`.

    Args:
        config: the constants (default :class:`SCvxConfig`).
        **overrides: fields of :class:`SCvxConfig` replacing the config's.

    One planner keeps its convex subproblems: plans of the same ``N`` reuse the one built
    first (only parameter values change). It also keeps the A* graph of the last map it
    searched (:class:`~trav_env.baselines.astar.GridSearch`; map values are read-only).
    """

    def __init__(self, config: SCvxConfig | None = None, **overrides: Any) -> None:
        base = config if config is not None else SCvxConfig()
        if "solvers" in overrides and isinstance(overrides["solvers"], str):
            overrides["solvers"] = (overrides["solvers"],)
        self.config = dataclasses.replace(base, **overrides)
        self.config.validate()
        self._solver = SCvxSolver(self.config)
        self.initial_trajectories = InitialTrajectories(
            self.config.init, self.config.astar_length_weight
        )

    def problem(
        self,
        spline: BSplineSurface,
        start: ArrayLike,
        goal: ArrayLike,
        final_time: float | None = None,
        num_intervals: int | None = None,
        initial_control: ArrayLike | None = None,
    ) -> TraversabilityProblem:
        """The validated problem (raises :class:`ValueError` on bad input)."""
        c = self.config
        bounds = None
        if c.position_margin > 0:
            bounds = _inner_bounds(spline.bounds, c.position_margin, start, goal)
        return TraversabilityProblem(
            spline,
            start,
            goal,
            c.final_time if final_time is None else final_time,
            c.num_intervals if num_intervals is None else num_intervals,
            limits=c.limits,
            epsilon=c.epsilon,
            slack_weight=c.slack_weight,
            initial_control=initial_control,
            bounds=bounds,
        )

    def prepare(
        self,
        spline: BSplineSurface,
        start: ArrayLike,
        goal: ArrayLike,
        final_time: float | None = None,
        num_intervals: int | None = None,
        initial: tuple[ArrayLike, ArrayLike] | None = None,
        traversability_map: TraversabilityMap | None = None,
        initial_control: ArrayLike | None = None,
    ) -> tuple[TraversabilityProblem, NDArray[np.float64], NDArray[np.float64], str]:
        """The validated problem and its initial trajectory, as :meth:`plan` starts a solve
        (arguments as :meth:`plan`; see :func:`initial_trajectory`).

        Returns:
            ``(problem, X0 (N+1, 3), U0 (N+1, 2), init_name)``.

        Raises:
            ValueError: on bad input.
        """
        problem = self.problem(spline, start, goal, final_time, num_intervals, initial_control)
        X0, U0, init_name = initial_trajectory(
            problem, self.initial_trajectories, initial, traversability_map
        )
        return problem, X0, U0, init_name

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
        initial_control: ArrayLike | None = None,
        time_limit_s: float | None = None,
    ) -> PlanResult:
        """Plan from ``start`` to ``goal`` (``(x, y, theta)``, metres and radians).

        Args:
            spline: the map ``T~``.
            final_time: ``tf`` in seconds (default the config's).
            num_intervals: ``N`` (default the config's).
            initial: warm start ``(X (N+1, 3), U (N+1, 2))``, e.g. a previous plan; its
                end headings set the goal's turn (``goal + 2 pi k``).
            traversability_map: the grid searched by ``init="astar"`` (default: the spline
                sampled at its nodes).
            initial_control: ``(u1, u2)`` imposed at node 0, m/s and rad/s (default
                ``(0, 0)``, the paper's ``u_0 = 0``): the control a moving car is applying
                when it re-plans, so that the plan continues its motion. Must satisfy
                ``0 <= u1 <= max_speed``, ``|u2| <= omega_max``.
            time_limit_s: wall time in seconds after which no SCvx iteration starts
                (``None``: none); a plan that runs out ends with status ``time_limit`` and
                its best iterate (an iteration is a few milliseconds).

        Raises:
            ValueError: on bad input, before any solve. A subproblem the solvers cannot
                solve ends in a status, not an exception.
        """
        t0 = time.perf_counter()
        if time_limit_s is not None and not (math.isfinite(time_limit_s) and time_limit_s > 0):
            raise ValueError(
                f"time_limit_s must be a positive number of seconds, got {time_limit_s!r}"
            )
        deadline = None if time_limit_s is None else t0 + float(time_limit_s)
        problem, X0, U0, init_name = self.prepare(
            spline,
            start,
            goal,
            final_time,
            num_intervals,
            initial,
            traversability_map,
            initial_control,
        )
        num = problem.num_intervals
        c = self.config
        radius = c.warm_start_trust_radius if initial is not None else c.trust_radius_init
        continuation: dict[str, Any] | None = None
        if initial is None and self.config.continuation_smoothing > 0:
            outcome, continuation = self._solve_with_continuation(problem, X0, U0, radius, deadline)
        else:
            outcome = self._solver.solve(problem, X0, U0, trust_radius=radius, deadline=deadline)
        margins = problem.plan_margins(outcome.X, outcome.U, c.defect_tolerance, c.hold, c.substeps)
        settings = {
            **self.config.as_dict(),
            **problem.settings(),
            "init": init_name,
            "message": outcome.message,
            "continuation": continuation,
            "map_bounds": list(spline.bounds),
        }
        return PlanResult(
            status=outcome.status,
            planner="scvx",
            t=np.linspace(0.0, problem.final_time, num + 1),
            X=outcome.X,
            U=outcome.U,
            cost=problem.cost(outcome.X, outcome.U),
            iterations=outcome.iterations,
            solve_time_s=time.perf_counter() - t0,
            iteration_times_s=outcome.iteration_times_s,
            history=outcome.history,
            margins=margins,
            initial_X=X0,
            initial_U=U0,
            settings=settings,
        )

    def _solve_with_continuation(
        self,
        problem: TraversabilityProblem,
        X0: NDArray[np.float64],
        U0: NDArray[np.float64],
        radius: float,
        deadline: float | None,
    ) -> tuple[SCvxOutcome, dict[str, Any]]:
        """SCvx on the smoothed map from ``(X0, U0)``, then on the map itself from that plan
        (or from ``(X0, U0)`` again if the first phase did not converge; from its last
        iterate if it ran out of time). The outcome holds both phases: their iterations,
        times and history, numbered on."""
        c = self.config
        smooth_problem = copy.copy(problem)
        smooth_problem.spline = problem.spline.smoothed(c.continuation_smoothing)
        first = self._solver.solve(
            smooth_problem,
            X0,
            U0,
            trust_radius=radius,
            settings=dataclasses.replace(
                c,
                max_iterations=min(c.max_iterations, c.continuation_max_iterations),
                step_tolerance=max(c.step_tolerance, c.continuation_tolerance),
                predicted_reduction_tolerance=c.continuation_tolerance,
                defect_tolerance=max(c.defect_tolerance, c.continuation_feasibility),
                constraint_tolerance=max(c.constraint_tolerance, c.continuation_feasibility),
                solver_tolerance=max(c.solver_tolerance, c.continuation_solver_tolerance),
            ),
            deadline=deadline,
        )
        if first.status in (PlanStatus.CONVERGED, PlanStatus.TIME_LIMIT):
            # the same plan goes on: Clarabel's solver continues (one set-up per plan)
            second = self._solver.solve(
                problem,
                first.X,
                first.U,
                trust_radius=c.warm_start_trust_radius,
                deadline=deadline,
                fresh_solver=False,
            )
        else:
            second = self._solver.solve(
                problem, X0, U0, trust_radius=radius, deadline=deadline, fresh_solver=False
            )
        history = first.history + [
            dataclasses.replace(record, iteration=record.iteration + first.iterations)
            for record in second.history
        ]
        outcome = dataclasses.replace(
            second,
            iterations=first.iterations + second.iterations,
            history=history,
            iteration_times_s=first.iteration_times_s + second.iteration_times_s,
            solve_time_s=first.solve_time_s + second.solve_time_s,
        )
        report = {
            "smoothing_m": c.continuation_smoothing,
            "status": first.status.value,
            "iterations": first.iterations,
            "used": first.status in (PlanStatus.CONVERGED, PlanStatus.TIME_LIMIT),
        }
        return outcome, report


def _spline_map(spline: BSplineSurface) -> TraversabilityMap:
    gx, gy = np.meshgrid(spline.x, spline.y, indexing="ij")
    return TraversabilityMap(np.clip(spline.value(gx, gy), 0.0, 1.0), spline.x, spline.y)


class InitialTrajectories:
    """The initial trajectories of problem (10): the grid A* path or the straight line.

    Keeps the A* graph of the last map searched (:class:`~trav_env.baselines.astar.GridSearch`; map
    values are read-only), so that plans on one map search it once. Shared by
    :class:`SCvxPlanner` and the IPOPT baseline.

    Args:
        init: the default, ``"astar"`` (grid A* path, cells above ``tau1 - epsilon``
            forbidden) or ``"straight"`` (the paper's straight line).
        astar_length_weight: A*'s cost per metre on top of ``T`` per metre.
    """

    def __init__(self, init: Init = "astar", astar_length_weight: float = 1.0) -> None:
        if init not in ("astar", "straight"):
            raise ValueError(f"init must be 'astar' or 'straight', got {init!r}")
        self.init: Init = init
        self.astar_length_weight = float(astar_length_weight)
        self._grid_search: GridSearch | None = None

    def __call__(
        self,
        problem: TraversabilityProblem,
        traversability_map: TraversabilityMap | None = None,
        init: Init | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The trajectory ``(X (N+1, 3), U (N+1, 2))`` of ``init`` (default :attr:`init`).

        For ``"astar"`` without a map, the spline sampled at its nodes is searched; when
        the grid has no path, the straight line is used. The controls are the problem's at
        both ends (``initial_control`` at node 0, zero at node N).
        """
        init = self.init if init is None else init
        args = (
            problem.start,
            problem.goal,
            problem.final_time,
            problem.num_intervals,
            problem.limits,
        )
        if init == "straight":
            X, U = straight_line_initial(*args)
        elif init == "astar":
            grid = (
                traversability_map
                if traversability_map is not None
                else _spline_map(problem.spline)
            )
            search = self._grid_search
            if (
                search is None
                or search.map is not grid
                or search.forbidden_above != problem.nta_bound
                or search.length_weight != self.astar_length_weight
            ):
                search = GridSearch(grid, problem.nta_bound, length_weight=self.astar_length_weight)
                self._grid_search = search
            try:
                path = search.path(problem.start[:2], problem.goal[:2])
            except ValueError:
                # no grid path (e.g. the start's nearest node is in the NTA margin): SCvx
                # may still find one from the straight line
                X, U = straight_line_initial(*args)
            else:
                X, U = path_initial(path, *args)
        else:
            raise ValueError(f"init must be 'astar' or 'straight', got {init!r}")
        U[0] = problem.initial_control
        return X, U


def initial_trajectory(
    problem: TraversabilityProblem,
    trajectories: InitialTrajectories,
    initial: tuple[ArrayLike, ArrayLike] | None = None,
    traversability_map: TraversabilityMap | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], str]:
    """The initial trajectory of a solve of ``problem``, as every planner of (10) starts.

    The warm start ``initial`` (``(X, U)``, e.g. a previous plan) or ``trajectories``'
    default; its final state becomes the problem's goal (the goal's turn, ``goal + 2 pi
    k``), and it is clipped into the problem's bounds.

    Returns:
        ``(X0 (N+1, 3), U0 (N+1, 2), init_name)``, ``init_name`` being ``"warm"`` or the
        initialisation used.

    Raises:
        ValueError: for a malformed ``initial``.
    """
    if initial is not None:
        X0, U0 = problem.warm_start(initial)
        init_name = "warm"
    else:
        X0, U0 = trajectories(problem, traversability_map)
        init_name = trajectories.init
    problem.goal = X0[-1].copy()
    X0, U0 = problem.clip_to_bounds(X0, U0)
    return X0, U0, init_name


def _inner_bounds(
    bounds: tuple[float, float, float, float], margin: float, *points: ArrayLike
) -> tuple[float, float, float, float]:
    """``bounds`` ``(x_min, x_max, y_min, y_max)`` shrunk by ``margin`` metres on each side,
    but never past the given points (a start or goal nearer the border keeps its side at
    the point); points outside ``bounds`` are left for the problem to refuse."""
    x_min, x_max, y_min, y_max = (float(b) for b in bounds)
    xs, ys = [], []
    for point in points:
        p = np.asarray(point, dtype=float).ravel()
        if p.size >= 2 and np.all(np.isfinite(p[:2])):
            xs.append(float(p[0]))
            ys.append(float(p[1]))
    low_x = min([x_min + margin, *xs]) if xs else x_min + margin
    high_x = max([x_max - margin, *xs]) if xs else x_max - margin
    low_y = min([y_min + margin, *ys]) if ys else y_min + margin
    high_y = max([y_max - margin, *ys]) if ys else y_max - margin
    return (max(low_x, x_min), min(high_x, x_max), max(low_y, y_min), min(high_y, y_max))
