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
schedules. Every other key is an argument of the algorithm's constructor.

The same file serves both learning libraries (:data:`LIBRARIES`): Stable-Baselines3 (torch;
TQC from sb3-contrib) and SBX (Stable-Baselines-Jax, the same API on JAX; CrossQ exists only
there). The settings are checked against the chosen library's classes: a key its algorithm
or policy does not take is refused, and the zoo's activation names (``nn.ReLU``,
``nn.Tanh``) become SBX's flax functions (``flax.linen.relu``, ``flax.linen.tanh``).

A config is named by its path, or by its name among the package's own files
(:func:`resolve_config`): ``ppo.yml``, ``reward_study/sac-geodesic-control-1.5.yml``, also
written ``training/hyperparams/reward_study/sac-geodesic-control-1.5.yml``, work from any
folder.

Every value is checked before anything is built: the keys (the zoo's, the algorithm's
arguments, the policy's ``policy_kwargs``, ``VecNormalize``'s ``normalize``), the types
and ranges (``gamma`` in (0, 1], ``batch_size >= 1``, a finite positive learning rate...),
and, against the env (:func:`check_against_env`), the policy for its observations, the
``info_keywords`` its episodes report, and the memory that the buffers and networks
need. A bad value is a :class:`ValueError` naming the file, the env id, the key and the
value.
"""

from __future__ import annotations

import ast
import importlib.util
import inspect
import itertools
import math
import numbers
import os
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from torch import nn

from trav_env.training.extras import require

__all__ = [
    "ALGORITHMS",
    "DEFAULT_LIBRARY",
    "HYPERPARAMS_DIR",
    "LIBRARIES",
    "LIBRARY_ALGORITHMS",
    "MAX_TIMESTEPS",
    "XLA_ONE_THREAD",
    "Hyperparams",
    "algorithm_class",
    "check_against_env",
    "check_library",
    "config_name",
    "default_library",
    "jax_on_one_thread",
    "load_hyperparams",
    "parse_value",
    "resolve_config",
    "shipped_configs",
]

#: Where the package's files are.
HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
#: The repository-relative folder of the package's files, accepted as a prefix of a name.
_REPO_PREFIXES = (("training", "hyperparams"), ("trav_env", "training", "hyperparams"))
#: Most training steps of a run.
MAX_TIMESTEPS = 10**9
#: Most parallel environments of a run.
MAX_ENVS = 4096

#: Keys the zoo handles itself (not the algorithm's).
_ZOO_KEYS = {
    "n_timesteps",
    "policy",
    "n_envs",
    "normalize",
    "env_kwargs",
    "monitor_kwargs",
    "noise_type",
    "noise_std",
    "frame_stack",
    "env_wrapper",
    "vec_env_wrapper",
    "callback",
}
#: Zoo keys that ``trav-env train`` does not support.
_UNSUPPORTED = ("frame_stack", "env_wrapper", "vec_env_wrapper", "callback")
#: Constructor arguments that ``trav-env train`` sets itself.
_SET_BY_TRAIN = {
    "env": "the env is made from env_kwargs",
    "seed": "give --seed",
    "device": "training runs on the CPU",
    "verbose": "set by trav-env train",
    "tensorboard_log": "the run folder's tb/",
    "_init_setup_model": "set by trav-env train",
}
#: Keys whose strings the zoo evaluates.
_EVALUATED = {
    "policy_kwargs",
    "replay_buffer_class",
    "replay_buffer_kwargs",
    "rollout_buffer_kwargs",
    "monitor_kwargs",
    "normalize",
    "env_kwargs",
    "train_freq",
}
#: Keys that take a ``lin_<x>`` schedule or a number.
_SCHEDULES = ("learning_rate", "clip_range", "clip_range_vf")
#: The zoo's action noise types (``noise_type``).
NOISE_TYPES = ("normal", "ornstein-uhlenbeck")


#: The learning libraries: ``sb3`` (Stable-Baselines3 on torch, TQC from sb3-contrib) and
#: ``sbx`` (Stable-Baselines-Jax, the ``jax`` extra).
LIBRARIES = ("sb3", "sbx")
#: The algorithms of each library.
LIBRARY_ALGORITHMS = {
    "sb3": ("ppo", "sac", "td3", "tqc"),
    "sbx": ("crossq", "ppo", "sac", "td3", "tqc"),
}
#: The library of each algorithm when none is named: the faster one as ``trav-env bench
#: train`` measures it on the package's config, torch and JAX on one thread each
#: (``docs/results/bench_learners.json``; SAC: SBX at a median 1.94x SB3's steps/s, the
#: gradient updates being 94 % of an SB3 SAC run; PPO with ``ppo.yml``'s minibatches of
#: 256: SBX at 1.36x; TD3 and TQC, not measured faster on SBX, stay on SB3; CrossQ is
#: SBX's only).
DEFAULT_LIBRARY = {"ppo": "sbx", "sac": "sbx", "td3": "sb3", "tqc": "sb3", "crossq": "sbx"}
#: XLA's flags for one CPU thread: set (unless the user set ``XLA_FLAGS``) before JAX is
#: first imported, which is when XLA reads them. A policy acts on one observation at a time
#: and training steps the env between updates, where a thread pool only adds waits.
XLA_ONE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def jax_on_one_thread() -> None:
    """Set ``XLA_FLAGS`` to :data:`XLA_ONE_THREAD` unless the user set it, or JAX is already
    imported (too late: XLA read its flags then)."""
    if "jax" not in sys.modules:
        os.environ.setdefault("XLA_FLAGS", XLA_ONE_THREAD)


def _algorithms(library: str) -> dict[str, type]:
    if library == "sb3":
        from sb3_contrib import TQC
        from stable_baselines3 import PPO, SAC, TD3

        return {"ppo": PPO, "sac": SAC, "td3": TD3, "tqc": TQC}
    defaults = ", ".join(a for a, lib in DEFAULT_LIBRARY.items() if lib == "sbx")
    require("jax", f"SBX (--library sbx, the default of {defaults}; --library sb3 needs no JAX)")
    jax_on_one_thread()
    import sbx

    return {"crossq": sbx.CrossQ, "ppo": sbx.PPO, "sac": sbx.SAC, "td3": sbx.TD3, "tqc": sbx.TQC}


#: Library -> algorithm name -> class, each library's made on first use.
ALGORITHMS: dict[str, dict[str, type]] = {}


def check_library(name: str, library: str) -> None:
    """ValueError unless ``library`` is one of :data:`LIBRARIES` with an algorithm ``name``."""
    if library not in LIBRARIES:
        raise ValueError(f"unknown library {library!r}; the libraries are {list(LIBRARIES)}")
    known = sorted({a for names in LIBRARY_ALGORITHMS.values() for a in names})
    if name not in known:
        raise ValueError(f"unknown algorithm {name!r}; known: {known}")
    if name not in LIBRARY_ALGORITHMS[library]:
        others = [lib for lib, names in LIBRARY_ALGORITHMS.items() if name in names]
        raise ValueError(
            f"{library} has no algorithm {name!r} (its algorithms are "
            f"{list(LIBRARY_ALGORITHMS[library])}); {name} is in {' and '.join(others)}: "
            f"use --library {others[0]}"
        )


def algorithm_class(name: str, library: str = "sb3") -> type:
    """The class of algorithm ``name`` in ``library`` (:data:`LIBRARY_ALGORITHMS`).

    Raises:
        ValueError: for an unknown library or algorithm, or one the library does not have.
        MissingExtraError: for ``sbx`` without the ``jax`` extra.
    """
    check_library(name, library)
    if library not in ALGORITHMS:
        ALGORITHMS[library] = _algorithms(library)
    return ALGORITHMS[library][name]


def default_library(name: str) -> str:
    """The library ``trav-env train`` uses for algorithm ``name`` when none is named
    (:data:`DEFAULT_LIBRARY`); SB3 where SBX is the default but the ``jax`` extra is not
    installed and the algorithm is in both (the run record names the library used)."""
    if name not in DEFAULT_LIBRARY:
        raise ValueError(f"unknown algorithm {name!r}; known: {sorted(DEFAULT_LIBRARY)}")
    library = DEFAULT_LIBRARY[name]
    if (
        library == "sbx"
        and name in LIBRARY_ALGORITHMS["sb3"]
        and importlib.util.find_spec("sbx") is None
    ):
        return "sb3"
    return library


# ---------------------------------------------------------------------- finding a file


def shipped_configs() -> list[str]:
    """The names of the package's config files (``ppo.yml``, ``reward_study/...``)."""
    return sorted(p.relative_to(HYPERPARAMS_DIR).as_posix() for p in HYPERPARAMS_DIR.rglob("*.yml"))


