"""The native batched envs: bitwise equality with single envs, autoreset modes, infos as
arrays, seeding, pickling, bad input; and the SB3 adapter (terminal observations,
truncation flags, VecNormalize, HER)."""

from __future__ import annotations

import os
import pickle
import time

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import trav_env  # noqa: F401  (registers the environments)
from trav_env.baselines.references import make_travtrack_env
from trav_env.envs import vector as vector_module
from trav_env.envs.vector import TravNavVectorEnv, available_memory, sub_env_bytes
from trav_env.training.vec_env import NativeVecEnv, make_native_vec_env

ENV_ID = "trav_env:TravNav-v1"


def _singles(count: int, seed: int, **config) -> tuple[list[gym.Env], list[np.ndarray]]:
    envs = [gym.make(ENV_ID, **config) for _ in range(count)]
    return envs, [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]


@pytest.mark.parametrize(
    "config",
    [
        {},
        {
            "speed_limit_mode": "penalize",
            "coarse_patch_size": 5,
            "progress_metric": "geodesic",
            "geodesic_observation": True,
        },
        {"terrain_seeds": (0, 5), "terrain_bank": 5},  # the singles make each terrain anew
        # Perlin and raster terrains in one batch: rows of both sizes, grown when needed
        {"terrain_seeds": "train+dem-train", "progress_metric": "geodesic"},
    ],
)
def test_steps_bitwise_equal_to_single_envs_with_next_step_autoreset(config):
    count, seed = 12, 7
    vector = gym.make_vec(ENV_ID, num_envs=count, vectorization_mode="vector_entry_point", **config)
    assert vector.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    obs, infos = vector.reset(seed=seed)
    if "terrain_bank" in config:  # 12 sub-envs on at most 5 terrains, each made once
        assert len({id(env.scenario.map) for env in vector.unwrapped.envs}) <= 5
    unbanked = {k: v for k, v in config.items() if k != "terrain_bank"}
    singles, single_obs = _singles(count, seed, **unbanked)
    np.testing.assert_array_equal(obs, np.stack(single_obs))
    rng = np.random.default_rng(0)
    ended = np.zeros(count, bool)
    resets = 0
    for _ in range(120):
        actions = rng.uniform(-1, 1, (count, 2)).astype(np.float32)
        obs, rewards, terminated, truncated, infos = vector.step(actions)
        assert isinstance(infos["speed"], np.ndarray) and infos["speed"].shape == (count,)
        for i, env in enumerate(singles):
            if ended[i]:  # the step after an end resets, reward 0
                expected_obs, _ = env.reset()
                expected = (expected_obs, 0.0, False, False)
                resets += 1
            else:
                o, r, te, tr, info = env.step(actions[i])
                expected = (o, r, te, tr)
                assert infos["speed"][i] == info["speed"]
                assert infos["rewards"]["progress_reward"][i] == info["rewards"]["progress_reward"]
                assert infos["is_success"][i] == info["is_success"]
            assert obs[i].tobytes() == expected[0].tobytes()
            assert (rewards[i], terminated[i], truncated[i]) == expected[1:]
        ended = terminated | truncated
    assert resets > 0


def test_same_step_autoreset_reports_the_final_observation():
    count = 6
    vector = TravNavVectorEnv(count, autoreset_mode="SameStep")
    vector.reset(seed=3)
    singles, _ = _singles(count, 3)
    rng = np.random.default_rng(1)
    finals = 0
    for _ in range(80):
        actions = rng.uniform(-1, 1, (count, 2)).astype(np.float32)
        obs, rewards, terminated, truncated, infos = vector.step(actions)
        for i, env in enumerate(singles):
            o, r, te, tr, info = env.step(actions[i])
            assert rewards[i] == r and terminated[i] == te and truncated[i] == tr
            if te or tr:
                finals += 1
                assert infos["_final_obs"][i]
                assert infos["final_obs"][i].tobytes() == o.tobytes()
                assert infos["final_info"]["is_success"][i] == info["is_success"]
                o, _ = env.reset()
            assert obs[i].tobytes() == o.tobytes()
    assert finals > 0


