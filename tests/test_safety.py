"""The safety filter: an action is kept exactly when the env's own period keeps off the NTA of
the filter's view of the map, a filtered agent never enters it, and ``safe:AGENT`` in
evaluations."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from scipy.interpolate import make_interp_spline

import trav_env  # noqa: F401 (registers the envs)
from trav_env.baselines.agents import Agent
from trav_env.baselines.safety import DEFAULT_MARGIN, VIEW_UPSAMPLING, SafetyFilter, map_view
from trav_env.maps import MAX_GRID_NODES, RasterTerrain, TraversabilityMap
from trav_env.scenarios import Scenario
from trav_env.training.evaluation import run_episode
from trav_env.training.scoring import agent_specs, evaluate_suite, parse_agent, summarise

H = 0.2
AXIS = np.arange(-5.0, 5.0 + H / 2, H)


class Constant(Agent):
    """Always the same action."""

    def __init__(self, action) -> None:
        self.action = np.asarray(action, dtype=np.float32)
        self.name = "constant"

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.action.copy(), state


def hills(x, y):
    """Four Gaussian hills of height 1, metres in, values in ``(0, 1.001)`` out."""
    return sum(
        np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / 1.5)
        for cx, cy in [(2.0, 0.5), (-1.5, 2.5), (0.5, -2.5), (-3.0, -1.0)]
    )


def blobs_map() -> TraversabilityMap:
    """Smooth hills of traversability up to 1 around free ground at the origin."""
    x, y = np.meshgrid(AXIS, AXIS, indexing="ij")
    return TraversabilityMap(np.clip(1.2 * hills(x, y), 0.0, 1.0), AXIS, AXIS.copy())


def ramp_map() -> TraversabilityMap:
    """``T = 0`` for ``x < 0``, rising to 1 at ``x = 2`` m, then 1."""
    values = np.clip(AXIS / 2.0, 0.0, 1.0)[:, None] * np.ones((1, AXIS.size))
    return TraversabilityMap(values, AXIS, AXIS.copy())


def view_terrain(traversability_map: TraversabilityMap) -> RasterTerrain:
    """The filter's view of ``traversability_map`` (:func:`map_view`) as a terrain."""
    view = map_view(traversability_map)
    return RasterTerrain(view.values, view.x, view.y)


def viewed(traversability_map, state, goal=(-4.0, -4.0, 0.0)) -> Scenario:
    """``traversability_map`` on a terrain that is the filter's view of it, from ``state``."""
    terrain = view_terrain(traversability_map)
    return Scenario(terrain, traversability_map, np.array(state, float), np.array(goal, float))


def start(env, traversability_map, state, goal=(-4.0, -4.0, 0.0)):
    """Reset ``env`` on ``traversability_map`` at ``state``, the terrain the filter's view."""
    return env.reset(seed=0, options={"map": viewed(traversability_map, state, goal)})


def enters(env, state, action) -> bool:
    """Whether the env's period from ``state`` under ``action`` enters the NTA or leaves the
    bounds (the env's own trace, on its terrain)."""
    _, period = env.unwrapped.period_trace(state, action)
    return int(period["event"]) in (1, 2)


def test_the_view_samples_the_maps_not_a_knot_cubic_interpolation_clipped():
    """Against scipy's not-a-knot cubic interpolation along x, then along y: the view's raster
    is it, clipped to [0, 1], sampled VIEW_UPSAMPLING times per cell; the map at the nodes."""
    m = blobs_map()
    view = map_view(m)
    k = VIEW_UPSAMPLING
    assert view.values.shape == (k * (AXIS.size - 1) + 1,) * 2
    for axis in (view.x, view.y):
        np.testing.assert_allclose(axis[::k], AXIS, atol=1e-12)
        np.testing.assert_allclose(np.diff(axis), H / k, atol=1e-12)
    along_x = make_interp_spline(m.x, m.values, k=3, axis=0)(view.x)
    expected = np.clip(make_interp_spline(m.y, along_x, k=3, axis=1)(view.y), 0.0, 1.0)
    assert np.abs(view.values - expected).max() < 1e-12
    assert np.abs(view.values[::k, ::k] - m.values).max() < 1e-12


