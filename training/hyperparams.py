"""Hyperparameter files in rl-baselines3-zoo's format, read without running code.

A file (``training/hyperparams/<algo>.yml``) maps an env id to its settings, as the zoo's::

    TravNav-v1:
      n_timesteps: !!float 2e6
      policy: 'MlpPolicy'
      n_envs: 16
      normalize: "{'norm_obs': True, 'norm_reward': True}"
      env_kwargs: {coarse_patch_size: 9}
      policy_kwargs: "dict(net_arch=[128, 128])"
      monitor_kwargs: "dict(info_keywords=('is_success',))"
      learning_rate: lin_3e-4
      n_steps: 256

so that ``python -m rl_zoo3.train --algo ppo --env TravNav-v1 --gym-packages trav_env
-conf training/hyperparams/ppo.yml`` runs the same settings. The zoo ``eval()``-s its string
values; :func:`parse_value` reads the same strings with a small evaluator that only builds
literals, ``dict(...)`` calls and names of ``torch.nn`` (``nn.Tanh``), and ``lin_<x>``
schedules. Every other key is an argument of the algorithm's constructor and is checked
against its signature: an unknown key or a value of the wrong type is a :class:`ValueError`
naming the file, the env id and the key.
"""

from __future__ import annotations

import ast
import inspect
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from torch import nn

__all__ = ["ALGORITHMS", "HYPERPARAMS_DIR", "Hyperparams", "load_hyperparams", "parse_value"]

#: Where the package's files are.
HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"

#: Keys the zoo handles itself (not the algorithm's).
_ZOO_KEYS = {
    "n_timesteps",
    "policy",
    "n_envs",
    "normalize",
    "env_kwargs",
    "monitor_kwargs",
    "frame_stack",
    "env_wrapper",
    "vec_env_wrapper",
    "callback",
    "normalize_kwargs",
}
#: Keys whose strings the zoo evaluates.
_EVALUATED = {
    "policy_kwargs",
    "replay_buffer_class",
    "replay_buffer_kwargs",
    "monitor_kwargs",
    "normalize",
    "env_kwargs",
    "train_freq",
    "action_noise",
}


def _algorithms() -> dict[str, type]:
    from sb3_contrib import TQC
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3, "tqc": TQC}


#: Algorithm name -> class (SB3 and sb3-contrib), made on first use.
ALGORITHMS: dict[str, type] = {}


def algorithm_class(name: str) -> type:
    """The SB3 class of ``name`` (``ppo``, ``sac``, ``td3``, ``tqc``); ValueError otherwise."""
    if not ALGORITHMS:
        ALGORITHMS.update(_algorithms())
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; known: {sorted(ALGORITHMS)}")
    return ALGORITHMS[name]


_NAMES: dict[str, Any] = {"True": True, "False": False, "None": None}


def _resolve(node: ast.expr, text: str) -> Any:
    """Value of an expression made of literals, dict(...) calls and ``nn.<Module>``."""
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, (ast.List, ast.Tuple)):
        items = [_resolve(e, text) for e in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)
    if isinstance(node, ast.Dict):
        return {
            _resolve(k, text): _resolve(v, text)
            for k, v in zip(node.keys, node.values, strict=True)
        }
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return -_resolve(node.operand, text)
    if isinstance(node, ast.Name) and node.id in _NAMES:
        return _NAMES[node.id]
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict":
        if node.args:
            raise ValueError(f"dict(...) takes keywords only in {text!r}")
        return {kw.arg: _resolve(kw.value, text) for kw in node.keywords}
    if (
        isinstance(node, ast.Attribute)
        and isinstance(node.value, ast.Name)
        and node.value.id in ("nn", "th.nn", "torch.nn")
    ):
        module = getattr(nn, node.attr, None)
        if module is None:
            raise ValueError(f"nn.{node.attr} is not a torch.nn name in {text!r}")
        return module
    raise ValueError(f"{text!r}: only literals, dict(...) and nn.<name> are read here")


def parse_value(key: str, value: Any) -> Any:
    """A zoo value as the zoo reads it: ``lin_<x>`` schedules, evaluated strings for the keys
    the zoo evaluates, buffer classes by name."""
    if key in ("learning_rate", "clip_range") and isinstance(value, str):
        if value.startswith("lin_"):
            start = float(value[4:])
            return _linear(start)
        return float(value)
    if key == "replay_buffer_class" and isinstance(value, str):
        from stable_baselines3 import HerReplayBuffer

        if value != "HerReplayBuffer":
            raise ValueError(f"replay_buffer_class {value!r}: only HerReplayBuffer is known")
        return HerReplayBuffer
    if key in _EVALUATED and isinstance(value, str):
        try:
            tree = ast.parse(value, mode="eval")
        except SyntaxError as err:
            raise ValueError(f"cannot read {value!r} ({err.msg})") from None
        return _resolve(tree.body, value)
    return value


