"""Planners and agents built on :mod:`trav_env`: SCvx, IPOPT, A*, MPPI and heuristics.

Importing this package registers ``TravTrack-v1``, the tracking env whose reference
plans come from the SCvx planner here, so ``gym.make("trav_env.baselines:TravTrack-v1")``
works in any process. Every id of :data:`ENVIRONMENTS` (``TravNav-v1`` included) is
registered once this package is imported.
"""

from __future__ import annotations

from trav_env.registration import ENVIRONMENTS as CORE_ENVIRONMENTS
from trav_env.registration import register_envs

__all__ = ["ENVIRONMENTS", "TRACKING_ENVIRONMENTS", "gym_id"]

#: id -> (entry point, vector entry point) of the envs this layer registers.
TRACKING_ENVIRONMENTS: dict[str, tuple[str, str]] = {
    "TravTrack-v1": (
        "trav_env.baselines.references:make_travtrack_env",
        "trav_env.baselines.references:make_travtrack_vector_env",
    ),
}
#: every env id of the package, core and tracking.
ENVIRONMENTS: dict[str, tuple[str, str]] = {**CORE_ENVIRONMENTS, **TRACKING_ENVIRONMENTS}

register_envs(TRACKING_ENVIRONMENTS)


def gym_id(env_id: str) -> str:
    """``env_id`` with the module prefix that registers it, for ``gym.make`` in any
    process: ``"trav_env:TravNav-v1"``, ``"trav_env.baselines:TravTrack-v1"``."""
    if env_id not in ENVIRONMENTS:
        raise ValueError(f"unknown env id {env_id!r}; known: {sorted(ENVIRONMENTS)}")
    module = "trav_env.baselines" if env_id in TRACKING_ENVIRONMENTS else "trav_env"
    return f"{module}:{env_id}"
