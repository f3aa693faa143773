"""``trav-env plan`` end to end, and :func:`trav_env.training.commands.bench_planner.robustness`."""

from __future__ import annotations

import json

import numpy as np

from trav_env.dynamics import DubinsCar
from trav_env.spline import BSplineSurface
from trav_env.training.cli import main
from trav_env.training.commands.bench_planner import robustness


def test_plan_command_writes_table_json_and_figures(tmp_path, capsys):
    out = tmp_path / "plans.json"
    code = main(
        ["plan", "--scenario", "paper", "--tf", "9", "--plot", str(tmp_path), "--json", str(out)]
    )
    assert code == 0
    table = capsys.readouterr().out
    assert "converged" in table and "max T between" in table
    for name in ("fig2_trajectories", "fig3_u1", "fig4_traversability", "fig5_u2"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    (row,) = json.loads(out.read_text())
    assert row["status"] == "converged" and row["tf"] == 9.0
    assert row["continuation"]["used"] and 0 < row["continuation"]["iterations"] < row["iterations"]
    X, U = np.array(row["X"]), np.array(row["U"])
    # re-check from the JSON alone: rebuild the map from its parameters and the dynamics
    from trav_env.maps import TraversabilityMap

    params = row["map"]
    tmap, _ = TraversabilityMap.perlin(
        octaves=params["octaves"],
        seed=params["seed"],
        h=params["h"],
        bounds=params["bounds"],
        scale=params["scale"],
    )
    spline = BSplineSurface.from_map(tmap, fit=params["fit"])
    values = spline.value(X[:, 0], X[:, 1])
    assert values.max() <= row["limits"]["tau1"] - row["epsilon"] + 1e-6
    dt = row["t"][1] - row["t"][0]
    mid = DubinsCar().step(X[:-1], 0.5 * (U[:-1] + U[1:]), dt)
    assert np.abs(mid - X[1:]).max() < 1e-2  # a crude midpoint-control check of the dynamics


def test_plan_command_rejects_bad_input(capsys):
    assert main(["plan", "--tf", "-1"]) == 2
    assert "tf" in capsys.readouterr().err
    assert main(["plan", "--tf", "9", "--smoothing", "-0.5"]) == 2
    assert "--smoothing must be >= 0" in capsys.readouterr().err


def test_plan_command_without_continuation(tmp_path, capsys):
    out = tmp_path / "plans.json"
    assert main(["plan", "--tf", "9", "--smoothing", "0", "--json", str(out)]) == 0
    assert "continuation smoothing 0 m" in capsys.readouterr().out
    (row,) = json.loads(out.read_text())
    assert row["status"] == "converged" and row["continuation"] is None


def test_robustness_reports_every_scenario():
    report = robustness(2, init="straight", seed=5, final_time=None)
    assert report["num_scenarios"] == 2 and report["exceptions"] == []
    assert sum(report["statuses"].values()) == 2
    assert 0 <= report["successes"] <= 2 and report["init"] == "straight"


def test_a_seed_with_the_paper_s_scenario_is_refused(capsys):
    """The paper's scenario has no seed: ``--scenario paper --seed 3`` is an error, not a
    random scenario planned in its place; ``--seed`` alone plans a random one."""
    assert main(["plan", "--scenario", "paper", "--seed", "3", "--tf", "8"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("trav-env plan: error: --seed 3") and "--scenario" in err
    assert err.count("\n") == 1
    assert main(["plan", "--seed", "3", "--tf", "8", "--num-intervals", "10"]) == 0
    from trav_env.scenarios import random_scenario

    assert f"scenario {random_scenario(3).name}:" in capsys.readouterr().out


def test_a_suite_tf_too_short_for_its_intervals_names_tf_and_the_smallest(tmp_path, capsys):
    """With ``--suite``, ``--tf`` sets TravTrack-v1's final_time; too short a one for the
    interval count makes more than MAX_PERIODS control periods of ``tf / N`` in the episode
    of ``tf + grace_time``: the error names ``--tf`` and the smallest value accepted."""
    from trav_env.envs.config import MAX_PERIODS
    from trav_env.envs.travtrack import TRAVTRACK_SCHEMA

    out = tmp_path / "store"
    for n in (40, 1000):
        argv = ["plan", "--suite", "train", "--episodes", "1", "--out", str(out)]
        assert main([*argv, "--tf", "1e-5", "--num-intervals", str(n)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(
            f"trav-env plan: error: --tf 1e-05 s is too short for --num-intervals {n}"
        )
        smallest = float(err.rsplit(" is ", 1)[1].split()[0])
        # independently: ceil(N (tf + grace) / tf) periods <= MAX_PERIODS
        grace = TRAVTRACK_SCHEMA.options["grace_time"].default
        exact = n * grace / (MAX_PERIODS - n)
        assert exact <= smallest <= exact * 1.01
        TRAVTRACK_SCHEMA.make({"final_time": smallest, "num_intervals": n})  # accepted
    assert main([*argv, "--tf", "2000"]) == 2
    assert "--tf 2000: TravTrack-v1 refuses it" in capsys.readouterr().err
    assert main([*argv, "--time-budget", "0"]) == 2
    assert "--time-budget 0: TravTrack-v1 refuses it" in capsys.readouterr().err
    assert main(["plan", "--time-budget", "5"]) == 2
    assert "give --suite too" in capsys.readouterr().err
    assert not out.exists()


def test_a_suite_is_read_by_the_env_of_its_time_budget(tmp_path, capsys):
    """``plan --suite`` plans with TravTrack-v1's default budget, so a default env reads
    the store; with ``--time-budget B`` only an env of budget B does (a plan is keyed on
    its budget)."""
    import gymnasium as gym

    def misses(folder, **config):
        env = gym.make(
            "trav_env.baselines:TravTrack-v1",
            terrain_seeds="train",
            plan_cache_dir=str(folder),
            **config,
        )
        cache = env.unwrapped.reference_planner
        env.reset(seed=0)
        return cache.stats.misses

    default, long = tmp_path / "default", tmp_path / "long"
    argv = ["plan", "--suite", "train", "--episodes", "1"]
    assert main([*argv, "--out", str(default)]) == 0
    assert "time budget 2 s: 1 planned" in capsys.readouterr().out
    assert misses(default) == 0  # read from the store
    assert main([*argv, "--out", str(long), "--time-budget", "30"]) == 0
    capsys.readouterr()
    assert misses(long, reference_time_budget=30.0) == 0
    assert misses(tmp_path / "long", reference_time_budget=2.0) == 1  # not the 30 s plan