def test_travtrack_vector_env_equals_single_envs(tmp_path):
    count = 3
    vector = gym.make_vec(
        "trav_env.baselines:TravTrack-v1",
        num_envs=count,
        vectorization_mode="vector_entry_point",
        terrain_seeds=[5, 6],
        plan_cache_dir=str(tmp_path),
    )
    obs, _ = vector.reset(seed=0)
    singles = [
        make_travtrack_env(terrain_seeds=[5, 6], plan_cache_dir=str(tmp_path)) for _ in range(count)
    ]
    for i, env in enumerate(singles):
        o, _ = env.reset(seed=i)
        assert o.tobytes() == obs[i].tobytes()
    actions = np.full((count, 2), [0.2, 0.1], np.float32)
    ended = [False] * count
    for _ in range(5):
        obs, rewards, *_, infos = vector.step(actions)
        for i, env in enumerate(singles):
            if ended[i]:  # the vector env resets it (NEXT_STEP): compared up to its end
                continue
            o, r, terminated, truncated, info = env.step(actions[i])
            assert o.tobytes() == obs[i].tobytes() and r == rewards[i]
            assert infos["tracking_error"][i] == info["tracking_error"]
            ended[i] = terminated or truncated
    assert not all(ended)


def test_goal_mode_dict_observations_and_compute_reward():
    vector = TravNavVectorEnv(4, obs_mode="goal")
    obs, _ = vector.reset(seed=0)
    assert set(obs) == {"observation", "achieved_goal", "desired_goal"}
    single = gym.make(ENV_ID, obs_mode="goal")
    o, _ = single.reset(seed=2)
    assert obs["observation"][2].tobytes() == o["observation"].tobytes()
    np.testing.assert_array_equal(obs["desired_goal"][2], o["desired_goal"])
    action = np.zeros((4, 2), np.float32)
    obs, rewards, *_ = vector.step(action)
    o, r, *_, info = single.step(action[2])
    assert rewards[2] == r
    again = vector.compute_reward(obs["achieved_goal"][2], obs["desired_goal"][2], info)
    assert again == pytest.approx(r, rel=1e-12, abs=1e-12)


def test_a_pickled_vector_env_continues_identically():
    vector = TravNavVectorEnv(4)
    vector.reset(seed=0)
    rng = np.random.default_rng(2)
    for _ in range(10):
        vector.step(rng.uniform(-1, 1, (4, 2)).astype(np.float32))
    copy = pickle.loads(pickle.dumps(vector))
    for _ in range(40):
        actions = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        a, b = vector.step(actions), copy.step(actions)
        assert a[0].tobytes() == b[0].tobytes() and np.array_equal(a[1], b[1])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"num_envs": 0}, "num_envs"),
        ({"num_envs": 2.5}, "num_envs"),
        ({"autoreset_mode": "Sometimes"}, "autoreset_mode"),
        ({"autoreset_mode": "Disabled"}, "Disabled"),
        ({"num_threads": 0}, "num_threads"),
        ({"render_mode": "rgb_array"}, "render"),
        ({"tau1": 2.0}, "tau1"),
    ],
)
def test_bad_construction_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TravNavVectorEnv(**{"num_envs": 2, **kwargs})


def test_bad_steps_raise():
    vector = TravNavVectorEnv(2)
    with pytest.raises(RuntimeError, match="reset"):
        vector.step(np.zeros((2, 2), np.float32))
    vector.reset(seed=0)
    for bad, match in (
        (np.zeros((3, 2)), r"\(2, 2\)"),
        (np.array([[np.nan, 0.0], [0.0, 0.0]]), "not finite"),
        (np.zeros((2, 2), complex), "real numbers"),
        ([["a", "b"], ["c", "d"]], "real numbers"),
    ):
        with pytest.raises(ValueError, match=match):
            vector.step(bad)
    with pytest.raises(ValueError, match="seeds"):
        vector.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="options"):
        vector.reset(options={"map": None})


@pytest.mark.parametrize(
    ("seed", "match"),
    [
        (True, "seed must be .*, got True"),
        ("abc", "seed must be .*, got 'abc'"),
        (-1, "seed must be .*, got -1"),
        (2.5, "seed must be .*, got 2.5"),
        ([1, "a"], r"seed\[1\] must be .*, got 'a'"),
        ([True, 2], r"seed\[0\] must be .*, got True"),
        ([4, -3], r"seed\[1\] must be .*, got -3"),
        (np.zeros((2, 1), int), r"seed must be .*, got array"),
    ],
)
def test_a_bad_reset_seed_is_refused_before_any_sub_env_resets(seed, match):
    vector = TravNavVectorEnv(2)
    vector.reset(seed=0)
    state = vector._work.copy()
    with pytest.raises(ValueError, match=match):
        vector.reset(seed=seed)
    assert np.array_equal(vector._work, state)  # no sub-env was reset


