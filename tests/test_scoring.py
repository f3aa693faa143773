"""Scoring: the metrics against hand-computed cases, paired suites, every output with every
metric, reproducibility across runs and workers, and bad agents or models."""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from scipy import stats

import trav_env  # noqa: F401  (registers the environments)
from trav_env.baselines.agents import PolicyAgent
from trav_env.baselines.registry import make_agent
from trav_env.suites import SPLITS, suite_episode, validation_terrains
from trav_env.training import cli
from trav_env.training.evaluation import TIMING_FIELDS
from trav_env.training.metrics import barn_score, bootstrap_interval, iqm, mean_and_std
from trav_env.training.policies import LoadedPolicy
from trav_env.training.scoring import (
    EpisodeTask,
    episode_config,
    evaluate_suite,
    parse_agent,
    seed_runs,
    summarise,
)
from trav_env.training.shipped import POLICIES_DIR


def test_barn_score_by_hand():
    assert barn_score(True, 8.0, 8.0) == 0.5  # AT clipped up to 2 OT
    assert barn_score(True, 16.0, 8.0) == 0.5
    assert barn_score(True, 32.0, 8.0) == pytest.approx(0.25)
    assert barn_score(True, 100.0, 8.0) == pytest.approx(1 / 8)  # clipped at 8 OT
    assert barn_score(False, 4.0, 8.0) == 0.0
    with pytest.raises(ValueError, match="optimal_time"):
        barn_score(True, 1.0, 0.0)


def test_iqm_is_scipys_trimmed_mean():
    rng = np.random.default_rng(0)
    for size in (4, 7, 10, 101):
        values = rng.normal(size=size)
        assert iqm(values) == pytest.approx(stats.trim_mean(values, 0.25), rel=1e-12)
    assert iqm([1, 2, 3, 100]) == pytest.approx(2.5)


def test_bootstrap_interval_by_hand():
    # one run: resampling runs changes nothing, the interval is the point
    low, high = bootstrap_interval(np.array([[0.2, 0.4, 0.9, 1.0]]), reps=50)
    assert low == high == pytest.approx(iqm([0.2, 0.4, 0.9, 1.0]))
    # identical runs too; different runs give an interval that contains the point
    scores = np.array([[0.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0], [0.0, 0.0, 1.0, 1.0]])
    low, high = bootstrap_interval(scores, np.mean, reps=4000, seed=1)
    assert low < scores.mean() < high and low >= 0.0 and high <= 1.0
    # a column is resampled over runs: every bootstrap mean lies in the span of run means
    assert low >= scores.mean(axis=1).min() - 1e-12
    assert mean_and_std([1.0, 3.0]) == (2.0, 1.0)


def test_suites_are_disjoint_and_fix_the_scenario():
    ranges = sorted(SPLITS.values(), key=lambda r: r.start)
    assert all(a.stop <= b.start for a, b in itertools.pairwise(ranges))
    assert set(SPLITS) == {"train", "val", "test", "holdout"}
    overrides, seed = suite_episode("test", 7)
    assert overrides["terrain_seeds"] == "test" and seed == 7
    a = gym.make("trav_env:TravNav-v1", **overrides).unwrapped
    b = gym.make("trav_env:TravNav-v1", **overrides).unwrapped
    a.reset(seed=seed)
    b.reset(seed=seed)
    assert a.scenario.name == b.scenario.name
    assert int(a.scenario.name.split("-")[1]) in SPLITS["test"]
    with pytest.raises(ValueError, match="4 episodes"):
        suite_episode("paper", 4)


@pytest.mark.parametrize(
    ("training", "validation"),
    [
        (None, "val"),
        ("train", "val"),
        ("train:1000", "val"),
        ((0, 5), "val"),
        ("dem-train", "dem-val"),
        ("train+dem-train", "val+dem-val"),
        ("dem-train+train", "dem-val+val"),
    ],
)
def test_a_policy_is_selected_on_the_validation_split_of_its_training_terrains(
    training, validation
):
    assert validation_terrains(training) == validation
    gym.make("trav_env:TravNav-v1", terrain_seeds=validation)  # a valid terrain_seeds


def test_agents_are_parsed_and_bad_names_raise(tmp_path):
    assert parse_agent("scvx").kind == "scvx" and not parse_agent("scvx").is_policy
    spec = parse_agent("ppo:runs/ppo/TravNav-v1_2")
    assert spec.is_policy and spec.name == spec.group == "ppo:TravNav-v1_2"
    assert spec.spec == "ppo:runs/ppo/TravNav-v1_2"
    for bad, match in (
        ("nonsense", "unknown agent"),
        ("dqn:x", "unknown policy kind"),
        ("ppo:", "path"),
    ):
        with pytest.raises(ValueError, match=match):
            parse_agent(bad)
    for n in (1, 2, 3):
        (tmp_path / f"TravNav-v1_{n}").mkdir()
    runs = seed_runs(parse_agent(f"ppo:{tmp_path / 'TravNav-v1_1'}"), 3)
    assert [r.path.rsplit("_", 1)[1] for r in runs] == ["1", "2", "3"]
    assert {r.group for r in runs} == {"ppo:TravNav-v1"}
    assert [r.name for r in runs] == [f"ppo:TravNav-v1_{n}" for n in (1, 2, 3)]
    with pytest.raises(ValueError, match="4 but 3"):
        seed_runs(parse_agent(f"ppo:{tmp_path / 'TravNav-v1_1'}"), 4)


