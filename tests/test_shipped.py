"""The shipped reference policies: each loads with SB3's loader, acts in the env its index
entry names, and was trained in the configuration the index (and the README) says."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import trav_env  # noqa: F401  (registers the environments)
from trav_env.training.policies import load_policy
from trav_env.training.shipped import shipped_policies

POLICIES = shipped_policies()


def test_the_index_lists_the_documented_policies():
    names = {p.name for p in POLICIES}
    assert {
        "ppo-travnav",
        "sac-geo-travnav",
        "sac-geo-control1.5-travnav",
        "ppo-travtrack",
    } <= names
    assert len(names) == len(POLICIES)


@pytest.mark.parametrize("policy", POLICIES, ids=[p.name for p in POLICIES])
def test_a_shipped_policy_loads_and_acts_in_its_env(policy):
    loaded = load_policy(policy.kind, policy.path)
    if loaded.env_id is not None:
        assert loaded.env_id == policy.env_id
    if policy.env_id.startswith("TravTrack"):
        assert loaded.env_kwargs == policy.env_kwargs
        return  # its env plans a reference at reset: scored by the demo and the evaluation tests
    make = f"trav_env:{policy.env_id}"
    env = gym.make(make, terrain_seeds="val", **policy.env_kwargs)
    trained = gym.make(make, terrain_seeds="val", **loaded.env_kwargs)
    assert env.unwrapped.config == trained.unwrapped.config  # what the index says it was trained on
    loaded.check_env(env)
    observation, info = env.reset(seed=0)
    loaded.agent.reset(env, info)
    action, _ = loaded.agent.predict(observation, deterministic=True)
    assert env.action_space.contains(np.asarray(action, dtype=env.action_space.dtype))
