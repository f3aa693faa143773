"""Agents on the paper's scenario of TravNav-v1, the expert's tracking, and bad input."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

import trav_env  # registers the environments; DubinsCar
from trav_env.baselines.agents import Agent, PolicyAgent
from trav_env.baselines.expert import SCvxExpert, TrackingWeights, plan_discretizer, tvlqr_gains
from trav_env.baselines.heuristics import RandomAgent, StraightToGoalAgent
from trav_env.baselines.mppi import MPPIAgent, MPPIConfig
from trav_env.baselines.pure_pursuit import PurePursuitAgent, resample_path
from trav_env.baselines.references import FallbackPlanner
from trav_env.baselines.registry import AGENTS, make_agent
from trav_env.dynamics import wrap_angle
from trav_env.training.evaluation import OUTCOMES, EpisodeRecord, run_episode

#: How far the tracked trajectory may stray from the SCvx plan, metres.
TRACKING_BOUND = 0.3

#: Test-sized settings (the registry defaults are the full-size ones).
SMALL = {
    "mppi": {"num_samples": 64, "horizon": 15},
    "scvx-mpc": {"replan_every": 20},
}


def paper_env(**config) -> gym.Env:
    return gym.make("TravNav-v1", scenario="paper", **config)


def check_record(record: EpisodeRecord, env: gym.Env) -> None:
    """The record is complete and agrees with an independent recomputation from its path."""
    flags = [record.success, record.nta, record.out_of_bounds, record.timeout]
    assert record.outcome in OUTCOMES and sum(flags) == 1
    assert flags[OUTCOMES.index(record.outcome)] and record.reason
    assert record.steps >= 1 and record.path.shape == (record.steps + 1, 3)
    assert record.times.shape == (record.steps + 1,) and np.all(np.diff(record.times) > 0)
    scenario = env.unwrapped.scenario
    np.testing.assert_array_equal(record.path[0], scenario.start)
    # the paper's traversability term: the true terrain at the node of each step
    nodes = record.path[:-1]
    assert record.cost_traversability == pytest.approx(
        float(np.sum(scenario.terrain(nodes[:, 0], nodes[:, 1]))), rel=1e-9
    )
    spline = env.unwrapped.spline
    assert record.cost_on_spline - record.cost_control == pytest.approx(
        float(np.sum(spline.value(nodes[:, 0], nodes[:, 1]))), rel=1e-9
    )
    assert record.cost == pytest.approx(record.cost_control + record.cost_traversability)
    goal_distance = math.hypot(*(record.path[-1, :2] - scenario.goal[:2]))
    assert record.final_goal_distance == pytest.approx(goal_distance)
    tolerance = env.unwrapped.config["goal_tolerance"]
    assert record.success == (goal_distance <= tolerance)
    if record.nta:
        assert record.max_traversability > env.unwrapped.limits.tau1
    b = scenario.map.bounds
    inside = (b[0] <= record.path[-1, 0] <= b[1]) and (b[2] <= record.path[-1, 1] <= b[3])
    assert record.out_of_bounds == (not inside)
    assert record.wall_time_s >= record.reset_time_s >= 0.0


@pytest.mark.parametrize("name", sorted(AGENTS))
def test_agent_on_the_paper_scenario(name):
    env = paper_env()
    agent = make_agent(name, **SMALL.get(name, {}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # cvxpy's "solution may be inaccurate"
        record = run_episode(agent, env, seed=0)
    check_record(record, env)
    assert record.agent == name
    if name in ("scvx", "scvx-mpc", "scvx-openloop", "astar-pp"):
        assert record.success, f"{name}: {record.outcome} ({record.reason})"
        assert record.max_traversability <= env.unwrapped.limits.tau1
    if name.startswith("scvx") or name == "astar-pp":
        assert record.reference_path is not None and record.reference_path.shape[1] == 2
    env.close()


@pytest.fixture(scope="module")
def tracked():
    """The expert tracking its plan to a tight tolerance (the whole plan is driven)."""
    env = paper_env(goal_tolerance=0.05)
    agent = SCvxExpert()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        record = run_episode(agent, env, seed=0)
    return env, agent, record


def test_expert_stays_close_to_its_plan(tracked):
    env, agent, record = tracked
    plan = agent.plan
    assert record.success and plan.num_intervals == env.unwrapped.config["num_intervals"]
    np.testing.assert_allclose(plan.t, np.arange(plan.num_intervals + 1) * env.unwrapped.dt)
    # at the env's control instants (the plan's nodes), computed here from the raw path
    nodes = min(record.steps, plan.num_intervals)
    on_nodes = np.isclose(record.times[: nodes + 1], plan.t[: nodes + 1])
    assert on_nodes[:-1].all()
    gap = np.hypot(*(record.path[:nodes, :2] - plan.X[:nodes, :2]).T)
    assert gap.max() < TRACKING_BOUND
    assert record.plan_deviation < TRACKING_BOUND


def test_tracking_corrects_an_actuator_bias():
    """With the turn rate 15% weaker than commanded, open loop drifts; the TVLQR does not."""

    class WeakSteering(gym.ActionWrapper):
        def action(self, action):
            return np.array([action[0], 0.85 * action[1]], dtype=np.float32)

    records = {}
    for mode in ("track", "openloop"):
        env = WeakSteering(paper_env(goal_tolerance=0.05))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            records[mode] = run_episode(SCvxExpert(mode=mode), env, seed=0)
    assert records["track"].plan_deviation < TRACKING_BOUND
    assert records["openloop"].plan_deviation > 2.0 * records["track"].plan_deviation
    assert records["track"].goal_error_at_tf < records["openloop"].goal_error_at_tf


def test_receding_horizon_replans_warm_started():
    env = paper_env()
    agent = SCvxExpert(mode="mpc", replan_every=10)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        record = run_episode(agent, env, seed=0)
    assert record.success and len(agent.plans) >= 2
    for plan, previous in zip(agent.plans[1:], agent.plans[:-1], strict=True):
        assert plan.settings["init"] == "warm"
        assert plan.num_intervals < previous.num_intervals
        # on the episode's clock: the re-plan starts now and still ends at tf
        assert plan.t[-1] == pytest.approx(env.unwrapped.final_time)
        start_period = round(plan.t[0] / env.unwrapped.dt)
        assert start_period % 10 == 0 and start_period > 0
        np.testing.assert_allclose(plan.X[0], record.path[start_period], atol=1e-9)
        # a tracked re-plan is a converged one
        assert plan.converged


def _speed_limit_at(env, position) -> float:
    """Eq. (9) at the spline value plus epsilon, written out here (scipy's NdBSpline)."""
    unwrapped = env.unwrapped
    limits = unwrapped.limits
    level = float(unwrapped.spline.to_scipy()(np.asarray(position)[None, :2])[0])
    level += unwrapped.config["epsilon"]
    return limits.max_speed / (1.0 + limits.speed_gain * max(level - limits.tau0, 0.0))


@pytest.mark.parametrize("final_time", [8.0, 9.0, 10.0, 11.0])
def test_mpc_replans_continue_the_applied_control_and_converge(final_time):
    """Every re-plan starts with the control the tracked plan applies at that instant
    (capped by the speed limit at the car's state), and SCvx converges on (nearly) all of
    them: with the paper's u_0 = 0 a moving car's re-plan is a different problem, which
    SCvx ends as infeasible at tf = 8 s."""
    env = paper_env(final_time=final_time)
    agent = SCvxExpert(mode="mpc", replan_every=5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        record = run_episode(agent, env, seed=0)
    assert record.success, f"{record.outcome} ({record.reason})"
    assert record.max_traversability <= env.unwrapped.limits.tau1
    replans = agent.replans
    assert len(replans) >= 4
    converged = [plan for plan in replans if plan.converged]
    assert len(converged) >= 0.75 * len(replans), [plan.status.value for plan in replans]
    # the tracked plans are the reset plan and exactly the converged re-plans
    assert len(agent.plans) == 1 + len(converged)
    assert all(a is b for a, b in zip(agent.plans[1:], converged, strict=True))
    dt = env.unwrapped.dt
    for plan in replans:
        period = round(plan.t[0] / dt)
        tracked = [p for p in agent.plans if p.t[0] < plan.t[0] - 1e-9][-1]
        applied = tracked.U[period - round(tracked.t[0] / dt)]
        speed = min(applied[0], _speed_limit_at(env, record.path[period]))
        np.testing.assert_allclose(plan.U[0], [speed, applied[1]], atol=1e-6)
        np.testing.assert_allclose(plan.X[0], record.path[period], atol=1e-9)
    for plan in converged:
        assert plan.margins["boundary"].min() >= -1e-9
        assert all(float(np.min(m)) >= -1e-6 for m in plan.margins.values())


def test_fallback_turn_on_the_spot_joins_the_plan_without_defect():
    env = paper_env(final_time=11.0)
    env.reset(seed=0, options={"start": [-4.0, -7.0, math.pi]})  # facing away from the goal
    u = env.unwrapped
    planner = FallbackPlanner()
    request = u.plan_request()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        first = planner.solve(request, planner.planner(request), u.scenario.start, u.scenario.goal)
        plan = planner.relaxed_plan(request, first, turn=True)
    periods, angle = plan.settings["turn_periods"], plan.settings["turn_angle"]
    num = u.config["num_intervals"]
    assert plan.X.shape == (num + 1, 3) and plan.t[-1] == pytest.approx(u.final_time)
    assert 2 <= periods < num and abs(angle) > 0.5 * math.pi
    turn = slice(0, periods + 1)
    start = np.tile(u.scenario.start[:2], (periods + 1, 1))
    np.testing.assert_allclose(plan.X[turn, :2], start, atol=1e-9)
    np.testing.assert_allclose(plan.U[turn, 0], 0.0, atol=1e-9)
    np.testing.assert_allclose(plan.U[[0, periods], 1], 0.0, atol=1e-9)  # at rest at both ends
    assert np.abs(plan.U[:, 1]).max() <= u.limits.omega_max + 1e-12
    assert plan.X[periods, 2] == pytest.approx(math.pi + angle)
    defects = plan_discretizer(plan).defects(plan.X, plan.U)
    np.testing.assert_allclose(defects[:periods], 0.0, atol=1e-9)  # the turn is exact


def test_tvlqr_converges_to_the_infinite_horizon_gain():
    rng = np.random.default_rng(0)
    a = np.eye(3) + 0.1 * rng.normal(size=(3, 3))
    b = rng.normal(size=(3, 2))
    q, r, _ = TrackingWeights().matrices()
    horizon = 300
    gains = tvlqr_gains(np.repeat(a[None], horizon, 0), np.repeat(b[None], horizon, 0), q, r, q)
    p = solve_discrete_are(a, b, q, r)
    expected = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    np.testing.assert_allclose(gains[0], expected, rtol=1e-8, atol=1e-10)
    # the last gain is the one-step problem with the terminal weight
    last = np.linalg.solve(r + b.T @ q @ b, b.T @ q @ a)
    np.testing.assert_allclose(gains[-1], last, rtol=1e-12)


def test_random_agent_is_reproducible():
    env = paper_env()
    env.reset(seed=0)
    actions = []
    for _ in range(2):
        agent = RandomAgent(seed=7)
        agent.reset(env, {})
        actions.append([agent.predict(None)[0] for _ in range(5)])
    np.testing.assert_array_equal(actions[0], actions[1])
    assert all(env.action_space.contains(a) for a in actions[0])


def test_policy_agent_wraps_an_sb3_style_model():
    class Constant:
        def predict(self, observation, state=None, episode_start=None, deterministic=False):
            return np.array([0.5, -0.25]), state

    agent = PolicyAgent(Constant(), name="constant")
    action, state = agent.predict(np.zeros(3), state="s")
    assert action.dtype == np.float32 and state == "s"
    np.testing.assert_array_equal(action, [0.5, -0.25])
    assert isinstance(agent, Agent) and agent.plan is None and agent.reference_path is None


def test_pure_pursuit_path_avoids_forbidden_nodes():
    env = paper_env()
    env.reset(seed=0)
    agent = PurePursuitAgent()
    agent.reset(env, {})
    u = env.unwrapped
    grid = u.scenario.map
    i = np.rint((agent.waypoints[1:-1, 0] - grid.x[0]) / grid.h).astype(int)
    j = np.rint((agent.waypoints[1:-1, 1] - grid.y[0]) / grid.h).astype(int)
    assert np.all(grid.values[i, j] <= u.limits.tau1 - u.config["epsilon"])
    steps = np.hypot(*np.diff(agent.path, axis=0).T)
    assert steps.max() <= agent.spacing + 1e-9


def test_pure_pursuit_respects_the_speed_limit():
    """In ``penalize`` mode the env drives the command as given: no excess over eq. (9)."""
    env = paper_env(speed_limit_mode="penalize")
    record = run_episode(PurePursuitAgent(), env, seed=0)
    assert record.success and record.max_speed_excess == 0.0


def test_resample_path_keeps_the_ends_and_the_spacing():
    path = resample_path(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]), 0.3)
    np.testing.assert_array_equal(path[0], [0.0, 0.0])
    np.testing.assert_array_equal(path[-1], [1.0, 1.0])
    assert np.hypot(*np.diff(path, axis=0).T).max() <= 0.3 + 1e-12
    with pytest.raises(ValueError, match="spacing"):
        resample_path(path, 0.0)
    with pytest.raises(ValueError, match="shape"):
        resample_path(np.zeros((3, 3)), 0.1)


