"""Successive convexification (SCvx) planning on B-spline traversability maps.

- :mod:`~trav_env.baselines.scvx.algorithm`: the generic SCvx (Algorithm 1), any
  :class:`SCPProblem`;
- :mod:`~trav_env.baselines.scvx.discretization`: exact FOH / ZOH discretisation;
- :mod:`~trav_env.baselines.scvx.problem`: the problem protocol;
- :mod:`~trav_env.baselines.scvx.traversability`: the paper's problem (10) with (13)-(14);
- :mod:`~trav_env.baselines.scvx.planner`: :class:`SCvxPlanner` and :class:`SCvxConfig`.
"""

from trav_env.baselines.scvx.algorithm import SCvxOutcome, SCvxRun, SCvxSettings, SCvxSolver
from trav_env.baselines.scvx.discretization import DiscreteLinearization, Discretizer
from trav_env.baselines.scvx.planner import SCvxConfig, SCvxPlanner
from trav_env.baselines.scvx.problem import ParameterValues, SCPProblem, SubproblemTerms
from trav_env.baselines.scvx.traversability import TraversabilityProblem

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
