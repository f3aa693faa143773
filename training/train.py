"""Training with Stable-Baselines3 (sb3-contrib for TQC) or SBX (JAX): ``trav-env train``.

:func:`train` reads the settings of an algorithm on an env from a zoo-format file
(:mod:`trav_env.training.hyperparams`), makes the model with the chosen library's class
(``library``: ``sb3`` or ``sbx``; by default the faster one for the algorithm,
:data:`~trav_env.training.hyperparams.DEFAULT_LIBRARY`), builds the training env (the
native batched env, :mod:`trav_env.training.vec_env`, on the ``train`` terrain split;
``VecMonitor``; ``VecNormalize`` if asked), evaluates on ``val`` terrains as it goes
(:class:`SeededEvalCallback`, which re-seeds the same validation episodes every time),
checkpoints at rollout boundaries and writes rl-baselines3-zoo's layout::

    <out>/<algo>/<env>_<n>/
        <env>.zip               final model          best_model.zip   best on val
        evaluations.npz         val curve (timesteps, results, ep_lengths, successes)
        <env>/config.yml        the settings         <env>/args.yml   the command's arguments
        <env>/vecnormalize.pkl  normalisation statistics (if any)
        run.json                library, seed, terrain splits, env config, versions, timings
        tb/                     TensorBoard          checkpoints/     for --resume

The settings are checked, and the env, the model and an ``init_from`` policy made, before
the run folder is: a refused run leaves nothing behind (a failure while the folder is
first written removes what the run created, and only that). Every file is written
atomically (models, statistics, ``evaluations.npz``, checkpoints): a run killed while it
saves leaves the previous file, or none, never half of one.

Training runs torch and JAX on one thread each: the networks are small, so a thread pool
only adds waits, and on a machine shared with other processes it makes an SB3 SAC run many
times slower (a 100k-step run that takes 16 minutes alone took hours beside other jobs).

A checkpoint holds the model, the training env (its episodes in flight and generators),
the normalisation, the callbacks' counters and the random generators' states, so
:func:`resume` continues to the same result as an uninterrupted run of the same seed (to
within SB3's own determinism; an SBX model's JAX key is kept too).

:func:`train_seeds` trains several seeds of one config as parallel jobs, on local worker
processes or on Ray (:func:`~trav_env.training.backends.map_tasks`), each a run of its own
(``<env>_<n>``, numbered in seed order), with the same results on either backend.

A run started from a cloned policy (``init_from``) first warms its critic up
(:class:`CriticWarmup`): for its first ``critic_warmup_steps`` timesteps (by default
:data:`CRITIC_WARMUP_ROLLOUTS` rollouts' worth) the actor is frozen and only the value
function learns, so that the first policy updates follow advantages of a critic fitted to
the clone, not of a random one.
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import random
import shutil
import subprocess
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor, VecNormalize

import trav_env  # noqa: F401  (registers the environments)
from trav_env.baselines import gym_id
from trav_env.fileio import atomic_write
from trav_env.suites import SPLITS, validation_terrains
from trav_env.training.hyperparams import (
    LIBRARIES,
    MAX_TIMESTEPS,
    Hyperparams,
    algorithm_class,
    check_against_env,
    check_library,
    config_name,
    default_library,
    load_hyperparams,
)
from trav_env.training.imitation import load_cloned_policy
from trav_env.training.vec_env import EPISODE_END_KEYS, make_native_vec_env

__all__ = [
    "CriticWarmup",
    "SeededEvalCallback",
    "parse_seeds",
    "resume",
    "run_directory",
    "save_model",
    "save_statistics",
    "train",
    "train_seeds",
    "training_model",
]

#: The seed of the validation episodes of every evaluation during training.
VALIDATION_SEED = 0
_CHECKPOINTS = "checkpoints"
#: The normalisation statistics of ``best_model.zip``, in ``<run>/<env>/``.
BEST_STATISTICS = "best_vecnormalize.pkl"
#: The rollouts (each ``n_steps`` in every env) of a run from ``init_from`` in which only
#: the critic learns, unless ``critic_warmup_steps`` says otherwise.
CRITIC_WARMUP_ROLLOUTS = 3


class SeededEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` on the same validation episodes every time (the eval env is
    re-seeded before each evaluation), so the curve compares like with like.

    ``evaluations.npz`` is written atomically (SB3 writes it in place): to a hidden file
    beside it, which then replaces it."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if self.log_path is not None:
            folder, name = os.path.split(self.log_path)
            self.final_log = Path(folder) / f"{name}.npz"
            self.log_path = os.path.join(folder, f".{name}.partial")

    def _on_step(self) -> bool:
        evaluating = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
        if evaluating:
            self.eval_env.seed(VALIDATION_SEED)
        result = super()._on_step()
        if evaluating and self.log_path is not None:
            os.replace(f"{self.log_path}.npz", self.final_log)
        return result

    def state(self) -> dict[str, Any]:
        """What a checkpoint keeps of the callback."""
        return {
            "n_calls": self.n_calls,
            "best_mean_reward": self.best_mean_reward,
            "last_mean_reward": self.last_mean_reward,
            "evaluations_results": self.evaluations_results,
            "evaluations_timesteps": self.evaluations_timesteps,
            "evaluations_length": self.evaluations_length,
            "evaluations_successes": self.evaluations_successes,
        }

    def restore(self, state: Mapping[str, Any]) -> None:
        for key, value in state.items():
            setattr(self, key, value)


class SaveBest(BaseCallback):
    """On a new best evaluation, saves the model as ``best_model.zip`` and the training
    env's ``VecNormalize`` statistics beside it (the final ``vecnormalize.pkl`` is the last
    model's), each atomically."""

    def __init__(self, model_path: Path, statistics_path: Path) -> None:
        super().__init__()
        self.model_path = model_path
        self.statistics_path = statistics_path

    def _on_step(self) -> bool:
        if self.model is None:
            return True
        save_model(self.model, self.model_path)
        normalize = self.model.get_vec_normalize_env()
        if normalize is not None:
            save_statistics(normalize, self.statistics_path)
        return True