def resolve_config(config: str | os.PathLike[str]) -> Path:
    """The file a config names: a path (absolute, or relative to the working folder), else
    a name among the package's files, relative to :data:`HYPERPARAMS_DIR`
    (``reward_study/sac-geodesic-control-1.5.yml``; ``training/hyperparams/`` before the
    name, the repository's folder, is accepted too).

    Raises:
        FileNotFoundError: naming every place looked at, and the shipped names.
        ValueError: if the path is a folder.
    """
    given = Path(os.path.expanduser(os.fspath(config)))
    candidates = [given]
    if not given.is_absolute():
        name = given.parts
        for prefix in _REPO_PREFIXES:
            if name[: len(prefix)] == prefix and len(name) > len(prefix):
                name = name[len(prefix) :]
                break
        candidates.append(HYPERPARAMS_DIR.joinpath(*name))
    for candidate in candidates:
        if candidate.is_file():
            return Path(os.path.abspath(candidate))
    if given.is_dir():
        raise ValueError(f"config {str(given)!r} is a folder; give a YAML file")
    looked = ", ".join(repr(str(c)) for c in dict.fromkeys(candidates))
    raise FileNotFoundError(
        f"no hyperparameter file {os.fspath(config)!r}: looked at {looked}; the package's "
        f"configs are {', '.join(shipped_configs())}"
    )


def config_name(path: str | os.PathLike[str]) -> str:
    """How a run records its config: the package name of a package file (found again by
    :func:`resolve_config` in any install), the absolute path of any other."""
    path = Path(path).resolve()
    try:
        return path.relative_to(HYPERPARAMS_DIR).as_posix()
    except ValueError:
        return str(path)


# ---------------------------------------------------------------------- zoo values

_NAMES: dict[str, Any] = {"True": True, "False": False, "None": None}


