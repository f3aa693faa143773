"""Native batched environments: ``M`` episodes of TravNav or TravTrack stepped by one
compiled call.

``gym.make_vec("trav_env:TravNav-v1", num_envs=M, vectorization_mode="vector_entry_point")``
makes a :class:`TravNavVectorEnv`. Each sub-env keeps its own terrain, episode and
generator: a sub-env *is* a :class:`~trav_env.envs.travnav.TravNavEnv` (it draws and packs
its scenarios), whose state, info, observation and episode arrays are rows of the batch's
arrays (a reset packs the new episode into its row);
a step of all of them is :func:`trav_env.envs.kernel.step_batch`, which runs the very
:func:`~trav_env.envs.kernel.step` the single env runs (one copy of the physics), in
parallel over numba's threads. Sub-env ``i`` reset with seed ``s + i`` steps bitwise like a
single env reset with that seed.

Infos are arrays (a key per info quantity, each of shape ``(M,)``, with gymnasium's
boolean ``_key`` masks), never per-env dicts. Autoreset follows gymnasium 1.x
(``metadata["autoreset_mode"]``): ``"NextStep"`` (default: the step after an episode's end
resets it, with reward 0) or ``"SameStep"`` (the episode is reset in the step that ends it;
``infos["final_obs"]`` and ``infos["final_info"]`` hold what it ended with).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numba
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from numpy.typing import ArrayLike, NDArray

from trav_env.dem import raster_nodes
from trav_env.envs import batch_reset, infos, kernel
from trav_env.envs.config import check_seed
from trav_env.envs.kernel import INFO, STATE
from trav_env.envs.travnav import TravNavEnv
from trav_env.envs.travtrack import TravTrackEnv
from trav_env.plans import ReferencePlanner

__all__ = [
    "TravNavVectorEnv",
    "TravTrackVectorEnv",
    "available_memory",
    "check_memory",
    "sub_env_bytes",
]

_I = INFO.at
_S = STATE.at
_W = STATE.size  # the info's offset in a work row

#: Python objects of a sub-env (config, spaces, scenario, generator), bytes: measured at the
#: default config (about 25 kB), rounded up.
_OBJECT_BYTES = 32 * 2**10


def sub_env_bytes(env: TravNavEnv) -> int:
    """Memory a sub-env of ``env``'s config takes once reset, bytes (an estimate): its float64
    episode array, map and spline (8 bytes per map node, about 4 to 6 times), its rows of the
    batch's state, info and observation arrays, its true terrain's raster and the batch's
    copy of it where its terrains include real ones (:func:`~trav_env.dem.raster_nodes`),
    and its Python objects. At the default config (a 76 x 76 map) about 0.23 MB on Perlin
    terrains, 1.6 MB with real ones."""
    rows = 8 * (STATE.size + INFO.size + 2) + env._obs.nbytes  # work, desired
    nodes = raster_nodes(env.config)
    terrain = 8 * nodes * (2 if nodes > 1 else 1)  # a Perlin terrain has no raster, its slot 1
    return env._episode_bytes() + rows + terrain + _OBJECT_BYTES


def available_memory() -> int | None:
    """Bytes of memory the process can still take: ``MemAvailable`` of ``/proc/meminfo``
    (else the physical memory, ``os.sysconf``), less a cgroup's ``memory.max`` if that is
    lower; None if the system tells neither."""
    available = None
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    available = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if available is None:
        try:
            available = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError, AttributeError):
            return None
    try:  # a container's limit (cgroup v2)
        with (
            open("/sys/fs/cgroup/memory.max") as limit,
            open("/sys/fs/cgroup/memory.current") as current,
        ):
            text = limit.read().strip()
            if text != "max":
                available = min(available, max(0, int(text) - int(current.read().strip())))
    except (OSError, ValueError):
        pass
    return available


def check_memory(num_envs: int, per_env: int) -> None:
    """ValueError, naming ``num_envs``, the bytes needed and the bytes available, if
    ``num_envs`` sub-envs of ``per_env`` bytes (:func:`sub_env_bytes`) do not fit in the
    memory the machine has left (:func:`available_memory`)."""
    available = available_memory()
    needed = num_envs * per_env
    if available is not None and needed > available:
        raise ValueError(
            f"num_envs={num_envs} needs about {needed / 2**30:.2f} GiB ({needed} bytes, "
            f"{per_env} per sub-env at this config), more than the {available / 2**30:.2f} "
            f"GiB ({available} bytes) of memory available; at most {available // per_env} "
            "sub-envs fit"
        )


class TravNavVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` TravNav-v1 episodes stepped by one compiled call (module doc).

    Args:
        num_envs: ``M``, the number of sub-envs (1 to 65,536, as memory allows: below).
        autoreset_mode: ``"NextStep"`` (default) or ``"SameStep"`` (an
            :class:`~gymnasium.vector.AutoresetMode` or its value).
        num_threads: threads of a step. 1 (the default): the calling thread. More: numba's
            thread pool, whose idle workers spin between steps and slow down what else
            runs in the process (SB3's torch updates run 10x slower beside them), so use
            it to step envs alone. ``None``: all of numba's threads.
        render_mode: ``None`` (a batch does not render).
        config: the single env's configuration keys (every sub-env has the same).

    Memory: a sub-env takes about 0.23 MB at the default config (:func:`sub_env_bytes`:
    four float64 arrays of the map's size, the map and its spline's control points in
    its episode array and again in the scenario it keeps, one or two more with a coarse
    patch or the geodesic metric, and about 32 kB of Python objects), so 65,536 of them
    about 15 GB; about 1.6 MB where the terrains include real ones (their true terrain's
    raster, 16 times the map's nodes, twice); ``num_envs`` sub-envs that need more than
    the memory available (:func:`available_memory`) are refused before any is made
    (ValueError naming the bytes).

    The observation and action spaces are the single env's, batched (goal mode: a dict of
    arrays, and :meth:`compute_reward` for HER); scenarios come from the config (random
    or paper), not from reset options.

    ## Version History
    * v1: initial version (with TravNav-v1).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}  # noqa: RUF012

    def __init__(
        self,
        num_envs: int = 1,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        num_threads: int | None = 1,
        render_mode: str | None = None,
        **config: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if not 1 <= num_envs <= 2**16:
            raise ValueError(f"num_envs must lie in [1, 65536], got {num_envs!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                f"got {autoreset_mode!r}"
            ) from None
        if mode is AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode 'Disabled' is not supported: NextStep or SameStep")
        threads = numba.config.NUMBA_NUM_THREADS
        if num_threads is not None and not (
            isinstance(num_threads, (int, np.integer)) and 1 <= num_threads <= threads
        ):
            raise ValueError(f"num_threads must be None or in [1, {threads}], got {num_threads!r}")
        if render_mode is not None:
            raise ValueError(f"a vector env does not render; got render_mode={render_mode!r}")
        self.num_envs = int(num_envs)
        self.autoreset_mode = mode
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.num_threads = num_threads
        self.render_mode = None
        first = self._make_env(config)  # checks the config
        check_memory(self.num_envs, sub_env_bytes(first))
        self.envs: list[TravNavEnv] = [first]
        self.envs += [self._make_env(config) for _ in range(self.num_envs - 1)]
        self.config = first.config
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._goal_mode = isinstance(self.single_observation_space, gym.spaces.Dict)
        self._desired = np.zeros((self.num_envs, 2))
        size = first._obs.size
        self._obs = np.zeros((self.num_envs, size), dtype=np.float32)
        self._work = np.zeros((self.num_envs, STATE.size + INFO.size))
        self._episodes: NDArray[np.float64] | None = None  # (num_envs, size), at the first reset
        self._terrains: NDArray[np.float64] | None = None
        self._link_rows()
        self._work[:, _S.done] = 1.0  # no episode yet
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        # batched resets where the config allows (TravTrack plans each reference apart)
        supported = type(first) is TravNavEnv and batch_reset.supports(self.config)
        self._batch = batch_reset.PerlinResets(self.config) if supported else None
        self._template: NDArray[np.float64] | None = None  # an episode row of the config
        self._tracking = isinstance(first, TravTrackEnv)
        # the info entries fixed per episode (TravTrack's reference figures), by sub-env
        self._episode_infos: dict[str, NDArray[Any]] = {}

    def _make_env(self, config: Mapping[str, Any]) -> TravNavEnv:
        return TravNavEnv(**config)

    def _link_rows(self) -> None:
        """Make each sub-env keep its state, info, observation and (once the batch has
        them, from the first reset) episode in the batch's rows."""
        episodes = self._episodes
        for i, env in enumerate(self.envs):
            env.use_rows(self._work[i], self._obs[i], None if episodes is None else episodes[i])

    def __setstate__(self, state: dict[str, Any]) -> None:
        # a pickle copies the sub-envs' rows apart from the batch's arrays: link them again
        self.__dict__.update(state)
        self._link_rows()

    # ------------------------------------------------------------------ gym API

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: Mapping[str, Any] | None = None,
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset every sub-env: ``seed`` an int (sub-env ``i`` gets ``seed + i``), a list of
        ``num_envs`` seeds (or ``None``s), or ``None``."""
        if options:
            raise ValueError("the native vector env takes no reset options (its config sets them)")
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            first = check_seed(seed)
            seeds = [first + i for i in range(self.num_envs)]
        elif (isinstance(seed, Sequence) and not isinstance(seed, (str, bytes))) or (
            isinstance(seed, np.ndarray) and seed.ndim == 1
        ):
            if len(seed) != self.num_envs:
                raise ValueError(f"reset needs {self.num_envs} seeds, got {len(seed)}")
            seeds = [check_seed(s, f"seed[{i}]") for i, s in enumerate(seed)]
        else:
            raise ValueError(
                f"seed must be None, a non-negative integer or a list of {self.num_envs} "
                f"(each an integer or None), got {seed!r}"
            )
        self._reset_envs(np.arange(self.num_envs), seeds)
        self._needs_reset[:] = False
        return self._observations(), self._infos(np.ones(self.num_envs, dtype=bool))

    def step(self, actions: ArrayLike) -> tuple[Any, ...]:
        """Step every sub-env by its row of ``actions`` ``(num_envs, 2)``: ``(obs, rewards,
        terminated, truncated, infos)``, arrays over the sub-envs."""
        if self._episodes is None:
            raise RuntimeError("call reset() before step()")
        actions = _check_actions(actions, self.num_envs)
        resetting = self._needs_reset.copy()
        active = ~resetting
        batch = (self._episodes, self._terrains, self._work, self._obs, actions, active)
        if self.num_threads == 1:
            kernel.step_batch(*batch)
        else:
            numba.set_num_threads(self.num_threads or numba.config.NUMBA_NUM_THREADS)
            kernel.step_batch_parallel(*batch)
        rewards = np.where(active, self._work[:, _W + _I.reward], 0.0)
        terminated = active & (self._work[:, _W + _I.terminated] != 0.0)
        truncated = active & (self._work[:, _W + _I.truncated] != 0.0)
        infos = self._infos(active)
        done = terminated | truncated
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            self._reset_envs(np.flatnonzero(resetting))
            if resetting.any():
                reset_infos = self._infos(resetting)
                for key, value in reset_infos.items():
                    if isinstance(value, dict):
                        for term, column in value.items():
                            infos[key][term][resetting] = column[resetting]
                    elif not key.startswith("_"):
                        infos[key][resetting] = value[resetting]
            self._needs_reset = done
        else:  # SAME_STEP: reset now, keep what the episode ended with
            if done.any():
                ended = self._observations()
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(done):
                    final_obs[i] = (
                        {k: v[i] for k, v in ended.items()} if self._goal_mode else ended[i]
                    )
                final_info = {
                    k: ({t: c.copy() for t, c in v.items()} if isinstance(v, dict) else v.copy())
                    for k, v in infos.items()
                }
                self._reset_envs(np.flatnonzero(done))
                infos["final_obs"], infos["_final_obs"] = final_obs, done.copy()
                infos["final_info"], infos["_final_info"] = final_info, done.copy()
        return self._observations(), rewards, terminated, truncated, infos

    def compute_reward(
        self, achieved_goal: ArrayLike, desired_goal: ArrayLike, info: Any
    ) -> NDArray[np.float64]:
        """Goal mode: the sub-envs' ``compute_reward`` (they share one config), for HER."""
        if not self._goal_mode:
            raise AttributeError("compute_reward exists in obs_mode='goal' only")
        return self.envs[0].compute_reward(achieved_goal, desired_goal, info)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()

    # ------------------------------------------------------------------ internals

    def _observations(self) -> Any:
        """The batch's observation: the vector, or goal mode's dict of arrays."""
        if not self._goal_mode:
            return self._obs.copy()
        low, high = self.envs[0]._position_low, self.envs[0]._position_high
        return {
            "observation": self._obs.copy(),
            "achieved_goal": np.clip(self._work[:, _S.x : _S.y + 1], low, high),
            "desired_goal": self._desired.copy(),
        }

    def _reset_envs(
        self, which: NDArray[np.intp], seeds: Sequence[int | None] | None = None
    ) -> None:
        """Reset sub-envs ``which`` (with ``seeds``, default unseeded): in one batch
        (:mod:`~trav_env.envs.batch_reset`) where the config allows, else one by one."""
        if which.size == 0:
            return
        seeds = [None] * which.size if seeds is None else list(seeds)
        if self._batch is None or self._template is None:
            self._reset_env(int(which[0]), seeds[0])
            if self._batch is not None:
                self._template = self._episodes[which[0]].copy()
            which, seeds = which[1:], seeds[1:]
        if self._batch is None:
            for i, seed in zip(which, seeds, strict=True):
                self._reset_env(int(i), seed)
            return
        if which.size == 0:
            return
        envs = [self.envs[i] for i in which]
        rngs = [env.begin_batched_reset(seed) for env, seed in zip(envs, seeds, strict=True)]
        recipes = self._batch.reset(
            self._episodes,
            self._terrains,
            self._work,
            self._obs,
            which.astype(np.int64),
            rngs,
            self._template,
            parallel=self.num_threads != 1,
        )
        for i, env, recipe in zip(which, envs, recipes, strict=True):
            self._desired[i] = env.end_batched_reset(*recipe)

    def _reset_env(self, i: int, seed: int | None) -> None:
        env = self.envs[i]
        env._start_episode(seed, None)
        self._desired[i] = env._desired_goal
        episode = env._episode
        terrain = env._raster  # the kernel's terrain values of its episode
        self._fit_rows(episode.size, terrain.shape)
        row = self._episodes[i]
        if not np.may_share_memory(episode, row):  # its first episode, or a larger one
            env.use_rows(self._work[i], self._obs[i], row)  # it packs the next into its row
        nx, ny = terrain.shape
        self._terrains[i, :nx, :ny] = terrain
        for key, value in env.episode_info.items():
            if key not in self._episode_infos:
                self._episode_infos[key] = np.zeros(self.num_envs, type(value))
            self._episode_infos[key][i] = value

    def _fit_rows(self, episode_size: int, terrain_shape: tuple[int, int]) -> None:
        """Make the episode rows and terrain slots hold an episode of ``episode_size`` and a
        terrain of ``terrain_shape``: made at the first reset, grown (the rows kept, the
        sub-envs linked again) when a terrain family of a mix packs a larger one (a raster
        terrain after Perlin ones); the kernel reads each row's own sizes."""
        if self._episodes is None:
            self._episodes = np.zeros((self.num_envs, episode_size))
            self._terrains = np.zeros((self.num_envs, *terrain_shape))
            self._link_rows()
            return
        width = max(self._episodes.shape[1], episode_size)
        shape = tuple(np.maximum(self._terrains.shape[1:], terrain_shape))
        if width == self._episodes.shape[1] and shape == self._terrains.shape[1:]:
            return
        episodes = np.zeros((self.num_envs, width))
        episodes[:, : self._episodes.shape[1]] = self._episodes
        terrains = np.zeros((self.num_envs, *shape))
        nx, ny = self._terrains.shape[1:]
        terrains[:, :nx, :ny] = self._terrains
        self._episodes, self._terrains = episodes, terrains
        self._link_rows()

    def _infos(self, mask: NDArray[np.bool_]) -> dict[str, Any]:
        """The step's infos as arrays, with gymnasium's ``_key`` masks."""
        return infos.info_arrays(self._work, mask, self._tracking, self._episode_infos)