def save_model(model: BaseAlgorithm, path: str | Path) -> None:
    """``model.save(path)``, atomically: a reader (or a run killed while saving) sees the
    old file or the new one, never half of one."""
    atomic_write(Path(path), model.save)


def save_statistics(normalize: VecNormalize, path: str | Path) -> None:
    """``VecNormalize.save(path)`` (a pickle of the wrapper, without its env), atomically."""
    atomic_write(Path(path), lambda handle: pickle.dump(normalize, handle))


class Checkpoints(BaseCallback):
    """Saves a resumable checkpoint every ``every`` steps, at the start of a rollout (after
    the previous update, so nothing is in flight but the envs' episodes)."""

    def __init__(self, run_dir: Path, every: int, evaluation: SeededEvalCallback) -> None:
        super().__init__()
        self.run_dir = run_dir
        self.every = int(every)
        self.evaluation = evaluation
        self.last = 0

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        if self.every > 0 and self.num_timesteps - self.last >= self.every:
            save_checkpoint(self.model, self.run_dir, self.evaluation, self)
            self.last = self.num_timesteps


def source_commit() -> str | None:
    """The git commit of the package's source when it runs from a git checkout (``+dirty``
    appended when files differ from it), else None (an installed release: its version is
    recorded beside)."""
    source = Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=source, capture_output=True, text=True, timeout=10
        )
        if head.returncode != 0:
            return None
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=source,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    dirty = "+dirty" if status.returncode == 0 and status.stdout.strip() else ""
    return head.stdout.strip() + dirty


def _actor_parameters(policy: ActorCriticPolicy) -> list[torch.nn.Parameter]:
    """The parameters of ``policy``'s actor: its features extractor (shared with the
    critic unless ``share_features_extractor`` is off), ``mlp_extractor.policy_net``,
    ``action_net`` and ``log_std`` (a Gaussian's; a categorical policy has none)."""
    modules = (policy.pi_features_extractor, policy.mlp_extractor.policy_net, policy.action_net)
    parameters = [p for module in modules for p in module.parameters()]
    log_std = getattr(policy, "log_std", None)
    if isinstance(log_std, torch.nn.Parameter):
        parameters.append(log_std)
    return parameters


class CriticWarmup(BaseCallback):
    """Only the value function of an on-policy model learns from the rollouts that start
    before ``steps`` timesteps: at each rollout's start the actor's parameters (its
    features extractor, ``mlp_extractor.policy_net``, ``action_net``, ``log_std``) are
    frozen (``requires_grad`` off) while the model's ``num_timesteps`` is below ``steps``
    and released from then on (the warm-up is rounded up to whole rollouts); they are
    released when training ends too. The state is the model's step count alone, so a
    resumed run freezes as the uninterrupted one."""

    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = int(steps)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        self._train_actor(self.model.num_timesteps >= self.steps)

    def _on_training_end(self) -> None:
        self._train_actor(True)

    def _train_actor(self, trains: bool) -> None:
        for parameter in _actor_parameters(self.model.policy):
            parameter.requires_grad_(trains)


def run_directory(out: Path, algo: str, env_id: str) -> Path:
    """The zoo's next free ``<out>/<algo>/<env>_<n>`` (``n`` from 1)."""
    base = Path(out) / algo
    n = 1
    while (base / f"{env_id}_{n}").exists():
        n += 1
    return base / f"{env_id}_{n}"


def _claim_run_directory(out: Path, algo: str, env_id: str) -> tuple[Path, list[Path]]:
    """Create the next free run folder (:func:`run_directory`; a folder another run takes
    meanwhile is skipped); returns it and the folders this call created, outermost first."""
    created = [p for p in (Path(out), Path(out) / algo) if not p.exists()]
    (Path(out) / algo).mkdir(parents=True, exist_ok=True)
    while True:
        run_dir = run_directory(out, algo, env_id)
        try:
            run_dir.mkdir()
        except FileExistsError:
            continue
        return run_dir, [*created, run_dir]


def _remove_created(created: list[Path]) -> None:
    """Remove the folders a refused run created: its run folder with what it holds, the
    parent folders if they are still empty (another run may have written there)."""
    shutil.rmtree(created[-1], ignore_errors=True)
    for folder in reversed(created[:-1]):
        try:
            folder.rmdir()
        except OSError:
            break