def test_mppi_rollout_cost_matches_a_direct_computation():
    env = paper_env()
    env.reset(seed=0)
    agent = MPPIAgent(num_samples=4, horizon=3, speed_excess_weight=0.0, nta_penalty=0.0)
    agent.reset(env, {})
    u = env.unwrapped
    controls = np.array([[[1.0, 0.2], [2.0, -0.1], [0.5, 0.0]]])
    cost = agent.rollout_costs(u.state, controls)[0]
    state, expected, goal = u.state, 0.0, u.scenario.goal[:2]
    for speed, turn in controls[0]:
        t = u.spline.value_at(state[0], state[1])
        applied = min(speed, u.limits.speed_limit(t))
        distance = math.hypot(*(goal - state[:2]))
        bearing = math.atan2(goal[1] - state[1], goal[0] - state[0]) - state[2]
        expected += applied**2 + turn**2 + t + 10.0 * distance + 10.0 * (1 - math.cos(bearing))
        state = trav_env.DubinsCar().step(state, [applied, turn], u.dt)
    expected += 50.0 * math.hypot(*(state[:2] - goal))
    assert cost == pytest.approx(expected, rel=1e-12)


def test_straight_agent_turns_toward_the_goal():
    env = paper_env()
    env.reset(seed=0)
    agent = StraightToGoalAgent(heading_gain=0.5, arrival_gain=1.5)
    agent.reset(env, {})
    u = env.unwrapped
    speed, turn = agent.control(np.array([0.0, 0.0, 0.0]), 0.0)  # goal (4, 5) from the origin
    bearing = math.atan2(5.0, 4.0)
    limit = u.limits.speed_limit(u.spline.value_at(0.0, 0.0))
    assert turn == pytest.approx(0.5 * bearing)
    assert speed == pytest.approx(min(limit, 1.5 * math.hypot(4.0, 5.0)) * math.cos(bearing))
    speed, turn = agent.control(np.array([0.0, 0.0, math.pi]), 0.0)  # facing away
    expected_turn = min(0.5 * (math.pi - bearing), u.limits.omega_max)
    assert speed == 0.0 and turn == pytest.approx(-expected_turn)
    assert wrap_angle(3.5 * math.pi) == pytest.approx(-0.5 * math.pi)


