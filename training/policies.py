"""Trained policies as agents: SB3 models (with their normalisation) and cloned policies.

:func:`load_policy` reads a model the user names, with Stable-Baselines3's own loader: a
zip file, or a run folder of ``trav-env train`` (rl-baselines3-zoo's layout: its
``best_model.zip``, else its final ``<env>.zip``, with ``<env>/vecnormalize.pkl``), or a
cloned policy (``bc``, :mod:`trav_env.training.imitation`); SB3 and torch (the ``train``
extra) are imported only then. The agent applies the observation
statistics the policy was trained with, and :class:`LoadedPolicy` carries the env id and
configuration it was trained on (its observation settings matter for scoring it). A
missing, corrupt or foreign file is a :class:`ValueError` naming it; so is a policy whose
spaces are not the env's (:meth:`LoadedPolicy.check_env`).
"""

from __future__ import annotations

import json
import pickle
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from trav_env.baselines.agents import Agent, PolicyAgent, PredictsLikeSB3
from trav_env.training.extras import require
from trav_env.training.labels import expand_path

if TYPE_CHECKING:
    from stable_baselines3.common.running_mean_std import RunningMeanStd

__all__ = [
    "POLICY_KINDS",
    "TRAINING_ONLY",
    "LoadedPolicy",
    "NormalizedPolicyAgent",
    "load_policy",
    "saved_algorithm",
]

#: Agent name prefixes of trained policies (``ppo:PATH``, ...).
POLICY_KINDS = ("ppo", "sac", "td3", "tqc", "crossq", "bc")


class NormalizedPolicyAgent(PolicyAgent):
    """A policy that was trained on normalised observations: ``obs_rms`` (mean, var),
    clipped at ``clip``, as ``VecNormalize`` does, before ``predict``."""

    def __init__(
        self,
        model: PredictsLikeSB3,
        obs_rms: RunningMeanStd | None,
        clip: float = 10.0,
        epsilon: float = 1e-8,
        name: str = "policy",
    ) -> None:
        super().__init__(model, name)
        self.obs_rms = obs_rms
        self.clip = float(clip)
        self.epsilon = float(epsilon)

    def normalize(self, observation: Any) -> Any:
        if self.obs_rms is None:
            return observation
        scaled = (np.asarray(observation) - self.obs_rms.mean) / np.sqrt(
            self.obs_rms.var + self.epsilon
        )
        return np.clip(scaled, -self.clip, self.clip).astype(np.float32)

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: NDArray[Any] | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        return super().predict(self.normalize(observation), state, episode_start, deterministic)


#: env settings that choose the training episodes, not what the policy observes: a policy is
#: scored without them (:meth:`LoadedPolicy.make_env`)
TRAINING_ONLY = ("terrain_seeds", "episode_pool", "terrain_bank", "scenario")


@dataclass
class LoadedPolicy:
    """A trained policy: the agent, where it came from and what it was trained on.

    Attributes:
        agent: the agent (observation statistics applied).
        kind: ``ppo``, ``sac``, ``td3``, ``tqc`` or ``bc``.
        path: the model file.
        env_id: the env id it was trained on (``None`` if the file does not say).
        env_kwargs: the env configuration it was trained with.
        run_dir: the run folder, if it came from one.
    """

    agent: Agent
    kind: str
    path: Path
    env_id: str | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    run_dir: Path | None = None

    def make_env(self, split: str = "test", **overrides: Any) -> gym.Env:
        """The policy's env on the terrains of ``split`` (``"test"``, ``"val"``, ...): its
        training-time observation and reward settings, none of its training-only ones
        (:data:`TRAINING_ONLY`), then ``overrides``. Episode ``i`` is ``reset(seed=i)``."""
        from trav_env.baselines import gym_id
        from trav_env.suites import SPLITS

        if self.env_id is None:
            raise ValueError(f"{self.path}: the policy's record names no env id")
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r}; splits are {sorted(SPLITS)}")
        settings = {k: v for k, v in self.env_kwargs.items() if k not in TRAINING_ONLY}
        return gym.make(gym_id(self.env_id), **{**settings, "terrain_seeds": split, **overrides})

    def check_env(self, env: gym.Env) -> None:
        """ValueError unless ``env``'s observation and action spaces are the policy's."""
        model = getattr(self.agent, "model", None)
        space = getattr(model, "observation_space", None)
        if space is not None and space != env.observation_space:
            raise ValueError(
                f"{self.path}: the policy observes {space}, the env {env.observation_space} "
                f"(a model of another env or configuration)"
            )
        action = getattr(model, "action_space", None)
        if action is not None and action != env.action_space:
            raise ValueError(
                f"{self.path}: the policy acts in {action}, the env in {env.action_space}"
            )