def _training_env(params: Hyperparams, seed: int) -> VecEnv:
    env_id = gym_id(params.env_id)
    venv: VecEnv = make_native_vec_env(env_id, params.n_envs, **params.env_kwargs)
    info_keywords = tuple(params.monitor_kwargs.get("info_keywords", ("is_success",)))
    venv = VecMonitor(venv, info_keywords=info_keywords)
    if params.normalize is not None:
        venv = VecNormalize(venv, **params.normalize)
    venv.seed(seed)
    return venv


def _eval_env(params: Hyperparams) -> VecEnv:
    env_id = gym_id(params.env_id)
    # the validation split's episodes of the training terrains, not the training pool's
    terrains = validation_terrains(params.env_kwargs.get("terrain_seeds", "train"))
    kwargs = {**params.env_kwargs, "terrain_seeds": terrains, "episode_pool": None}
    # wrapped as the training env (VecMonitor, then VecNormalize): SB3 syncs the statistics
    venv: VecEnv = VecMonitor(DummyVecEnv([lambda: gym.make(env_id, **kwargs)]))
    if params.normalize is not None:
        venv = VecNormalize(venv, training=False, norm_reward=False, **_obs_only(params.normalize))
    return venv


def _obs_only(normalize: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in normalize.items() if k not in ("norm_reward", "training")}


def _write_yaml(path: Path, data: Any) -> None:
    text = yaml.safe_dump(data, sort_keys=False).encode()
    atomic_write(path, lambda handle: handle.write(text))


def _write_json(path: Path, data: Any) -> None:
    text = json.dumps(data, indent=1, default=str).encode()
    atomic_write(path, lambda handle: handle.write(text))


def _yaml_safe(value: Any) -> Any:
    """``value`` with schedules and classes as the zoo's strings (for config.yml)."""
    if isinstance(value, dict):
        return {k: _yaml_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_yaml_safe(v) for v in value]
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    if isinstance(value, range):
        return [value.start, value.stop]
    return getattr(value, "zoo_value", getattr(value, "__name__", repr(value)))


def train(
    algo: str,
    env_id: str,
    *,
    config: str | Path | None = None,
    seed: int = 0,
    timesteps: int | None = None,
    out: str | Path = "runs",
    eval_freq: int = 10_000,
    eval_episodes: int = 20,
    checkpoint_freq: int = 50_000,
    init_from: str | None = None,
    critic_warmup_steps: int | None = None,
    progress: bool = True,
    verbose: int = 0,
    library: str | None = None,
    run_dir: str | Path | None = None,
) -> Path:
    """Train ``algo`` on ``env_id`` with the settings of ``config`` (default the package's
    file); returns the run folder (module doc).

    Everything is checked, and the env, the model and the ``init_from`` policy are made,
    before the run folder is: a refused run leaves no folder behind.

    Args:
        algo: ``ppo``, ``sac``, ``td3``, ``tqc`` or ``crossq`` (SBX only).
        env_id: ``TravNav-v1`` or ``TravTrack-v1``.
        config: a zoo-format YAML file, or the name of one of the package's
            (``reward_study/sac-geodesic-control-1.5.yml``;
            :func:`~trav_env.training.hyperparams.resolve_config`).
        seed: the training seed (model, envs).
        timesteps: overrides the file's ``n_timesteps``.
        out: the parent folder of the zoo layout.
        eval_freq, eval_episodes: evaluation on ``val`` every ``eval_freq`` steps (in all
            envs), ``eval_episodes`` episodes; 0 turns it off.
        checkpoint_freq: steps between checkpoints (0: none).
        init_from: ``bc:PATH``, a behaviour-cloned policy (:mod:`trav_env.training.imitation`)
            whose weights and observation statistics start the training.
        critic_warmup_steps: timesteps at the start in which only the value function
            learns (:class:`CriticWarmup`; rounded up to whole rollouts); a positive value
            needs ``init_from`` and an on-policy algorithm. Default: with ``init_from`` and
            an on-policy algorithm :data:`CRITIC_WARMUP_ROLLOUTS` rollouts
            (``3 * n_steps * n_envs``), else 0.
        progress: show a progress bar.
        verbose: SB3's verbosity.
        library: ``sb3`` or ``sbx`` (default
            :func:`~trav_env.training.hyperparams.default_library` of ``algo``; ``sb3``
            with ``init_from``, a torch policy).
        run_dir: an empty folder made for this run (by :func:`train_seeds`), used instead
            of the next free ``<out>/<algo>/<env>_<n>`` and removed if the run is refused.

    Raises:
        ValueError: for a bad setting, a library without ``algo``, a bad ``init_from`` or
            ``critic_warmup_steps`` (before any folder is made).
        FileNotFoundError: for a missing config or ``init_from`` file.
        MissingExtraError: for ``library="sbx"`` without the ``jax`` extra.
    """
    try:
        params = _checked_params(
            algo,
            env_id,
            config,
            library,
            timesteps,
            eval_freq,
            eval_episodes,
            checkpoint_freq,
            init_from,
        )
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**31:
            raise ValueError(f"seed must be an integer in [0, 2^31), got {seed!r}")
        _check_critic_warmup(critic_warmup_steps, params, init_from)
        if init_from is not None and params.library != "sb3":
            raise ValueError(
                f"init_from {init_from!r} starts a torch policy: it needs library 'sb3', got "
                f"{params.library!r}"
            )
        cloned = _read_init_from(init_from) if init_from is not None else None
        set_random_seed(seed)
        env = _training_env(params, seed)
        model = _make_model(params, env, seed, verbose)
        if cloned is not None:
            _initialise(model, env, *cloned)
        warmup = _critic_warmup(critic_warmup_steps, model, init_from)
        eval_env = _eval_env(params)
    except BaseException:
        if run_dir is not None:
            _remove_created([Path(run_dir)])
        raise
    if run_dir is None:
        run_dir, created = _claim_run_directory(Path(out), algo, params.env_id)
    else:
        run_dir, created = Path(run_dir), [Path(run_dir)]
    model.tensorboard_log = str(run_dir / "tb")
    try:
        (run_dir / params.env_id).mkdir()
        _write_yaml(run_dir / params.env_id / "config.yml", _yaml_safe(params.raw))
        _write_yaml(
            run_dir / params.env_id / "args.yml",
            {
                "algo": algo,
                "library": params.library,
                "env": params.env_id,
                "seed": seed,
                "n_timesteps": params.n_timesteps,
                "conf_file": config_name(params.source),
                "eval_freq": eval_freq,
                "eval_episodes": eval_episodes,
                "init_from": init_from,
                "critic_warmup_steps": warmup,
            },
        )
        record = {
            "algo": algo,
            "library": params.library,
            "library_version": _library_version(params.library),
            "env_id": params.env_id,
            "seed": seed,
            "n_timesteps": params.n_timesteps,
            "hyperparams": config_name(params.source),
            "env_kwargs": _yaml_safe(params.env_kwargs),
            "env_config": _yaml_safe(env.get_attr("config")[0]),
            "terrain_splits": {"train": str(SPLITS["train"]), "val": str(SPLITS["val"])},
            "trav_env_version": version("trav-env"),
            "commit": source_commit(),
            "eval_freq": eval_freq,
            "eval_episodes": eval_episodes,
            "checkpoint_freq": checkpoint_freq,
            "init_from": init_from,
            "critic_warmup_steps": warmup,
        }
        _write_json(run_dir / "run.json", record)
    except BaseException:
        _remove_created(created)
        raise
    _learn(
        model,
        run_dir,
        params,
        eval_freq,
        eval_episodes,
        checkpoint_freq,
        progress,
        None,
        eval_env,
        warmup,
    )
    return run_dir


