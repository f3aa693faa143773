"""TravTrack-v1: checkers, observation and reward against direct computations, config, cache."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import trav_env  # noqa: F401  (registers the environments)
from trav_env.baselines.expert import SCvxExpert
from trav_env.baselines.references import FallbackPlanner, make_travtrack_env
from trav_env.envs.travtrack import TRAVTRACK_SCHEMA, TravTrackEnv
from trav_env.training.cli import main
from trav_env.training.evaluation import run_episode


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return str(tmp_path_factory.mktemp("plans"))


def make(cache_dir: str, **config) -> TravTrackEnv:
    config.setdefault("scenario", "paper")
    return make_travtrack_env(plan_cache_dir=cache_dir, **config)


def body_frame(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """``points`` ``(K, 2)`` in the frame of ``pose`` = (x, y, theta): forward, left."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    d = points - pose[:2]
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=-1)


def test_registered_and_made_through_gym(cache_dir):
    env = gym.make("TravTrack-v1", scenario="paper", plan_cache_dir=cache_dir)
    assert isinstance(env.unwrapped, TravTrackEnv)
    env.close()


@pytest.mark.parametrize(
    "config",
    [
        {"scenario": "paper"},
        {"scenario": "paper", "obs_mode": "goal"},
        {"scenario": "random", "terrain_seeds": [3, 4]},
    ],
)
def test_checkers_pass_without_warnings(cache_dir, config):
    config = {**config, "plan_cache_dir": cache_dir}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(gym.make("TravTrack-v1", **config).unwrapped)
        gym_check_env(gym.make("TravTrack-v1", render_mode="rgb_array", **config).unwrapped)
        sb3_check_env(gym.make("TravTrack-v1", **config).unwrapped, warn=True)


