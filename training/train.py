"""Training with Stable-Baselines3 (sb3-contrib for TQC): ``trav-env train``.

:func:`train` reads the settings of an algorithm on an env from a zoo-format file
(:mod:`trav_env.training.hyperparams`), builds the training env (the native batched env,
:mod:`trav_env.training.vec_env`, on the ``train`` terrain split; ``VecMonitor``; ``VecNormalize``
if asked), evaluates on ``val`` terrains as it goes (:class:`SeededEvalCallback`, which
re-seeds the same validation episodes every time), checkpoints at rollout boundaries and
writes rl-baselines3-zoo's layout::

    <out>/<algo>/<env>_<n>/
        <env>.zip               final model          best_model.zip   best on val
        evaluations.npz         val curve (timesteps, results, ep_lengths, successes)
        <env>/config.yml        the settings         <env>/args.yml   the command's arguments
        <env>/vecnormalize.pkl  normalisation statistics (if any)
        run.json                seed, terrain splits, env config, package version, timings
        tb/                     TensorBoard          checkpoints/     for --resume

A checkpoint holds the model, the training env (its episodes in flight and generators),
the normalisation, the callbacks' counters and the random generators' states, so
:func:`resume` continues to the same result as an uninterrupted run of the same seed (to
within SB3's own determinism).
"""

from __future__ import annotations

import json
import pickle
import random
import time
from collections.abc import Mapping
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
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor, VecNormalize

import trav_env  # noqa: F401  (registers the environments)
from trav_env.baselines import gym_id
from trav_env.fileio import atomic_write
from trav_env.suites import SPLITS
from trav_env.training.hyperparams import Hyperparams, algorithm_class, load_hyperparams
from trav_env.training.imitation import load_cloned_policy
from trav_env.training.vec_env import make_native_vec_env

__all__ = ["SeededEvalCallback", "resume", "run_directory", "train"]

#: The seed of the validation episodes of every evaluation during training.
VALIDATION_SEED = 0
_CHECKPOINTS = "checkpoints"
#: The normalisation statistics of ``best_model.zip``, in ``<run>/<env>/``.
BEST_STATISTICS = "best_vecnormalize.pkl"


class SeededEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` on the same validation episodes every time (the eval env is
    re-seeded before each evaluation), so the curve compares like with like."""

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            self.eval_env.seed(VALIDATION_SEED)
        return super()._on_step()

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


class SaveBestStatistics(BaseCallback):
    """On a new best evaluation, saves the training env's ``VecNormalize`` statistics next
    to ``best_model.zip`` (the final ``vecnormalize.pkl`` is the last model's)."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = path

    def _on_step(self) -> bool:
        normalize = self.model.get_vec_normalize_env() if self.model is not None else None
        if normalize is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            normalize.save(str(self.path))
        return True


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


def run_directory(out: Path, algo: str, env_id: str) -> Path:
    """The zoo's next free ``<out>/<algo>/<env>_<n>`` (``n`` from 1)."""
    base = Path(out) / algo
    n = 1
    while (base / f"{env_id}_{n}").exists():
        n += 1
    return base / f"{env_id}_{n}"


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
    # the val suite's episodes, not the training pool's
    kwargs = {**params.env_kwargs, "terrain_seeds": "val", "episode_pool": None}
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
    progress: bool = True,
    verbose: int = 0,
) -> Path:
    """Train ``algo`` on ``env_id`` with the settings of ``config`` (default the package's
    file); returns the run folder (module doc).

    Args:
        algo: ``ppo``, ``sac``, ``td3`` or ``tqc``.
        env_id: ``TravNav-v1`` or ``TravTrack-v1``.
        config: a zoo-format YAML file.
        seed: the training seed (model, envs).
        timesteps: overrides the file's ``n_timesteps``.
        out: the parent folder of the zoo layout.
        eval_freq, eval_episodes: evaluation on ``val`` every ``eval_freq`` steps (in all
            envs), ``eval_episodes`` episodes; 0 turns it off.
        checkpoint_freq: steps between checkpoints (0: none).
        init_from: ``bc:PATH``, a behaviour-cloned policy (:mod:`trav_env.training.imitation`) whose
            weights and observation statistics start the training.
        progress: show a progress bar.
        verbose: SB3's verbosity.

    Raises:
        ValueError: for a bad setting (before any training), a bad ``init_from``.
    """
    params = load_hyperparams(algo, env_id, config)
    if timesteps is not None:
        if isinstance(timesteps, bool) or not isinstance(timesteps, int) or timesteps < 1:
            raise ValueError(f"timesteps must be a positive integer, got {timesteps!r}")
        params.n_timesteps = timesteps
    for name, value in (("eval_freq", eval_freq), ("eval_episodes", eval_episodes)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**31:
        raise ValueError(f"seed must be an integer in [0, 2^31), got {seed!r}")
    # the env config is checked before anything is built
    gym.make(gym_id(params.env_id), **params.env_kwargs).close()
    run_dir = run_directory(Path(out), algo, params.env_id)
    (run_dir / params.env_id).mkdir(parents=True)
    cls = algorithm_class(algo)
    set_random_seed(seed)
    env = _training_env(params, seed)
    model = cls(
        params.policy,
        env,
        seed=seed,
        device="cpu",
        verbose=verbose,
        tensorboard_log=str(run_dir / "tb"),
        **params.algo_kwargs,
    )
    if init_from is not None:
        _initialise(model, env, init_from)
    _write_yaml(run_dir / params.env_id / "config.yml", _yaml_safe(params.raw))
    _write_yaml(
        run_dir / params.env_id / "args.yml",
        {
            "algo": algo,
            "env": params.env_id,
            "seed": seed,
            "n_timesteps": params.n_timesteps,
            "conf_file": params.source,
            "eval_freq": eval_freq,
            "eval_episodes": eval_episodes,
            "init_from": init_from,
        },
    )
    record = {
        "algo": algo,
        "env_id": params.env_id,
        "seed": seed,
        "n_timesteps": params.n_timesteps,
        "hyperparams": params.source,
        "env_kwargs": _yaml_safe(params.env_kwargs),
        "env_config": _yaml_safe(env.get_attr("config")[0]),
        "terrain_splits": {"train": str(SPLITS["train"]), "val": str(SPLITS["val"])},
        "trav_env_version": version("trav-env"),
        "eval_freq": eval_freq,
        "eval_episodes": eval_episodes,
        "checkpoint_freq": checkpoint_freq,
        "init_from": init_from,
    }
    _write_json(run_dir / "run.json", record)
    _learn(model, run_dir, params, eval_freq, eval_episodes, checkpoint_freq, progress, None)
    return run_dir


def _callbacks(
    run_dir: Path, params: Hyperparams, eval_freq: int, eval_episodes: int, checkpoint_freq: int
) -> tuple[CallbackList, SeededEvalCallback, Checkpoints]:
    evaluation = SeededEvalCallback(
        _eval_env(params),
        n_eval_episodes=max(eval_episodes, 1),
        eval_freq=max(eval_freq // params.n_envs, 1) if eval_freq else 0,
        log_path=str(run_dir),
        best_model_save_path=str(run_dir),
        callback_on_new_best=SaveBestStatistics(run_dir / params.env_id / BEST_STATISTICS),
        deterministic=True,
        verbose=0,
    )
    checkpoints = Checkpoints(run_dir, checkpoint_freq, evaluation)
    return CallbackList([evaluation, checkpoints]), evaluation, checkpoints


def _learn(
    model: BaseAlgorithm,
    run_dir: Path,
    params: Hyperparams,
    eval_freq: int,
    eval_episodes: int,
    checkpoint_freq: int,
    progress: bool,
    restored: Mapping[str, Any] | None,
) -> None:
    callbacks, evaluation, checkpoints = _callbacks(
        run_dir, params, eval_freq, eval_episodes, checkpoint_freq
    )
    if restored is not None:
        evaluation.restore(restored["evaluation"])
        checkpoints.last = restored["checkpoint_last"]
    started = time.perf_counter()
    model.learn(
        total_timesteps=params.n_timesteps - model.num_timesteps,
        callback=callbacks,
        reset_num_timesteps=restored is None,
        progress_bar=progress,
        tb_log_name="run",
    )
    model.save(run_dir / f"{params.env_id}.zip")
    normalize = model.get_vec_normalize_env()
    if normalize is not None:
        normalize.save(str(run_dir / params.env_id / "vecnormalize.pkl"))
    summary = json.loads((run_dir / "run.json").read_text())
    summary.setdefault("train_seconds", []).append(time.perf_counter() - started)
    summary["num_timesteps"] = int(model.num_timesteps)
    _write_json(run_dir / "run.json", summary)


def save_checkpoint(
    model: BaseAlgorithm, run_dir: Path, evaluation: SeededEvalCallback, checkpoints: Checkpoints
) -> Path:
    """Write a resumable checkpoint of ``model`` in ``run_dir/checkpoints``; its path."""
    folder = run_dir / _CHECKPOINTS
    folder.mkdir(exist_ok=True)
    steps = int(model.num_timesteps)
    stem = folder / f"checkpoint_{steps:010d}"
    model.save(f"{stem}.zip")
    if isinstance(model, OffPolicyAlgorithm):
        model.save_replay_buffer(f"{stem}_replay.pkl")
    state = {
        "env": _env_state(model.get_env()),
        "evaluation": evaluation.state(),
        "checkpoint_last": steps,
        "rng": {
            "torch": torch.get_rng_state(),
            "numpy": np.random.get_state(),  # noqa: NPY002  (SB3 samples from it)
            "python": random.getstate(),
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


def resume(run_dir: str | Path, progress: bool = True) -> Path:
    """Continue the run in ``run_dir`` from its last checkpoint to its ``n_timesteps``.

    Raises:
        ValueError: if ``run_dir`` is not a run folder or has no checkpoint.
    """
    run_dir = Path(run_dir)
    try:
        record = json.loads((run_dir / "run.json").read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"{run_dir}: not a trav-env run folder ({err})") from None
    states = sorted((run_dir / _CHECKPOINTS).glob("checkpoint_*_state.pkl"))
    if not states:
        raise ValueError(f"{run_dir}: no checkpoint to resume from")
    last = states[-1]
    stem = str(last)[: -len("_state.pkl")]
    try:
        state = pickle.loads(last.read_bytes())
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError) as err:
        raise ValueError(f"{last}: a corrupt checkpoint ({err})") from None
    params = load_hyperparams(record["algo"], record["env_id"], record["hyperparams"])
    params.n_timesteps = int(record["n_timesteps"])
    cls = algorithm_class(record["algo"])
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
    _learn(
        model,
        run_dir,
        params,
        int(record["eval_freq"]),
        int(record["eval_episodes"]),
        int(record["checkpoint_freq"]),
        progress,
        state,
    )
    return run_dir


def _initialise(model: BaseAlgorithm, env: VecEnv, init_from: str) -> None:
    """Start ``model`` from a behaviour-cloned policy (``bc:PATH``)."""
    kind, _, path = init_from.partition(":")
    if kind != "bc" or not path:
        raise ValueError(f"init_from must be 'bc:PATH', got {init_from!r}")
    policy, obs_rms = load_cloned_policy(path)
    try:
        model.policy.load_state_dict(policy.state_dict())
    except RuntimeError as err:
        raise ValueError(
            f"{path}: the cloned policy does not fit {type(model).__name__}'s ({err})"
        ) from None
    if isinstance(env, VecNormalize) and obs_rms is not None:
        env.obs_rms = obs_rms
