"""The evaluation loop: outcomes, costs recomputed independently, seeds, and the rollout CLI."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image

import trav_env  # noqa: F401  (registers the environments)
from trav_env.baselines.agents import PrivilegedAgent
from trav_env.baselines.heuristics import StraightToGoalAgent
from trav_env.dynamics import DubinsCar
from trav_env.maps import TraversabilityMap, grid_axes
from trav_env.training import cli
from trav_env.training.evaluation import OUTCOMES, evaluate, run_episode


class ConstantControl(PrivilegedAgent):
    """Holds ``(u1, u2)`` (m/s, rad/s) for the whole episode."""

    name = "constant"

    def __init__(self, speed: float, turn_rate: float) -> None:
        super().__init__()
        self.command = np.array([speed, turn_rate])

    def control(self, state, time):
        return self.command


def wall_map() -> TraversabilityMap:
    """Free ground (T = 0.1) with a non-traversable wall (T = 1) across x = 0."""
    x, y = grid_axes((-5.0, 5.0, -5.0, 5.0), 0.2)
    values = np.full((x.size, y.size), 0.1)
    values[np.abs(x) <= 0.4, :] = 1.0
    return TraversabilityMap(values, x, y)


class OnMap(gym.Wrapper):
    """Resets onto the wall map with a given start and goal."""

    def __init__(self, env, start, goal):
        super().__init__(env)
        self.options = {"map": wall_map(), "start": start, "goal": goal}

    def reset(self, *, seed=None, options=None):
        return self.env.reset(seed=seed, options=self.options)


@pytest.mark.parametrize(
    ("agent", "start", "goal", "outcome"),
    [
        (StraightToGoalAgent(), (-3.0, 0.0, 0.0), (3.0, 0.0, 0.0), "nta"),
        (ConstantControl(3.0, 0.0), (-3.0, 0.0, math.pi), (-3.0, 3.0, 0.0), "out_of_bounds"),
        (ConstantControl(0.0, 0.0), (-3.0, 0.0, 0.0), (-3.0, 3.0, 0.0), "timeout"),
        (StraightToGoalAgent(), (-3.0, -3.0, 0.0), (-3.0, 3.0, 0.0), "success"),
    ],
)
def test_each_outcome_is_recorded(agent, start, goal, outcome):
    env = OnMap(gym.make("TravNav-v1"), start, goal)
    record = run_episode(agent, env, seed=0)
    assert record.outcome == outcome
    flags = {name: getattr(record, name) for name in OUTCOMES}
    assert [name for name, flag in flags.items() if flag] == [outcome]
    if outcome == "timeout":
        assert record.sim_time_s == pytest.approx(env.unwrapped.config["time_limit"])
        np.testing.assert_array_equal(record.path[-1], start)


def test_constant_control_path_and_cost_against_direct_integration():
    start = (-3.0, -3.0, 0.3)
    env = OnMap(gym.make("TravNav-v1", time_limit=1.0), start, (-3.0, 4.0, 0.0))
    record = run_episode(ConstantControl(1.0, 0.2), env, seed=0)
    assert record.outcome == "timeout" and record.steps == 5
    car, state, dt = DubinsCar(), np.array(start), env.unwrapped.dt
    expected = [state]
    for _ in range(record.steps):
        state = car.step(state, [1.0, 0.2], dt, method="rk4", substeps=50)
        expected.append(state)
    np.testing.assert_allclose(record.path, expected, atol=1e-9)
    assert record.cost_control == pytest.approx(record.steps * (1.0**2 + 0.2**2))
    assert record.cost_traversability == pytest.approx(record.steps * 0.1)  # flat T = 0.1
    assert record.cost == pytest.approx(record.cost_control + record.cost_traversability)


def test_evaluate_is_reproducible_over_seeds():
    env = gym.make("TravNav-v1")
    first = evaluate(StraightToGoalAgent(), env, seeds=[3, 4])
    second = evaluate(StraightToGoalAgent(), env, episodes=2, seeds=[3, 4])
    assert [r.seed for r in first] == [3, 4]
    assert first[0].scenario != first[1].scenario
    for a, b in zip(first, second, strict=True):
        assert a.path.tobytes() == b.path.tobytes() and a.cost == b.cost
    assert len(evaluate(StraightToGoalAgent(), env, episodes=2)) == 2
    summary = first[0].summary()
    assert "path" not in summary and json.dumps(summary)


def test_evaluate_rejects_bad_arguments():
    env = gym.make("TravNav-v1")
    with pytest.raises(ValueError, match="episodes, seeds"):
        evaluate(StraightToGoalAgent(), env)
    with pytest.raises(ValueError, match="2 seeds"):
        evaluate(StraightToGoalAgent(), env, episodes=3, seeds=[1, 2])
    with pytest.raises(ValueError, match=">= 1"):
        evaluate(StraightToGoalAgent(), env, episodes=0)
    with pytest.raises(ValueError, match="empty"):
        evaluate(StraightToGoalAgent(), env, seeds=[])


def test_rollout_command_prints_the_outcome_and_plots(tmp_path, capsys):
    png = tmp_path / "rollout.png"
    assert cli.main(["rollout", "--agent", "astar-pp", "--tf", "9", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "outcome      success" in out and "paper cost" in out and "time taken" in out
    assert "tf = 9 s" in out
    with Image.open(png) as image:
        assert image.format == "PNG" and min(image.size) > 300
        pixels = np.asarray(image.convert("RGB"), dtype=float)
    assert pixels.std() > 10.0  # a drawn map, not a blank canvas


def test_rollout_command_json_on_a_random_scenario(capsys):
    assert cli.main(["rollout", "--agent", "straight", "--seed", "2", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["seed"] == 2 and record["scenario"].startswith("random-")
    assert record["outcome"] in OUTCOMES and record["agent"] == "straight"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--tf", "-1"], "--tf"),
        (["--seed", "-3"], "--seed"),
        (["--plot", "out.jpg"], ".png"),
    ],
)
def test_rollout_command_bad_input(argv, message, capsys):
    assert cli.main(["rollout", "--agent", "straight", *argv]) == 2
    assert message in capsys.readouterr().err