def _resolve(node: ast.expr, text: str) -> Any:
    """Value of an expression made of literals, dict(...) calls and ``nn.<Module>``."""
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, (ast.List, ast.Tuple)):
        items = [_resolve(e, text) for e in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)
    if isinstance(node, ast.Dict):
        if any(k is None for k in node.keys):
            raise ValueError(f"{text!r}: '**' is not read here")
        return {
            _resolve(k, text): _resolve(v, text)  # type: ignore[arg-type]
            for k, v in zip(node.keys, node.values, strict=True)
        }
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        operand = _resolve(node.operand, text)
        if isinstance(operand, bool) or not isinstance(operand, (int, float)):
            raise ValueError(f"{text!r}: '-' of a non-number")
        return -operand
    if isinstance(node, ast.Name) and node.id in _NAMES:
        return _NAMES[node.id]
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict":
        if node.args or any(kw.arg is None for kw in node.keywords):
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
    if key in _SCHEDULES and isinstance(value, str):
        text = value[4:] if value.startswith("lin_") else value
        try:
            number = float(text)
        except ValueError:
            raise ValueError(f"{key} {value!r} is neither a number nor lin_<number>") from None
        if not math.isfinite(number) or number <= 0:
            raise ValueError(f"{key} {value!r} must be a finite positive number")
        return _linear(number) if value.startswith("lin_") else number
    if key == "replay_buffer_class" and isinstance(value, str):
        from stable_baselines3 import HerReplayBuffer

        if value != "HerReplayBuffer":
            raise ValueError(f"replay_buffer_class {value!r}: only HerReplayBuffer is known")
        return HerReplayBuffer
    if key in _EVALUATED and isinstance(value, str):
        try:
            tree = ast.parse(value, mode="eval")
            return _resolve(tree.body, value)
        except SyntaxError as err:
            raise ValueError(f"{key}: cannot read {value[:80]!r} ({err.msg})") from None
        except (RecursionError, MemoryError):
            raise ValueError(f"{key}: {value[:80]!r}... is nested too deeply to read") from None
        except ValueError as err:
            raise ValueError(f"{key}: {err}") from None
    return value


def _linear(start: float) -> Callable[[float], float]:
    """The zoo's ``lin_<x>``: ``x * progress_remaining``."""

    def schedule(progress_remaining: float) -> float:
        return progress_remaining * start

    schedule.zoo_value = f"lin_{start}"  # type: ignore[attr-defined]
    schedule.start = start  # type: ignore[attr-defined]
    return schedule


# ---------------------------------------------------------------------- value checks


class _Bad(ValueError):
    """A value out of its range: the message says what it must be."""


