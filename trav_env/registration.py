"""Registration of the core environments with Gymnasium.

Called on ``import trav_env``, so ``gym.make("trav_env:TravNav-v1")`` works in any
process (the ``module:`` prefix imports ``trav_env`` first). ``TravTrack-v1`` needs a
reference planner, so the planners' layer registers it: ``import trav_env.baselines``
or ``gym.make("trav_env.baselines:TravTrack-v1")``. The environments keep their own time
budget (config ``time_limit``), so no ``max_episode_steps`` is set.
"""

from __future__ import annotations

from collections.abc import Mapping

import gymnasium as gym

__all__ = ["ENVIRONMENTS", "register_envs"]

#: id -> (entry point, native batched entry point for ``gym.make_vec``) of the core's envs.
ENVIRONMENTS: dict[str, tuple[str, str]] = {
    "TravNav-v1": ("trav_env.envs.travnav:TravNavEnv", "trav_env.envs.vector:TravNavVectorEnv"),
}


def register_envs(environments: Mapping[str, tuple[str, str]] = ENVIRONMENTS) -> None:
    """Register every id of ``environments`` (id -> entry point and vector entry point);
    an id already registered is left as it is, so the call is idempotent."""
    for env_id, (entry_point, vector_entry_point) in environments.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, vector_entry_point=vector_entry_point)
