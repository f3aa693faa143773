"""The native batched environments as a Stable-Baselines3 ``VecEnv``.

SB3 takes its own :class:`~stable_baselines3.common.vec_env.VecEnv`, not gymnasium vector
envs. :class:`NativeVecEnv` wraps a :class:`~trav_env.envs.vector.TravNavVectorEnv` (or
TravTrack's) in its same-step autoreset mode, as SB3 expects: a finished sub-env is reset
in the step that ends it, its last observation in ``infos[i]["terminal_observation"]``,
with ``infos[i]["TimeLimit.truncated"]`` (a truncation, for bootstrapping) and
``infos[i]["is_success"]`` (for ``Monitor(info_keywords=("is_success",))`` and
``EvalCallback``). Other steps' infos are empty dicts, unless ``full_infos`` (automatic
in goal mode: HER's ``copy_info_dict`` recomputes rewards from them). Seeding follows SB3:
``seed(s)`` seeds the next ``reset``, sub-env ``i`` with ``s + i``. ``VecNormalize``,
``VecMonitor`` and HER work on it as on any ``VecEnv``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from trav_env.envs.config import check_seed
from trav_env.envs.vector import TravNavVectorEnv

__all__ = ["NativeVecEnv", "make_native_vec_env"]

#: Episode-end infos copied into each finished sub-env's info dict.
EPISODE_END_KEYS = ("is_success", "nta", "out_of_bounds", "time_limit_reached")


class NativeVecEnv(VecEnv):
    """An SB3 ``VecEnv`` over a native batched env (module doc).

    Args:
        vector_env: a :class:`~trav_env.envs.vector.TravNavVectorEnv` (or subclass) made
            with ``autoreset_mode="SameStep"``.
        full_infos: build every step's info dicts (default: in goal mode only).

    Raises:
        ValueError: for a vector env in another autoreset mode.
    """

    def __init__(self, vector_env: TravNavVectorEnv, full_infos: bool | None = None) -> None:
        if not isinstance(vector_env, TravNavVectorEnv):
            raise ValueError(f"NativeVecEnv wraps a TravNavVectorEnv, got {type(vector_env)}")
        if vector_env.autoreset_mode is not AutoresetMode.SAME_STEP:
            raise ValueError("NativeVecEnv needs the vector env's autoreset_mode='SameStep'")
        self.vector_env = vector_env
        self._goal_mode = isinstance(vector_env.single_observation_space, gym.spaces.Dict)
        self.full_infos = self._goal_mode if full_infos is None else bool(full_infos)
        super().__init__(
            vector_env.num_envs,
            vector_env.single_observation_space,
            vector_env.single_action_space,
        )
        self._actions: NDArray[np.float32] | None = None
        self._seeds: list[int | None] = [None] * self.num_envs
        self.render_mode = None

    # ------------------------------------------------------------------ VecEnv API

    def reset(self) -> Any:
        seeds = self._seeds
        self._seeds = [None] * self.num_envs
        obs, _ = self.vector_env.reset(seed=seeds)
        self._reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: NDArray[Any]) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[Any, NDArray[np.float32], NDArray[np.bool_], list[dict]]:
        if self._actions is None:
            raise RuntimeError("step_async must be called before step_wait")
        obs, rewards, terminated, truncated, infos = self.vector_env.step(self._actions)
        self._actions = None
        dones = terminated | truncated
        if self.full_infos:
            dicts = [self._info_of(infos, i) for i in range(self.num_envs)]
        else:
            dicts = [{} for _ in range(self.num_envs)]
        if dones.any():
            final_obs, final_info = infos["final_obs"], infos["final_info"]
            for i in np.flatnonzero(dones):
                info = dicts[i]
                info["terminal_observation"] = final_obs[i]
                info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                for key in EPISODE_END_KEYS:
                    info[key] = bool(final_info[key][i])
        return obs, rewards.astype(np.float32), dones, dicts

    def close(self) -> None:
        self.vector_env.close()

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        seed = check_seed(seed)
        if seed is None:
            seed = int(np.random.default_rng().integers(0, 2**31 - 1))
        self._seeds = [seed + i for i in range(self.num_envs)]
        return self._seeds

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.vector_env.envs[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for i in self._get_indices(indices):
            setattr(self.vector_env.envs[i], attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        envs = self.vector_env.envs
        return [
            getattr(envs[i], method_name)(*method_args, **method_kwargs)
            for i in self._get_indices(indices)
        ]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[NDArray[Any] | None]:
        return [None for _ in range(self.num_envs)]

    # ------------------------------------------------------------------ internals

    @staticmethod
    def _info_of(infos: dict[str, Any], i: int) -> dict[str, Any]:
        """Sub-env ``i``'s info dict (the keys of the single env's)."""
        info: dict[str, Any] = {}
        for key, value in infos.items():
            if key.startswith("_") or key in ("final_obs", "final_info"):
                continue
            if isinstance(value, dict):
                info[key] = {term: float(column[i]) for term, column in value.items()}
            elif value.ndim > 1:
                info[key] = tuple(value[i].tolist())
            else:
                info[key] = value[i].item()
        return info


def make_native_vec_env(env_id: str, num_envs: int, **kwargs: Any) -> NativeVecEnv:
    """``NativeVecEnv`` of ``gym.make_vec(env_id, num_envs, "vector_entry_point",
    autoreset_mode="SameStep", **kwargs)``."""
    vector_env = gym.make_vec(
        env_id,
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        autoreset_mode=AutoresetMode.SAME_STEP,
        **kwargs,
    )
    return NativeVecEnv(vector_env.unwrapped if hasattr(vector_env, "unwrapped") else vector_env)