def _library_version(library: str) -> str:
    """The installed version of ``library``'s package (``stable-baselines3``, ``sbx-rl``)."""
    return version({"sb3": "stable-baselines3", "sbx": "sbx-rl"}[library])


def _checked_params(
    algo: str,
    env_id: str,
    config: str | Path | None,
    library: str | None,
    timesteps: int | None,
    eval_freq: int,
    eval_episodes: int,
    checkpoint_freq: int,
    init_from: str | None = None,
) -> Hyperparams:
    """The run's settings, checked (the file's, the counts', and against the env)."""
    if library is None:
        # a cloned policy is a torch one: SB3 takes it
        library = "sb3" if init_from is not None else default_library(algo)
    check_library(algo, library)
    params = load_hyperparams(algo, env_id, config, library)
    if timesteps is not None:
        if (
            isinstance(timesteps, bool)
            or not isinstance(timesteps, int)
            or not 1 <= timesteps <= MAX_TIMESTEPS
        ):
            raise ValueError(f"timesteps must be an integer in [1, 1e9], got {timesteps!r}")
        params.n_timesteps = timesteps
    for name, value in (
        ("eval_freq", eval_freq),
        ("eval_episodes", eval_episodes),
        ("checkpoint_freq", checkpoint_freq),
    ):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    _check_env(params)
    return params


def _check_critic_warmup(
    critic_warmup_steps: int | None, params: Hyperparams, init_from: str | None
) -> None:
    """``critic_warmup_steps`` (``None``: the default) checked: an integer in
    ``[0, MAX_TIMESTEPS]``, and a positive one only for an on-policy algorithm started from
    ``init_from`` (the actor it keeps)."""
    if critic_warmup_steps is None:
        return
    value = critic_warmup_steps
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_TIMESTEPS:
        raise ValueError(f"critic_warmup_steps must be an integer in [0, 1e9], got {value!r}")
    if value == 0:
        return
    if not issubclass(algorithm_class(params.algo, params.library), OnPolicyAlgorithm):
        raise ValueError(
            f"critic_warmup_steps {value} trains an on-policy critic alone: it needs an "
            f"on-policy algorithm (ppo), got {params.algo!r}"
        )
    if init_from is None:
        raise ValueError(
            f"critic_warmup_steps {value} keeps the actor of a cloned policy while the "
            "critic learns: it needs init_from (bc:PATH)"
        )


def _critic_warmup(
    critic_warmup_steps: int | None, model: BaseAlgorithm, init_from: str | None
) -> int:
    """The run's warm-up steps: ``critic_warmup_steps``, or by default
    :data:`CRITIC_WARMUP_ROLLOUTS` rollouts of an on-policy ``model`` from ``init_from``."""
    if critic_warmup_steps is not None:
        return critic_warmup_steps
    if init_from is None or not isinstance(model, OnPolicyAlgorithm):
        return 0
    return CRITIC_WARMUP_ROLLOUTS * model.n_steps * model.n_envs


