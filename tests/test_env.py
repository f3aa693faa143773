"""TravNav-v1: config, actions, physics, reward, observations, scenarios, reproducibility."""

from __future__ import annotations

import math

import gymnasium as gym
import noise
import numpy as np
import pytest
from scipy import sparse
from scipy.integrate import solve_ivp
from scipy.interpolate import RegularGridInterpolator
from scipy.sparse import csgraph

import trav_env  # noqa: F401
from trav_env.envs.config import TRAVNAV_SCHEMA, Option, default_config, make_config, positive_float
from trav_env.geodesic import geodesic_distance
from trav_env.maps import TraversabilityMap, bilinear
from trav_env.paper import PAPER
from trav_env.robot import RobotLimits

ENV_ID = "trav_env:TravNav-v1"


def make(**config):
    return gym.make(ENV_ID, **config).unwrapped


def band_map(threshold_x: float = 2.0, half: float = 5.0, h: float = 0.2) -> TraversabilityMap:
    """A map that is free (T = 0) for x < threshold_x and non-traversable (T = 1) beyond."""
    x = np.arange(-half, half + h / 2, h)
    values = np.where(x[:, None] >= threshold_x, 1.0, 0.0) * np.ones((1, x.size))
    return TraversabilityMap(values, x, x.copy())


# ---------------------------------------------------------------------------- config


def test_defaults_are_the_papers():
    c = default_config()
    limits = RobotLimits()
    assert c["scenario"] == "random"
    assert (c["final_time"], c["num_intervals"]) == (8.0, 40)
    assert c["max_speed"] == pytest.approx(20 / 3.6) and c["omega_max"] == pytest.approx(
        math.pi / 3
    )
    assert (c["speed_gain"], c["tau0"], c["tau1"], c["epsilon"], c["h"], c["octaves"]) == (
        limits.speed_gain,
        limits.tau0,
        limits.tau1,
        0.05,
        0.2,
        4,
    )
    assert c["bounds"] == (-7.5, 7.5, -7.5, 7.5)
    assert c["time_limit"] == 2 * c["final_time"]
    env = make()
    assert env.dt == pytest.approx(0.2) and env.final_time == 8.0
    assert env.limits.tau1 == 0.9 and env.config == c


def test_unknown_key_lists_valid_keys():
    with pytest.raises(ValueError, match="unknown config key") as err:
        make_config({"tau2": 1.0})
    assert "tau1" in str(err.value) and "final_time" in str(err.value)
    with pytest.raises(ValueError, match="unknown config key"):
        gym.make(ENV_ID, max_sped=3.0)


@pytest.mark.parametrize(
    ("user", "key"),
    [
        ({"tau0": 0.9, "tau1": 0.9}, "tau0"),
        ({"tau0": 0.95}, "tau0"),
        ({"tau1": 1.5}, "tau1"),
        ({"h": 0.0}, "h"),
        ({"h": -0.2}, "h"),
        ({"h": 0.7}, "h"),
        ({"max_speed": -1.0}, "max_speed"),
        ({"omega_max": 0.0}, "omega_max"),
        ({"speed_gain": -5.0}, "speed_gain"),
        ({"num_intervals": 0}, "num_intervals"),
        ({"num_intervals": 2.5}, "num_intervals"),
        ({"integration_step": 0.0}, "integration_step"),
        ({"integration_step": 5.0}, "integration_step"),
        ({"speed_tolerance": 1e-9}, "speed_tolerance"),
        ({"event_tolerance": 1.0}, "event_tolerance"),
        ({"speed_limit_sampling": "sometimes"}, "speed_limit_sampling"),
        ({"steering_bias": 5.0}, "steering_bias"),
        ({"final_time": float("nan")}, "final_time"),
        ({"scenario": "moon"}, "scenario"),
        ({"obs_mode": "pixels"}, "obs_mode"),
        ({"speed_limit_mode": "ignore"}, "speed_limit_mode"),
        ({"fit": "cubic"}, "fit"),
        ({"render_mode": "ansi"}, "render_mode"),
        ({"patch_size": 0}, "patch_size"),
        ({"goal_tolerance": 0.0}, "goal_tolerance"),
        ({"time_limit": -1.0}, "time_limit"),
        ({"bounds": (0, 1, 2)}, "bounds"),
        ({"bounds": (1, 0, 0, 1)}, "bounds"),
        ({"epsilon": 0.95}, "epsilon"),
        ({"terrain_seeds": []}, "terrain_seeds"),
        ({"terrain_seeds": [1, -2]}, "terrain_seeds"),
        ({"terrain_seeds": [1.5]}, "terrain_seeds"),
        ({"terrain_seeds": (5, 3)}, "terrain_seeds"),
        ({"terrain_seeds": (1, 2, 3)}, "terrain_seeds"),
        ({"terrain_seeds": "abc"}, "terrain_seeds"),
        ({"terrain_seeds": "train:0"}, r"'train:n' needs n a whole number in \[1, 2147483648\]"),
        ({"terrain_seeds": "val:-3"}, "'val:n' needs n"),
        ({"terrain_seeds": "test:2e3"}, "'test:n' needs n"),
        ({"terrain_seeds": "test:16777217"}, "'test:n' needs n"),
        ({"terrain_seeds": "nope:5"}, "unknown seed split 'nope'"),
        ({"control_cost": -1.0}, "control_cost"),
        ({"success_reward": 1e308}, "success_reward"),
    ],
)
@pytest.mark.filterwarnings("ignore:.*render_mode='ansi':UserWarning")
def test_invalid_values_name_key(user, key):
    with pytest.raises(ValueError, match=key):
        make_config(user)
    with pytest.raises(ValueError, match=key):
        gym.make(ENV_ID, **user)


