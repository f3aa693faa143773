"""The envs' inputs: config values, limits and types at make, sizes that would exhaust
memory or time, impossible scenario settings, terrain seeds, reset options and endpoints,
actions of the wrong kind, and a step after the episode ended."""

from __future__ import annotations

import json
import math
import time

import gymnasium as gym
import numpy as np
import pytest

import trav_env  # noqa: F401  (registers the environments)
from trav_env.baselines.ipopt import IpoptConfig
from trav_env.baselines.scvx import SCvxPlanner
from trav_env.baselines.scvx.algorithm import MAX_SUBSTEPS
from trav_env.envs.config import TRAVNAV_SCHEMA, make_config

from support import NAV, TRACK, make_track

# -- config: values, limits, types ------------------------------------------------------------


def test_the_paper_scenario_with_other_bounds_is_rejected():
    """ "Config ...: `scenario="paper"` with other `bounds` rejected." """
    with pytest.raises(ValueError, match=r"bounds=\(-5.0, 5.0, -5.0, 5.0\).*scenario='paper'"):
        gym.make(NAV, scenario="paper", bounds=(-5.0, 5.0, -5.0, 5.0))
    with pytest.raises(ValueError, match="scenario='paper'"):
        gym.make(NAV, scenario="paper", bounds=(-7.5, 7.5, -7.5, 7.0))
    env = gym.make(NAV, scenario="paper", bounds=(-7.5, 7.5, -7.5, 7.5))  # its own: fine
    env.reset(seed=0)


INF_VALUES = [
    ("final_time", 1e300),
    ("max_speed", 1e300),
    ("omega_max", 1e300),
    ("speed_gain", 1e300),
    ("time_limit", 1e300),
    ("patch_spacing", 1e300),
    ("coarse_patch_spacing", 1e300),
    ("goal_tolerance", 1e300),
    ("steering_bias", 1e300),
] + [
    (key, 1e308)
    for key in (
        "control_cost",
        "traversability_cost",
        "speed_excess_cost",
        "progress_reward",
        "success_reward",
        "nta_penalty",
        "out_of_bounds_penalty",
        "timeout_penalty",
    )
]


@pytest.mark.parametrize("key, value", INF_VALUES)
def test_values_that_would_make_spaces_or_rewards_inf_are_rejected(key, value):
    """ "Config ...: values so large that spaces or rewards become inf
    (`final_time=1e300`, `max_speed=1e300`, weights 1e308) ...: documented upper limits
    checked at make ..." """
    with pytest.raises(ValueError, match=rf"invalid config {key}={value!r}".replace("+", r"\+")):
        gym.make(NAV, **{key: value})


@pytest.mark.parametrize(
    "key", ["tracking_cost", "heading_cost", "early_end_penalty", "tracking_clip", "grace_time"]
)
def test_travtrack_weights_that_would_make_rewards_inf_are_rejected(tmp_path, key):
    """ "Config ...: weights 1e308 ...: documented upper limits checked at make." """
    with pytest.raises(ValueError, match=key):
        make_track(tmp_path, **{key: 1e308})
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("obs_mode", ["vector", "goal"])
def test_at_the_documented_limits_spaces_and_rewards_stay_finite(obs_mode):
    """ "Config ...: values so large that spaces or rewards become inf ...:
    documented upper limits" (the limits themselves keep everything finite)."""
    weights = {
        key: TRAVNAV_SCHEMA.options[key].check.limits[1]
        for key, value in INF_VALUES
        if value == 1e308
    }
    config = {
        "final_time": 1000.0,
        "num_intervals": 10_000,
        "time_limit": 1e5,
        "max_speed": 100.0,
        "omega_max": 100.0,
        "speed_gain": 1000.0,
        "patch_size": 64,
        "patch_spacing": 100.0,
        "coarse_patch_size": 64,
        "coarse_patch_spacing": 100.0,
        **weights,
    }
    for key, value in config.items():  # they are the limits
        limits = getattr(TRAVNAV_SCHEMA.options[key].check, "limits", None)
        assert limits is not None and limits[1] == value, key
    env = gym.make(NAV, obs_mode=obs_mode, **config)
    spaces = (
        env.observation_space.spaces.values() if obs_mode == "goal" else [env.observation_space]
    )
    for space in spaces:
        assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    for _ in range(30):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        assert math.isfinite(reward) and env.observation_space.contains(obs)
        if terminated or truncated:
            break