def test_bad_input():
    with pytest.raises(ValueError, match="unknown agent"):
        make_agent("nope")
    with pytest.raises(ValueError, match="mode"):
        SCvxExpert(mode="fly")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="replan_every"):
        SCvxExpert(replan_every=0)
    with pytest.raises(ValueError, match=r"TrackingWeights\.position"):
        TrackingWeights(position=-1.0)
    with pytest.raises(ValueError, match="unknown MPPI settings"):
        MPPIAgent(samples=3)
    with pytest.raises(ValueError, match="temperature"):
        MPPIConfig(temperature=0.0)
    with pytest.raises(ValueError, match="noise_std"):
        MPPIConfig(noise_std=(1.0, -1.0))
    with pytest.raises(ValueError, match="lookahead"):
        PurePursuitAgent(lookahead=math.nan)
    with pytest.raises(ValueError, match="heading_gain"):
        StraightToGoalAgent(heading_gain=0.0)
    with pytest.raises(ValueError, match="predict"):
        PolicyAgent(object())  # type: ignore[arg-type]
    with pytest.raises(RuntimeError, match="reset"):
        StraightToGoalAgent().predict(None)
    with pytest.raises(RuntimeError, match="reset"):
        RandomAgent().predict(None)
    with pytest.raises(ValueError, match="A must be"):
        tvlqr_gains(np.zeros((2, 3)), np.zeros((2, 3, 2)), np.eye(3), np.eye(2), np.eye(3))