FLOAT_KEYS = [k for k, v in TRAVNAV_SCHEMA.defaults().items() if isinstance(v, float)]


@pytest.mark.parametrize("key", FLOAT_KEYS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_every_float_key_refuses_non_finite_values(key, bad):
    assert len(FLOAT_KEYS) >= 25  # every float key, not the few a check happens to catch
    with pytest.raises(ValueError, match=rf"invalid config {key}={bad!r}: must"):
        make_config({key: bad})


def test_steering_bias_nan_or_huge_is_refused_at_make():
    for bad in (float("nan"), np.float64("nan"), float("-inf"), 10**400):
        with pytest.raises(ValueError, match=r"invalid config steering_bias=.*: must"):
            gym.make(ENV_ID, steering_bias=bad)


def test_the_schema_refuses_non_finite_floats_whatever_a_keys_check():
    # the finiteness check is the schema's own: a key whose check lets NaN through, or a
    # tuple of floats, is still refused
    schema = TRAVNAV_SCHEMA.extend(
        options={
            "gain": Option(1.0, "a gain", float),
            "pair": Option((0.0, 1.0), "two numbers", lambda v: tuple(float(x) for x in v)),
        }
    )
    assert schema.make({"gain": 2.0, "pair": [1, 2]})["pair"] == (1.0, 2.0)
    with pytest.raises(ValueError, match=r"invalid config gain=nan: must be a finite number"):
        schema.make({"gain": math.nan})
    with pytest.raises(ValueError, match=r"invalid config pair=\(0.0, inf\): must be a finite"):
        schema.make({"pair": (0.0, math.inf)})


@pytest.mark.parametrize("mode", [1, ["human"], 2.5, b"human"])
def test_a_render_mode_that_is_no_string_is_refused_naming_the_modes(mode):
    for maker in (lambda: gym.make(ENV_ID, render_mode=mode), lambda: make(render_mode=mode)):
        with pytest.raises(ValueError, match="render_mode") as err:
            maker()
        assert repr(mode) in str(err.value)
        assert "'human'" in str(err.value) and "'rgb_array'" in str(err.value)
    assert gym.make(ENV_ID, render_mode="rgb_array_list").render_mode == "rgb_array_list"


def test_epsilon_that_leaves_no_free_ground_below_tau0_is_refused_at_make():
    # random scenarios join nodes with T < tau0 through ground with T < tau1 - epsilon
    with pytest.raises(ValueError, match=r"epsilon=0.85: .* at most tau1 - tau0 = 0.7\b"):
        gym.make(ENV_ID, epsilon=0.85)
    with pytest.raises(ValueError, match=r"epsilon=0.35: .* tau1 - tau0 = 0.3\b"):
        make_config({"epsilon": 0.35, "tau0": 0.5, "tau1": 0.8})
    assert make_config({"epsilon": 0.7})["epsilon"] == 0.7  # the bound itself
    assert make_config({"epsilon": 0.85, "scenario": "paper"})["epsilon"] == 0.85  # no drawing


def test_a_reset_that_finds_no_scenario_names_epsilon():
    env = make(epsilon=0.6, terrain_seeds=[0])  # free ground only below T = 0.3
    with pytest.raises(RuntimeError, match=r"tau1 - epsilon = 0.3\).*epsilon"):
        env.reset(seed=0)


@pytest.mark.parametrize("seed", [True, False, np.bool_(True), 1.0, "3", -1, [3], 2.5])
def test_a_reset_seed_must_be_a_non_negative_integer(seed):
    env = make()
    with pytest.raises(ValueError, match="seed must be None or a non-negative integer") as err:
        env.reset(seed=seed)
    assert repr(seed) in str(err.value)


def test_a_numpy_integer_seed_is_the_same_seed():
    a, b = make(), make()
    assert repr(a.reset(seed=np.int64(7))) == repr(b.reset(seed=7))


def test_terrain_seed_forms():
    assert make_config({"terrain_seeds": (3, 7)})["terrain_seeds"] == range(3, 7)
    assert make_config({"terrain_seeds": "train:1000"})["terrain_seeds"] == range(1000)
    assert make_config({"terrain_seeds": "val:5"})["terrain_seeds"] == range(2**31, 2**31 + 5)
    assert make_config({"terrain_seeds": range(2, 4)})["terrain_seeds"] == range(2, 4)
    assert make_config({"terrain_seeds": [5, np.int64(9)]})["terrain_seeds"] == [5, 9]
    for user in ({"terrain_seeds": [3, 9]}, {"terrain_seeds": (3, 9)}, {"h": 0.3, "tau0": 0.1}):
        config = make_config(user)
        assert make_config(config) == config  # a merged config is a valid input (round trip)


def test_schema_extension():
    schema = TRAVNAV_SCHEMA.extend(
        options={"lookahead": Option(1.5, "lookahead distance, m", positive_float)},
        defaults={"time_limit": 20.0},
    )
    config = schema.make({"lookahead": 2.0})
    assert config["lookahead"] == 2.0 and config["time_limit"] == 20.0
    assert config["tau1"] == 0.9
    with pytest.raises(ValueError, match="lookahead"):
        schema.make({"lookahead": -1.0})
    with pytest.raises(ValueError, match="tau0"):
        schema.make({"tau0": 0.95})
    with pytest.raises(ValueError, match="already exists"):
        TRAVNAV_SCHEMA.extend(options={"h": Option(0.1, "", positive_float)})
    with pytest.raises(ValueError, match="unknown option"):
        TRAVNAV_SCHEMA.extend(defaults={"nope": 1})
    assert "lookahead" not in default_config()
    assert "tau1" in TRAVNAV_SCHEMA.describe()


# ---------------------------------------------------------------------------- actions


def test_action_rescaling_and_inverse():
    env = make()
    assert env.control_from_action(np.array([-1.0, -1.0], np.float32)) == (
        0.0,
        -env.limits.omega_max,
    )
    u1, u2 = env.control_from_action([1.0, 0.5])
    assert u1 == pytest.approx(env.limits.max_speed) and u2 == pytest.approx(
        env.limits.omega_max / 2
    )
    assert env.control_from_action([7.0, -3.0]) == env.control_from_action([1.0, -1.0])
    rng = np.random.default_rng(0)
    for a in rng.uniform(-1, 1, size=(20, 2)).astype(np.float32):
        back = env.action_from_control(env.control_from_action(a))
        assert back.dtype == np.float32
        np.testing.assert_allclose(back, a, atol=1e-6)
    np.testing.assert_array_equal(env.action_from_control([100.0, -100.0]), [1.0, -1.0])


@pytest.mark.parametrize("bad", [[np.nan, 0.0], [0.0, np.inf], [-np.inf, 0.0]])
def test_non_finite_action_raises(bad):
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array(bad, dtype=np.float32))