class TravTrackVectorEnv(TravNavVectorEnv):
    """``num_envs`` TravTrack-v1 episodes stepped by one compiled call; every sub-env asks the
    same ``planner`` (one plan cache) for its references.

    Args:
        num_envs, autoreset_mode, num_threads, render_mode: as :class:`TravNavVectorEnv`.
        planner: the reference planner (``gym.make_vec`` wires in the SCvx one).
        config: the single env's configuration keys.

    ## Version History
    * v1: initial version (with TravTrack-v1).
    """

    def __init__(
        self,
        num_envs: int = 1,
        planner: ReferencePlanner | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        num_threads: int | None = 1,
        render_mode: str | None = None,
        **config: Any,
    ) -> None:
        self._planner = planner
        super().__init__(num_envs, autoreset_mode, num_threads, render_mode, **config)
        # one cache for all: a scenario planned by one sub-env is a hit for the others
        shared = self.envs[0].reference_planner
        for env in self.envs[1:]:
            env.reference_planner = shared

    def _make_env(self, config: Mapping[str, Any]) -> TravNavEnv:
        return TravTrackEnv(planner=self._planner, **config)


def _check_actions(actions: ArrayLike, num_envs: int) -> NDArray[np.float32]:
    """``actions`` as a finite ``(num_envs, 2)`` float32 array; ValueError otherwise."""
    try:
        a = np.asarray(actions)
    except (TypeError, ValueError):
        raise ValueError(f"actions must be a ({num_envs}, 2) array of numbers") from None
    if a.shape != (num_envs, 2) or a.dtype.kind not in "fiu" or a.dtype == np.bool_:
        raise ValueError(
            f"actions must be a ({num_envs}, 2) array of real numbers, got shape {a.shape}, "
            f"dtype {a.dtype}"
        )
    a = np.ascontiguousarray(a, dtype=np.float32)
    if not np.isfinite(a).all():
        bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
        raise ValueError(f"actions of sub-envs {bad.tolist()} are not finite")
    return a
