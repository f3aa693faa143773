"""Successive convexification (SCvx) planning on B-spline traversability maps.

- :mod:`~baselines.scvx.algorithm`: the generic SCvx (Algorithm 1), any :class:`SCPProblem`;
- :mod:`~baselines.scvx.discretization`: exact FOH / ZOH discretisation;
- :mod:`~baselines.scvx.problem`: the problem protocol;
- :mod:`~baselines.scvx.traversability`: the paper's problem (10) with (13)-(14);
- :mod:`~baselines.scvx.planner`: :class:`SCvxPlanner` and :class:`SCvxConfig`.
"""

from baselines.scvx.algorithm import SCvxOutcome, SCvxRun, SCvxSettings, SCvxSolver
from baselines.scvx.discretization import DiscreteLinearization, Discretizer
from baselines.scvx.planner import SCvxConfig, SCvxPlanner
from baselines.scvx.problem import ParameterValues, SCPProblem, SubproblemTerms
from baselines.scvx.traversability import TraversabilityProblem

__all__ = [
    "DiscreteLinearization",
    "Discretizer",
    "ParameterValues",
    "SCPProblem",
    "SCvxConfig",
    "SCvxOutcome",
    "SCvxPlanner",
    "SCvxRun",
    "SCvxSettings",
    "SCvxSolver",
    "SubproblemTerms",
    "TraversabilityProblem",
]