def _episode_info_keys(env: gym.Env) -> set[str]:
    """The keys of a training env's info at an episode's end (:mod:`~trav_env.training.vec_env`:
    the episode-end keys; every key of the env's info in goal mode, where each step's info
    is built)."""
    keys = {*EPISODE_END_KEYS, "terminal_observation", "TimeLimit.truncated"}
    if isinstance(env.observation_space, gym.spaces.Dict):
        env.reset(seed=0)
        _, _, _, _, info = env.step(np.zeros(env.action_space.shape, env.action_space.dtype))
        keys |= set(info)
    return keys


def _check_env(params: Hyperparams) -> None:
    """The env config (the env's own checks) and the settings that depend on the env
    (:func:`~trav_env.training.hyperparams.check_against_env`)."""
    env = gym.make(gym_id(params.env_id), **params.env_kwargs)
    try:
        check_against_env(params, env.observation_space, env.action_space, _episode_info_keys(env))
    finally:
        env.close()


def _action_noise(params: Hyperparams, env: VecEnv) -> Any:
    """The zoo's ``noise_type``/``noise_std`` as SB3's action noise (``None`` without)."""
    if params.noise is None:
        return None
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    noise_type, std = params.noise
    n_actions = int(np.prod(env.action_space.shape))
    sigma = np.asarray(std, dtype=np.float64) * np.ones(n_actions)
    noise_class = NormalActionNoise if noise_type == "normal" else OrnsteinUhlenbeckActionNoise
    return noise_class(mean=np.zeros(n_actions), sigma=sigma)


def _make_model(params: Hyperparams, env: VecEnv, seed: int, verbose: int) -> BaseAlgorithm:
    """The algorithm's model on ``env``; anything the library still refuses is a ValueError
    naming the file."""
    cls = algorithm_class(params.algo, params.library)
    kwargs = dict(params.algo_kwargs)
    noise = _action_noise(params, env)
    if noise is not None:
        kwargs["action_noise"] = noise
    try:
        return cls(params.policy, env, seed=seed, device="cpu", verbose=verbose, **kwargs)
    except (AssertionError, TypeError, ValueError, OverflowError, MemoryError, RuntimeError) as err:
        raise ValueError(
            f"{params.where}: {cls.__name__} refused the settings ({type(err).__name__}: {err})"
        ) from None


def training_model(params: Hyperparams, seed: int, verbose: int = 0) -> BaseAlgorithm:
    """The model :func:`train` makes for ``params`` and ``seed``, on the same training env
    (no run folder, no callbacks): what ``trav-env bench train`` times."""
    set_random_seed(seed)
    return _make_model(params, _training_env(params, seed), seed, verbose)


