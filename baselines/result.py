"""What every planner returns: :class:`PlanResult`, and its check on the true terrain."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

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

    def at(self, time: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(states (..., 3), controls (..., 2))`` at ``time`` seconds: states linear between
        nodes, controls first-order hold; held at the first and last nodes outside
        ``[t_0, t_N]``."""
        t = np.clip(np.asarray(time, dtype=float), self.t[0], self.t[-1])
        states = np.stack([np.interp(t, self.t, self.X[:, i]) for i in range(3)], axis=-1)
        controls = np.stack([np.interp(t, self.t, self.U[:, i]) for i in range(2)], axis=-1)
        return states, controls

    def dense_trajectory(
        self, substeps: int = 20
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """The plan's controls integrated densely from ``X[0]`` with the core's Dubins car.

        The controls are first-order hold (linear between nodes). Each interval is cut
        into ``substeps`` pieces, each integrated by the exact Dubins step under the
        control at the piece's midpoint (error O((dt / substeps)^2)).

        Returns:
            ``(times (M,), states (M, 3), speeds (M,))`` at every piece's midpoint and end,
            ``M = 2 * substeps * N + 1``; the nodes are every ``2 * substeps`` samples.
        """
        from trav_env.dynamics import dubins_exact_step

        if (
            isinstance(substeps, bool)
            or not isinstance(substeps, (int, np.integer))
            or substeps < 1
        ):
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        state = tuple(float(v) for v in self.X[0])
        times, states, speeds = [float(self.t[0])], [state], [float(self.U[0, 0])]
        for k in range(self.num_intervals):
            dt = (self.t[k + 1] - self.t[k]) / substeps
            for i in range(substeps):
                for fraction in (0.5, 1.0):
                    s = (i + fraction) / substeps
                    speeds.append(float((1.0 - s) * self.U[k, 0] + s * self.U[k + 1, 0]))
                    times.append(float(self.t[k] + s * (self.t[k + 1] - self.t[k])))
                s_mid = (i + 0.5) / substeps
                speed, turn_rate = (1.0 - s_mid) * self.U[k] + s_mid * self.U[k + 1]
                # the scalar kernel of DubinsCar.step(method="exact"), without its array checks
                states.append(dubins_exact_step(*state, speed, turn_rate, 0.5 * dt))
                state = dubins_exact_step(*state, speed, turn_rate, dt)
                states.append(state)
        return np.asarray(times), np.asarray(states), np.asarray(speeds)

    def verify(
        self, terrain: Terrain, limits: RobotLimits, substeps: int = 20
    ) -> VerificationReport:
        """Check the plan on the true ``terrain``, between nodes too.

        Integrates the controls with :meth:`dense_trajectory` and evaluates ``T`` and the
        speed limit of eq. (9) at every sample (no margin epsilon: this is the real thing).
        """
        _, states, speeds = self.dense_trajectory(substeps)
        values = np.asarray(terrain(states[:, 0], states[:, 1]), dtype=float)
        excess = speeds - np.asarray(limits.speed_limit(values))
        nodes = states[:: 2 * substeps]
        errors = np.hypot(*(nodes[:, :2] - self.X[:, :2]).T)
        return VerificationReport(
            max_traversability=float(values.max()),
            max_traversability_nodes=float(values[:: 2 * substeps].max()),
            max_speed_excess=float(excess.max()),
            enters_nta=bool(values.max() > limits.tau1),
            max_state_error=float(errors.max()),
            final_position_error=float(errors[-1]),
            samples=int(values.size),
        )