def test_a_large_map_is_viewed_with_fewer_samples_and_a_tiny_one_bilinearly():
    """The view keeps within MAX_GRID_NODES nodes (3 samples per cell on a 600 x 600 map,
    where 4 would give 5.7 million); a map of 3 nodes per axis is its own bilinear raster,
    on which the filter replaces an action the env's period drives into the NTA."""
    axis = np.linspace(0.0, 119.8, 600)
    values = np.random.default_rng(2).uniform(0.0, 1.0, (600, 600))
    view = map_view(TraversabilityMap(values, axis, axis.copy()))
    assert view.values.shape == (1798, 1798) and view.values.size <= MAX_GRID_NODES
    np.testing.assert_allclose(view.values[::3, ::3], values, atol=1e-12)
    axis = np.array([-5.0, 0.0, 5.0])
    tiny = TraversabilityMap(np.array([[0, 0, 0], [0, 0.5, 1.0], [0, 1.0, 1.0]]), axis, axis)
    view = map_view(tiny)
    assert np.array_equal(view.values, tiny.values) and np.array_equal(view.x, axis)
    env = gym.make("TravNav-v1")  # its terrain: the tiny map's bilinear interpolation
    state, full_speed = (2.6, 2.6, 0.78), np.float32([1.0, 0.0])  # T = 0.885, uphill
    obs, info = env.reset(seed=0, options={"map": tiny, "start": state, "goal": (-4, 4, 0)})
    assert enters(env, state, full_speed)
    agent = SafetyFilter(Constant(full_speed), margin=0.0)
    agent.reset(env, info)
    action, _ = agent.predict(obs)
    assert agent.interventions == 1 and not enters(env, state, action)


def test_the_view_follows_a_smooth_terrain_closer_than_the_bilinear_map():
    """Between the nodes of a smooth terrain's map, the view's sup error (and its largest
    underestimate, what a margin has to cover) is under a third of bilinear interpolation's."""
    axis = np.arange(-5.0, 5.0 + H / 2, H)
    gx, gy = np.meshgrid(axis, axis, indexing="ij")
    m = TraversabilityMap(hills(gx, gy) / 1.2, axis, axis.copy())
    fine = np.linspace(-4.9, 4.9, 491)
    fx, fy = np.meshgrid(fine, fine, indexing="ij")
    true = hills(fx, fy) / 1.2
    view = map_view(m)
    rise = {
        "bilinear": true - m.terrain()(fx, fy),
        "view": true - RasterTerrain(view.values, view.x, view.y)(fx, fy),
    }
    assert np.abs(rise["view"]).max() < np.abs(rise["bilinear"]).max() / 3
    assert rise["view"].max() < rise["bilinear"].max() / 3


def test_an_action_is_kept_exactly_when_the_envs_period_keeps_off_the_nta():
    """With margin 0 on a terrain that is the filter's view of the map, the filter's check is
    the env's step: an action is returned unchanged iff the env's period neither enters the
    NTA nor leaves the bounds; a replaced action is one the env drives safely."""
    rng = np.random.default_rng(3)
    env = gym.make("TravNav-v1")
    m = blobs_map()
    view = view_terrain(m)
    tau1 = env.unwrapped.limits.tau1
    kept = replaced = 0
    while kept + replaced < 120:
        state = (*rng.uniform(-4.8, 4.8, 2), rng.uniform(-np.pi, np.pi))
        if not 0.75 < view.value_at(*state[:2]) < tau1 - 0.01:  # near the NTA
            continue
        action = rng.uniform(-1.0, 1.0, 2).astype(np.float32)
        agent = SafetyFilter(Constant(action), margin=0.0)
        obs, info = start(env, m, state)
        agent.reset(env, info)
        out, _ = agent.predict(obs)
        unsafe = enters(env, state, action)
        assert np.array_equal(out, action) is not unsafe
        if unsafe:
            assert not enters(env, state, out)
            replaced += 1
        else:
            kept += 1
        assert agent.interventions == int(unsafe)
    assert kept > 20 and replaced > 20  # both branches were exercised