@pytest.mark.parametrize("bad", [[0.0], [0.0, 0.0, 0.0], [[0.0, 0.0]]])
def test_wrong_action_shape_raises(bad):
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.array(bad, dtype=np.float32))


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        make().step(np.zeros(2, np.float32))


def test_out_of_box_actions_are_clipped():
    a, b = make(scenario="paper"), make(scenario="paper")
    a.reset(seed=1)
    b.reset(seed=1)
    for _ in range(5):
        ra = a.step(np.array([3.0, -9.0], np.float32))
        rb = b.step(np.array([1.0, -1.0], np.float32))
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1:4] == rb[1:4]
        if ra[2] or ra[3]:
            break


# ---------------------------------------------------------------------------- physics and reward


def _expected_speed_limit(config, t):
    return config["max_speed"] / (1.0 + config["speed_gain"] * max(t - config["tau0"], 0.0))


def _noise_terrain(terrain):
    """The paper terrain's ``T`` written out with the noise package (independent of the
    compiled Perlin)."""

    def T(x, y):
        raw = noise.pnoise2(
            x / terrain.scale + terrain._ox,
            y / terrain.scale + terrain._oy,
            octaves=terrain.octaves,
            persistence=terrain.persistence,
            lacunarity=terrain.lacunarity,
            repeatx=1024,
            repeaty=1024,
            base=terrain.seed % 256,
        )
        return min(max((raw - terrain._low) * terrain._inv_span, 0.0), 1.0)

    return T


