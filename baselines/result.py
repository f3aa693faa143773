"""What every planner returns: :class:`PlanResult`, and its check on the true terrain."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from trav_env.maps import Terrain
    from trav_env.robot import RobotLimits

__all__ = ["IterationRecord", "PlanResult", "PlanStatus", "VerificationReport"]


class PlanStatus(str, Enum):
    """How a plan ended."""

    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    INFEASIBLE = "infeasible"
    SOLVER_ERROR = "solver_error"


@dataclass(frozen=True)
class IterationRecord:
    """One outer iteration of an iterative planner (SCvx); NaN where not applicable."""

    iteration: int
    cost: float
    predicted_reduction: float
    actual_reduction: float
    ratio: float
    trust_radius: float
    virtual_control_norm: float
    slack_norm: float
    accepted: bool
    solve_time_s: float
    solver: str


@dataclass(frozen=True)
class VerificationReport:
    """The plan's controls integrated densely on the true terrain (see :meth:`PlanResult.verify`).

    Attributes:
        max_traversability: largest true ``T`` along the continuous path.
        max_traversability_nodes: largest true ``T`` at the integrated node states.
        max_speed_excess: largest ``u1(t) - speed_limit(T(x(t)))`` along the path, m/s
            (negative when the limit holds everywhere).
        enters_nta: whether ``T > tau1`` anywhere along the path.
        max_state_error: largest distance, metres, between the integrated path at the node
            times and the plan's nodes ``X[:, :2]``.
        final_position_error: distance, metres, from the integrated end point to ``X[-1, :2]``.
        samples: number of points checked along the path.
    """

    max_traversability: float
    max_traversability_nodes: float
    max_speed_excess: float
    enters_nta: bool
    max_state_error: float
    final_position_error: float
    samples: int

    def as_dict(self) -> dict[str, float | bool | int]:
        return asdict(self)


@dataclass
class PlanResult:
    """A trajectory plan.

    Attributes:
        status: how the planner ended.
        planner: ``"scvx"``, ``"ipopt"``, ...
        t: node times in seconds, shape ``(N + 1,)``.
        X: states ``(x, y, theta)`` at the nodes, shape ``(N + 1, 3)``.
        U: controls ``(u1, u2)`` at the nodes, shape ``(N + 1, 2)``.
        cost: the paper's objective ``sum_{k<N} u1_k^2 + u2_k^2 + T(x_k, y_k)`` on the spline.
        iterations: outer iterations taken (1 for a direct solver).
        solve_time_s: total wall time of the plan, seconds.
        iteration_times_s: wall time of each iteration, seconds.
        history: per-iteration records.
        margins: per-node margin of every constraint, ``name -> (N + 1,)`` array,
            non-negative where the constraint holds.
        initial_X, initial_U: the initial guess, same shapes as ``X`` and ``U``.
        settings: the planner's settings and the problem's parameters (JSON-able).
    """

    status: PlanStatus
    planner: str
    t: NDArray[np.float64]
    X: NDArray[np.float64]
    U: NDArray[np.float64]
    cost: float
    iterations: int
    solve_time_s: float
    iteration_times_s: list[float] = field(default_factory=list)
    history: list[IterationRecord] = field(default_factory=list)
    margins: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    initial_X: NDArray[np.float64] | None = None
    initial_U: NDArray[np.float64] | None = None
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def converged(self) -> bool:
        return self.status is PlanStatus.CONVERGED

    @property
    def num_intervals(self) -> int:
        """``N``."""
        return self.t.size - 1

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable summary with the full trajectory."""
        return {
            "planner": self.planner,
            "status": self.status.value,
            "iterations": self.iterations,
            "solve_time_s": self.solve_time_s,
            "cost": self.cost,
            "t": self.t.tolist(),
            "X": self.X.tolist(),
            "U": self.U.tolist(),
            "min_margins": {k: float(np.min(v)) for k, v in self.margins.items()},
            "settings": self.settings,
        }

    def verify(
        self, terrain: Terrain, limits: RobotLimits, substeps: int = 20
    ) -> VerificationReport:
        """Integrate the plan's controls on the true ``terrain``, between nodes too.

        The controls are first-order hold (linear between nodes). Each interval is cut
        into ``substeps`` pieces, each integrated by the core's exact Dubins step under
        the control at the piece's midpoint (error O((dt / substeps)^2)); ``T`` and the
        speed limit of eq. (9) are checked at every piece's end and midpoint, from ``X[0]``.
        """
        from trav_env.dynamics import DubinsCar

        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        car = DubinsCar()
        state = np.array(self.X[0], dtype=float)
        points = [state[:2].copy()]
        speeds = [float(self.U[0, 0])]
        node_states = [state.copy()]
        for k in range(self.num_intervals):
            dt = (self.t[k + 1] - self.t[k]) / substeps
            for i in range(substeps):
                s_mid = (i + 0.5) / substeps
                control = (1.0 - s_mid) * self.U[k] + s_mid * self.U[k + 1]
                half = car.step(state, control, 0.5 * dt)
                state = car.step(state, control, dt)
                s_end = (i + 1.0) / substeps
                points += [half[:2], state[:2].copy()]
                speeds += [float(control[0]), float((1.0 - s_end) * self.U[k, 0] + s_end * self.U[k + 1, 0])]
            node_states.append(state.copy())
        xy = np.asarray(points)
        values = np.asarray(terrain(xy[:, 0], xy[:, 1]), dtype=float)
        excess = np.asarray(speeds) - np.asarray(limits.speed_limit(values))
        nodes = np.asarray(node_states)
        node_values = np.asarray(terrain(nodes[:, 0], nodes[:, 1]), dtype=float)
        errors = np.hypot(*(nodes[:, :2] - self.X[:, :2]).T)
        return VerificationReport(
            max_traversability=float(values.max()),
            max_traversability_nodes=float(node_values.max()),
            max_speed_excess=float(excess.max()),
            enters_nta=bool(values.max() > limits.tau1),
            max_state_error=float(errors.max()),
            final_position_error=float(errors[-1]),
            samples=int(values.size),
        )