def test_a_filtered_agent_driving_at_a_wall_stops_short_of_it():
    env = gym.make("TravNav-v1")
    at_wall = Constant([1.0, 0.0])  # full speed, straight at the ramp
    raw = run_episode_from(env, at_wall, (-2.0, 0.0, 0.0))
    assert raw.outcome == "nta"
    margin = 0.2
    filtered = SafetyFilter(at_wall, margin=margin)
    record = run_episode_from(env, filtered, (-2.0, 0.0, 0.0))
    assert record.outcome == "timeout" and filtered.interventions > 0
    assert record.replaced_steps == filtered.interventions / record.steps
    assert raw.replaced_steps == 0.0
    tau1 = env.unwrapped.limits.tau1
    # the terrain is the filter's view: the margin held along the whole path
    assert record.max_traversability <= tau1 - margin + 1e-9
    assert record.max_traversability > tau1 - margin - 0.1  # it drove up to the margin


def run_episode_from(env, agent, state):
    """One episode of ``agent`` on the ramp map (the terrain its view) from ``state``."""
    options = {"map": viewed(ramp_map(), state, goal=(-4.0, 4.0, 0.0))}
    env.reset(seed=0, options=options)
    return run_episode(agent, _Fixed(env, options), seed=0)


class _Fixed(gym.Wrapper):
    """``env`` whose every reset takes ``options``."""

    def __init__(self, env, options) -> None:
        super().__init__(env)
        self._options = options

    def reset(self, *, seed=None, options=None):
        return self.env.reset(seed=seed, options=self._options)


def test_in_the_margin_band_actions_leading_out_are_kept():
    """Standing above ``tau1 - margin`` on the view, the filter keeps an action that lowers
    the traversability and replaces one that raises it past where the robot stands."""
    env = gym.make("TravNav-v1")
    margin = 0.3
    state = (1.4, 0.0, np.pi)  # T = 0.7, above tau1 - margin = 0.6; heading downhill
    away = SafetyFilter(Constant([0.0, 0.0]), margin=margin)
    obs, info = start(env, ramp_map(), state)
    away.reset(env, info)
    assert np.array_equal(away.predict(obs)[0], np.float32([0.0, 0.0]))
    uphill = SafetyFilter(Constant([0.0, 0.0]), margin=margin)
    obs, info = start(env, ramp_map(), (1.4, 0.0, 0.0))  # heading uphill
    uphill.reset(env, info)
    action, _ = uphill.predict(obs)
    # every speed and turn rate climbs within one period: it turns in place
    assert uphill.interventions == 1 and np.array_equal(action, np.float32([-1.0, 0.0]))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"margin": -0.1}, "margin must be a finite number >= 0, got -0.1"),
        ({"margin": float("nan")}, "margin must be a finite number >= 0, got nan"),
        ({"margin": float("inf")}, "margin must be a finite number >= 0, got inf"),
        ({"margin": True}, "margin must be a finite number >= 0, got True"),
        ({"bounds_margin": -1.0}, "bounds_margin must be a finite number >= 0, got -1.0"),
        ({"turn_rates": 1}, "turn_rates must be an integer >= 2, got 1"),
        ({"turn_rates": 3.0}, "turn_rates must be an integer >= 2, got 3.0"),
        ({"speed_fractions": ()}, r"speed_fractions must be numbers in \(0, 1\], got \(\)"),
        ({"speed_fractions": (0.5, 0.0)}, r"in \(0, 1\], got \(0.5, 0.0\)"),
    ],
)
def test_bad_settings_are_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SafetyFilter(Constant([0.0, 0.0]), **kwargs)


def test_a_margin_beyond_tau1_and_a_predict_before_reset_are_refused():
    with pytest.raises(ValueError, match="agent must be an Agent, got str"):
        SafetyFilter("scvx")  # type: ignore[arg-type]
    env = gym.make("TravNav-v1")
    obs, info = env.reset(seed=0)
    filtered = SafetyFilter(Constant([0.0, 0.0]), margin=0.95)
    with pytest.raises(RuntimeError, match=r"reset\(env, info\) must be called first"):
        filtered.predict(obs)
    with pytest.raises(ValueError, match=r"margin must be below tau1 = 0\.9, got 0\.95"):
        filtered.reset(env, info)