@pytest.mark.parametrize("mode", ["clip", "penalize"])
def test_rollout_matches_independent_recomputation(mode):
    """The continuous speed limit, the Dubins flow and every reward term against solve_ivp on
    the noise package's terrain; the paper objective from the infos."""
    env = make(scenario="paper", speed_limit_mode=mode)
    c = env.config
    env.reset(seed=0)
    T = _noise_terrain(env.scenario.terrain)
    goal = env.scenario.goal
    rng = np.random.default_rng(1)
    objective_env = objective_ref = 0.0
    dt = c["final_time"] / c["num_intervals"]
    steps = 0
    for _ in range(60):
        state = env.state
        action = np.array([rng.uniform(-0.6, 1.0), rng.uniform(-1, 1)], np.float32)
        command = (float(action[0]) + 1.0) / 2.0 * c["max_speed"]
        turn = float(action[1]) * c["omega_max"]
        _, reward, terminated, truncated, info = env.step(action)
        steps += 1
        t_node = T(state[0], state[1])

        def f(_, s, command=command, turn=turn):
            limit = _expected_speed_limit(c, T(s[0], s[1]))
            speed = min(command, limit) if mode == "clip" else command
            return [speed * math.cos(s[2]), speed * math.sin(s[2]), turn, max(command - limit, 0.0)]

        duration = info["time"] - steps * dt + dt
        sol = solve_ivp(f, (0.0, duration), [*state, 0.0], rtol=1e-9, atol=1e-11, max_step=1e-3)
        reference = sol.y[:, -1]
        np.testing.assert_allclose(env.state[:2], reference[:2], atol=3e-3)
        assert env.state[2] == pytest.approx(reference[2], abs=1e-12)
        assert info["speed_limit"] == pytest.approx(
            _expected_speed_limit(c, T(*env.state[:2])), abs=1e-5
        )
        assert info["cost_traversability"] == pytest.approx(t_node, abs=1e-6)
        assert info["spline_traversability"] == pytest.approx(
            float(env.spline.value(state[0], state[1])), abs=1e-12
        )
        travelled = math.hypot(*(env.state[:2] - state[:2]))
        assert info["speed"] * duration >= travelled - 1e-9  # the arc is longer than its chord
        assert info["cost_control"] == pytest.approx(info["speed"] ** 2 + turn**2, rel=1e-12)
        if mode == "penalize":
            assert info["speed"] == pytest.approx(command, rel=1e-12)
        w = c
        expected = {
            "control_cost": -w["control_cost"] * info["cost_control"] * duration,
            "traversability_cost": -w["traversability_cost"]
            * info["cost_traversability"]
            * duration,
            "speed_excess_cost": -w["speed_excess_cost"] * reference[3]
            if mode == "penalize"
            else 0.0,
            "progress_reward": w["progress_reward"]
            * (np.hypot(*(state[:2] - goal[:2])) - np.hypot(*(env.state[:2] - goal[:2]))),
            "success_reward": w["success_reward"] * info["is_success"],
            "nta_penalty": -w["nta_penalty"] * info["nta"],
            "out_of_bounds_penalty": -w["out_of_bounds_penalty"] * info["out_of_bounds"],
            "timeout_penalty": -w["timeout_penalty"] * (truncated and not info["is_success"]),
        }
        for name, value in expected.items():
            assert info["rewards"][name] == pytest.approx(value, rel=1e-6, abs=2e-3), name
        assert reward == pytest.approx(sum(info["rewards"].values()), rel=1e-12)
        objective_env += info["cost_control"] + info["cost_traversability"]
        objective_ref += info["speed"] ** 2 + turn**2 + t_node
        if terminated or truncated:
            break
    assert steps > 5
    assert objective_env == pytest.approx(objective_ref, rel=1e-6)


def test_nta_terminates_with_penalty():
    env = make()
    env.reset(seed=0, options={"map": band_map(2.0), "start": (0.0, 0.0, 0.0), "goal": (-3, -3, 0)})
    for _ in range(10):
        _, _, terminated, _, info = env.step(np.array([1.0, 0.0], np.float32))
        if terminated:
            break
    assert terminated and info["nta"] and not info["out_of_bounds"] and not info["is_success"]
    assert info["rewards"]["nta_penalty"] == -env.config["nta_penalty"]
    assert env.scenario.terrain.value_at(*env.state[:2]) > env.limits.tau1
    assert info["max_traversability"] > env.limits.tau1


def test_a_thin_nta_strip_is_caught_at_its_edge():
    """A 0.44 m strip (three 0.2 m cells of a raster) crossed at full speed: one control
    period jumps 1.1 m, the entry is still found, at the strip's edge."""
    x = np.arange(-5.0, 5.0 + 0.1, 0.2)
    values = np.where(np.isin(np.round(x, 6), [0.8, 1.0, 1.2]), 1.0, 0.0)[:, None] * np.ones(x.size)
    strip = TraversabilityMap(values, x, x.copy())
    env = make()
    env.reset(seed=0, options={"map": strip, "start": (-0.5, 0.0, 0.0), "goal": (-3.0, 3.0, 0.0)})
    for _ in range(2):
        _, _, terminated, _, info = env.step(np.array([1.0, 0.0], np.float32))
        if terminated:
            break
    assert info["nta"]
    # T = (x - 0.6) / 0.2 on the ramp before the strip: T > tau1 from x = 0.78
    assert env.state[0] == pytest.approx(0.6 + 0.2 * env.limits.tau1, abs=2e-4)