def _callbacks(
    run_dir: Path,
    params: Hyperparams,
    eval_freq: int,
    eval_episodes: int,
    checkpoint_freq: int,
    eval_env: VecEnv,
    critic_warmup_steps: int = 0,
) -> tuple[CallbackList, SeededEvalCallback, Checkpoints]:
    evaluation = SeededEvalCallback(
        eval_env,
        n_eval_episodes=max(eval_episodes, 1),
        eval_freq=max(eval_freq // params.n_envs, 1) if eval_freq else 0,
        log_path=str(run_dir),
        best_model_save_path=None,  # SaveBest saves it (atomically)
        callback_on_new_best=SaveBest(
            run_dir / "best_model.zip", run_dir / params.env_id / BEST_STATISTICS
        ),
        deterministic=True,
        verbose=0,
    )
    checkpoints = Checkpoints(run_dir, checkpoint_freq, evaluation)
    callbacks: list[BaseCallback] = [evaluation, checkpoints]
    if critic_warmup_steps > 0:
        callbacks.append(CriticWarmup(critic_warmup_steps))
    return CallbackList(callbacks), evaluation, checkpoints


def _learn(
    model: BaseAlgorithm,
    run_dir: Path,
    params: Hyperparams,
    eval_freq: int,
    eval_episodes: int,
    checkpoint_freq: int,
    progress: bool,
    restored: Mapping[str, Any] | None,
    eval_env: VecEnv,
    critic_warmup_steps: int = 0,
) -> None:
    callbacks, evaluation, checkpoints = _callbacks(
        run_dir, params, eval_freq, eval_episodes, checkpoint_freq, eval_env, critic_warmup_steps
    )
    if restored is not None:
        evaluation.restore(restored["evaluation"])
        checkpoints.last = restored["checkpoint_last"]
    started = time.perf_counter()
    with _torch_threads(1):
        model.learn(
            total_timesteps=params.n_timesteps - model.num_timesteps,
            callback=callbacks,
            reset_num_timesteps=restored is None,
            progress_bar=progress,
            tb_log_name="run",
        )
    save_model(model, run_dir / f"{params.env_id}.zip")
    normalize = model.get_vec_normalize_env()
    if normalize is not None:
        save_statistics(normalize, run_dir / params.env_id / "vecnormalize.pkl")
    summary = json.loads((run_dir / "run.json").read_text())
    summary.setdefault("train_seconds", []).append(time.perf_counter() - started)
    summary["num_timesteps"] = int(model.num_timesteps)
    _write_json(run_dir / "run.json", summary)


def save_checkpoint(
    model: BaseAlgorithm, run_dir: Path, evaluation: SeededEvalCallback, checkpoints: Checkpoints
) -> Path:
    """Write a resumable checkpoint of ``model`` in ``run_dir/checkpoints``; its path. Each
    file is written atomically, the state last: a checkpoint without its state is skipped
    by :func:`resume`."""
    folder = run_dir / _CHECKPOINTS
    folder.mkdir(exist_ok=True)
    steps = int(model.num_timesteps)
    stem = folder / f"checkpoint_{steps:010d}"
    save_model(model, f"{stem}.zip")
    if isinstance(model, OffPolicyAlgorithm):
        atomic_write(Path(f"{stem}_replay.pkl"), model.save_replay_buffer)
    state = {
        "env": _env_state(model.get_env()),
        "evaluation": evaluation.state(),
        "checkpoint_last": steps,
        "rng": {
            "torch": torch.get_rng_state(),
            "numpy": np.random.get_state(),  # noqa: NPY002  (SB3 samples from it)
            "python": random.getstate(),
            # an SBX model's JAX key (its loader re-makes it from the seed)
            "jax": None if getattr(model, "key", None) is None else np.asarray(model.key),
        },
        "num_timesteps": steps,
    }
    payload = pickle.dumps(state)
    atomic_write(Path(f"{stem}_state.pkl"), lambda handle: handle.write(payload))
    return Path(f"{stem}.zip")


def _env_state(env: VecEnv) -> dict[str, Any]:
    """The training env stack (``[VecNormalize](VecMonitor(NativeVecEnv))``) as picklable
    data: SB3's wrappers hold unpicklable class attributes, and ``VecNormalize`` drops its
    running returns when pickled, so each layer's state is kept apart."""
    normalize = env if isinstance(env, VecNormalize) else None
    monitor = normalize.venv if normalize is not None else env
    if not isinstance(monitor, VecMonitor):
        raise ValueError(f"cannot checkpoint a training env stack with {type(monitor).__name__}")
    return {
        "native": monitor.venv,
        "monitor": {
            "info_keywords": monitor.info_keywords,
            "episode_returns": monitor.episode_returns,
            "episode_lengths": monitor.episode_lengths,
            "episode_count": monitor.episode_count,
            "t_start": monitor.t_start,
        },
        "normalize": normalize,
        "returns": None if normalize is None else normalize.returns.copy(),
    }


def _restore_env(state: Mapping[str, Any]) -> VecEnv:
    saved = state["monitor"]
    monitor = VecMonitor(state["native"], info_keywords=saved["info_keywords"])
    for key in ("episode_returns", "episode_lengths", "episode_count", "t_start"):
        setattr(monitor, key, saved[key])
    normalize = state["normalize"]
    if normalize is None:
        return monitor
    normalize.set_venv(monitor)
    normalize.returns = state["returns"]
    return normalize


#: The keys of ``run.json`` that :func:`resume` reads, and their types.
_RECORD_KEYS = {
    "algo": str,
    "env_id": str,
    "hyperparams": str,
    "n_timesteps": int,
    "eval_freq": int,
    "eval_episodes": int,
    "checkpoint_freq": int,
}
#: The keys of a checkpoint's state.
_STATE_KEYS = ("env", "evaluation", "checkpoint_last", "rng", "num_timesteps")


def _read_record(run_dir: Path) -> dict[str, Any]:
    """``run_dir/run.json``, checked for what :func:`resume` reads."""
    path = run_dir / "run.json"
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"{run_dir}: not a trav-env run folder ({err})") from None
    if not isinstance(record, dict):
        raise ValueError(f"{path}: expected a JSON object, got a {type(record).__name__}")
    missing = sorted(k for k in _RECORD_KEYS if k not in record)
    if missing:
        raise ValueError(f"{path}: missing key(s) {missing} of a trav-env run")
    for key, kind in _RECORD_KEYS.items():
        value = record[key]
        if isinstance(value, bool) or not isinstance(value, kind):
            raise ValueError(f"{path}: {key} must be a {kind.__name__}, got {value!r}")
    warmup = record.get("critic_warmup_steps", 0)  # runs recorded before the warm-up had none
    if isinstance(warmup, bool) or not isinstance(warmup, int) or warmup < 0:
        raise ValueError(
            f"{path}: critic_warmup_steps must be a non-negative integer, got {warmup!r}"
        )
    if record.get("library", "sb3") not in LIBRARIES:
        raise ValueError(
            f"{path}: library must be one of {list(LIBRARIES)}, got {record['library']!r}"
        )
    return record