# ---------------------------------------------------------------------------- safe:AGENT


def test_safe_prefixes_parse_to_a_filtered_agent_with_its_margin():
    default, set_margin, labelled = agent_specs(
        ["safe:scvx", "safe@0.03:astar-pp", "mine=safe:straight"]
    )
    assert (default.name, default.kind, default.filter_margin) == (
        "scvx+safe",
        "scvx",
        DEFAULT_MARGIN,
    )
    assert default.spec == f"safe@{DEFAULT_MARGIN!r}:scvx"
    assert (set_margin.name, set_margin.filter_margin) == ("astar-pp+safe@0.03", 0.03)
    assert (labelled.name, labelled.group) == ("mine", "mine")
    assert labelled.filter_margin == DEFAULT_MARGIN
    # the filtered and the bare agent are two agents of one evaluation
    assert [s.name for s in agent_specs(["scvx", "safe:scvx"])] == ["scvx", "scvx+safe"]
    # two margins of one agent are two agents, each label naming its margin
    names = [s.name for s in agent_specs(["safe:scvx", "safe@0.02:scvx", "safe@0:scvx"])]
    assert names == ["scvx+safe", "scvx+safe@0.02", "scvx+safe@0.0"]
    # the default margin spelled out is the same agent as safe:
    with pytest.raises(ValueError, match="names the same agent as 'safe:scvx'"):
        agent_specs(["safe:scvx", f"safe@{DEFAULT_MARGIN}:scvx"])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("safe@x:scvx", r"'safe@x:scvx': safe@MARGIN takes a traversability margin in \[0, 1\)"),
        ("safe@1.5:scvx", r"margin in \[0, 1\) \(and below the env's tau1\), got '1.5'"),
        ("safe@nan:scvx", r"got 'nan'"),
        ("safe@0.02:safe:scvx", "'safe@0.02:safe:scvx' is filtered twice: give safe: once"),
        ("safe:", "'safe:': give the agent after safe:, safe:AGENT"),
        ("x=safe@0.1:", "'safe@0.1:': give the agent after safe@0.1:"),
        ("safe:nope", "unknown agent 'nope'"),
    ],
)
def test_bad_safe_specs_name_the_bad_part(text, match):
    with pytest.raises(ValueError, match=match):
        parse_agent(text)


def test_seed_runs_of_a_filtered_policy_are_filtered_runs(tmp_path):
    for n in (1, 2):
        (tmp_path / f"TravNav-v1_{n}").mkdir()
    runs = agent_specs([f"safe:sac:{tmp_path / 'TravNav-v1_1'}"], seeds=2)
    assert [r.name for r in runs] == ["sac:TravNav-v1_1+safe", "sac:TravNav-v1_2+safe"]
    assert {r.group for r in runs} == {"sac:TravNav-v1+safe"}
    assert [r.spec for r in runs] == [
        f"safe@{DEFAULT_MARGIN!r}:sac:{tmp_path / f'TravNav-v1_{n}'}" for n in (1, 2)
    ]
    assert all(r.filter_margin == DEFAULT_MARGIN for r in runs)
    wider = agent_specs([f"safe@0.02:sac:{tmp_path / 'TravNav-v1_1'}"], seeds=2)
    assert [r.name for r in wider] == ["sac:TravNav-v1_1+safe@0.02", "sac:TravNav-v1_2+safe@0.02"]
    assert {r.group for r in wider} == {"sac:TravNav-v1+safe@0.02"}


def test_the_unfiltered_agent_is_the_reference_of_the_costs():
    """Listed first, the filtered A* agent is not the cost reference: the bare one is, so its
    costs are paired with every episode it solves."""
    specs = [parse_agent(name) for name in ("safe@0.15:astar-pp", "astar-pp")]
    results = evaluate_suite(specs, "TravNav-v1", "val", 4, progress=False)
    summaries = {s.agent: s for s in summarise(results, reference="astar-pp")}
    bare = {r.task.index: r.record for r in results if r.task.agent.name == "astar-pp"}
    label = "astar-pp+safe@0.15"
    filtered = {r.task.index: r.record for r in results if r.task.agent.name == label}
    solved = [i for i in bare if bare[i].success]
    both = [i for i in solved if filtered[i].success]
    assert len(both) < len(solved)  # the filter changed outcomes: the reference tells
    assert summaries["astar-pp"].vs_expert["episodes"] == len(solved)
    assert summaries[label].vs_expert["episodes"] == len(both)


