"""Imitation of the planner: demonstrations, behaviour cloning and DAgger, on torch.

The policies are Stable-Baselines3's own ``ActorCriticPolicy`` (the network PPO trains),
so a cloned policy starts PPO as is (``trav-env train --init-from bc:PATH``), and its file
is an SB3 PPO zip that ``PPO.load`` reads (:func:`save_cloned_policy`). Behaviour
cloning maximises the log-likelihood of the expert's actions (in the env's action space,
``[-1, 1]^2``) under the policy's Gaussian, on observations normalised by the
demonstrations' own statistics, which are saved with the policy and start PPO's
``VecNormalize``. DAgger rolls out the current policy, has the expert label the states it
visits (the SCvx expert's tracking control from wherever the car is), aggregates and
re-clones.

HumanCompatibleAI's ``imitation`` is not used: its last release pins gymnasium 0.29 and
Stable-Baselines3 2.2, which this package's environments and trainer do not run on; a
``--no-deps`` install works, but not as a dependency a ``pip install`` can resolve. The
loop here is small: a few dozen lines of torch.
"""

from __future__ import annotations

import io
import os
import pickle
import re
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from numpy.typing import NDArray
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.running_mean_std import RunningMeanStd

from trav_env.baselines.agents import Agent
from trav_env.fileio import atomic_write
from trav_env.training.demonstrations import Demonstrations
from trav_env.training.threads import one_torch_thread

__all__ = [
    "CloneResult",
    "Demonstrations",
    "clone",
    "collect_demonstrations",
    "dagger",
    "load_cloned_policy",
    "save_cloned_policy",
]