def test_seeds_as_a_numpy_array_or_numpy_integers():
    a, b = TravNavVectorEnv(2), TravNavVectorEnv(2)
    assert repr(a.reset(seed=np.array([5, 9]))) == repr(b.reset(seed=[5, 9]))
    assert repr(a.reset(seed=np.int64(3))) == repr(b.reset(seed=3))


@pytest.mark.parametrize("seed", ["abc", True, -2, 1.5])
def test_the_sb3_adapter_refuses_a_bad_seed_at_seed(seed):
    venv = make_native_vec_env(ENV_ID, 2)
    with pytest.raises(ValueError, match="seed must be None or a non-negative integer") as err:
        venv.seed(seed)
    assert repr(seed) in str(err.value)
    assert venv.seed(np.int64(4)) == [4, 5]


def test_a_batch_beyond_the_memory_is_refused_before_it_is_made(monkeypatch):
    per_env = sub_env_bytes(TravNavVectorEnv(1).envs[0])
    assert 150_000 < per_env < 300_000  # the docstring's figure: about 0.23 MB
    # a machine with room for 100 sub-envs
    monkeypatch.setattr(vector_module, "available_memory", lambda: 100 * per_env + 1)
    assert TravNavVectorEnv(100).num_envs == 100
    with pytest.raises(ValueError, match="num_envs=65536 needs about") as err:
        gym.make_vec(ENV_ID, num_envs=65536, vectorization_mode="vector_entry_point")
    message = str(err.value)
    assert f"needs about {65536 * per_env / 2**30:.2f} GiB" in message
    assert f"({65536 * per_env} bytes, {per_env} per sub-env" in message
    assert f"({100 * per_env + 1} bytes) of memory available; at most 100 sub-envs" in message


def test_the_memory_check_uses_the_machines_memory():
    available = available_memory()
    physical = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    assert available is not None and 0 < available <= physical
    # 65,536 sub-envs on a 301 x 301 map need about 250 GB: refused at once
    started = time.perf_counter()
    with pytest.raises(ValueError, match="num_envs=65536 needs about"):
        TravNavVectorEnv(65536, h=0.05)
    assert time.perf_counter() - started < 5.0


@pytest.mark.parametrize(
    "config",
    [
        {},
        {"coarse_patch_size": 5, "progress_metric": "geodesic", "h": 0.25},
        {"obs_mode": "goal"},
        {"terrain_seeds": "dem-test"},
    ],
)
def test_the_memory_estimate_covers_what_a_sub_env_holds(config):
    vector = TravNavVectorEnv(2, **config)
    vector.reset(seed=0)
    env = vector.envs[1]
    raster = env._raster.nbytes if env._raster.size > 1 else 0  # a real terrain's truth
    assert env.spline is not None  # a batched reset makes its map and spline when asked
    spline_map, spline, pooled = env._map_cache
    held = (
        vector._episodes[1].nbytes  # its episode row
        + spline_map.values.nbytes
        + spline.coefficients.nbytes
        + (0 if pooled is None else pooled.nbytes)
        + vector._work[1].nbytes
        + vector._obs[1].nbytes
        + vector._terrains[1].nbytes  # the batch's copy of its terrain
        + raster
    )
    estimate = sub_env_bytes(env)
    assert held <= estimate <= held + 40_000  # the arrays, and the Python objects around them


def test_sb3_adapter_reports_episode_ends_as_sb3_expects():
    from stable_baselines3.common.vec_env import VecNormalize

    venv = make_native_vec_env(ENV_ID, 4)
    assert isinstance(venv, NativeVecEnv)
    venv.seed(11)
    obs = venv.reset()
    single = gym.make(ENV_ID)
    first, _ = single.reset(seed=12)
    assert obs[1].tobytes() == first.tobytes()  # sub-env i gets seed + i
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(100):
        actions = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        venv.step_async(actions)
        obs, rewards, dones, infos = venv.step_wait()
        assert rewards.dtype == np.float32 and len(infos) == 4
        for i in np.flatnonzero(dones):
            ends += 1
            info = infos[i]
            assert info["terminal_observation"].shape == obs[i].shape
            assert isinstance(info["is_success"], bool)
            assert info["TimeLimit.truncated"] == (
                info["time_limit_reached"]
                and not (info["nta"] or info["out_of_bounds"] or info["is_success"])
            )
    assert ends > 0
    assert venv.get_attr("dt") == [0.2] * 4
    assert venv.env_method("plan_request", indices=[0])[0].num_intervals == 40
    normalized = VecNormalize(venv)
    normalized.reset()
    normalized.step_async(np.zeros((4, 2), np.float32))
    assert normalized.step_wait()[0].shape == (4, venv.observation_space.shape[0])


