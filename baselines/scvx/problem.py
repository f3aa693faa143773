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
parameter values (:class:`ParameterValues`) change between iterations and between
problems of the same structure.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray

from trav_env.dynamics import VehicleModel

__all__ = ["ParameterValues", "SCPProblem", "SubproblemTerms", "variable_bounds"]


class ParameterValues:
    """The values of a set of cvxpy parameters, by name, kept in arrays this class owns.

    The SCvx subproblem is solved from these arrays (the direct backend gathers them into
    its parameter vector); cvxpy's own ``Parameter.value`` is set from them, through its
    public setter, only where cvxpy reads it (:meth:`push`: compiling the problem, or
    cvxpy's own solve). An assignment checks the shape (and the sign of a ``nonneg``
    parameter), not cvxpy's full validation: tens of microseconds saved per parameter and
    iteration.

    Args:
        parameters: the parameters, by name.
    """

    def __init__(self, parameters: Mapping[str, cp.Parameter]) -> None:
        self.parameters: dict[str, cp.Parameter] = dict(parameters)
        self._arrays: dict[str, NDArray[np.float64]] = {}
        self._nonneg = {name for name, p in self.parameters.items() if p.is_nonneg()}

    def __setitem__(self, name: str, value: Any) -> None:
        """Set parameter ``name`` to ``value``.

        Raises:
            ValueError: for an unknown name, a value of another shape, or a negative value
                of a ``nonneg`` parameter.
        """
        parameter = self.parameters.get(name)
        if parameter is None:
            raise ValueError(f"unknown parameter {name!r}; known: {sorted(self.parameters)}")
        array = np.asarray(value, dtype=float)
        if array.shape != parameter.shape:
            raise ValueError(f"parameter {name!r} has shape {parameter.shape}, got {array.shape}")
        if name in self._nonneg and array.size and array.min() < 0.0:
            raise ValueError(f"parameter {name!r} is nonneg, got a minimum of {array.min():g}")
        self._arrays[name] = array

    def __getitem__(self, name: str) -> NDArray[np.float64]:
        """The value of parameter ``name`` (KeyError if never set)."""
        return self._arrays[name]

    def by_id(self) -> dict[int, NDArray[np.float64]]:
        """The values keyed by the parameters' cvxpy ids."""
        return {self.parameters[name].id: array for name, array in self._arrays.items()}

    def push(self) -> None:
        """Set every parameter's cvxpy ``value`` (validated by cvxpy) from these arrays."""
        for name, array in self._arrays.items():
            self.parameters[name].value = array


@dataclass
class SubproblemTerms:
    """What a problem adds to the convex subproblem (built once, DPP).

    Attributes:
        cost: convex objective, the problem's cost linearised about the reference.
        penalty: non-negative convex penalty of the problem's slacks (weights included).
        constraints: convex constraints and the linearised non-convex ones (with slacks).
        parameters: the problem's parameters by name; :meth:`SCPProblem.assign` sets their
            values.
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
    """A fixed-time optimal control problem for
    :meth:`trav_env.baselines.scvx.algorithm.SCvxSolver.solve`.

    Attributes:
        model: the continuous dynamics and their Jacobians.
        num_intervals: ``N``; the problem has ``N + 1`` nodes.
        final_time: ``tf`` in seconds; nodes are at ``linspace(0, tf, N + 1)``.
        state_scale: characteristic magnitude of each state, shape ``(n,)``: the trust
            region and the step tolerance are measured in these units.
        control_scale: the same for the controls, shape ``(m,)``.
        state_bounds: optional (not checked by ``isinstance``; read by
            :func:`variable_bounds`): ``(lower, upper)``, each of shape ``(N + 1, n)``
            (``-inf``/``inf`` where unbounded; ``lower == upper`` fixes the entry, e.g. a
            boundary condition), in the states' units. Problems of equal
            :attr:`structure_key` must fix the same entries and bound the same ones.
        control_bounds: optional, the same for the controls, shape ``(N + 1, m)``.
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
        self, values: ParameterValues, X: NDArray[np.float64], U: NDArray[np.float64]
    ) -> None:
        """Set ``values[name]`` for every parameter of :meth:`build` (of an equal-key
        problem), for the reference ``(X, U)``."""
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