def test_the_same_suite_gives_the_same_numbers_locally_and_across_workers():
    agents = [parse_agent(name) for name in ("straight", "random")]
    first = evaluate_suite(agents, "TravNav-v1", "val", 4, progress=False)
    again = evaluate_suite(agents, "TravNav-v1", "val", 4, progress=False)
    parallel = evaluate_suite(agents, "TravNav-v1", "val", 4, workers=2, progress=False)
    timing = set(TIMING_FIELDS)

    def untimed(result):  # repr: nan equals nan
        return repr({k: v for k, v in result.row().items() if k not in timing})

    for a, b, c in zip(first, again, parallel, strict=True):
        assert untimed(a) == untimed(b) == untimed(c)
        assert a.record.path.tobytes() == c.record.path.tobytes()
        assert (a.record.cost, a.record.outcome) == (c.record.cost, c.record.outcome)
    # paired: episode i is one scenario for every agent
    for i in range(4):
        names = {r.record.scenario for r in first if r.task.index == i}
        assert len(names) == 1


def test_summary_rates_and_costs_are_the_records(tmp_path):
    results = evaluate_suite(
        [parse_agent(name) for name in ("scvx", "straight")],
        "TravNav-v1",
        "paper",
        2,
        progress=False,
    )
    summaries = {s.agent: s for s in summarise(results)}
    straight = [r.record for r in results if r.task.agent.name == "straight"]
    s = summaries["straight"]
    assert s.rates["success"] == np.mean([r.success for r in straight])
    assert sum(s.rates.values()) == pytest.approx(1.0)
    wins = [r for r in straight if r.success]
    if wins:
        assert s.cost == pytest.approx(np.mean([r.cost for r in wins]))
        integrals = [r.cost * r.final_time / 40 for r in wins]  # dt = tf / N, N = 40
        assert s.cost_integral == pytest.approx(np.mean(integrals))
    expert = {r.task.index: r.record for r in results if r.task.agent.name == "scvx"}
    pairs = [
        (r.record.cost, expert[r.task.index].cost)
        for r in results
        if r.task.agent.name == "straight" and r.record.success and expert[r.task.index].success
    ]
    assert s.vs_expert["episodes"] == len(pairs)
    if pairs:
        a, b = np.array(pairs).T
        assert s.vs_expert["ratio_of_means"][0] == pytest.approx(a.sum() / b.sum())
        assert s.vs_expert["median_ratio"][0] == pytest.approx(np.median(a / b))
        assert s.vs_expert["fraction_cheaper"][0] == pytest.approx(np.mean(a < b))
    assert summaries["scvx"].ratio_of_means() == pytest.approx(1.0)
    assert 0.0 <= s.barn <= 0.5 and s.decision_time_s > 0
    # compute per episode: at least the decisions and the reset, every episode
    computes = [r.compute_time_s for r in straight]
    assert s.compute_s == pytest.approx(
        [np.median(computes), np.percentile(computes, 95), max(computes)]
    )
    assert all(r.compute_time_s >= r.reset_time_s > 0 for r in straight)
    # one run of a classical agent: no IQM over runs, and the summary says so
    assert s.runs == 1 and "one run" in s.over_runs["note"]


