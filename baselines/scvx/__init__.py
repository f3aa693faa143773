"""Successive convexification (SCvx) planning on B-spline traversability maps.

- :mod:`~baselines.scvx.algorithm`: the generic SCvx (Algorithm 1), any :class:`SCPProblem`;
- :mod:`~baselines.scvx.discretization`: exact FOH / ZOH discretisation;
- :mod:`~baselines.scvx.problem`: the problem protocol;
- :mod:`~baselines.scvx.traversability`: the paper's problem (10) with (13)-(14);
- :mod:`~baselines.scvx.planner`: :class:`SCvxPlanner` and :class:`SCvxConfig`;
- :func:`robustness`: success rate on seeded random scenarios.
"""

from baselines.scvx.algorithm import SCvxOutcome, SCvxSettings, SCvxSolver
from baselines.scvx.discretization import DiscreteLinearization, Discretizer
from baselines.scvx.planner import SCvxConfig, SCvxPlanner, robustness
from baselines.scvx.problem import SCPProblem, SubproblemTerms, set_parameter
from baselines.scvx.traversability import TraversabilityProblem

__all__ = [
    "DiscreteLinearization",
    "Discretizer",
    "SCPProblem",
    "SCvxConfig",
    "SCvxOutcome",
    "SCvxPlanner",
    "SCvxSettings",
    "SCvxSolver",
    "SubproblemTerms",
    "TraversabilityProblem",
    "robustness",
    "set_parameter",
]
