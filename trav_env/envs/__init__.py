"""Gymnasium environments of trav-env (registered on ``import trav_env``)."""

from trav_env.envs.config import ConfigSchema, Option, default_config, make_config
from trav_env.envs.travnav import TravNavEnv

__all__ = ["ConfigSchema", "Option", "TravNavEnv", "default_config", "make_config"]