def test_the_largest_random_bounds_keep_the_spaces_finite():
    """ "Config ...: values so large that spaces ... become inf ...: checked at
    make" (bounds: the Perlin range is checked at make, and what passes stays finite)."""
    b = 1.6e10  # octaves 1 at scale 1000 m: the lattice coordinate stays below 2^24
    env = gym.make(NAV, bounds=(-b, b, -b, b), h=b / 50, octaves=1, terrain_scale=1000.0)
    assert np.all(np.isfinite(env.observation_space.low))
    assert np.all(np.isfinite(env.observation_space.high))
    env.reset(seed=0)
    _, reward, *_ = env.step(env.action_space.sample())
    assert math.isfinite(reward)
    for bounds in ((-1e39, 1e39, -1e39, 1e39), (-1e300, 1e300, -1e300, 1e300)):
        with pytest.raises(ValueError, match=r"bounds \(-1e\+(39|300)") as info:
            gym.make(NAV, bounds=bounds, h=bounds[1] / 50)
        assert "NaN" not in str(info.value) and " inf" not in str(info.value)


@pytest.mark.parametrize(
    "key, value, match",
    [
        ("h", 1e-3, "MAX_GRID_NODES"),
        ("patch_size", 10**5, "at most 64"),
        ("coarse_patch_size", 10**5, "at most 64"),
        ("render_size", 20000, r"in \[16, 4096\]"),
        ("num_intervals", 10**7, "at most 10000"),
        ("episode_pool", 10**12, "at most 1e+07"),
        ("terrain_bank", 10**6, "at most 100000"),
        ("octaves", 150, "at most 12"),
        ("time_limit", 1e6, "at most 100000"),
    ],
)
def test_sizes_that_exhaust_memory_or_time_are_rejected_at_make(key, value, match):
    """ "Config ...: sizes that exhaust memory or time (`h=1e-3`,
    `patch_size=10**5`, `render_size=20000` ...): documented upper limits checked at make
    ..." """
    started = time.perf_counter()
    with pytest.raises(ValueError, match=rf"{key}={value!r}.*{match}".replace("+", r"\+")):
        gym.make(NAV, **{key: value})
    assert time.perf_counter() - started < 2.0


@pytest.mark.parametrize("key, value", [("preview_steps", 10**6), ("preview_stride", 10**6)])
def test_travtrack_sizes_are_rejected_at_make(tmp_path, key, value):
    """ "Config ...: sizes that exhaust memory or time ...: documented upper
    limits checked at make." """
    with pytest.raises(ValueError, match=rf"{key}={value}.*at most 100"):
        make_track(tmp_path, **{key: value})


def test_planner_substeps_have_a_documented_upper_limit(tmp_path):
    """ "Config ...: planner `substeps=10**7`: documented upper limits checked at
    make ..." """
    for build in (
        lambda: SCvxPlanner(substeps=10**7),
        lambda: IpoptConfig(substeps=10**7),
        lambda: gym.make(TRACK, planner={"substeps": 10**7}, plan_cache_dir=str(tmp_path)),
    ):
        started = time.perf_counter()
        with pytest.raises(ValueError, match=r"substeps must be .*1000.*got 10000000"):
            build()
        assert time.perf_counter() - started < 5.0
    for bad in (0, -3, 2.5, True, "10"):
        with pytest.raises(ValueError, match="substeps"):
            SCvxPlanner(substeps=bad)
    assert MAX_SUBSTEPS == 1000
    assert SCvxPlanner(substeps=MAX_SUBSTEPS).config.substeps == MAX_SUBSTEPS
    assert SCvxPlanner(substeps=np.int64(12)).config.substeps == 12
    assert IpoptConfig(substeps=MAX_SUBSTEPS).substeps == MAX_SUBSTEPS