def _linear(start: float) -> Callable[[float], float]:
    """The zoo's ``lin_<x>``: ``x * progress_remaining``."""

    def schedule(progress_remaining: float) -> float:
        return progress_remaining * start

    schedule.zoo_value = f"lin_{start}"  # type: ignore[attr-defined]
    return schedule


@dataclass
class Hyperparams:
    """The settings of one (algorithm, env id) from a zoo file.

    Attributes:
        algo: the algorithm's name.
        env_id: the env id the settings are for.
        n_timesteps: training steps.
        policy: the SB3 policy name.
        n_envs: parallel environments.
        normalize: ``VecNormalize`` keyword arguments (``None``: no normalisation).
        env_kwargs: the env's configuration keys.
        monitor_kwargs: ``Monitor`` keyword arguments.
        algo_kwargs: the algorithm's constructor arguments (parsed).
        raw: the file's entry as written (for ``config.yml``).
        source: the file.
    """

    algo: str
    env_id: str
    n_timesteps: int
    policy: str
    n_envs: int = 1
    normalize: dict[str, Any] | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    monitor_kwargs: dict[str, Any] = field(default_factory=dict)
    algo_kwargs: dict[str, Any] = field(default_factory=dict)
    raw: dict[str, Any] = field(default_factory=dict)
    source: str = ""


def load_hyperparams(
    algo: str, env_id: str, path: str | os.PathLike[str] | None = None
) -> Hyperparams:
    """The settings of ``algo`` on ``env_id`` from ``path`` (default the package's
    ``training/hyperparams/<algo>.yml``).

    Raises:
        FileNotFoundError: for a missing file.
        ValueError: naming the file and key, for a file that is not YAML, an env id it does
            not have, an unknown key (the zoo's keys and the algorithm's arguments are
            known) or a value of the wrong type.
    """
    cls = algorithm_class(algo)
    path = Path(path) if path is not None else HYPERPARAMS_DIR / f"{algo}.yml"
    if not path.is_file():
        raise FileNotFoundError(f"no hyperparameter file {str(path)!r}")
    try:
        document = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not a YAML file ({err})") from None
    if not isinstance(document, Mapping):
        raise ValueError(f"{path}: expected a mapping of env ids to settings")
    short = env_id.split(":")[-1]
    entry = document.get(short, document.get("default"))
    if entry is None:
        raise ValueError(f"{path}: no settings for {short!r} (has {sorted(document)})")
    if not isinstance(entry, Mapping):
        raise ValueError(f"{path}: the settings of {short!r} must be a mapping")
    where = f"{path} [{short}]"
    accepted = set(inspect.signature(cls.__init__).parameters) - {"self", "env", "policy"}
    unknown = sorted(set(entry) - _ZOO_KEYS - accepted - {"policy"})
    if unknown:
        raise ValueError(
            f"{where}: unknown key(s) {unknown}; the zoo's keys and {cls.__name__}'s "
            f"arguments are {sorted(_ZOO_KEYS | accepted)}"
        )
    for key in ("frame_stack", "env_wrapper", "vec_env_wrapper", "callback"):
        if key in entry:
            raise ValueError(f"{where}: {key!r} is a zoo key trav-env train does not support")
    try:
        values = {key: parse_value(key, value) for key, value in entry.items()}
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    n_timesteps = values.get("n_timesteps")
    if (
        isinstance(n_timesteps, bool)
        or not isinstance(n_timesteps, (int, float))
        or n_timesteps < 1
    ):
        raise ValueError(f"{where}: n_timesteps must be a positive number, got {n_timesteps!r}")
    n_envs = values.get("n_envs", 1)
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or not 1 <= n_envs <= 4096:
        raise ValueError(f"{where}: n_envs must be an integer in [1, 4096], got {n_envs!r}")
    policy = values.get("policy")
    if not isinstance(policy, str):
        raise ValueError(f"{where}: policy must be a policy name, got {policy!r}")
    normalize = values.get("normalize", False)
    if normalize is True:
        normalize = {}
    elif normalize is False or normalize is None:
        normalize = None
    elif not isinstance(normalize, Mapping):
        raise ValueError(f"{where}: normalize must be true, false or a dict, got {normalize!r}")
    for key in ("env_kwargs", "monitor_kwargs", "policy_kwargs", "replay_buffer_kwargs"):
        if key in values and not isinstance(values[key], Mapping):
            raise ValueError(f"{where}: {key} must be a mapping, got {values[key]!r}")
    algo_kwargs = {k: v for k, v in values.items() if k not in _ZOO_KEYS}
    return Hyperparams(
        algo=algo,
        env_id=short,
        n_timesteps=int(n_timesteps),
        policy=policy,
        n_envs=n_envs,
        normalize=None if normalize is None else dict(normalize),
        env_kwargs=dict(values.get("env_kwargs", {})),
        monitor_kwargs=dict(values.get("monitor_kwargs", {})),
        algo_kwargs=algo_kwargs,
        raw=dict(entry),
        source=str(path),
    )
