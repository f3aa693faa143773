"""TravNav-v1 with the ecosystem: env checkers, spawned vector envs, rendering, SB3 HER, bench."""

from __future__ import annotations

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest

import trav_env  # noqa: F401
from trav_env.baselines import ENVIRONMENTS
from trav_env.training import cli

ENV_ID = "trav_env:TravNav-v1"


def _supported_modes(env_id: str) -> list[str]:
    """The obs modes that the env's config accepts (its schema, through the entry point's
    env class)."""
    modes = []
    for mode in ("vector", "goal"):
        try:
            gym.make(env_id, obs_mode=mode, scenario="paper").close()
        except ValueError:
            continue
        modes.append(mode)
    return modes


ID_MODES = [(env_id, mode) for env_id in sorted(ENVIRONMENTS) for mode in _supported_modes(env_id)]


def test_every_package_env_is_registered():
    for env_id, (entry_point, vector_entry_point) in ENVIRONMENTS.items():
        assert gym.registry[env_id].entry_point == entry_point
        assert gym.registry[env_id].vector_entry_point == vector_entry_point
    assert gym.registry["TravNav-v1"].max_episode_steps is None


def test_travnav_offers_both_obs_modes():
    assert ("TravNav-v1", "vector") in ID_MODES and ("TravNav-v1", "goal") in ID_MODES


@pytest.mark.parametrize(("env_id", "obs_mode"), ID_MODES)
def test_env_checkers_pass_without_warnings(env_id, obs_mode):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(env_id, obs_mode=obs_mode).unwrapped)
        check_env(gym.make(env_id, obs_mode=obs_mode, render_mode="rgb_array").unwrapped)
        sb3_check_env(gym.make(env_id, obs_mode=obs_mode).unwrapped, warn=True)


def _make_env():
    return gym.make(ENV_ID)


def test_async_vector_env_in_spawned_processes():
    envs = gym.vector.AsyncVectorEnv([_make_env, _make_env], context="spawn")
    try:
        obs, _ = envs.reset(seed=[0, 1])
        assert obs.shape == (2, *gym.make(ENV_ID).observation_space.shape)
        envs.action_space.seed(0)
        for _ in range(5):
            obs, rewards, _, _, _ = envs.step(envs.action_space.sample())
        assert np.all(np.isfinite(obs)) and rewards.shape == (2,)
    finally:
        envs.close()


def test_rgb_array_frames_show_the_robot_moving():
    env = gym.make(ENV_ID, render_mode="rgb_array", render_size=200, scenario="paper")
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (200, 200, 3) and first.dtype == np.uint8
    for _ in range(4):
        env.step(np.array([1.0, 0.0], np.float32))
    later = env.render()
    assert later.shape == first.shape and np.any(later != first)
    env.reset(seed=0)
    np.testing.assert_array_equal(env.render(), first)
    env.close()


def test_human_mode_without_display_runs():
    env = gym.make(ENV_ID, render_mode="human", render_size=120)
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    assert env.render() is None
    env.close()


def test_record_video_writes_a_file(tmp_path):
    pytest.importorskip("moviepy", reason="moviepy is a dev dependency (pyproject [dev])")
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(
        gym.make(ENV_ID, render_mode="rgb_array", render_size=160, time_limit=2.0),
        str(tmp_path / "videos"),
        episode_trigger=lambda episode: True,
        disable_logger=True,
    )
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.array([-0.5, 0.3], np.float32))
        done = terminated or truncated
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 0


def test_sb3_sac_with_her_learns_a_few_steps():
    from stable_baselines3 import SAC, HerReplayBuffer

    env = gym.make(ENV_ID, obs_mode="goal", patch_size=3)
    model = SAC(
        "MultiInputPolicy",
        env,
        buffer_size=500,
        batch_size=16,
        learning_starts=50,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={
            "n_sampled_goal": 2,
            "goal_selection_strategy": "future",
            "copy_info_dict": True,
        },
        policy_kwargs={"net_arch": [16, 16]},
        seed=0,
        device="cpu",
    )
    model.learn(total_timesteps=200)
    assert model.num_timesteps == 200
    assert model.replay_buffer.size() > 0


def test_bench_env_json(capsys):
    assert (
        cli.main(
            [
                "bench",
                "env",
                "--steps",
                "300",
                "--rounds",
                "1",
                "--resets",
                "3",
                "--no-track",
                "--json",
            ]
        )
        == 0
    )
    figures = json.loads(capsys.readouterr().out)
    for key in ("travnav_steps_per_s", "pendulum_steps_per_s", "ratio", "reset_median_ms"):
        assert figures[key] > 0
    assert figures["ratio"] == pytest.approx(
        figures["travnav_steps_per_s"] / figures["pendulum_steps_per_s"]
    )
    assert cli.main(["bench", "env", "--steps", "0"]) == 2
