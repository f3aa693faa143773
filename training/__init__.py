"""Training, imitation, evaluation and datasets on top of the envs and the planners, and the
``trav-env`` command line.

``load_policy`` loads a trained or shipped policy in one call (no torch is imported until
a policy is loaded)::

    from trav_env.training import load_policy

    policy = load_policy("sac-geo-control1.5-travnav")
    env = policy.make_env("test")
"""

from trav_env.training.policies import LoadedPolicy, load_policy

__all__ = ["LoadedPolicy", "load_policy"]