def _run_record(path: Path) -> dict[str, Any]:
    """The ``run.json`` at ``path`` (empty if there is none); ValueError naming it unless it
    is an object whose ``env_id`` is a string (or absent) and ``env_kwargs`` an object."""
    if not path.is_file():
        return {}
    record = json.loads(path.read_text())
    if not isinstance(record, dict):
        raise ValueError(f"{path}: a run record is a JSON object, got {type(record).__name__}")
    _check_origin(path, record.get("env_id"), record.get("env_kwargs", {}))
    return record


def _check_origin(path: Path, env_id: Any, env_kwargs: Any) -> None:
    if env_id is not None and not isinstance(env_id, str):
        raise ValueError(f"{path}: env_id must be a string, got {env_id!r}")
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"{path}: env_kwargs must be a mapping, got {env_kwargs!r}")


def _run_files(path: Path) -> tuple[Path, Path | None, dict[str, Any], Path | None]:
    """``(model, vecnormalize or None, run record, run folder)`` of a zip or a run folder."""
    if path.is_dir():
        record = _run_record(path / "run.json")
        env_id = record.get("env_id")
        candidates = [path / "best_model.zip"]
        if env_id:
            candidates.append(path / f"{env_id}.zip")
        candidates += sorted(path.glob("*.zip"))
        model = next((c for c in candidates if c.is_file()), None)
        if model is None:
            raise ValueError(f"{path}: a folder without a model zip")
        stats = _statistics(path, model)
        return model, stats, record, path
    if not path.exists():
        raise ValueError(f"no model at {str(path)!r}")
    record = _run_record(path.parent / "run.json")
    stats = _statistics(path.parent, path)
    return path, stats, record, path.parent if record else None


def _statistics(folder: Path, model: Path) -> Path | None:
    """The ``VecNormalize`` statistics of ``model``: beside it (``vecnormalize.pkl`` in its
    folder, as the shipped policies have them), else in its run ``folder``'s zoo layout
    (``<env>/vecnormalize.pkl``); for ``best_model.zip`` those saved with the best model
    first."""
    from trav_env.training.train import BEST_STATISTICS

    names = (BEST_STATISTICS, "vecnormalize.pkl") if model.name == "best_model.zip" else ()
    for name in (*names, "vecnormalize.pkl"):
        beside = model.parent / name
        if beside.is_file():
            return beside
        found = next(iter(sorted(folder.glob(f"*/{name}"))), None)
        if found is not None:
            return found
    return None


def load_policy(kind: str, path: str | Path | None = None, name: str | None = None) -> LoadedPolicy:
    """The policy ``kind`` (:data:`POLICY_KINDS`) at ``path`` (module doc), or, with no
    ``path``, the shipped policy whose index name is ``kind``::

        policy = load_policy("sac-geo-control1.5-travnav")
        env = policy.make_env("test")  # its observation settings, on the test terrains
        action, _ = policy.agent.predict(env.reset(seed=0)[0])

    Raises:
        ValueError: naming the path, for an unknown kind, a missing or corrupt file, or a
            model of another algorithm.
        MissingExtraError: without the ``train`` extra (SB3 and torch).
    """
    if path is None:
        return _load_shipped(kind)
    if kind not in POLICY_KINDS:
        raise ValueError(f"unknown policy kind {kind!r}; known: {list(POLICY_KINDS)}")
    require("train", f"policy {kind}:{path}")
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from trav_env.training.hyperparams import algorithm_class

    path = expand_path(str(path))
    label = name or f"{kind}:{path}"
    if kind == "bc":
        return _load_cloned(path, label)
    try:
        model_path, stats_path, record, run_dir = _run_files(path)
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: unreadable run files ({err})") from None
    saved = saved_algorithm(model_path)
    if saved is not None and saved != kind:
        raise ValueError(
            f"{model_path}: a {saved.upper()} model, not a {kind.upper()} one; name it "
            f"{saved}:{path}"
        )
    cls = algorithm_class(kind, _saved_library(model_path, record))
    try:
        model = cls.load(model_path, device="cpu")
    except (zipfile.BadZipFile, ValueError, KeyError, RuntimeError, EOFError) as err:
        raise ValueError(
            f"{model_path}: not a {kind.upper()} model ({type(err).__name__}: {err})"
        ) from None
    except Exception as err:  # SB3's loader raises many kinds on foreign files
        raise ValueError(
            f"{model_path}: not a {kind.upper()} model ({type(err).__name__}: {err})"
        ) from None
    obs_rms = None
    clip, epsilon = 10.0, 1e-8
    if stats_path is not None:
        try:
            dummy = DummyVecEnv([lambda: _SpacesOnly(model.observation_space, model.action_space)])
            normalize = VecNormalize.load(str(stats_path), dummy)
        except Exception as err:  # a pickle of another shape or version
            raise ValueError(f"{stats_path}: unreadable normalisation statistics ({err})") from None
        if normalize.norm_obs:
            obs_rms, clip, epsilon = normalize.obs_rms, normalize.clip_obs, normalize.epsilon
    agent = NormalizedPolicyAgent(model, obs_rms, clip, epsilon, name=label)
    env_kwargs = dict(record.get("env_kwargs", {}))
    return LoadedPolicy(agent, kind, model_path, record.get("env_id"), env_kwargs, run_dir)