def test_labelled_filtered_seed_runs_and_colliding_policies_keep_their_labels_apart(tmp_path):
    for folder in ("a", "b"):
        for n in (1, 2):
            (tmp_path / folder / f"TravNav-v1_{n}").mkdir(parents=True)
    labelled = agent_specs([f"mine=safe:sac:{tmp_path / 'a' / 'TravNav-v1_1'}"], seeds=2)
    assert [(r.name, r.group) for r in labelled] == [("mine_1", "mine"), ("mine_2", "mine")]
    assert all(r.filter_margin == DEFAULT_MARGIN for r in labelled)
    # two policies of the same run name: the labels take their folders, the filter its suffix
    a, b = (tmp_path / folder / "TravNav-v1_1" for folder in ("a", "b"))
    names = [s.name for s in agent_specs([f"sac:{a}", f"safe:sac:{b}"])]
    assert names == ["sac:a/TravNav-v1_1", "sac:b/TravNav-v1_1+safe"]


def test_a_margin_not_below_tau1_is_refused_before_any_episode():
    with pytest.raises(ValueError, match=r"'safe@0.95:straight': the safety margin 0.95 is not"):
        evaluate_suite([parse_agent("safe@0.95:straight")], "TravNav-v1", "val", 2, progress=False)


def test_a_replacement_is_the_nearest_safe_candidate():
    """Every candidate nearer than the replacement enters the NTA in the env's own period
    (margin 0, terrain = the filter's view), and the candidates come nearest first."""
    rng = np.random.default_rng(5)
    env = gym.make("TravNav-v1")
    m = blobs_map()
    view = view_terrain(m)
    checked = 0
    while checked < 15:
        state = (*rng.uniform(-4.5, 4.5, 2), rng.uniform(-np.pi, np.pi))
        if not 0.75 < view.value_at(*state[:2]) < env.unwrapped.limits.tau1 - 0.01:
            continue
        action = rng.uniform(-1.0, 1.0, 2).astype(np.float32)
        obs, info = start(env, m, state)
        if not enters(env, state, action):
            continue
        agent = SafetyFilter(Constant(action), margin=0.0, bounds_margin=0.0)
        agent.reset(env, info)
        out, _ = agent.predict(obs)
        candidates = agent.candidates(action)
        distances = [float(np.hypot(*(c - action))) for c in candidates]
        assert distances == sorted(distances)
        nearer = [c for c in candidates if np.hypot(*(c - action)) < np.hypot(*(out - action))]
        assert all(enters(env, state, c) for c in nearer)
        assert not enters(env, state, out)
        checked += 1


@pytest.mark.parametrize("action", [[0.5, 0.0], [0.5, 1.0], [0.2, 0.3], [1.7, -2.0]])
def test_the_candidates_are_each_speed_fraction_with_each_turn_rate_once(action):
    agent = SafetyFilter(Constant(action), turn_rates=5, speed_fractions=(1.0, 0.5))
    clipped = np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)
    speed = (float(clipped[0]) + 1.0) / 2.0
    turns = {-1.0, -0.5, 0.0, 0.5, 1.0, float(clipped[1])}
    expected = {
        (float(np.float32(2.0 * f * speed - 1.0)), float(np.float32(t)))
        for f in (1.0, 0.5)
        for t in turns
    } - {(float(clipped[0]), float(clipped[1]))}
    got = [tuple(float(v) for v in c) for c in agent.candidates(np.asarray(action, np.float32))]
    assert len(got) == len(set(got))  # no candidate twice (the own turn rate of the grid's)
    assert set(got) == expected


def test_a_filters_name_says_its_margin_unless_the_default():
    assert SafetyFilter(Constant([0, 0])).name == "constant+safe"
    assert SafetyFilter(Constant([0, 0]), margin=0.05).name == "constant+safe@0.05"