def resume(run_dir: str | Path, progress: bool = True) -> Path:
    """Continue the run in ``run_dir`` from its last checkpoint to its ``n_timesteps``.

    Raises:
        ValueError: if ``run_dir`` is not a run folder (no ``run.json``, or one that is not
            a JSON object with the keys a run writes) or has no intact checkpoint.
    """
    run_dir = Path(run_dir)
    record = _read_record(run_dir)
    states = sorted((run_dir / _CHECKPOINTS).glob("checkpoint_*_state.pkl"))
    if not states:
        raise ValueError(f"{run_dir}: no checkpoint to resume from")
    last = states[-1]
    stem = str(last)[: -len("_state.pkl")]
    try:
        state = pickle.loads(last.read_bytes())
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError, ImportError) as err:
        raise ValueError(f"{last}: a corrupt checkpoint ({err})") from None
    if not isinstance(state, dict) or any(k not in state for k in _STATE_KEYS):
        raise ValueError(f"{last}: a corrupt checkpoint (not a trav-env checkpoint's state)")
    library = record.get("library", "sb3")  # runs recorded before SBX were SB3's
    params = load_hyperparams(record["algo"], record["env_id"], record["hyperparams"], library)
    params.n_timesteps = record["n_timesteps"]
    cls = algorithm_class(record["algo"], library)
    env = _restore_env(state["env"])
    model = cls.load(
        f"{stem}.zip",
        env=env,
        device="cpu",
        tensorboard_log=str(run_dir / "tb"),
        force_reset=False,  # continue the episodes in flight, as the run would have
    )
    if isinstance(model, OffPolicyAlgorithm):
        model.load_replay_buffer(f"{stem}_replay.pkl")
    torch.set_rng_state(state["rng"]["torch"])
    np.random.set_state(state["rng"]["numpy"])  # noqa: NPY002
    random.setstate(state["rng"]["python"])
    if state["rng"].get("jax") is not None:
        import jax.numpy as jnp

        model.key = jnp.asarray(state["rng"]["jax"])
    _learn(
        model,
        run_dir,
        params,
        record["eval_freq"],
        record["eval_episodes"],
        record["checkpoint_freq"],
        progress,
        state,
        _eval_env(params),
        record.get("critic_warmup_steps", 0),
    )
    return run_dir


def _read_init_from(init_from: str) -> tuple[ActorCriticPolicy, RunningMeanStd, str]:
    """The cloned policy of ``bc:PATH`` (an SB3 PPO zip with its observation statistics,
    :func:`~trav_env.training.imitation.load_cloned_policy`): ``(policy, obs_rms, path)``."""
    kind, _, path = str(init_from).partition(":")
    if kind != "bc" or not path:
        raise ValueError(f"init_from must be 'bc:PATH', got {init_from!r}")
    policy, obs_rms = load_cloned_policy(path)
    return policy, obs_rms, path


def _initialise(
    model: BaseAlgorithm,
    env: VecEnv,
    policy: ActorCriticPolicy,
    obs_rms: RunningMeanStd,
    path: str,
) -> None:
    """Start ``model`` from a behaviour-cloned policy: its weights (all of them, the
    critic's too) and its observation statistics, as the training env's."""
    try:
        model.policy.load_state_dict(policy.state_dict())
    except RuntimeError as err:
        raise ValueError(
            f"{path}: the cloned policy does not fit {type(model).__name__}'s ({_brief(str(err))})"
        ) from None
    if isinstance(env, VecNormalize):
        env.obs_rms = obs_rms


def _brief(text: str, limit: int = 300) -> str:
    """``text`` on one line, cut at ``limit`` characters."""
    line = " ".join(part.strip() for part in text.splitlines() if part.strip())
    return line if len(line) <= limit else f"{line[:limit]}..."


# ---------------------------------------------------------------------- several seeds

#: Most seeds of one ``train_seeds`` call.
MAX_SEEDS = 1000


def parse_seeds(text: str) -> list[int]:
    """Seeds written ``1-5`` (both ends in), ``1,3,5`` or both (``1-3,7``), in the order
    written.

    Raises:
        ValueError: naming the bad part: not an integer, a range that runs backwards, a
            seed outside ``[0, 2^31)``, a seed named twice, or more than
            :data:`MAX_SEEDS` seeds.
    """
    seeds: list[int] = []
    for part in str(text).split(","):
        low, dash, high = part.strip().partition("-")
        try:
            first = int(low)
            last = int(high) if dash else first
        except ValueError:
            raise ValueError(
                f"--seeds {text!r}: {part.strip()!r} is not a seed or a range such as 1-5"
            ) from None
        if last < first:
            raise ValueError(f"--seeds {text!r}: the range {part.strip()!r} runs backwards")
        for seed in (first, last):
            if not 0 <= seed < 2**31:
                raise ValueError(f"--seeds {text!r}: seed {seed} is outside [0, 2^31)")
        if len(seeds) + last - first + 1 > MAX_SEEDS:
            raise ValueError(f"--seeds {text!r}: more than {MAX_SEEDS} seeds")
        for seed in range(first, last + 1):
            if seed in seeds:
                raise ValueError(f"--seeds {text!r}: seed {seed} is named twice")
            seeds.append(seed)
    return seeds


@dataclass(frozen=True)
class SeedRun:
    """One seed's job of :func:`train_seeds`, and what it made.

    Attributes:
        seed: the training seed.
        run_dir: its run folder.
        seconds: the job's wall time (set when it finished).
        val_success: the last evaluation's success rate on ``val`` (``None`` without).
    """

    seed: int
    run_dir: Path
    seconds: float | None = None
    val_success: float | None = None


@dataclass(frozen=True)
class _SeedJob:
    algo: str
    env_id: str
    seed: int
    run_dir: str
    kwargs: tuple[tuple[str, Any], ...]