def test_leaving_bounds_terminates():
    env = make()
    env.reset(
        seed=0, options={"map": band_map(100.0), "start": (4.0, 0.0, 0.0), "goal": (-3, 0, 0)}
    )
    for _ in range(10):
        _, _, terminated, _, info = env.step(np.array([1.0, 0.0], np.float32))
        if terminated:
            break
    assert terminated and info["out_of_bounds"] and not info["nta"]
    assert env.state[0] == pytest.approx(5.0, abs=2e-4)  # the exit itself
    assert info["rewards"]["out_of_bounds_penalty"] == -env.config["out_of_bounds_penalty"]


def test_success_within_tolerance():
    env = make(goal_tolerance=0.3)
    env.reset(
        seed=0, options={"map": band_map(100.0), "start": (-3.0, 1.0, 0.0), "goal": (1, 1, 2)}
    )
    for _ in range(20):
        _, _, terminated, _, info = env.step(np.array([0.0, 0.0], np.float32))
        if terminated:
            break
    assert terminated and info["is_success"]
    assert info["distance_to_goal"] == pytest.approx(0.3, abs=2e-4)  # the pass itself
    assert info["rewards"]["success_reward"] == env.config["success_reward"]


def test_truncation_after_time_limit():
    env = make(time_limit=3.0)
    env.reset(seed=0, options={"map": band_map(100.0), "start": (0.0, 0.0, 0.0), "goal": (3, 3, 0)})
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(np.array([-1.0, 1.0], np.float32))
        steps += 1
        assert not terminated
        if truncated:
            break
    assert steps == round(3.0 / env.dt) and info["time"] == pytest.approx(3.0)
    assert env.time == pytest.approx(3.0)


# ---------------------------------------------------------------------------- observations


def test_vector_observation_content():
    env = make(scenario="paper", patch_size=7, patch_spacing=0.7)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(3)
    for _ in range(15):
        x, y, theta = env.state
        goal = env.scenario.goal
        c, s = math.cos(theta), math.sin(theta)
        dx, dy = goal[0] - x, goal[1] - y
        ahead, left = c * dx + s * dy, -s * dx + c * dy
        value, gx, gy = env.spline.value_and_gradient(x, y)
        m = env.scenario.map
        ticks = (np.arange(7) - 3) * 0.7
        fa, fl = np.meshgrid(ticks, ticks, indexing="ij")
        px, py = x + c * fa - s * fl, y + s * fa + c * fl
        inside = (px >= m.x[0]) & (px <= m.x[-1]) & (py >= m.y[0]) & (py <= m.y[-1])
        patch = np.where(inside, bilinear(m.values, m.x, m.y, px, py), 1.0)
        t_true = env.scenario.terrain.value_at(x, y)
        expected = np.concatenate(
            [
                [
                    ahead,
                    left,
                    left / np.hypot(ahead, left),
                    ahead / np.hypot(ahead, left),
                    _expected_speed_limit(env.config, t_true),
                    value,
                    gx,
                    gy,
                    env.config["time_limit"] - env.time,
                ],
                patch.ravel(),
            ]
        )
        np.testing.assert_allclose(obs, expected.astype(np.float32), rtol=1e-5, atol=1e-5)
        obs, _, terminated, truncated, _ = env.step(rng.uniform(-0.5, 1, 2).astype(np.float32))
        if terminated or truncated:
            break


def test_geodesic_observation_is_the_fields_steepest_descent_and_value():
    """``geodesic_observation``: against the field interpolated by scipy and differentiated
    by forward differences (the kernel's cell convention), rotated into the body frame."""
    env = make(progress_metric="geodesic", geodesic_observation=True, terrain_seeds=(0, 50))
    layout = env.observation_layout
    assert layout.names[-3:] == ("geodesic_ahead", "geodesic_left", "geodesic_distance")
    rng = np.random.default_rng(4)
    checked = 0
    for episode in range(4):
        obs, info = env.reset(seed=episode)
        m, goal, c = env.scenario.map, env.scenario.goal, env.config
        field = geodesic_distance(
            m.values, m.x[0], m.y[0], m.h, goal[0], goal[1], c["tau1"] - c["epsilon"]
        )
        interpolate = RegularGridInterpolator((m.x, m.y), field)
        for _ in range(25):
            x, y, theta = env.state
            px, py = np.clip(x, m.x[0], m.x[-1]), np.clip(y, m.y[0], m.y[-1])
            value = interpolate([px, py])[0]
            step = 1e-7
            sx = step if px + step <= m.x[-1] else -step
            sy = step if py + step <= m.y[-1] else -step
            gx = (interpolate([px + sx, py])[0] - value) / sx
            gy = (interpolate([px, py + sy])[0] - value) / sy
            norm = math.hypot(gx, gy)
            ca, sa = math.cos(theta), math.sin(theta)
            ahead = -(ca * gx + sa * gy) / norm
            left = -(-sa * gx + ca * gy) / norm
            got = [obs[layout.slice(k)][0] for k in layout.names[-3:]]
            np.testing.assert_allclose(got[:2], [ahead, left], atol=2e-4)
            np.testing.assert_allclose(got[2], value, rtol=1e-6)
            assert got[2] == pytest.approx(info["distance_to_goal"], rel=1e-6)  # the reward's
            checked += 1
            obs, _, terminated, truncated, info = env.step(
                rng.uniform(-0.2, 1.0, 2).astype(np.float32)
            )
            if terminated or truncated:
                break
    assert checked >= 40


