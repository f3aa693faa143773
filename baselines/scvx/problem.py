"""The problem protocol the generic SCvx algorithm is handed (SCPToolbox.jl-style).

A problem is a fixed-final-time optimal control problem on ``N + 1`` nodes::

    min  J(X, U)   s.t.  dx/dt = f(x, u),  convex constraints,  non-convex constraints,

where ``f`` is a :class:`~trav_env.dynamics.VehicleModel`. The algorithm owns the
state and control variables, the dynamics (discretised about the reference), the
virtual control, the trust region and the simple bounds the problem declares (optional
attributes ``state_bounds`` and ``control_bounds``, see :func:`variable_bounds`: they
are merged into the trust region's box, and an entry whose bounds are equal is fixed by
one equality); the problem owns everything else and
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

__all__ = ["SCPProblem", "SubproblemTerms", "set_parameter", "variable_bounds"]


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
        slacks: the slack variables; the iteration history reports the sum of their
            magnitudes (their L1 norm).
    """

    cost: cp.Expression
    penalty: cp.Expression
    constraints: list[cp.Constraint]
    parameters: dict[str, cp.Parameter] = field(default_factory=dict)
    slacks: tuple[cp.Variable, ...] = ()


@runtime_checkable
class SCPProblem(Protocol):
    """A fixed-time optimal control problem for :meth:`baselines.scvx.algorithm.SCvxSolver.solve`.

    Attributes:
        model: the continuous dynamics and their Jacobians.
        num_intervals: ``N``; the problem has ``N + 1`` nodes.
        final_time: ``tf`` in seconds; nodes are at ``linspace(0, tf, N + 1)``.
        state_scale: characteristic magnitude of each state, shape ``(n,)``: the trust
            region and the step tolerance are measured in these units.
        control_scale: the same for the controls, shape ``(m,)``.

    Optional attributes (not checked by ``isinstance``; read by :func:`variable_bounds`):
        state_bounds: ``(lower, upper)``, each of shape ``(N + 1, n)`` (``-inf``/``inf``
            where unbounded; ``lower == upper`` fixes the entry, e.g. a boundary
            condition), in the states' units. Problems of equal :attr:`structure_key`
            must fix the same entries and bound the same ones.
        control_bounds: the same for the controls, shape ``(N + 1, m)``.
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

    def violations(self, X: NDArray[np.float64], U: NDArray[np.float64]) -> tuple[float, float]:
        """``(penalty, largest)`` at ``(X, U)``: the weighted violation of the non-convex
        constraints, the nonlinear counterpart of :attr:`SubproblemTerms.penalty`, and the
        largest violation of any of them (both 0 when they hold)."""
        ...


def _bound_pair(
    problem: SCPProblem, name: str, shape: tuple[int, int]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    pair = getattr(problem, name, None)
    if pair is None:
        return np.full(shape, -np.inf), np.full(shape, np.inf)
    try:
        lower, upper = (np.asarray(b, dtype=float) for b in pair)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (lower, upper) pair of arrays, got {pair!r}") from None
    if lower.shape != shape or upper.shape != shape:
        raise ValueError(
            f"{name} must be arrays of shape {shape}, got {lower.shape} and {upper.shape}"
        )
    # one pass in the common case (read once per solve); NaN fails lower <= upper
    if not ((lower <= upper) & (lower < np.inf) & (upper > -np.inf)).all():
        if np.isnan(lower).any() or np.isnan(upper).any():
            raise ValueError(f"{name} contain NaN")
        k, i = np.argwhere(~((lower <= upper) & (lower < np.inf) & (upper > -np.inf)))[0]
        raise ValueError(
            f"{name} at node {k}, entry {i}: need lower <= upper, lower < inf and "
            f"upper > -inf, got [{lower[k, i]!r}, {upper[k, i]!r}]"
        )
    return lower, upper


def variable_bounds(
    problem: SCPProblem,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(X_lower, X_upper, U_lower, U_upper)`` from ``problem``'s optional ``state_bounds``
    and ``control_bounds`` (shapes ``(N + 1, n)`` and ``(N + 1, m)``; infinite where a
    problem declares none).

    Raises:
        ValueError: for bounds of the wrong shape, NaN, or ``lower > upper``.
    """
    num = problem.num_intervals + 1
    X_lower, X_upper = _bound_pair(problem, "state_bounds", (num, problem.model.state_dim))
    U_lower, U_upper = _bound_pair(problem, "control_bounds", (num, problem.model.control_dim))
    return X_lower, X_upper, U_lower, U_upper