def test_sb3_ppo_and_her_run_on_the_native_env():
    from stable_baselines3 import PPO, SAC, HerReplayBuffer

    venv = make_native_vec_env(ENV_ID, 4, patch_size=3)
    PPO("MlpPolicy", venv, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu").learn(128)
    goal = make_native_vec_env(ENV_ID, 2, obs_mode="goal", patch_size=3)
    model = SAC(
        "MultiInputPolicy",
        goal,
        buffer_size=400,
        batch_size=16,
        learning_starts=40,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 2, "copy_info_dict": True},
        policy_kwargs={"net_arch": [16, 16]},
        seed=0,
        device="cpu",
    )
    model.learn(120)
    assert model.replay_buffer.size() > 0


def test_make_vec_registration():
    vector = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    assert isinstance(vector, TravNavVectorEnv)
    with pytest.raises(gym.error.Error, match="deprecated"), pytest.warns(DeprecationWarning):
        gym.make("trav_env:TravNav-v0")


def _row_info(infos: dict, i: int) -> dict:
    """Sub-env ``i``'s info dict out of a vector env's info arrays."""
    row = {}
    for key, value in infos.items():
        if key.startswith("_"):
            continue
        if key == "rewards":
            row[key] = {term: float(column[i]) for term, column in value.items()}
        elif key == "previous_position":
            row[key] = tuple(float(v) for v in value[i])
        else:
            row[key] = value[i].item()
    return row


@pytest.mark.parametrize("env_id", [ENV_ID, "trav_env.baselines:TravTrack-v1"])
def test_vector_infos_are_the_single_envs_infos(env_id, tmp_path):
    count = 3
    config = {"terrain_seeds": [5, 6]}
    if "TravTrack" in env_id:
        config["plan_cache_dir"] = str(tmp_path)
        singles = [make_travtrack_env(**config) for _ in range(count)]
    else:
        singles = [gym.make(env_id, **config) for _ in range(count)]
    vector = gym.make_vec(env_id, num_envs=count, vectorization_mode="vector_entry_point", **config)
    _, infos = vector.reset(seed=0)
    for i, env in enumerate(singles):
        _, info = env.reset(seed=i)
        assert _row_info(infos, i) == info
    rng = np.random.default_rng(1)
    ended = np.zeros(count, bool)
    for _ in range(40):
        actions = rng.uniform(-1, 1, (count, 2)).astype(np.float32)
        *_, terminated, truncated, infos = vector.step(actions)
        for i, env in enumerate(singles):
            info = env.reset()[1] if ended[i] else env.step(actions[i])[4]
            assert _row_info(infos, i) == info
        ended = terminated | truncated
    if "TravTrack" in env_id:
        assert {"reference_converged", "reference_cost", "reference_defect"} <= set(info)


@pytest.mark.parametrize("config", [{}, {"episode_pool": 7}, {"obs_mode": "goal"}])
def test_batched_resets_pack_the_single_envs_episodes(config):
    count = 8
    vector = TravNavVectorEnv(count, **config)
    assert vector._batch is not None  # random Perlin scenarios reset in one batch
    vector.reset(seed=5)
    singles, _ = _singles(count, 5, **config)
    rng = np.random.default_rng(2)
    ended = np.zeros(count, bool)
    resets = 0
    for _ in range(60):
        actions = rng.uniform(-1, 1, (count, 2)).astype(np.float32)
        *_, terminated, truncated, _ = vector.step(actions)
        for i, env in enumerate(singles):
            if ended[i]:
                env.reset()
                resets += 1
            else:
                env.step(actions[i])
            assert vector._episodes[i].tobytes() == env.unwrapped._episode.tobytes()
            assert vector._work[i].tobytes() == env.unwrapped._work.tobytes()
        ended = terminated | truncated
    assert resets > 0
    for i, env in enumerate(singles):  # the scenario a batched reset makes when asked
        made, single = vector.envs[i].scenario, env.unwrapped.scenario
        assert made.name == single.name
        assert made.map.values.tobytes() == single.map.values.tobytes()
        assert made.start.tobytes() == single.start.tobytes()
        assert made.goal.tobytes() == single.goal.tobytes()
        spline = vector.envs[i].spline.coefficients
        assert spline.tobytes() == env.unwrapped.spline.coefficients.tobytes()