def _integer(value: Any, low: int, high: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            value = int(value)  # 2e6 as YAML writes it
        else:
            raise _Bad("must be an integer")
    value = int(value)
    if value < low or (high is not None and value > high):
        raise _Bad(f"must be an integer in [{low}, {high}]" if high else f"must be >= {low}")
    return value


def _real(value: Any, low: float, high: float = math.inf, *, open_low: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _Bad("must be a number")
    value = float(value)
    if not math.isfinite(value):
        raise _Bad("must be a finite number")
    if value < low or (open_low and value == low) or value > high:
        left = "(" if open_low else "["
        right = "]" if math.isfinite(high) else ")"
        raise _Bad(f"must lie in {left}{low}, {high if math.isfinite(high) else 'inf'}{right}")
    return value


def _flag(value: Any) -> bool:
    if not isinstance(value, bool):
        raise _Bad("must be true or false")
    return value


def _mapping(value: Any) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise _Bad("must be a mapping")
    if not all(isinstance(k, str) for k in value):
        raise _Bad("must have string keys")
    return dict(value)


def _positive_schedule(value: Any) -> Any:
    if callable(value) and hasattr(value, "start"):
        return value  # lin_<x>, checked by parse_value
    return _real(value, 0.0, open_low=True)


def _optional(check: Callable[[Any], Any]) -> Callable[[Any], Any]:
    return lambda value: None if value is None else check(value)


def _train_freq(value: Any) -> Any:
    if isinstance(value, (list, tuple)):
        if len(value) != 2:
            raise _Bad("must be an integer or [integer, 'step' | 'episode']")
        unit = value[1]
        if unit not in ("step", "episode"):
            raise _Bad(f"has the unit {unit!r}; the units are 'step' and 'episode'")
        return (_integer(value[0], 1), unit)  # a tuple, as SB3 needs
    return _integer(value, 1)


def _gradient_steps(value: Any) -> int:
    steps = _integer(value, -1)
    if steps == 0:
        raise _Bad("must be >= 1, or -1 (as many as the steps collected); 0 never trains")
    return steps


def _sac_ent_coef(value: Any) -> Any:
    if isinstance(value, str):
        if value == "auto":
            return value
        if value.startswith("auto_"):
            try:
                initial = float(value[5:])
            except ValueError:
                raise _Bad("must be a number >= 0, 'auto' or 'auto_<initial value>'") from None
            if math.isfinite(initial) and initial > 0:
                return value
        raise _Bad("must be a number >= 0, 'auto' or 'auto_<initial value > 0>'")
    return _real(value, 0.0)


def _target_entropy(value: Any) -> Any:
    return value if value == "auto" else _real(value, -math.inf)


def _never(why: str) -> Callable[[Any], Any]:
    def check(value: Any) -> Any:
        if value is not None:
            raise _Bad(why)
        return value

    return check


def _her_class(value: Any) -> Any:
    if value is None:
        return value
    from stable_baselines3 import HerReplayBuffer

    if value is not HerReplayBuffer:
        raise _Bad("must be HerReplayBuffer (by name) or null")
    return value


def _noise_std(value: Any) -> Any:
    if isinstance(value, (list, tuple)):
        return [_real(v, 0.0) for v in value]
    return _real(value, 0.0)


#: Key -> check of the algorithms' arguments (each returns the value as SB3 takes it).
_CHECKS: dict[str, Callable[[Any], Any]] = {
    "learning_rate": _positive_schedule,
    "clip_range": _positive_schedule,
    "clip_range_vf": _optional(_positive_schedule),
    "n_steps": lambda v: _integer(v, 1),
    "batch_size": lambda v: _integer(v, 1),
    "n_epochs": lambda v: _integer(v, 1),
    "gamma": lambda v: _real(v, 0.0, 1.0, open_low=True),
    "gae_lambda": lambda v: _real(v, 0.0, 1.0),
    "normalize_advantage": _flag,
    "vf_coef": lambda v: _real(v, 0.0),
    "max_grad_norm": lambda v: _real(v, 0.0, open_low=True),
    "use_sde": _flag,
    "sde_sample_freq": lambda v: _integer(v, -1),
    "rollout_buffer_class": _never("is not read here: a class cannot be named in YAML"),
    "rollout_buffer_kwargs": _optional(_mapping),
    "target_kl": _optional(lambda v: _real(v, 0.0, open_low=True)),
    "stats_window_size": lambda v: _integer(v, 1),
    "buffer_size": lambda v: _integer(v, 1),
    "learning_starts": lambda v: _integer(v, 0),
    "tau": lambda v: _real(v, 0.0, 1.0, open_low=True),
    "train_freq": _train_freq,
    "gradient_steps": _gradient_steps,
    "action_noise": _never(
        "is set by the zoo's keys noise_type ('normal' or 'ornstein-uhlenbeck') and noise_std"
    ),
    "replay_buffer_class": _her_class,
    "replay_buffer_kwargs": _optional(_mapping),
    "optimize_memory_usage": _flag,
    "target_update_interval": lambda v: _integer(v, 1),
    "target_entropy": _target_entropy,
    "use_sde_at_warmup": _flag,
    "policy_delay": lambda v: _integer(v, 1),
    "target_policy_noise": lambda v: _real(v, 0.0),
    "target_noise_clip": lambda v: _real(v, 0.0),
    "top_quantiles_to_drop_per_net": lambda v: _integer(v, 0),
    "noise_std": _noise_std,
    "qf_learning_rate": _optional(lambda v: _real(v, 0.0, open_low=True)),
    "param_resets": _optional(lambda v: _widths(v)),
}
#: PPO's ``ent_coef`` is a number; SAC's, TQC's and CrossQ's may be learnt (``auto``).
_ENT_COEF = {
    "ppo": lambda v: _real(v, 0.0),
    "sac": _sac_ent_coef,
    "tqc": _sac_ent_coef,
    "crossq": _sac_ent_coef,
}


def _optimizer_class(value: Any) -> Any:
    import torch

    if not (isinstance(value, type) and issubclass(value, torch.optim.Optimizer)):
        raise _Bad("must be a torch optimizer class")
    return value


def _features_extractor_class(value: Any) -> Any:
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    if not (isinstance(value, type) and issubclass(value, BaseFeaturesExtractor)):
        raise _Bad("must be a subclass of SB3's BaseFeaturesExtractor")
    return value


def _activation(value: Any) -> Any:
    if not (isinstance(value, type) and issubclass(value, nn.Module)):
        raise _Bad("must be a torch.nn module class, such as nn.ReLU or nn.Tanh")
    return value


#: The zoo's activation names (``torch.nn`` classes) and SBX's flax functions of the same
#: maths.
_FLAX_ACTIVATIONS = {
    "ReLU": "relu",
    "Tanh": "tanh",
    "ELU": "elu",
    "GELU": "gelu",
    "SiLU": "silu",
    "LeakyReLU": "leaky_relu",
    "Sigmoid": "sigmoid",
    "Softplus": "softplus",
    "SELU": "selu",
}


def _flax_activation(value: Any) -> Any:
    """An activation for SBX: the flax function of the zoo's ``nn.<Name>``."""
    name = value.__name__ if isinstance(value, type) else None
    if name not in _FLAX_ACTIVATIONS:
        raise _Bad(
            "must be one of the activations SBX takes: "
            + ", ".join(f"nn.{n} (flax.linen.{f})" for n, f in _FLAX_ACTIVATIONS.items())
        )
    import flax.linen

    return getattr(flax.linen, _FLAX_ACTIVATIONS[name])


def _widths(value: Any) -> list[int]:
    if not isinstance(value, (list, tuple)):
        raise _Bad("must be a list of layer widths")
    return [_integer(width, 1) for width in value]


def _net_arch(algo: str) -> Callable[[Any], Any]:
    heads = ("pi", "vf") if algo == "ppo" else ("pi", "qf")

    def check(value: Any) -> Any:
        if isinstance(value, Mapping):
            unknown = sorted(map(str, set(value) - set(heads)))
            if unknown:
                raise _Bad(f"has unknown head(s) {unknown}; the heads are {list(heads)}")
            return {head: _widths(widths) for head, widths in value.items()}
        try:
            return _widths(value)
        except _Bad:
            raise _Bad(
                f"must be a list of positive layer widths, or dict({heads[0]}=[...], "
                f"{heads[1]}=[...])"
            ) from None

    return check


def _policy_checks(algo: str, library: str = "sb3") -> dict[str, Callable[[Any], Any]]:
    """Checks of the policy's ``policy_kwargs`` (the keys the table names; any other key the
    constructor takes passes as is)."""
    if library == "sbx":
        classes = _never("is not read here: a class cannot be named in YAML")
        return {
            **_policy_checks(algo),
            "activation_fn": _flax_activation,
            "optimizer_class": classes,
            "features_extractor_class": classes,
            "actor_class": classes,
            "critic_class": classes,
            "vector_critic_class": classes,
            "dropout_rate": _optional(lambda v: _real(v, 0.0, 1.0)),
            "layer_norm": _flag,
            "batch_norm": _flag,
            "batch_norm_actor": _flag,
            "batch_norm_momentum": lambda v: _real(v, 0.0, 1.0),
            "renorm_warmup_steps": lambda v: _integer(v, 0),
        }
    return {
        "net_arch": _net_arch(algo),
        "activation_fn": _activation,
        "ortho_init": _flag,
        "use_sde": _flag,
        "log_std_init": lambda v: _real(v, -math.inf),
        "full_std": _flag,
        "use_expln": _flag,
        "squash_output": _flag,
        "clip_mean": lambda v: _real(v, 0.0, open_low=True),
        "features_extractor_class": _features_extractor_class,
        "features_extractor_kwargs": _optional(_mapping),
        "share_features_extractor": _flag,
        "normalize_images": _flag,
        "optimizer_class": _optimizer_class,
        "optimizer_kwargs": _optional(_mapping),
        "n_critics": lambda v: _integer(v, 1),
        "n_quantiles": lambda v: _integer(v, 1),
    }


def _strings(value: Any) -> list[str]:
    if isinstance(value, str) or not isinstance(value, (list, tuple)):
        raise _Bad("must be a list of names")
    if not all(isinstance(v, str) for v in value):
        raise _Bad("must be a list of names (strings)")
    return list(value)


#: ``VecNormalize``'s keyword arguments, checked.
_NORMALIZE_CHECKS: dict[str, Callable[[Any], Any]] = {
    "training": _flag,
    "norm_obs": _flag,
    "norm_reward": _flag,
    "clip_obs": lambda v: _real(v, 0.0, open_low=True),
    "clip_reward": lambda v: _real(v, 0.0, open_low=True),
    "gamma": lambda v: _real(v, 0.0, 1.0, open_low=True),
    "epsilon": lambda v: _real(v, 0.0, open_low=True),
    "norm_obs_keys": _optional(_strings),
}
#: HerReplayBuffer's keyword arguments, checked.
_HER_CHECKS: dict[str, Callable[[Any], Any]] = {
    "n_sampled_goal": lambda v: _integer(v, 1),
    "copy_info_dict": _flag,
    "handle_timeout_termination": _flag,
}
_GOAL_STRATEGIES = ("future", "final", "episode")


def _parameters(function: Callable[..., Any], skip: Iterable[str]) -> list[str]:
    names = inspect.signature(function).parameters
    return [n for n in names if n not in {"self", *skip} and names[n].kind.name != "VAR_KEYWORD"]


@dataclass
class Hyperparams:
    """The settings of one (algorithm, env id) from a zoo file.

    Attributes:
        algo: the algorithm's name.
        library: the library whose classes the settings are for (:data:`LIBRARIES`).
        env_id: the env id the settings are for.
        n_timesteps: training steps.
        policy: the policy name (``MlpPolicy``, ...).
        n_envs: parallel environments.
        normalize: ``VecNormalize`` keyword arguments (``None``: no normalisation).
        env_kwargs: the env's configuration keys.
        monitor_kwargs: ``VecMonitor`` keyword arguments (``info_keywords``).
        algo_kwargs: the algorithm's constructor arguments (parsed).
        noise: the zoo's action noise, ``(noise_type, noise_std)``, or ``None``.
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
    noise: tuple[str, Any] | None = None
    raw: dict[str, Any] = field(default_factory=dict)
    source: str = ""
    library: str = "sb3"

    @property
    def where(self) -> str:
        """``<file> [<env id>]``, how errors name the settings."""
        return f"{self.source} [{self.env_id}]"


def _read_document(path: Path) -> Any:
    try:
        return yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not a YAML file ({err})") from None
    except RecursionError:
        raise ValueError(f"{path}: the YAML is nested too deeply to read") from None


def _check(where: str, key: str, value: Any, check: Callable[[Any], Any]) -> Any:
    try:
        return check(value)
    except _Bad as err:
        raise ValueError(f"{where}: {key} {_shown(value)} {err}") from None


def _shown(value: Any) -> str:
    if isinstance(value, type) and issubclass(value, nn.Module):
        return f"nn.{value.__name__}"  # as the zoo's files name it
    text = getattr(value, "zoo_value", None) or repr(value)
    return text if len(text) <= 80 else f"{text[:80]}... ({len(text)} characters)"


def load_hyperparams(
    algo: str, env_id: str, path: str | os.PathLike[str] | None = None, library: str = "sb3"
) -> Hyperparams:
    """The settings of ``algo`` on ``env_id`` from ``path`` (a path or a package name,
    :func:`resolve_config`; default the package's ``<algo>.yml``), checked (module doc)
    against the classes of ``library`` (:data:`LIBRARIES`).

    Raises:
        FileNotFoundError: for a missing file (naming where it was looked for).
        ValueError: naming the file, env id, key and value, for a file that is not YAML, an
            env id it does not have, an unknown key (the zoo's keys and the algorithm's
            arguments are known) or a value of the wrong type or out of its range; for an
            algorithm ``library`` does not have.
        MissingExtraError: for ``sbx`` without the ``jax`` extra.
    """
    cls = algorithm_class(algo, library)
    path = resolve_config(path if path is not None else f"{algo}.yml")
    document = _read_document(path)
    if not isinstance(document, Mapping):
        raise ValueError(f"{path}: expected a mapping of env ids to settings")
    short = env_id.split(":")[-1]
    entry = document.get(short, document.get("default"))
    if entry is None:
        raise ValueError(f"{path}: no settings for {short!r} (has {sorted(map(str, document))})")
    if not isinstance(entry, Mapping):
        raise ValueError(f"{path}: the settings of {short!r} must be a mapping")
    where = f"{path} [{short}]"
    if not all(isinstance(key, str) for key in entry):
        bad = [key for key in entry if not isinstance(key, str)]
        raise ValueError(f"{where}: keys must be names, got {bad!r}")
    accepted = set(_parameters(cls.__init__, ("policy",)))
    for key, why in _SET_BY_TRAIN.items():
        if key in entry:
            raise ValueError(f"{where}: {key} is not a setting of the file ({why})")
    unknown = sorted(set(entry) - _ZOO_KEYS - accepted)
    if unknown:
        raise ValueError(
            f"{where}: unknown key(s) {_with_values(entry, unknown)}; the zoo's keys and "
            f"{_qualified(cls)}'s arguments are "
            f"{sorted(_ZOO_KEYS - set(_UNSUPPORTED) | accepted - set(_SET_BY_TRAIN))}"
        )
    for key in _UNSUPPORTED:
        if key in entry:
            raise ValueError(f"{where}: {key!r} is a zoo key trav-env train does not support")
    values = {}
    for key, value in entry.items():
        try:
            values[key] = parse_value(key, value)
        except ValueError as err:
            raise ValueError(f"{where}: {err}") from None
    params = Hyperparams(
        algo=algo,
        env_id=short,
        n_timesteps=_check(
            where, "n_timesteps", values.get("n_timesteps"), lambda v: _integer(v, 1, MAX_TIMESTEPS)
        ),
        policy=_check(where, "policy", values.get("policy"), lambda v: _policy_name(cls, v)),
        n_envs=_check(where, "n_envs", values.get("n_envs", 1), lambda v: _integer(v, 1, MAX_ENVS)),
        raw=dict(entry),
        source=str(path),
        library=library,
    )
    normalize = values.get("normalize", False)
    if normalize is True:
        normalize = {}
    if normalize is not False and normalize is not None:
        normalize = _check(where, "normalize", normalize, _mapping_or_flag)
        params.normalize = _keyed(where, "normalize", normalize, _NORMALIZE_CHECKS, "VecNormalize")
    params.env_kwargs = _check(where, "env_kwargs", values.get("env_kwargs", {}), _mapping)
    monitor = _check(where, "monitor_kwargs", values.get("monitor_kwargs", {}), _mapping)
    params.monitor_kwargs = _keyed(
        where,
        "monitor_kwargs",
        monitor,
        {"info_keywords": lambda v: tuple(_strings(v))},  # a tuple, as VecMonitor takes
        "trav-env's VecMonitor",
    )
    params.noise = _noise(where, algo, values)
    algo_kwargs = {}
    for key, value in values.items():
        if key in _ZOO_KEYS:
            continue
        check = _ENT_COEF.get(algo, _ENT_COEF["ppo"]) if key == "ent_coef" else _CHECKS.get(key)
        algo_kwargs[key] = value if check is None else _check(where, key, value, check)
    _check_together(where, algo, params, algo_kwargs)
    params.algo_kwargs = algo_kwargs
    return params


def _mapping_or_flag(value: Any) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise _Bad("must be true, false or a mapping of VecNormalize's arguments")
    return _mapping(value)


def _keyed(
    where: str,
    key: str,
    value: Mapping[str, Any],
    checks: Mapping[str, Callable[[Any], Any]],
    owner: str,
    known: Iterable[str] | None = None,
) -> dict[str, Any]:
    """``value`` with each entry checked; ValueError for a key ``owner`` does not take."""
    known = set(checks) if known is None else set(known)
    unknown = sorted(set(value) - known)
    if unknown:
        raise ValueError(
            f"{where}: {key} has unknown key(s) {_with_values(value, unknown)}; {owner} takes "
            f"{sorted(known)}"
        )
    return {
        name: _check(where, f"{key}.{name}", item, checks[name]) if name in checks else item
        for name, item in value.items()
    }


def _with_values(mapping: Mapping[str, Any], keys: Iterable[str]) -> str:
    """``key=value, ...`` of ``keys`` in ``mapping``, each value as an error shows it."""
    return ", ".join(f"{key}={_shown(mapping[key])}" for key in keys)


#: How errors name the library a class comes from.
_LIBRARY_NAMES = {"stable_baselines3": "SB3", "sb3_contrib": "sb3-contrib", "sbx": "SBX"}


def _qualified(cls: type) -> str:
    """A class with its library: ``SAC (SBX)``, ``TQC (sb3-contrib)``."""
    top = cls.__module__.split(".")[0]
    return f"{cls.__name__} ({_LIBRARY_NAMES.get(top, top)})"


def _policy_name(cls: type, value: Any) -> str:
    if not isinstance(value, str):
        raise _Bad("must be a policy name")
    if value == "CnnPolicy":
        raise _Bad(
            "is for image observations; trav-env's observations are vectors: use MlpPolicy "
            "(MultiInputPolicy for obs_mode: goal)"
        )
    known = sorted(k for k in cls.policy_aliases if k != "CnnPolicy")
    if value not in known:
        raise _Bad(f"is not one of {_qualified(cls)}'s policies {known}")
    return value


def _noise(where: str, algo: str, values: Mapping[str, Any]) -> tuple[str, Any] | None:
    """The zoo's ``noise_type`` and ``noise_std``, checked."""
    if "noise_type" not in values and "noise_std" not in values:
        return None
    if algo == "ppo":
        raise ValueError(f"{where}: noise_type and noise_std are for off-policy algorithms")
    noise_type = values.get("noise_type")
    if noise_type not in NOISE_TYPES:
        raise ValueError(
            f"{where}: noise_type {_shown(noise_type)} is not one of {list(NOISE_TYPES)}"
        )
    if "noise_std" not in values:
        raise ValueError(f"{where}: noise_type {noise_type!r} needs noise_std")
    return noise_type, _check(where, "noise_std", values["noise_std"], _noise_std)


def _check_together(where: str, algo: str, params: Hyperparams, kwargs: dict[str, Any]) -> None:
    """The checks of one key against another (SB3's assertions, with names)."""
    cls = algorithm_class(algo, params.library)
    policy_class = cls.policy_aliases[params.policy]
    policy_kwargs = _check(where, "policy_kwargs", kwargs.get("policy_kwargs") or {}, _mapping)
    if "policy_kwargs" in kwargs:
        skip = ("observation_space", "action_space", "lr_schedule")
        kwargs["policy_kwargs"] = _keyed(
            where,
            "policy_kwargs",
            policy_kwargs,
            _policy_checks(algo, params.library),
            f"{params.policy} of {_qualified(cls)}",
            known=_parameters(policy_class.__init__, skip),
        )
    if algo == "ppo" and kwargs.get("normalize_advantage", True):
        batch_size = kwargs.get("batch_size", 64)
        if batch_size < 2:
            raise ValueError(
                f"{where}: batch_size must be >= 2 with normalize_advantage (the default), "
                f"got {batch_size}"
            )
        if kwargs.get("n_steps", 2048) * params.n_envs < 2:
            raise ValueError(
                f"{where}: n_steps * n_envs must be >= 2 with normalize_advantage (the "
                f"default), got n_steps {kwargs.get('n_steps')} and n_envs {params.n_envs}"
            )
    train_freq = kwargs.get("train_freq")
    if isinstance(train_freq, tuple) and train_freq[1] == "episode" and params.n_envs != 1:
        raise ValueError(
            f"{where}: train_freq {list(train_freq)} counts episodes, which needs n_envs: 1 "
            f"(got {params.n_envs})"
        )
    if algo == "tqc":
        drop = kwargs.get("top_quantiles_to_drop_per_net", 2)
        quantiles = (kwargs.get("policy_kwargs") or {}).get("n_quantiles", 25)
        if drop >= quantiles:
            raise ValueError(
                f"{where}: top_quantiles_to_drop_per_net must be below n_quantiles "
                f"({quantiles}), got {drop}"
            )
    buffer_kwargs = kwargs.get("replay_buffer_kwargs") or {}
    if kwargs.get("replay_buffer_class") is not None:
        her = dict(_HER_CHECKS, goal_selection_strategy=_goal_strategy)
        kwargs["replay_buffer_kwargs"] = _keyed(
            where, "replay_buffer_kwargs", buffer_kwargs, her, "HerReplayBuffer"
        )
    elif buffer_kwargs:
        kwargs["replay_buffer_kwargs"] = _keyed(
            where,
            "replay_buffer_kwargs",
            buffer_kwargs,
            {"handle_timeout_termination": _flag},
            "ReplayBuffer",
        )
    if kwargs.get("optimize_memory_usage") and buffer_kwargs.get(
        "handle_timeout_termination", True
    ):
        raise ValueError(
            f"{where}: optimize_memory_usage: true needs replay_buffer_kwargs "
            '"dict(handle_timeout_termination=False)" (SB3\'s replay buffer cannot do both)'
        )


def _goal_strategy(value: Any) -> str:
    if value not in _GOAL_STRATEGIES:
        raise _Bad(f"must be one of {list(_GOAL_STRATEGIES)}")
    return value


# ---------------------------------------------------------------------- against the env


def physical_memory() -> int | None:
    """The machine's memory in bytes (``None`` where the system does not say)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def _space_bytes(space: Any) -> int:
    """Bytes of one element of a Box (or of a Dict of Boxes) as SB3's buffers store it."""
    from gymnasium import spaces

    if isinstance(space, spaces.Dict):
        return sum(_space_bytes(s) for s in space.spaces.values())
    return math.prod(space.shape) * np.dtype(space.dtype).itemsize


def _space_size(space: Any) -> int:
    from gymnasium import spaces

    if isinstance(space, spaces.Dict):
        return sum(_space_size(s) for s in space.spaces.values())
    return math.prod(space.shape)


def _network_parameters(inputs: int, widths: list[int], outputs: int) -> int:
    sizes = [inputs, *widths, outputs]
    return sum((a + 1) * b for a, b in itertools.pairwise(sizes))


def memory_estimate(params: Hyperparams, observation_space: Any, action_space: Any) -> dict:
    """Bytes that the run's buffers and networks need at least, by part
    (``rollout buffer``/``replay buffer``, ``networks``: weights, gradients and Adam's two
    moments, target networks included)."""
    kwargs = params.algo_kwargs
    obs, act = _space_bytes(observation_space), _space_bytes(action_space)
    parts = {}
    if params.algo == "ppo":
        # observations, actions and 6 float32 columns per step (rewards, returns, values...)
        steps = kwargs.get("n_steps", 2048) * params.n_envs
        parts["rollout buffer"] = steps * (obs + act + 6 * 4)
    else:
        copies = 1 if kwargs.get("optimize_memory_usage") else 2
        # observations (and next observations), actions, rewards, dones, timeouts
        parts["replay buffer"] = kwargs.get("buffer_size", 1_000_000) * (copies * obs + act + 12)
    arch = (kwargs.get("policy_kwargs") or {}).get("net_arch", [64, 64])
    if isinstance(arch, Mapping):
        actor, critic = arch.get("pi", []), arch.get("vf", arch.get("qf", []))
    else:
        actor = critic = list(arch)
    n_obs, n_act = _space_size(observation_space), _space_size(action_space)
    if params.algo == "ppo":
        count = _network_parameters(n_obs, actor, n_act) + _network_parameters(n_obs, critic, 1)
        count += n_act  # the Gaussian's log standard deviations
    else:
        n_critics = (kwargs.get("policy_kwargs") or {}).get("n_critics", 2)
        outputs = (kwargs.get("policy_kwargs") or {}).get("n_quantiles", 1)
        actors = 2 if params.algo == "td3" else 1  # TD3 keeps a target actor
        critics = 1 if params.algo == "crossq" else 2  # CrossQ keeps no target critics
        count = actors * _network_parameters(n_obs, actor, 2 * n_act)
        count += critics * n_critics * _network_parameters(n_obs + n_act, critic, outputs)
    parts["networks"] = 4 * 4 * count  # float32 weights, gradients, 2 Adam moments
    return parts


def check_against_env(
    params: Hyperparams,
    observation_space: Any,
    action_space: Any,
    info_keys: Iterable[str],
    memory: int | None = None,
) -> None:
    """The checks of the settings that need the env: the policy for its observation space,
    ``monitor_kwargs``' ``info_keywords`` among ``info_keys`` (what the training env's info
    has when an episode ends), ``noise_std``'s length, HER's goal observations, and the
    memory the buffers and networks need (:func:`memory_estimate`) against ``memory``
    (bytes; default the machine's, :func:`physical_memory`).

    Raises:
        ValueError: naming the file, the key and the value.
    """
    from gymnasium import spaces

    where = params.where
    goal_mode = isinstance(observation_space, spaces.Dict)
    cls = algorithm_class(params.algo, params.library)
    if goal_mode and "MultiInputPolicy" not in cls.policy_aliases:
        raise ValueError(
            f"{where}: {_qualified(cls)} has no policy for the env's dict observations "
            "(obs_mode: goal); use --library sb3"
        )
    if goal_mode and params.policy != "MultiInputPolicy":
        raise ValueError(
            f"{where}: policy {params.policy!r} cannot read the env's dict observations "
            f"(obs_mode: goal); use MultiInputPolicy"
        )
    if not goal_mode and params.policy == "MultiInputPolicy":
        raise ValueError(
            f"{where}: policy 'MultiInputPolicy' is for dict observations (obs_mode: goal); "
            "the env's observations are a vector: use MlpPolicy"
        )
    kwargs = params.algo_kwargs
    if kwargs.get("replay_buffer_class") is not None and not goal_mode:
        raise ValueError(
            f"{where}: replay_buffer_class HerReplayBuffer needs goal observations "
            "(env_kwargs obs_mode: goal)"
        )
    if goal_mode and params.algo != "ppo" and kwargs.get("n_steps", 1) > 1:
        raise ValueError(
            f"{where}: n_steps {kwargs['n_steps']} (n-step returns) does not work with dict "
            "observations (obs_mode: goal); use n_steps: 1"
        )
    if goal_mode and kwargs.get("optimize_memory_usage"):
        raise ValueError(
            f"{where}: optimize_memory_usage does not work with dict observations (obs_mode: goal)"
        )
    known = set(info_keys)
    keywords = params.monitor_kwargs.get("info_keywords", ())
    missing = [k for k in keywords if k not in known]
    if missing:
        raise ValueError(
            f"{where}: monitor_kwargs info_keywords {missing} are not in the info of an "
            f"episode's end, which has {sorted(known)}"
        )
    noise_std = None if params.noise is None else params.noise[1]
    if isinstance(noise_std, list) and len(noise_std) != _space_size(action_space):
        raise ValueError(
            f"{where}: noise_std {params.noise[1]} needs one value per action "
            f"({_space_size(action_space)})"
        )
    memory = physical_memory() if memory is None else memory
    if memory is None:
        return
    parts = memory_estimate(params, observation_space, action_space)
    total = sum(parts.values())
    if total > memory:
        detail = ", ".join(f"{name} {_gib(size)} GiB" for name, size in parts.items())
        culprit = max(parts, key=parts.get)  # type: ignore[arg-type]
        key = {
            "replay buffer": f"buffer_size {kwargs.get('buffer_size', 1_000_000)}",
            "rollout buffer": f"n_steps {kwargs.get('n_steps', 2048)} x n_envs {params.n_envs}",
            "networks": "policy_kwargs net_arch "
            f"{(kwargs.get('policy_kwargs') or {}).get('net_arch', [64, 64])}",
        }[culprit]
        raise ValueError(
            f"{where}: {key} needs about {_gib(total)} GiB ({detail}), more than the "
            f"machine's {_gib(memory)} GiB of memory"
        )


def _gib(size: int) -> str:
    """``size`` bytes in GiB, to 3 digits (a power of two beyond a float's range)."""
    return f"{size / 2**30:.3g}" if size < 2**1000 else f"2^{size.bit_length() - 31}"
