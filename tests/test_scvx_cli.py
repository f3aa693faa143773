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