def test_observation_matches_the_reference(cache_dir):
    env = make(cache_dir, preview_steps=3, preview_stride=2)
    obs, info = env.reset(seed=0)
    plan = env.reference
    assert info["reference_converged"] == plan.converged
    layout = env.observation_layout
    assert layout.sizes["patch"] == env.config["patch_size"] ** 2
    assert layout.sizes["preview"] == 3 * 3
    rng = np.random.default_rng(0)
    for _ in range(7):
        obs, *_ = env.step(rng.uniform([-0.2, -0.3], [0.4, 0.3]).astype(np.float32))
    pose, time = env.state, env.time
    k = round(time / env.dt)
    assert time == pytest.approx(k * env.dt)  # on a node: no interpolation needed
    now = np.array([obs[layout.slice(n)][0] for n in ("reference_ahead", "reference_left")])
    np.testing.assert_allclose(now, body_frame(plan.X[k : k + 1, :2], pose)[0], atol=1e-5)
    heading = (plan.X[k, 2] - pose[2] + math.pi) % (2 * math.pi) - math.pi
    assert obs[layout.slice("heading_error")][0] == pytest.approx(heading, abs=1e-5)
    controls = [obs[layout.slice(n)][0] for n in ("reference_speed", "reference_turn_rate")]
    np.testing.assert_allclose(controls, plan.U[k], atol=1e-5)
    ahead = plan.X[[k + 2, k + 4, k + 6]]
    preview = obs[layout.slice("preview")].reshape(3, 3)
    np.testing.assert_allclose(preview[:, :2], body_frame(ahead[:, :2], pose), atol=1e-5)
    expected = (ahead[:, 2] - pose[2] + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(preview[:, 2], expected, atol=1e-5)
    assert env.observation_space.contains(obs)


def test_reward_penalises_tracking_error_and_effort(cache_dir):
    env = make(cache_dir)
    env.reset(seed=0)
    c = env.config
    _, reward, terminated, _, info = env.step(np.array([1.0, 1.0], dtype=np.float32))
    assert not terminated
    ref = env.reference.X[1]  # the step ends on node 1
    pose = env.state
    error = math.hypot(*(ref[:2] - pose[:2]))
    heading = (ref[2] - pose[2] + math.pi) % (2 * math.pi) - math.pi
    effort = info["speed"] ** 2 + info["turn_rate"] ** 2
    expected = (
        -(
            c["tracking_cost"] * min(error, c["tracking_clip"]) ** 2
            + c["heading_cost"] * heading**2
            + c["control_cost"] * effort
        )
        * env.dt
    )
    assert reward == pytest.approx(expected, rel=1e-9)
    assert info["tracking_error"] == pytest.approx(error)
    assert error > 0.0 and effort > 0.0


def test_ending_early_never_pays(cache_dir):
    """At any point, driving out (a bounds exit or an NTA entry) returns less than stopping
    there and standing still to the end: the early-end penalty charges the time left at the
    worst tracking rate."""
    ahead = np.array([1.0, 0.0], dtype=np.float32)
    stop = np.array([-1.0, 0.0], dtype=np.float32)
    env = make(cache_dir)
    env.reset(seed=0)
    prefix = 0
    while True:  # full speed ahead until the step that ends the episode
        *_, terminated, _, info = env.step(ahead)
        if terminated:
            break
        prefix += 1
    assert info["nta"] or info["out_of_bounds"]
    assert info["rewards"]["early_end_penalty"] < 0.0
    returns = {}
    for name, then in (("exit", ahead), ("stand", stop)):
        env.reset(seed=0)
        total = 0.0
        for _ in range(prefix):
            total += env.step(ahead)[1]
        while True:
            _, reward, terminated, truncated, _ = env.step(then)
            total += reward
            if terminated or truncated:
                break
        returns[name] = total
    assert returns["exit"] <= returns["stand"] - env.config["nta_penalty"] + 1e-9


def test_goal_mode_reward_is_recomputed_for_any_goal(cache_dir):
    env = make(cache_dir, obs_mode="goal")
    obs, _ = env.reset(seed=0)
    assert obs["observation"].shape == env.observation_space["observation"].shape
    assert not hasattr(make(cache_dir), "compute_reward")  # only goal-mode envs (SB3's rule)
    vector = make(cache_dir)
    vector.reset(seed=0)
    achieved, desired, infos, rewards = [], [], [], []
    for _ in range(4):
        action = np.array([0.6, 0.1], dtype=np.float32)
        obs, reward, *_, info = env.step(action)
        vector_obs, vector_reward, *_ = vector.step(action)
        assert reward == pytest.approx(vector_reward)  # same task, same reward
        tracking = 5 + 3 * env.config["preview_steps"]  # the same tracking entries in both
        np.testing.assert_array_equal(obs["observation"][-tracking:], vector_obs[-tracking:])
        assert env.unwrapped.observation_layout.names[-6:] == vector.observation_layout.names[-6:]
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(reward)
    batch = env.compute_reward(np.array(achieved), np.array(desired), np.array(infos))
    np.testing.assert_allclose(batch, rewards, rtol=1e-12, atol=1e-12)
    # relabelled onto the achieved positions: every step earns the success reward
    relabelled = env.compute_reward(np.array(achieved), np.array(achieved), np.array(infos))
    np.testing.assert_allclose(relabelled - batch, env.config["success_reward"])
    with pytest.raises(ValueError, match="step info"):
        env.compute_reward(np.array(achieved), np.array(desired), [{} for _ in infos])


def test_nta_terminates_as_in_travnav(cache_dir):
    env = make(cache_dir)
    env.reset(seed=0)
    for _ in range(200):
        _, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
        if terminated or truncated:
            break
    assert terminated and (info["nta"] or info["out_of_bounds"])
    failure = info["rewards"]["nta_penalty"] + info["rewards"]["out_of_bounds_penalty"]
    assert failure < 0 and reward <= failure + 1e-12


def test_expert_succeeds_by_tf_plus_grace(cache_dir):
    env = make(cache_dir)
    assert env.config["time_limit"] == pytest.approx(env.final_time + env.config["grace_time"])
    agent = SCvxExpert()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        record = run_episode(agent, env, seed=0)
    assert record.success and record.sim_time_s <= env.config["time_limit"] + 1e-9
    assert agent.plan.X.tobytes() == env.reference.X.tobytes()  # tracks the env's reference
    assert record.plan_deviation < 0.3


def test_reproducible_with_a_seed(cache_dir):
    runs = []
    for _ in range(2):
        env = make(cache_dir, scenario="random", terrain_seeds=[5])
        obs, _ = env.reset(seed=11)
        env.action_space.seed(3)
        trace = [obs]
        for _ in range(5):
            obs, reward, *_ = env.step(env.action_space.sample())
            trace.append(np.append(obs, reward))
        runs.append(trace)
    for a, b in zip(*runs, strict=True):
        assert a.tobytes() == b.tobytes()


def test_reset_uses_the_plan_cache(cache_dir):
    env = make(cache_dir)
    env.reset(seed=0)
    first = env.reference
    env.reset(seed=1)
    assert env.reference_planner.stats.memory_hits >= 1
    fresh = make(cache_dir)  # a new env (a new process, in effect): read from disk
    fresh.reset(seed=0)
    stats = fresh.reference_planner.stats
    assert stats.disk_hits == 1 and stats.misses == 0
    assert fresh.reference.X.tobytes() == first.X.tobytes()


def test_a_handed_planner_is_used_and_keyed_on_its_settings(cache_dir):
    """TravTrack asks the planner it is handed; the cache keys on the planner's settings."""

    class Recording(FallbackPlanner):
        requests = 0

        def plan(self, request, allow_turn=True):
            type(self).requests += 1
            assert request.time_budget_s == pytest.approx(2.0)
            return super().plan(request, allow_turn)

    env = make_travtrack_env(
        scenario="paper", planner=Recording(max_iterations=45), plan_cache_disk=False
    )
    env.reset(seed=0)
    assert Recording.requests == 1 and env.reference.settings["max_iterations"] == 45
    other = make_travtrack_env(scenario="paper", planner=Recording(), plan_cache_dir=cache_dir)
    other.reset(seed=0)
    keys = {p.stem for p in __import__("pathlib").Path(cache_dir).glob("*.npz")}
    assert len(keys) >= 1


def test_config_validation(cache_dir):
    with pytest.raises(ValueError, match="unknown config key"):
        make(cache_dir, preview=3)
    with pytest.raises(ValueError, match="obs_mode"):
        make(cache_dir, obs_mode="dict")
    with pytest.raises(ValueError, match="time_limit"):
        make(cache_dir, time_limit=9.0)  # < final_time 8 + grace 2
    with pytest.raises(ValueError, match="tracking_cost"):
        make(cache_dir, tracking_cost=-1.0)
    with pytest.raises(ValueError, match="unknown SCvxConfig"):
        make(cache_dir, planner={"iterations": 3})
    with pytest.raises(ValueError, match="env's own keys"):
        make(cache_dir, planner={"final_time": 3.0})
    with pytest.raises(ValueError, match="preview_steps"):
        make(cache_dir, preview_steps=0)
    assert {"grace_time", "preview_steps", "plan_cache_dir"} <= set(TRAVTRACK_SCHEMA.options)
    assert "grace_time" in TRAVTRACK_SCHEMA.describe()
    with pytest.raises(RuntimeError, match="reset"):
        make(cache_dir).step(np.zeros(2, dtype=np.float32))
    with pytest.raises(ValueError, match="reference planner"):
        TravTrackEnv(scenario="paper")
    with pytest.raises(ValueError, match="reference planner"):
        make(cache_dir, planner=3)


TRACK_FLOAT_KEYS = [k for k, v in TRAVTRACK_SCHEMA.defaults().items() if isinstance(v, float)]


@pytest.mark.parametrize("key", TRACK_FLOAT_KEYS)
def test_every_float_key_refuses_nan_and_infinities(key):
    assert {"grace_time", "tracking_clip", "steering_bias"} <= set(TRACK_FLOAT_KEYS)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match=rf"invalid config {key}={bad!r}: must"):
            TRAVTRACK_SCHEMA.make({key: bad})