def test_geodesic_field_is_scipys_dijkstra_on_free_nodes():
    """The free nodes' geodesic distances against scipy's Dijkstra on the 8-connected grid,
    from a source joined to the goal cell's free nodes by their straight-line distances."""
    values = TraversabilityMap.perlin(seed=7)[0].values
    nx, ny = values.shape
    # at this threshold the free ground has four 8-connected components
    h, x0, y0, goal, blocked = 0.2, -7.5, -7.5, (1.23, -0.71), 0.6
    field = geodesic_distance(values, x0, y0, h, goal[0], goal[1], blocked)
    free = values <= blocked
    source = nx * ny
    rows, cols, weights = [], [], []
    for i in range(nx):
        for j in range(ny):
            for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
                a, b = i + di, j + dj
                if 0 <= a < nx and 0 <= b < ny and free[i, j] and free[a, b]:
                    rows.append(i * ny + j)
                    cols.append(a * ny + b)
                    weights.append(h * math.hypot(di, dj))
    gi, gj = int((goal[0] - x0) // h), int((goal[1] - y0) // h)
    for i in (gi, gi + 1):
        for j in (gj, gj + 1):
            if free[i, j]:
                rows.append(source)
                cols.append(i * ny + j)
                weights.append(math.hypot(x0 + i * h - goal[0], y0 + j * h - goal[1]))
    graph = sparse.coo_array((weights, (rows, cols)), shape=(source + 1, source + 1))
    expected = csgraph.dijkstra(graph.tocsr(), directed=False, indices=source)[:source]
    reachable = free.ravel() & np.isfinite(expected)
    assert reachable.sum() > 1000
    np.testing.assert_allclose(field.ravel()[reachable], expected[reachable], rtol=1e-12)
    # free nodes that cannot reach the goal lie beyond every reachable one
    unreachable = free.ravel() & ~np.isfinite(expected)
    assert unreachable.any()
    assert np.all(field.ravel()[unreachable] > expected[reachable].max())


def test_geodesic_observation_needs_the_geodesic_metric_and_a_bool():
    with pytest.raises(ValueError, match="geodesic_observation=True with progress_metric"):
        gym.make(ENV_ID, geodesic_observation=True)
    with pytest.raises(ValueError, match="geodesic_observation=1: must be True or False"):
        gym.make(ENV_ID, progress_metric="geodesic", geodesic_observation=1)
    env = make(progress_metric="geodesic", geodesic_observation=np.bool_(True))
    assert env.observation_space.shape == (make().observation_space.shape[0] + 3,)


@pytest.mark.parametrize(
    "obs_mode, extra",
    [
        ("vector", {}),
        ("goal", {}),
        ("vector", {"progress_metric": "geodesic", "geodesic_observation": True}),
    ],
)
def test_observations_stay_in_space_over_long_rollouts(obs_mode, extra):
    env = gym.make(ENV_ID, obs_mode=obs_mode, terrain_seeds=(0, 50), **extra)
    space = env.observation_space
    bounded = space["observation"] if obs_mode == "goal" else space
    assert np.all(np.isfinite(bounded.low)) and np.all(np.isfinite(bounded.high))
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    episodes = 0
    for _ in range(3000):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert space.contains(obs)
        if terminated or truncated:
            episodes += 1
            obs, _ = env.reset()
            assert space.contains(obs)
    assert episodes >= 10


# ---------------------------------------------------------------------------- goal mode


def test_goal_mode_compute_reward_batched_matches_steps():
    env = make(obs_mode="goal", scenario="paper")
    assert not hasattr(make(), "compute_reward")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    achieved, desired, infos, rewards = [], [], [], []
    for _ in range(40):
        obs, reward, terminated, truncated, info = env.step(
            rng.uniform(-1, 1, 2).astype(np.float32)
        )
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(reward)
        recomputed = env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert reward == pytest.approx(recomputed, rel=1e-12, abs=1e-12)
        if terminated or truncated:
            break
    batch = env.compute_reward(np.array(achieved), np.array(desired), np.array(infos))
    np.testing.assert_allclose(batch, rewards, rtol=1e-12, atol=1e-12)
    # relabelled goals: independent recomputation
    c = env.config
    new_goals = rng.uniform(-7, 7, size=(len(infos), 2))
    new_goals[-1] = achieved[-1]
    relabelled = env.compute_reward(np.array(achieved), new_goals, np.array(infos))
    for k, info in enumerate(infos):
        before = np.hypot(*(np.array(info["previous_position"]) - new_goals[k]))
        after = np.hypot(*(achieved[k] - new_goals[k]))
        goal_free = (
            sum(
                info["rewards"][name]
                for name in ("control_cost", "traversability_cost", "speed_excess_cost")
            )
            + info["rewards"]["nta_penalty"]
            + info["rewards"]["out_of_bounds_penalty"]
        )
        reached = after <= c["goal_tolerance"]
        expected = (
            goal_free
            + c["progress_reward"] * (before - after)
            + (c["success_reward"] if reached else 0.0)
            - (c["timeout_penalty"] if info["time_limit_reached"] and not reached else 0.0)
        )
        assert relabelled[k] == pytest.approx(expected, rel=1e-12, abs=1e-12)
    # the last goal is the achieved position itself: the relabelled step is a success
    bonus_free = env.compute_reward(np.array(achieved[-1:]), new_goals[-1:] + 100.0, infos[-1:])
    assert relabelled[-1] - bonus_free[0] >= c["success_reward"]  # triangle inequality
    with pytest.raises(ValueError, match="copy_info_dict"):
        env.compute_reward(np.array(achieved), np.array(desired), [{} for _ in infos])


# ---------------------------------------------------------------------------- scenarios


def test_paper_scenario():
    env = make(scenario="paper")
    env.reset(seed=0)
    np.testing.assert_array_equal(env.scenario.start, PAPER.start)
    np.testing.assert_array_equal(env.scenario.goal, PAPER.goal)
    assert env.scenario.name == "paper" and env.spline.fit == "paper"
    np.testing.assert_array_equal(env.state, PAPER.start)


def test_random_scenarios_and_seed_splits():
    env = make()
    names = set()
    for seed in range(4):
        env.reset(seed=seed)
        names.add(env.scenario.name)
        assert np.hypot(*(env.scenario.start[:2] - env.scenario.goal[:2])) >= 8.0
        assert env.scenario.terrain.value_at(*env.scenario.start[:2]) < env.limits.tau0
    assert len(names) == 4
    listed = make(terrain_seeds=[11, 12])
    ranged = make(terrain_seeds=(100, 103))
    for seed in range(6):
        listed.reset(seed=seed)
        ranged.reset(seed=seed)
        assert listed.scenario.name in {"random-11", "random-12"}
        assert int(ranged.scenario.name.split("-")[1]) in range(100, 103)


def test_reset_with_user_map_and_terrain():
    env = make()
    m = band_map(3.0)
    env.reset(seed=0, options={"map": m, "start": (0.0, 0.0, 0.5), "goal": (-2.0, 2.0, 0.0)})
    assert env.scenario.map is m and env.spline.x.size == m.x.size
    np.testing.assert_array_equal(env.state, [0.0, 0.0, 0.5])
    terrain = m.terrain()
    env.reset(options={"map": terrain, "start": (0.0, 0.0, 0.0), "goal": (-2.0, 2.0, 0.0)})
    np.testing.assert_allclose(env.scenario.map.values, m.values)
    env.reset(seed=0, options={"goal": (4.0, 5.0, 0.0)})
    np.testing.assert_array_equal(env.scenario.goal, [4.0, 5.0, 0.0])


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"map": "band", "start": (0, 0, 0), "goal": (1, 1, 0)}, "TraversabilityMap"),
        ({"map": "MAP"}, "needs 'start' and 'goal'"),
        ({"map": "MAP", "start": (4.0, 0, 0), "goal": (-2, 2, 0)}, "non-traversable"),
        ({"map": "MAP", "start": (0, 0, 0), "goal": (9.0, 0, 0)}, "outside the map bounds"),
        ({"map": "MAP", "start": (0, 0), "goal": (1, 1, 0)}, "start must be 3 finite"),
        ({"map": "MAP", "start": (0, np.nan, 0), "goal": (1, 1, 0)}, "start must be 3 finite"),
        ({"start": (20.0, 0.0, 0.0)}, "start"),
        ({"target": (1, 1, 0)}, "unknown reset option"),
    ],
)
def test_bad_reset_options_raise(options, match):
    env = make(scenario="paper")
    options = {k: (band_map(3.0) if v == "MAP" else v) for k, v in options.items()}
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


