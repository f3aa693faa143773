"""Agents by name: ``make_agent("scvx")`` and the list :data:`AGENTS`.

=============  ==========================================================================
name           agent
=============  ==========================================================================
scvx           SCvx plan at reset, TVLQR tracking (:class:`~trav_env.baselines.expert.SCvxExpert`)
scvx-mpc       the same, re-planning from the current state every few periods
scvx-openloop  the SCvx plan replayed open loop
astar-pp       grid A*, pure pursuit (:class:`~trav_env.baselines.pure_pursuit.PurePursuitAgent`)
mppi           MPPI (:class:`~trav_env.baselines.mppi.MPPIAgent`)
straight       straight to the goal (:class:`~trav_env.baselines.heuristics.StraightToGoalAgent`)
random         uniform random actions (:class:`~trav_env.baselines.heuristics.RandomAgent`)
=============  ==========================================================================

Heavy modules (cvxpy for SCvx) are imported only when their agent is made.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from trav_env.baselines.agents import Agent

__all__ = ["AGENTS", "make_agent"]


def _scvx(mode: str) -> Callable[..., Agent]:
    def factory(**kwargs: Any) -> Agent:
        from trav_env.baselines.expert import SCvxExpert

        return SCvxExpert(mode=mode, **kwargs)  # type: ignore[arg-type]

    return factory


def _astar_pp(**kwargs: Any) -> Agent:
    from trav_env.baselines.pure_pursuit import PurePursuitAgent

    return PurePursuitAgent(**kwargs)


def _mppi(**kwargs: Any) -> Agent:
    from trav_env.baselines.mppi import MPPIAgent

    return MPPIAgent(**kwargs)


def _straight(**kwargs: Any) -> Agent:
    from trav_env.baselines.heuristics import StraightToGoalAgent

    return StraightToGoalAgent(**kwargs)


def _random(**kwargs: Any) -> Agent:
    from trav_env.baselines.heuristics import RandomAgent

    return RandomAgent(**kwargs)


#: name -> factory taking the agent's keyword arguments.
AGENTS: dict[str, Callable[..., Agent]] = {
    "scvx": _scvx("track"),
    "scvx-mpc": _scvx("mpc"),
    "scvx-openloop": _scvx("openloop"),
    "astar-pp": _astar_pp,
    "mppi": _mppi,
    "straight": _straight,
    "random": _random,
}


def make_agent(name: str, **kwargs: Any) -> Agent:
    """A new agent by ``name`` (see the module table); ``kwargs`` go to its constructor."""
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; known agents: {sorted(AGENTS)}")
    return AGENTS[name](**kwargs)