def test_nan_steering_bias_and_a_render_mode_that_is_no_string_are_refused(cache_dir):
    with pytest.raises(ValueError, match="invalid config steering_bias=nan"):
        gym.make("TravTrack-v1", scenario="paper", plan_cache_dir=cache_dir, steering_bias=math.nan)
    for mode in (1, ["rgb_array"]):
        with pytest.raises(ValueError, match="render_mode") as err:
            gym.make("TravTrack-v1", scenario="paper", plan_cache_dir=cache_dir, render_mode=mode)
        assert repr(mode) in str(err.value) and "'rgb_array'" in str(err.value)


def test_a_suite_planned_ahead_serves_every_pool_reset_without_planning(tmp_path, capsys):
    """``trav-env plan --suite train --episodes 3 --out DIR`` stores the references of
    episodes 0..2; a TravTrack env with ``episode_pool=3`` on that store draws only those
    episodes (each the one ``reset(seed=i)`` of a pool-less env gives) and never plans."""
    store = tmp_path / "plans"
    argv = ["plan", "--suite", "train", "--episodes", "3", "--out", str(store)]
    assert main(argv) == 0
    assert "3 planned, 0 already in the store" in capsys.readouterr().out
    assert main(argv) == 0  # again: nothing to plan
    assert "0 planned, 3 already in the store" in capsys.readouterr().out
    plain = gym.make(
        "trav_env.baselines:TravTrack-v1", plan_cache_dir=str(store), terrain_seeds="train"
    )
    starts = {}
    for i in range(3):
        plain.reset(seed=i)
        starts[tuple(plain.unwrapped.scenario.start)] = i
    assert plain.unwrapped.reference_planner.stats.misses == 0
    pooled = gym.make(
        "trav_env.baselines:TravTrack-v1",
        plan_cache_dir=str(store),
        terrain_seeds="train",
        episode_pool=3,
    )
    pooled.reset(seed=7)
    seen = set()
    for _ in range(12):
        pooled.reset()
        seen.add(starts[tuple(pooled.unwrapped.scenario.start)])  # KeyError: not in the pool
    assert seen == {0, 1, 2}
    assert pooled.unwrapped.reference_planner.stats.misses == 0


def test_plan_suite_arguments_are_checked(tmp_path, capsys):
    for argv, match in (
        (["plan", "--suite", "train"], "--suite needs --episodes"),
        (["plan", "--suite", "train", "--episodes", "0"], "--episodes must be >= 1"),
        (["plan", "--episodes", "3"], "give --suite too"),
        (["plan", "--suite", "train", "--episodes", "2", "--json", "x.json"], "do not apply"),
        (["plan", "--suite", "train", "--episodes", "2", "--workers", "0"], "--workers"),
    ):
        assert main([*argv, "--out", str(tmp_path / "s")] if "--out" not in argv else argv) == 2
        assert match in capsys.readouterr().err