@contextlib.contextmanager
def _torch_threads(count: int) -> Iterator[None]:
    """Torch on ``count`` intra-op threads within, the process's count restored after."""
    threads = torch.get_num_threads()
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _train_seed(job: _SeedJob) -> SeedRun:
    """A seed's run, in this process or a worker."""
    start = time.perf_counter()
    run_dir = train(job.algo, job.env_id, seed=job.seed, run_dir=job.run_dir, **dict(job.kwargs))
    success = None
    evaluations = run_dir / "evaluations.npz"
    if evaluations.is_file():
        with np.load(evaluations) as data:
            if len(data["successes"]):
                success = float(np.mean(data["successes"][-1]))
    return SeedRun(job.seed, run_dir, time.perf_counter() - start, success)


def train_seeds(
    algo: str,
    env_id: str,
    seeds: Sequence[int],
    *,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
    num_cpus: int | None = None,
    on_done: Callable[[SeedRun], None] | None = None,
    config: str | Path | None = None,
    library: str | None = None,
    timesteps: int | None = None,
    out: str | Path = "runs",
    eval_freq: int = 10_000,
    eval_episodes: int = 20,
    checkpoint_freq: int = 50_000,
    init_from: str | None = None,
    critic_warmup_steps: int | None = None,
) -> list[SeedRun]:
    """Train ``algo`` on ``env_id`` once per seed of ``seeds``, as parallel jobs
    (:func:`~trav_env.training.backends.map_tasks`), each a :func:`train` run of its own
    in the zoo layout; returns them in the order of ``seeds``.

    The settings are checked once, then the run folders are claimed in the order of
    ``seeds`` (``<out>/<algo>/<env>_<n>``, the next free numbers, safe against other runs
    claiming at the same time), so a seed's folder does not depend on which job starts
    first. Each job is the run :func:`train` makes of its seed (torch and JAX on one
    thread), so a seed gives the same weights on any backend and number of workers. When
    a job fails (or on Ctrl-C), the others are ended and the error raised; the folders of
    jobs that had not started are removed, those of ended jobs keep their checkpoints
    (:func:`resume` continues them).

    Args:
        backend, workers, address, num_cpus: where the jobs run (``local`` with ``workers``
            processes, or ``ray``: a local Ray of ``num_cpus`` CPUs, or the cluster at
            ``address``, whose workers must see ``out``).
        on_done: called with each seed's :class:`SeedRun` as it finishes (in this process).
        others: as :func:`train`.

    Raises:
        ValueError: for an empty or repeated seed list, a seed out of range, a bad backend
            option (``address``/``num_cpus`` without Ray, ``workers < 1``, an address where
            no Ray cluster answers), or any of :func:`train`'s, before a folder is made.
    """
    from trav_env.training.backends import check_backend, map_tasks

    seeds = list(seeds)
    if not seeds:
        raise ValueError("seeds: give at least one seed")
    for seed in seeds:
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**31:
            raise ValueError(f"seeds: each seed must be an integer in [0, 2^31), got {seed!r}")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds: a seed is named twice in {seeds}")
    if backend != "ray":
        for option, value in (("address", address), ("num_cpus", num_cpus)):
            if value is not None:
                raise ValueError(f"{option} is an option of the ray backend, got {value!r}")
    check_backend(backend, workers, address)  # a Ray address answers, before any folder
    params = _checked_params(
        algo,
        env_id,
        config,
        library,
        timesteps,
        eval_freq,
        eval_episodes,
        checkpoint_freq,
        init_from,
    )
    _check_critic_warmup(critic_warmup_steps, params, init_from)
    if init_from is not None:
        if params.library != "sb3":
            raise ValueError(
                f"init_from {init_from!r} starts a torch policy: it needs library 'sb3', got "
                f"{params.library!r}"
            )
        _read_init_from(init_from)
    kwargs = {
        "config": config,
        "library": params.library,
        "timesteps": timesteps,
        "eval_freq": eval_freq,
        "eval_episodes": eval_episodes,
        "checkpoint_freq": checkpoint_freq,
        "init_from": init_from,
        "critic_warmup_steps": critic_warmup_steps,
        "progress": False,
    }
    claimed: list[Path] = []
    parents: list[Path] = []
    try:
        for _ in seeds:
            run_dir, created = _claim_run_directory(Path(out), algo, params.env_id)
            parents += [p for p in created[:-1] if p not in parents]
            claimed.append(run_dir)
    except BaseException:
        _remove_unstarted(claimed, parents)
        raise
    jobs = [
        _SeedJob(algo, params.env_id, seed, str(run_dir), tuple(kwargs.items()))
        for seed, run_dir in zip(seeds, claimed, strict=True)
    ]
    try:
        return map_tasks(
            _train_seed,
            jobs,
            backend=backend,
            workers=workers,
            address=address,
            num_cpus=num_cpus,
            chunk_size=1,
            progress=False,
            description="seeds",
            on_result=None if on_done is None else lambda _job, run: on_done(run),
        )
    except BaseException:
        _remove_unstarted(claimed, parents)
        raise


def _remove_unstarted(claimed: list[Path], parents: list[Path]) -> None:
    """Remove the claimed run folders that are still empty (their jobs never started), then
    the parent folders made for them if nothing else is in them."""
    for folder in claimed:
        with contextlib.suppress(OSError):
            folder.rmdir()  # only if empty
    for folder in reversed(parents):
        try:
            folder.rmdir()
        except OSError:
            break