def test_the_command_writes_every_file_with_every_metric(tmp_path, capsys):
    out = tmp_path / "out"
    code = cli.main(
        [
            "evaluate",
            "--agents",
            "straight",
            "random",
            "--suite",
            "val",
            "--episodes",
            "2",
            "--out",
            str(out),
            "--json",
            str(tmp_path / "scores.json"),
            "--no-progress",
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "straight" in printed and "BARN" in printed
    for name in ("summary.md", "episodes.csv", "results.json", "scores.png", "paths_val_0.png"):
        assert (out / name).is_file(), name
    document = json.loads((out / "results.json").read_text())
    summary = document["summary"][0]
    for key in (
        "rates",
        "cost",
        "path_length",
        "time_to_goal_s",
        "barn",
        "clipped_steps",
        "max_speed_clip",
        "decision_time_s",
        "compute_s",
        "vs_expert",
        "cost_integral",
        "over_runs",
    ):
        assert key in summary, key
    with open(out / "episodes.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 4 and {"agent", "episode", "barn", "cost", "outcome"} <= set(rows[0])
    assert json.loads((tmp_path / "scores.json").read_text())["suite"] == "val"


@pytest.mark.parametrize(
    ("agents", "match"),
    [
        (["teleport"], "unknown agent"),
        (["ppo:/nonexistent/model.zip"], "no model"),
        (["bc:/nonexistent/bc.zip"], "no cloned policy"),
    ],
)
def test_bad_agents_exit_2_with_nothing_written(tmp_path, capsys, agents, match):
    out = tmp_path / "out"
    code = cli.main(["evaluate", "--agents", *agents, "--episodes", "1", "--out", str(out)])
    assert code == 2
    assert match in capsys.readouterr().err
    assert not out.exists()


def test_corrupt_and_foreign_models_are_clear_errors(tmp_path, capsys):
    from stable_baselines3 import PPO

    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(b"PK\x03\x04 not really a zip")
    assert cli.main(["evaluate", "--agents", f"ppo:{corrupt}", "--episodes", "1"]) == 2
    assert "not a PPO model" in capsys.readouterr().err
    foreign = tmp_path / "pendulum.zip"
    PPO("MlpPolicy", gym.make("Pendulum-v1"), n_steps=64, device="cpu").save(foreign)
    assert cli.main(["evaluate", "--agents", f"ppo:{foreign}", "--episodes", "1"]) == 2
    assert "another env" in capsys.readouterr().err


def test_a_policy_trained_on_an_episode_pool_is_scored_on_the_suite_episodes():
    """A TravTrack policy trained with ``episode_pool`` (references planned ahead) keeps its
    observation settings when scored, but episode ``i`` is the suite's, not a pool draw."""
    loaded = LoadedPolicy(
        make_agent("straight"),
        "ppo",
        Path("x.zip"),
        "TravNav-v1",
        {"steering_bias": 0.2, "episode_pool": 5},
    )
    task = EpisodeTask(parse_agent("straight"), "TravNav-v1", "test", 3)
    config, seed = episode_config(task, loaded)
    assert config["steering_bias"] == 0.2 and config["episode_pool"] is None and seed == 3
    scored = gym.make("trav_env:TravNav-v1", **config)
    scored.reset(seed=seed)
    plain = gym.make("trav_env:TravNav-v1", terrain_seeds="test", steering_bias=0.2)
    plain.reset(seed=3)
    assert scored.unwrapped.scenario.name == plain.unwrapped.scenario.name
    np.testing.assert_array_equal(scored.unwrapped.scenario.start, plain.unwrapped.scenario.start)


def test_policies_drive_on_one_torch_thread_and_the_count_is_restored(monkeypatch):
    """A policy acts on one observation at a time: torch's pool only adds waits, so episodes
    run it on one thread; the caller's thread count is restored after."""
    seen = []
    predict = PolicyAgent.predict

    def counting(self, *args, **kwargs):
        seen.append(torch.get_num_threads())
        return predict(self, *args, **kwargs)

    monkeypatch.setattr(PolicyAgent, "predict", counting)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        agent = parse_agent(f"ppo:{POLICIES_DIR / 'ppo-travnav'}")
        evaluate_suite([agent], "TravNav-v1", "val", 1, progress=False)
        assert seen and set(seen) == {1}
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_barn_takes_each_scenarios_shortest_path_and_separates_successful_agents():
    """OT is each episode's geodesic start-goal distance over the top speed (not the env's
    tf), so two agents that both succeed score apart by their times."""
    from trav_env.geodesic import geodesic_length
    from trav_env.training.metrics import barn_score

    results = evaluate_suite(
        [parse_agent(name) for name in ("scvx", "astar-pp")],
        "TravNav-v1",
        "val",
        3,
        progress=False,
    )
    optimal = {r.task.index: r.optimal_time_s for r in results}
    assert len(set(optimal.values())) == 3  # one per scenario
    env = gym.make("trav_env:TravNav-v1", terrain_seeds="val")
    for index, ot in optimal.items():
        env.reset(seed=index)
        scenario, limits = env.unwrapped.scenario, env.unwrapped.limits
        length = geodesic_length(scenario.map, scenario.start, scenario.goal, limits.tau1)
        assert ot == pytest.approx(length / limits.max_speed)
        assert length >= np.hypot(*(np.subtract(scenario.goal, scenario.start)[:2])) - 1e-9
    for r in results:
        assert r.barn == pytest.approx(
            barn_score(r.record.success, r.record.sim_time_s, r.optimal_time_s)
        )
    both = [i for i in optimal if all(r.record.success for r in results if r.task.index == i)]
    assert both
    barn = {(r.task.agent.name, r.task.index): r.barn for r in results}
    assert any(barn["scvx", i] != barn["astar-pp", i] for i in both)