def test_custom_map_beyond_the_config_bounds_raises():
    env = make(obs_mode="goal")
    big = band_map(100.0, half=10.0)
    with pytest.raises(ValueError, match=r"beyond the env's bounds"):
        env.reset(options={"map": big, "start": (8.0, 8.0, 0.0), "goal": (9.0, 9.0, 0.0)})
    wide = make(obs_mode="goal", bounds=(-10.0, 10.0, -10.0, 10.0))
    observation, _ = wide.reset(
        options={"map": big, "start": (8.0, 8.0, 0.0), "goal": (9.0, 9.0, 0.0)}
    )
    np.testing.assert_allclose(observation["achieved_goal"], (8.0, 8.0))
    np.testing.assert_allclose(observation["desired_goal"], (9.0, 9.0))


def test_custom_map_bounds_are_the_maps():
    env = make()
    env.reset(options={"map": band_map(100.0, half=3.0), "start": (1, 0, 0), "goal": (-2, 2, 0)})
    np.testing.assert_allclose(env.scenario.map.bounds, (-3.0, 3.0, -3.0, 3.0))
    for _ in range(5):
        _, _, terminated, _, info = env.step(np.array([1.0, 0.0], np.float32))
        if terminated:
            break
    assert info["out_of_bounds"] and 3.0 < env.state[0] < 4.5


