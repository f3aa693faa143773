"""Registration of the trav-env environments with Gymnasium.

Called on ``import trav_env``, so ``gym.make("trav_env:TravNav-v1")`` works in any
process (the ``module:`` prefix imports ``trav_env`` first). The environments keep
their own time budget (config ``time_limit``), so no ``max_episode_steps`` is set.
"""

from __future__ import annotations

import gymnasium as gym

__all__ = ["ENVIRONMENTS", "VECTOR_ENVIRONMENTS", "register_envs"]

#: id -> entry point of every environment of the package.
ENVIRONMENTS: dict[str, str] = {
    "TravNav-v1": "trav_env.envs.travnav:TravNavEnv",
    # the SCvx reference planner is wired in by its factory, one layer up
    "TravTrack-v1": "baselines.references:make_travtrack_env",
}
#: id -> entry point of the native batched version (``gym.make_vec``).
VECTOR_ENVIRONMENTS: dict[str, str] = {
    "TravNav-v1": "trav_env.envs.vector:TravNavVectorEnv",
    "TravTrack-v1": "baselines.references:make_travtrack_vector_env",
}


def register_envs() -> None:
    """Register every id of :data:`ENVIRONMENTS` (idempotent)."""
    for env_id, entry_point in ENVIRONMENTS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=entry_point,
                vector_entry_point=VECTOR_ENVIRONMENTS[env_id],
            )