def test_one_filter_on_two_maps_decides_as_a_new_one():
    env = gym.make("TravNav-v1")
    action = np.float32([1.0, 0.0])
    reused = SafetyFilter(Constant(action), margin=0.0)
    obs, info = start(env, blobs_map(), (0.0, 0.0, 0.0))
    reused.reset(env, info)
    reused.predict(obs)
    decisions = []
    for agent in (reused, SafetyFilter(Constant(action), margin=0.0)):
        obs, info = start(env, ramp_map(), (1.6, 0.0, 0.0))  # full speed up the ramp: unsafe
        agent.reset(env, info)
        decisions.append(agent.predict(obs)[0])
    assert np.array_equal(decisions[0], decisions[1]) and not np.array_equal(decisions[0], action)


def flat_scenario(start_state, spikes=()) -> Scenario:
    """Flat free terrain; its map flat too but for ``spikes``: nodes ``(i, j)`` at 0.95."""
    terrain = RasterTerrain(np.zeros((AXIS.size, AXIS.size)), AXIS, AXIS.copy())
    values = np.zeros((AXIS.size, AXIS.size))
    for i, j in spikes:
        values[i, j] = 0.95
    return Scenario(
        terrain,
        TraversabilityMap(values, AXIS, AXIS.copy()),
        np.array(start_state, dtype=float),
        np.array([-4.0, 4.0, 0.0]),
    )


def test_a_robot_above_tau1_on_the_map_may_still_drive_downhill():
    """A map spike above tau1 under the robot (the terrain is free): actions that do not
    climb stay allowed, so the filtered agent drives off it."""
    env = gym.make("TravNav-v1")
    i0 = int(np.argmin(np.abs(AXIS)))  # the node at x = 0
    scenario = flat_scenario((0.0, 0.0, np.pi), spikes=[(i0, i0)])  # on the spike, heading -x
    away = SafetyFilter(Constant([0.0, 0.0]))
    obs, info = env.reset(seed=0, options={"map": scenario})
    away.reset(env, info)
    assert np.array_equal(away.predict(obs)[0], np.float32([0.0, 0.0]))
    assert away.interventions == 0


def test_the_filter_keeps_its_distance_from_the_bounds():
    """Full speed at the map's edge: unfiltered it leaves the bounds; filtered it stops at
    least bounds_margin inside them and never leaves."""
    env = gym.make("TravNav-v1")
    scenario = flat_scenario((3.5, 0.0, 0.0))
    at_edge = Constant([1.0, 0.0])
    options = {"map": scenario}
    env.reset(seed=0, options=options)
    assert run_episode(at_edge, _Fixed(env, options), seed=0).outcome == "out_of_bounds"
    filtered = SafetyFilter(at_edge, bounds_margin=0.3)
    record = run_episode(filtered, _Fixed(env, options), seed=0)
    assert record.outcome == "timeout" and filtered.interventions > 0
    x_max = scenario.map.bounds[1]
    assert x_max - 0.6 < record.path[:, 0].max()  # it drove to within a slow step of it
    assert record.path[:, 0].max() <= x_max - 0.3 + 1e-9
    # standing inside the margin, a move inward is kept
    inside = SafetyFilter(Constant([0.0, 0.0]), bounds_margin=0.3)
    obs, info = env.reset(seed=0, options={"map": flat_scenario((x_max - 0.1, 0.0, np.pi))})
    inside.reset(env, info)
    assert np.array_equal(inside.predict(obs)[0], np.float32([0.0, 0.0]))


def test_a_pickled_filter_keeps_its_settings_not_its_episode():
    env = gym.make("TravNav-v1")
    filtered = SafetyFilter(Constant([0.5, 0.0]), margin=0.02, bounds_margin=0.1)
    obs, info = env.reset(seed=0)
    filtered.reset(env, info)
    copy = pickle.loads(pickle.dumps(filtered))
    assert (copy.margin, copy.bounds_margin) == (0.02, 0.1)
    with pytest.raises(RuntimeError, match="must be called first"):
        copy.predict(obs)
    copy.reset(env, info)
    assert np.array_equal(copy.predict(obs)[0], filtered.predict(obs)[0])
