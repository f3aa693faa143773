"""The safety filter: an action is kept exactly when the env's own period keeps off the map's
NTA, a filtered agent never enters it, and ``safe:AGENT`` in evaluations."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import trav_env  # noqa: F401 (registers the envs)
from trav_env.baselines.agents import Agent
from trav_env.baselines.safety import DEFAULT_MARGIN, SafetyFilter
from trav_env.maps import TraversabilityMap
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


def blobs_map() -> TraversabilityMap:
    """Smooth hills of traversability up to 1 around free ground at the origin."""
    x, y = np.meshgrid(AXIS, AXIS, indexing="ij")
    hills = sum(
        np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / 1.5)
        for cx, cy in [(2.0, 0.5), (-1.5, 2.5), (0.5, -2.5), (-3.0, -1.0)]
    )
    return TraversabilityMap(np.clip(1.2 * hills, 0.0, 1.0), AXIS, AXIS.copy())


def ramp_map() -> TraversabilityMap:
    """``T = 0`` for ``x < 0``, rising to 1 at ``x = 2`` m, then 1."""
    values = np.clip(AXIS / 2.0, 0.0, 1.0)[:, None] * np.ones((1, AXIS.size))
    return TraversabilityMap(values, AXIS, AXIS.copy())


def start(env, traversability_map, state, goal=(-4.0, -4.0, 0.0)):
    """Reset ``env`` on ``traversability_map`` (its terrain: the map's interpolation) at
    ``state``."""
    options = {"map": traversability_map, "start": tuple(state), "goal": goal}
    return env.reset(seed=0, options=options)


def enters(env, state, action) -> bool:
    """Whether the env's period from ``state`` under ``action`` enters the NTA or leaves the
    bounds (the env's own trace, on its terrain)."""
    _, period = env.unwrapped.period_trace(state, action)
    return int(period["event"]) in (1, 2)


def test_an_action_is_kept_exactly_when_the_envs_period_keeps_off_the_nta():
    """With margin 0 on a terrain that is the map's interpolation, the filter's check is the
    env's step: an action is returned unchanged iff the env's period neither enters the
    NTA nor leaves the bounds; a replaced action is one the env drives safely."""
    rng = np.random.default_rng(3)
    env = gym.make("TravNav-v1")
    m = blobs_map()
    tau1 = env.unwrapped.limits.tau1
    kept = replaced = 0
    while kept + replaced < 120:
        state = (*rng.uniform(-4.8, 4.8, 2), rng.uniform(-np.pi, np.pi))
        if not 0.75 < m.terrain().value_at(*state[:2]) < tau1 - 0.01:  # near the NTA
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
    tau1 = env.unwrapped.limits.tau1
    # the terrain is the map's interpolation: the margin held along the whole path
    assert record.max_traversability <= tau1 - margin + 1e-9
    assert record.max_traversability > tau1 - margin - 0.1  # it drove up to the margin


def run_episode_from(env, agent, state):
    """One episode of ``agent`` on the ramp map from ``state``."""
    options = {"map": ramp_map(), "start": tuple(state), "goal": (-4.0, 4.0, 0.0)}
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
    """Standing above ``tau1 - margin`` on the map, the filter keeps an action that lowers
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
        ({"margin": -0.1}, "margin must be a number >= 0, got -0.1"),
        ({"margin": float("nan")}, "margin must be a number >= 0, got nan"),
        ({"margin": float("inf")}, "margin must be finite, got inf"),
        ({"margin": True}, "margin must be a number >= 0, got True"),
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
    assert default.spec == f"safe@{DEFAULT_MARGIN:g}:scvx"
    assert (set_margin.name, set_margin.filter_margin) == ("astar-pp+safe", 0.03)
    assert (labelled.name, labelled.group, labelled.filter_margin) == ("mine", "mine", 0.01)
    # the filtered and the bare agent are two agents of one evaluation
    assert [s.name for s in agent_specs(["scvx", "safe:scvx"])] == ["scvx", "scvx+safe"]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("safe@x:scvx", r"'safe@x:scvx': safe@MARGIN takes a margin in \[0, 1\), got 'x'"),
        ("safe@1.5:scvx", r"takes a margin in \[0, 1\), got '1.5'"),
        ("safe@nan:scvx", r"got 'nan'"),
        ("safe:safe:scvx", "is filtered already: give safe: once"),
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
        f"safe@0.01:sac:{tmp_path / f'TravNav-v1_{n}'}" for n in (1, 2)
    ]
    assert all(r.filter_margin == DEFAULT_MARGIN for r in runs)


def test_the_unfiltered_agent_is_the_reference_of_the_costs():
    """Listed first, the filtered A* agent is not the cost reference: the bare one is, so its
    costs are paired with every episode it solves."""
    specs = [parse_agent(name) for name in ("safe@0.15:astar-pp", "astar-pp")]
    results = evaluate_suite(specs, "TravNav-v1", "val", 4, progress=False)
    summaries = {s.agent: s for s in summarise(results, reference="astar-pp")}
    bare = {r.task.index: r.record for r in results if r.task.agent.name == "astar-pp"}
    filtered = {r.task.index: r.record for r in results if r.task.agent.name == "astar-pp+safe"}
    solved = [i for i in bare if bare[i].success]
    both = [i for i in solved if filtered[i].success]
    assert len(both) < len(solved)  # the filter changed outcomes: the reference tells
    assert summaries["astar-pp"].vs_expert["episodes"] == len(solved)
    assert summaries["astar-pp+safe"].vs_expert["episodes"] == len(both)