def test_numpy_scalars_are_accepted_where_a_float_or_int_is(tmp_path):
    """ "`np.float32`/`np.int64` values are accepted where a float or int is." """
    config = {
        "final_time": np.float32(8.0),
        "num_intervals": np.int64(40),
        "max_speed": np.float32(5.0),
        "omega_max": np.float64(1.0),
        "h": np.float32(0.25),
        "octaves": np.int64(3),
        "terrain_scale": np.float32(4.0),
        "terrain_seeds": [np.int64(3), np.uint32(9)],
        "bounds": np.array([-5.0, 5.0, -5.0, 5.0], np.float32),
        "tau0": np.float32(0.25),
        "control_cost": np.float32(0.5),
        "patch_size": np.int64(7),
        "render_size": np.int32(64),
        "min_distance": np.int64(4),
        "time_limit": np.float32(12.0),
    }
    env = gym.make(NAV, render_mode="rgb_array", **config)
    c = env.unwrapped.config
    for key in config:
        value = c[key]
        if isinstance(value, (int, float)):
            assert type(value) in (int, float), (key, type(value))
    assert c["num_intervals"] == 40 and type(c["num_intervals"]) is int
    assert c["bounds"] == (-5.0, 5.0, -5.0, 5.0) and c["terrain_seeds"] == [3, 9]
    json.dumps({k: v for k, v in c.items() if k != "terrain_seeds"})  # plain Python values
    env.reset(seed=0)
    _, reward, *_ = env.step(np.array([0.5, 0.0], np.float32))
    assert math.isfinite(reward) and env.render().shape == (64, 64, 3)
    track = make_track(
        tmp_path,
        preview_steps=np.int64(3),
        grace_time=np.float32(1.0),
        plan_cache_max_mb=np.float32(1.0),
        plan_cache_disk=np.bool_(True),
    )
    track.reset(seed=0)
    assert track.unwrapped.config["preview_steps"] == 3


@pytest.mark.parametrize(
    "config, match",
    [
        ({"tau0": 0.0}, "tau0=0.0"),
        ({"border_margin": 7.4, "min_distance": 0.0}, "border_margin=7.4"),
        ({"border_margin": 7.5, "min_distance": 0.0}, "border_margin=7.5"),
        # the corners of the inner region are no grid nodes: 3.39 m apart at most, not 4.24
        (
            {"bounds": (-2.0, 2.0, -2.0, 2.0), "h": 0.4, "border_margin": 0.5, "min_distance": 4.0},
            "min_distance=4.0",
        ),
        ({"min_distance": 100.0}, "min_distance=100.0"),
        ({"bounds": (0.0, 1e20, 0.0, 1e20), "h": 1e18}, "bounds"),
        ({"bounds": (-1e5, 1e5, -1e5, 1e5), "h": 2000.0, "octaves": 12}, "octaves=12"),
    ],
)
def test_impossible_random_scenario_settings_raise_at_make(config, match):
    """ "Impossible random-scenario settings raise ValueError at make, not
    RuntimeError at reset." """
    with pytest.raises(ValueError, match=match) as info:
        gym.make(NAV, **config)
    assert "no random scenario" in str(info.value) or "random terrains" in str(info.value)


def test_possible_random_scenario_settings_at_the_edge_are_accepted():
    """ "Impossible random-scenario settings raise ValueError at make" (and only
    the impossible ones)."""
    env = gym.make(NAV, bounds=(-2.0, 2.0, -2.0, 2.0), h=0.4, border_margin=0.5, min_distance=2.0)
    env.reset(seed=0)
    gym.make(NAV, tau0=1e-3)  # a tiny tau0 may be unlucky, but it is not impossible
    gym.make(NAV, scenario="paper", tau0=0.0).reset(seed=0)  # the paper's draws nothing


@pytest.mark.parametrize(
    "seeds",
    [
        [2**63],
        [0, 2**64],
        (0, 2**63 + 1),
        (2**63, 2**63 + 2),
        range(2**63 - 1, 2**63 + 1),
        [np.uint64(2**63)],
        [-1],
        range(-1, 5),
    ],
)
def test_terrain_seeds_beyond_the_seed_range(seeds):
    """ "`terrain_seeds` beyond the seed range [0, 2^63) ...: clear errors." """
    with pytest.raises(ValueError, match=r"invalid config terrain_seeds=.*2\^63"):
        gym.make(NAV, terrain_seeds=seeds)