#: The module of each algorithm's policy classes (PPO's are SB3's common actor-critic ones).
_POLICY_MODULES = {
    "stable_baselines3.common.policies": "ppo",
    "stable_baselines3.sac.policies": "sac",
    "stable_baselines3.td3.policies": "td3",
    "sb3_contrib.tqc.policies": "tqc",
    "sbx.ppo.policies": "ppo",
    "sbx.sac.policies": "sac",
    "sbx.td3.policies": "td3",
    "sbx.tqc.policies": "tqc",
    "sbx.crossq.policies": "crossq",
}


def _saved_library(model_path: Path, record: dict[str, Any]) -> str:
    """The library a model was trained with: its run record's ``library``, else ``sbx`` for
    a zip whose policy class is SBX's (module ``sbx.*``), else ``sb3``."""
    if "library" in record:
        return str(record["library"])
    try:
        with zipfile.ZipFile(model_path) as archive:
            module = json.loads(archive.read("data"))["policy_class"]["__module__"]
    except (OSError, zipfile.BadZipFile, KeyError, TypeError, ValueError):
        return "sb3"
    return "sbx" if isinstance(module, str) and module.split(".")[0] == "sbx" else "sb3"


def saved_algorithm(model_path: Path) -> str | None:
    """The policy kind an SB3 zip was saved by, read from the module of the policy class in
    its ``data`` member; ``None`` when the zip does not say (a custom policy class, a
    foreign file: the loader then judges it)."""
    try:
        with zipfile.ZipFile(model_path) as archive:
            data = json.loads(archive.read("data"))
        module = data["policy_class"]["__module__"]
    except (OSError, zipfile.BadZipFile, KeyError, TypeError, ValueError):
        return None
    return _POLICY_MODULES.get(module) if isinstance(module, str) else None


def _load_cloned(path: Path, label: str) -> LoadedPolicy:
    """The cloned policy at ``path`` (an SB3 PPO zip with its statistics and metadata,
    read and checked by ``load_cloned_policy``), its metadata checked: a mapping, of a
    string ``env_id`` and a mapping ``env_kwargs``."""
    from trav_env.training.imitation import META_MEMBER, load_cloned_policy

    if not path.is_file():
        raise ValueError(f"no cloned policy at {str(path)!r}")
    policy, obs_rms = load_cloned_policy(path)
    try:
        with zipfile.ZipFile(path) as archive:
            meta = pickle.loads(archive.read(META_MEMBER))
    except (KeyError, pickle.UnpicklingError, EOFError, AttributeError, ImportError) as err:
        raise ValueError(f"{path}: not a cloned policy ({type(err).__name__}: {err})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: the metadata of a cloned policy is a mapping, got {meta!r:.60}")
    _check_origin(path, meta.get("env_id"), meta.get("env_kwargs", {}))
    agent = NormalizedPolicyAgent(policy, obs_rms, name=label)
    return LoadedPolicy(
        agent, "bc", path, meta.get("env_id"), dict(meta.get("env_kwargs", {})), None
    )


def _load_shipped(name: str) -> LoadedPolicy:
    """The shipped policy ``name`` (``training/reference_policies/index.json``), labelled by
    its name, with the index's env id and observation settings."""
    from trav_env.training.shipped import shipped_policies

    policies = {policy.name: policy for policy in shipped_policies()}
    if name not in policies:
        raise ValueError(
            f"{name!r} is neither a shipped policy nor a kind with a path; shipped: "
            f"{sorted(policies)}; kinds: {', '.join(f'{k}:PATH' for k in POLICY_KINDS)}"
        )
    shipped = policies[name]
    loaded = load_policy(shipped.kind, shipped.path, name=name)
    loaded.env_id = shipped.env_id
    loaded.env_kwargs = dict(shipped.env_kwargs)
    return loaded


class _SpacesOnly(gym.Env):
    """An env with the given spaces only: what ``VecNormalize.load`` needs to attach to."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space) -> None:
        self.observation_space = observation_space
        self.action_space = action_space

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[Any, dict]:
        raise NotImplementedError

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        raise NotImplementedError
