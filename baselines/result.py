"""What every planner returns: :class:`PlanResult`, and its check on the true terrain."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["IterationRecord", "PlanResult", "PlanStatus"]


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