def test_the_last_seed_of_the_range_works():
    """ "`terrain_seeds` beyond the seed range [0, 2^63)" (its last seed is in)."""
    assert make_config({"terrain_seeds": (2**63 - 2, 2**63)})["terrain_seeds"] == range(
        2**63 - 2, 2**63
    )
    env = gym.make(NAV, terrain_seeds=[2**63 - 1])
    env.reset(seed=0)
    assert env.unwrapped.scenario.name == f"random-{2**63 - 1}"


@pytest.mark.parametrize("options", [[("start", (0, 0, 0))], "abc", ("start",), 3, b"{}"])
def test_reset_options_that_are_not_a_mapping(options):
    """ "`reset(options=[...])` that is not a mapping ...: clear errors." """
    env = gym.make(NAV, scenario="paper")
    env.reset(seed=0)
    with pytest.raises(
        ValueError, match=f"reset options must be a mapping, got {type(options).__name__}"
    ):
        env.reset(seed=0, options=options)
    env.reset(seed=0, options={})  # still usable


@pytest.mark.parametrize("key", ["start", "goal"])
@pytest.mark.parametrize("value", ["abc", "1 2 3", [1, "2", 3], None, {"x": 1}])
def test_reset_endpoints_that_are_not_numbers_name_the_value(key, value):
    """ "Errors that name the bad value: ... `start="abc"`." """
    env = gym.make(NAV, scenario="paper")
    env.reset(seed=0)
    with pytest.raises(ValueError) as info:
        env.reset(seed=0, options={key: value})
    assert str(info.value) == f"{key} must be 3 finite numbers (x, y, theta), got {value!r}"


@pytest.mark.parametrize(
    "action",
    [
        np.array([0.5 + 1j, 0.0]),
        np.array([0.5, 0.0], np.complex64),
        [0.5 + 0j, 0.0],
        np.array([0.5, 0.0], dtype=object),
        np.array([object(), 0.0], dtype=object),
        np.array(["0.5", "0"]),
        None,
        {"speed": 1.0},
    ],
    ids=["complex", "complex64", "py-complex", "object-floats", "object", "str", "None", "dict"],
)
def test_actions_that_are_complex_or_object_arrays(action):
    """ "an action that is complex or an object array: clear errors." """
    env = gym.make(NAV, scenario="paper")
    env.reset(seed=0)
    state = env.unwrapped.state
    with pytest.raises(ValueError, match=r"action must be 2 finite real numbers.*got ") as info:
        env.step(action)
    assert "dtype" in str(info.value)
    np.testing.assert_array_equal(env.unwrapped.state, state)  # nothing moved
    assert env.unwrapped.time == 0.0
    env.step(np.array([0.5, 0.0], np.float32))  # and the env goes on


# -- step after the end -----------------------------------------------------------------------


def _run_to_the_end(env) -> None:
    for _ in range(10_000):
        *_, terminated, truncated, _ = env.step(np.array([1.0, 1.0], np.float32))
        if terminated or truncated:
            return
    raise AssertionError("the episode did not end")


@pytest.mark.parametrize("env_id", [NAV, TRACK])
def test_step_after_the_episode_ended_raises(env_id, tmp_path):
    """ "`step` after an episode ended without `reset`: raises RuntimeError." """
    env = make_track(tmp_path) if env_id == TRACK else gym.make(env_id, scenario="paper")
    env.reset(seed=0)
    _run_to_the_end(env)
    end_state, end_time = env.unwrapped.state, env.unwrapped.time
    for _ in range(2):
        with pytest.raises(RuntimeError, match=r"episode has ended.*reset\(\)"):
            env.step(np.array([1.0, 0.0], np.float32))
    np.testing.assert_array_equal(env.unwrapped.state, end_state)
    assert env.unwrapped.time == end_time
    env.reset(seed=0)
    env.step(np.array([1.0, 0.0], np.float32))  # a reset starts a new episode