def collect_demonstrations(
    expert: Agent,
    env: gym.Env,
    seeds: list[int],
    actor: Callable[[NDArray[np.float32]], NDArray[np.float32]] | None = None,
    beta: float = 1.0,
    rng: np.random.Generator | None = None,
) -> Demonstrations:
    """Run episodes with ``seeds`` and record the expert's action at every state.

    ``actor`` (DAgger): with probability ``1 - beta`` per step the actor's action is the one
    applied (the states are the actor's), the expert's is recorded either way.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    obs_list, act_list, rew_list, start_list, infos = [], [], [], [], []
    for seed in seeds:
        observation, info = env.reset(seed=seed)
        expert.reset(env, info)
        done, first = False, True
        while not done:
            label, _ = expert.predict(observation, deterministic=True)
            applied = label
            if actor is not None and rng.uniform() >= beta:
                applied = actor(observation)
            next_observation, reward, terminated, truncated, info = env.step(applied)
            obs_list.append(np.asarray(observation, dtype=np.float32))
            act_list.append(np.asarray(label, dtype=np.float32))
            rew_list.append(float(reward))
            start_list.append(first)
            infos.append(info)
            observation, first = next_observation, False
            done = terminated or truncated
    return Demonstrations(
        np.stack(obs_list),
        np.stack(act_list),
        np.asarray(rew_list),
        np.asarray(start_list, dtype=bool),
        infos,
    )


@dataclass
class CloneResult:
    """A cloned policy, its observation statistics and its training curve (mean negative
    log-likelihood per epoch)."""

    policy: ActorCriticPolicy
    obs_rms: RunningMeanStd
    losses: list[float]


def _policy(env: gym.Env, net_arch: list[int], learning_rate: float) -> ActorCriticPolicy:
    return ActorCriticPolicy(
        env.observation_space,
        env.action_space,
        lr_schedule=lambda _: learning_rate,
        net_arch=list(net_arch),
    )


def clone(
    demonstrations: Demonstrations,
    env: gym.Env,
    *,
    epochs: int = 30,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    net_arch: tuple[int, ...] = (128, 128),
    policy: ActorCriticPolicy | None = None,
    obs_rms: RunningMeanStd | None = None,
    seed: int = 0,
) -> CloneResult:
    """Behaviour cloning (module doc) of ``demonstrations`` into an ``ActorCriticPolicy`` of
    ``env``'s spaces (a new one, or ``policy`` continued, e.g. by DAgger).

    The same arguments give the same weights, bit for bit: torch is seeded with ``seed`` and
    trains on one thread (a sum split over threads rounds differently), whatever the
    process's thread count, which is restored afterwards."""
    for name, value in (("epochs", epochs), ("batch_size", batch_size)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if len(demonstrations) == 0:
        raise ValueError("no demonstrations to clone")
    with one_torch_thread():
        return _clone(
            demonstrations,
            env,
            epochs=epochs,
            batch_size=batch_size,
            learning_rate=learning_rate,
            net_arch=net_arch,
            policy=policy,
            obs_rms=obs_rms,
            seed=seed,
        )


def _clone(
    demonstrations: Demonstrations,
    env: gym.Env,
    *,
    epochs: int,
    batch_size: int,
    learning_rate: float,
    net_arch: tuple[int, ...],
    policy: ActorCriticPolicy | None,
    obs_rms: RunningMeanStd | None,
    seed: int,
) -> CloneResult:
    torch.manual_seed(seed)
    generator = np.random.default_rng(seed)
    if obs_rms is None:
        obs_rms = RunningMeanStd(shape=demonstrations.observations.shape[1:])
        obs_rms.update(demonstrations.observations.astype(np.float64))
    if policy is None:
        policy = _policy(env, list(net_arch), learning_rate)
    normalised = _normalise(demonstrations.observations, obs_rms)
    observations = torch.as_tensor(normalised)
    actions = torch.as_tensor(demonstrations.actions)
    losses = []
    policy.set_training_mode(True)
    for _ in range(epochs):
        order = generator.permutation(len(demonstrations))
        total = 0.0
        for start in range(0, len(order), batch_size):
            batch = torch.as_tensor(order[start : start + batch_size])
            _, log_prob, _ = policy.evaluate_actions(observations[batch], actions[batch])
            loss = -log_prob.mean()
            policy.optimizer.zero_grad()
            loss.backward()
            policy.optimizer.step()
            total += float(loss.detach()) * len(batch)
        losses.append(total / len(order))
    policy.set_training_mode(False)
    return CloneResult(policy, obs_rms, losses)


def _normalise(observations: NDArray[Any], obs_rms: RunningMeanStd) -> NDArray[np.float32]:
    """``VecNormalize``'s observation normalisation (clip 10, epsilon 1e-8)."""
    scaled = (observations - obs_rms.mean) / np.sqrt(obs_rms.var + 1e-8)
    return np.clip(scaled, -10.0, 10.0).astype(np.float32)


def cloned_actor(result: CloneResult) -> Callable[[NDArray[np.float32]], NDArray[np.float32]]:
    """The cloned policy's deterministic action of a raw observation."""

    def act(observation: NDArray[np.float32]) -> NDArray[np.float32]:
        normalised = _normalise(np.asarray(observation)[None], result.obs_rms)
        action, _ = result.policy.predict(normalised, deterministic=True)
        return np.asarray(action[0], dtype=np.float32)

    return act


def dagger(
    expert: Agent,
    env: gym.Env,
    demonstrations: Demonstrations,
    *,
    rounds: int = 3,
    episodes_per_round: int = 20,
    seeds_start: int = 10_000,
    epochs: int = 10,
    **clone_kwargs: Any,
) -> tuple[CloneResult, Demonstrations]:
    """DAgger (Ross et al.): clone, then ``rounds`` times roll out the policy (``beta`` from
    1/2 halving each round: the expert acts on the rest of the steps), have the expert
    label every visited state, aggregate and re-clone. Returns the last clone and the
    aggregated data."""
    if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 0:
        raise ValueError(f"rounds must be a non-negative integer, got {rounds!r}")
    with one_torch_thread():  # the rollouts' actions too, as the clones'
        return _dagger(
            expert,
            env,
            demonstrations,
            rounds,
            episodes_per_round,
            seeds_start,
            epochs,
            clone_kwargs,
        )


def _dagger(
    expert: Agent,
    env: gym.Env,
    demonstrations: Demonstrations,
    rounds: int,
    episodes_per_round: int,
    seeds_start: int,
    epochs: int,
    clone_kwargs: dict[str, Any],
) -> tuple[CloneResult, Demonstrations]:
    result = clone(demonstrations, env, **clone_kwargs)
    data = demonstrations
    rng = np.random.default_rng(clone_kwargs.get("seed", 0))
    for k in range(rounds):
        seeds = list(
            range(seeds_start + k * episodes_per_round, seeds_start + (k + 1) * episodes_per_round)
        )
        visited = collect_demonstrations(
            expert, env, seeds, actor=cloned_actor(result), beta=0.5 ** (k + 1), rng=rng
        )
        data = data + visited
        result = clone(
            data,
            env,
            epochs=epochs,
            policy=result.policy,
            obs_rms=result.obs_rms,
            **{
                key: value
                for key, value in clone_kwargs.items()
                if key not in ("policy", "obs_rms", "epochs")
            },
        )
    return result, data


#: The date of every member of a cloned policy's zip (the zip format's earliest), so that
#: the same policy gives the same bytes.
ZIP_DATE = (1980, 1, 1, 0, 0, 0)
#: The members of a cloned policy's zip beside SB3's: the observation statistics (a
#: pickled ``RunningMeanStd``) and the metadata (a pickled dict).
STATISTICS_MEMBER = "obs_rms.pkl"
META_MEMBER = "meta.pkl"
#: A memory address in a repr (``<function f at 0x7f...>``).
_ADDRESS = re.compile(rb" at 0x[0-9a-fA-F]+")
#: The constructor parameters of an ``ActorCriticPolicy`` that PPO passes itself.
_PPO_OWN = ("observation_space", "action_space", "lr_schedule", "use_sde")


def _as_ppo(policy: ActorCriticPolicy) -> PPO:
    """A PPO (SB3's default hyperparameters, no env) whose policy has ``policy``'s class,
    settings and weights. The caller's torch generator is left as it was (the network
    PPO makes, then overwrites, draws its initial weights from a fork of it)."""
    settings = policy._get_constructor_parameters()
    model = PPO(
        type(policy),
        env=None,
        use_sde=settings["use_sde"],
        policy_kwargs={k: v for k, v in settings.items() if k not in _PPO_OWN},
        device="cpu",
        _init_setup_model=False,
    )
    model.observation_space = settings["observation_space"]
    model.action_space = settings["action_space"]
    model.n_envs = 1
    with torch.random.fork_rng(devices=[]):
        model._setup_model()
    model.policy.load_state_dict(policy.state_dict())
    return model


def save_cloned_policy(
    result: CloneResult, path: str | os.PathLike[str], meta: Mapping[str, Any]
) -> None:
    """Write the cloned policy as an SB3 PPO zip (``PPO.load(path)`` reads it: a PPO of
    SB3's default hyperparameters whose policy is the clone) that also holds the
    observation statistics (:data:`STATISTICS_MEMBER`) and ``meta`` (env id, config) with
    the training curve (:data:`META_MEMBER`), members SB3's loader skips; atomically. The
    same policy and ``meta`` give the same bytes in any process (every member's date is
    :data:`ZIP_DATE`; the memory addresses of SB3's readable reprs are dropped)."""
    path = Path(path)
    buffer = io.BytesIO()
    _as_ppo(result.policy).save(buffer)
    with zipfile.ZipFile(buffer) as saved:
        members = [(info.filename, saved.read(info)) for info in saved.infolist()]
    # SB3's data holds readable reprs beside each pickled value, of functions at their
    # memory addresses, which differ from process to process
    members = [
        (name, _ADDRESS.sub(b"", data) if name == "data" else data) for name, data in members
    ]
    members.append((STATISTICS_MEMBER, pickle.dumps(result.obs_rms)))
    members.append((META_MEMBER, pickle.dumps({"losses": result.losses, **dict(meta)})))

    def write(handle: Any) -> None:
        with zipfile.ZipFile(handle, "w") as archive:
            for name, data in members:
                member = zipfile.ZipInfo(name, date_time=ZIP_DATE)
                member.external_attr = 0o600 << 16  # rw-------, as writestr gives a name
                archive.writestr(member, data)

    atomic_write(path, write)


def load_cloned_policy(path: str | os.PathLike[str]) -> tuple[ActorCriticPolicy, RunningMeanStd]:
    """``(policy, obs_rms)`` from :func:`save_cloned_policy`'s file: the policy of
    ``PPO.load(path)`` and the statistics it was cloned on.

    Raises:
        FileNotFoundError: for a missing file.
        ValueError: naming the file, for anything else.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no cloned policy {str(path)!r}")
    try:
        with zipfile.ZipFile(path) as archive:
            obs_rms = pickle.loads(archive.read(STATISTICS_MEMBER))
        model = PPO.load(path, device="cpu")
    except Exception as err:  # SB3's loader raises many kinds on foreign files
        raise ValueError(
            f"{path}: not a cloned policy of trav-env (an SB3 PPO zip with "
            f"{STATISTICS_MEMBER} and {META_MEMBER}; {type(err).__name__}: {_brief(err)})"
        ) from None
    policy = model.policy
    if not isinstance(policy, ActorCriticPolicy):
        raise ValueError(
            f"{path}: not a cloned policy of trav-env (its policy is a "
            f"{type(policy).__name__}, not an ActorCriticPolicy)"
        )
    shape = policy.observation_space.shape
    if not (
        isinstance(obs_rms, RunningMeanStd)
        and np.shape(obs_rms.mean) == shape
        and np.shape(obs_rms.var) == shape
    ):
        raise ValueError(
            f"{path}: its observation statistics are not a RunningMeanStd of the policy's "
            f"observation shape {shape}"
        )
    return policy, obs_rms


def _brief(err: BaseException, limit: int = 200) -> str:
    """``err``'s message on one line, cut at ``limit`` characters."""
    line = " ".join(str(err).split())
    return line if len(line) <= limit else f"{line[:limit]}..."
