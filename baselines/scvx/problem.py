"""The problem protocol the generic SCvx algorithm is handed (SCPToolbox.jl-style).

A problem is a fixed-final-time optimal control problem on ``N + 1`` nodes::

    min  J(X, U)   s.t.  dx/dt = f(x, u),  convex constraints,  non-convex constraints,

where ``f`` is a :class:`~trav_env.dynamics.VehicleModel`. The algorithm owns the
state and control variables, the dynamics (discretised about the reference), the
virtual control and the trust region; the problem owns everything else and
expresses it in cvxpy with :class:`cvxpy.Parameter` s, so that the convex
subproblem is built once (per :attr:`SCPProblem.structure_key`) and only its
parameter values change between iterations and between problems of the same
structure.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray

from trav_env.dynamics import VehicleModel

__all__ = ["SCPProblem", "SubproblemTerms", "set_parameter"]


def set_parameter(parameter: cp.Parameter, value: Any) -> None:
    """``parameter.value = value`` without cvxpy's per-assignment validation (tens of
    microseconds each, a fifth of an iteration over the planner's parameters): only the
    shape is checked. The caller guarantees the sign of a ``nonneg`` parameter.

    Raises:
        ValueError: if ``value`` does not have the parameter's shape.
    """
    array = np.asarray(value, dtype=float)
    if array.shape != parameter.shape:
        raise ValueError(
            f"parameter {parameter.name()!r} has shape {parameter.shape}, got {array.shape}"
        )
    parameter._value = array


@dataclass
class SubproblemTerms:
    """What a problem adds to the convex subproblem (built once, DPP).

    Attributes:
        cost: convex objective, the problem's cost linearised about the reference.
        penalty: non-negative convex penalty of the problem's slacks (weights included).
        constraints: convex constraints and the linearised non-convex ones (with slacks).
        parameters: the problem's parameters by name; :meth:`SCPProblem.assign` sets them.
        slack: expression of the L1 norm of the slacks, for the iteration history.
    """

    cost: cp.Expression
    penalty: cp.Expression
    constraints: list[cp.Constraint]
    parameters: dict[str, cp.Parameter] = field(default_factory=dict)
    slack: cp.Expression | None = None


@runtime_checkable
class SCPProblem(Protocol):
    """A fixed-time optimal control problem for :func:`baselines.scvx.algorithm.solve`.

    Attributes:
        model: the continuous dynamics and their Jacobians.
        num_intervals: ``N``; the problem has ``N + 1`` nodes.
        final_time: ``tf`` in seconds; nodes are at ``linspace(0, tf, N + 1)``.
        state_scale: characteristic magnitude of each state, shape ``(n,)``: the trust
            region and the step tolerance are measured in these units.
        control_scale: the same for the controls, shape ``(m,)``.
    """

    model: VehicleModel
    num_intervals: int
    final_time: float
    state_scale: NDArray[np.float64]
    control_scale: NDArray[np.float64]

    @property
    def structure_key(self) -> tuple[Any, ...]:
        """Hashable key: problems with equal keys share one built subproblem."""
        ...

    def build(self, X: cp.Variable, U: cp.Variable) -> SubproblemTerms:
        """Create the problem's parameters, slacks, cost and constraints on ``X, U``."""
        ...

    def assign(
        self, parameters: dict[str, cp.Parameter], X: NDArray[np.float64], U: NDArray[np.float64]
    ) -> None:
        """Set ``parameters`` (from :meth:`build` of an equal-key problem) for the reference."""
        ...

    def cost(self, X: NDArray[np.float64], U: NDArray[np.float64]) -> float:
        """The nonlinear objective ``J(X, U)``."""
        ...

    def penalty(self, X: NDArray[np.float64], U: NDArray[np.float64]) -> float:
        """Weighted violation of the non-convex constraints at ``(X, U)``, the nonlinear
        counterpart of :attr:`SubproblemTerms.penalty` (0 when they hold)."""
        ...

    def violation(self, X: NDArray[np.float64], U: NDArray[np.float64]) -> float:
        """Largest violation of any non-convex constraint at ``(X, U)`` (0 when they hold)."""
        ...