# ---------------------------------------------------------------------------- reproducibility


@pytest.mark.parametrize("obs_mode", ["vector", "goal"])
def test_same_seed_same_episode_bitwise(obs_mode):
    envs = [gym.make(ENV_ID, obs_mode=obs_mode) for _ in range(2)]
    traces = []
    for env in envs:
        env.action_space.seed(5)
        obs, info = env.reset(seed=42)
        trace = [obs, info]
        for _ in range(200):
            step = env.step(env.action_space.sample())
            trace.append(step)
            if step[2] or step[3]:
                trace.append(env.reset())
        traces.append(trace)
    for a, b in zip(*traces, strict=True):
        assert repr(a) == repr(b)
    other = gym.make(ENV_ID, obs_mode=obs_mode)
    other.reset(seed=43)
    envs[0].reset(seed=42)
    assert other.unwrapped.scenario.name != envs[0].unwrapped.scenario.name


def test_privileged_api():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    u = env.unwrapped
    from trav_env import BSplineSurface, RobotLimits, Scenario

    assert isinstance(u.scenario, Scenario) and isinstance(u.spline, BSplineSurface)
    assert isinstance(u.limits, RobotLimits) and isinstance(u.config, dict)
    assert u.dt == pytest.approx(0.2) and u.final_time == 8.0 and u.time == 0.0
    state = u.state
    state[0] += 100.0
    assert u.state[0] != state[0]
    np.testing.assert_array_equal(u.state, u.scenario.start)
    assert u.spline.x.size == u.scenario.map.x.size


def test_a_reset_rewrites_the_episode_array_as_a_new_env_packs_it():
    # a reset packs into the last episode's array when the sizes match (a new one when they
    # do not): every episode must be what a fresh env packs, whatever came before
    reused = make()
    custom = {"map": band_map(2.0, half=4.0), "start": (0.0, 0.0, 0.0), "goal": (-3, -3, 0)}
    for seed, options in ((0, None), (1, None), (2, custom), (3, None), (4, None)):
        reused.reset(seed=seed, options=options)
        fresh = make()
        fresh.reset(seed=seed, options=options)
        assert reused.unwrapped._episode.tobytes() == fresh.unwrapped._episode.tobytes()
        for action in ((1.0, 0.3), (0.2, -1.0)):
            a, b = reused.step(np.array(action)), fresh.step(np.array(action))
            assert a[0].tobytes() == b[0].tobytes() and a[1] == b[1] and a[4] == b[4]


@pytest.mark.parametrize("config", [{}, {"obs_mode": "goal"}, {"episode_pool": 5}])
def test_compiled_resets_give_the_episodes_of_random_scenario_bitwise(config):
    """After its first episode a random Perlin env resets in compiled code (its scenario
    made only when asked for); a rendering env resets through ``random_scenario`` and
    ``pack_episode``. Seeded and unseeded resets give both the same episodes, steps and
    scenarios."""
    compiled = gym.make("trav_env:TravNav-v1", **config).unwrapped
    reference = gym.make("trav_env:TravNav-v1", render_mode="rgb_array", **config).unwrapped

    def flat(observation):
        parts = observation.values() if isinstance(observation, dict) else [observation]
        return np.concatenate([np.ravel(part) for part in parts])

    rng = np.random.default_rng(0)
    for seed in [7, None, None, 123456789, None, 2**40, None]:
        (obs_c, info_c), (obs_r, info_r) = compiled.reset(seed=seed), reference.reset(seed=seed)
        assert np.array_equal(compiled._episode, reference._episode)
        assert np.array_equal(flat(obs_c), flat(obs_r)) and info_c == info_r
        for _ in range(5):
            action = rng.uniform(-1.0, 1.0, 2).astype(np.float32)
            step_c, step_r = compiled.step(action), reference.step(action)
            assert np.array_equal(flat(step_c[0]), flat(step_r[0]))
            assert step_c[1:] == step_r[1:]
            if step_c[2] or step_c[3]:
                break
        made, expected = compiled.scenario, reference.scenario
        assert made.name == expected.name
        assert np.array_equal(made.start, expected.start)
        assert np.array_equal(made.goal, expected.goal)
        assert np.array_equal(made.map.values, expected.map.values)
        assert np.array_equal(compiled.spline.coefficients, reference.spline.coefficients)
    assert compiled._compiled_resets is not None  # the path under test was taken
