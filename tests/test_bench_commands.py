"""The bench vec, bench train, bench env (TravTrack section) and bench planner commands at
tiny sizes, run in-process through trav_env.training.cli.main."""

from __future__ import annotations

import json

import pytest

from trav_env.training.cli import main
from trav_env.training.commands.bench_env import plan_store_ahead


def _run_json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_bench_vec_json(capsys):
    figures = _run_json(
        capsys, ["bench", "vec", "--num-envs", "8", "--steps", "20", "--rounds", "1"]
    )
    assert figures["num_envs"] == 8
    assert figures["steps_per_round"] == 20
    assert figures["single_steps_per_round"] == 160
    assert figures["threads"][0] == 1
    assert figures["single_steps_per_s_with_resets"] > 0
    for k in figures["threads"]:
        suffix = f"{k}_thread" if k == 1 else f"{k}_threads"
        with_resets = figures[f"vector_steps_per_s_with_resets_{suffix}"]
        assert 0 < with_resets <= figures[f"vector_steps_per_s_{suffix}"]
        assert figures[f"ratio_with_resets_{suffix}"] > 0
        assert 0 <= figures[f"reset_time_share_{suffix}"] < 1
        assert figures[f"target_ratio_{suffix}"] == {1: 3.0, 2: 5.0}[k]
    best = figures["best_threads"]
    suffix = f"{best}_thread" if best == 1 else f"{best}_threads"
    assert figures["ratio_with_resets"] == figures[f"ratio_with_resets_{suffix}"]
    assert figures["vector_mean_episode_steps"] > 0
    ways = ("pipelined", "unpipelined", "resident")
    assert all(figures[f"kernel_us_per_step_{way}"] > 0 for way in ways)
    assert figures["pipelining_speedup"] > 0 and figures["cache_gap"] > 0
    assert figures["resident_rows"] == 64


def test_bench_train_json(capsys):
    argv = ["bench", "train", "--compare", "envs", "--timesteps", "512", "--num-envs", "8"]
    figures = _run_json(capsys, [*argv, "--rollout-size", "256"])
    assert figures["compare"] == "envs"
    assert figures["rollout_size"] == 256 and figures["threads"] == 1
    for name, envs, n_steps in (("native", 8, 32), ("dummy", 4, 64)):
        run = figures[name]
        assert (run["num_envs"], run["n_steps"], run["timesteps"]) == (envs, n_steps, 512)
        for key in ("steps_per_s", "collect_steps_per_s", "env_steps_per_s", "env_s", "train_s"):
            assert run[key] > 0, (name, key)
        assert run["policy_s"] >= 0
        parts = run["env_s"] + run["policy_s"] + run["train_s"] + run["other_s"]
        assert parts == pytest.approx(run["wall_s"])
        assert run["gradient_steps"] == 2 * 10 * 4  # 2 rollouts x 10 epochs x 256 / 64
    assert figures["native_steps_per_s"] == figures["native"]["steps_per_s"]
    assert figures["ratio"] == pytest.approx(
        figures["native_steps_per_s"] / figures["dummy_steps_per_s"]
    )
    assert figures["collect_ratio"] > 0 and figures["env_ratio"] > 0


TINY_SAC = """
TravNav-v1:
  n_timesteps: 1000
  policy: 'MlpPolicy'
  n_envs: 2
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  env_kwargs: {patch_size: 3}
  buffer_size: 500
  batch_size: 8
  learning_starts: 16
  train_freq: 2
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[8])"
"""


def test_bench_train_times_sb3_and_sbx_alternately_after_a_warm_up(tmp_path):
    pytest.importorskip("sbx")
    from trav_env.training.commands.bench_train import measure_learners

    config = tmp_path / "sac.yml"
    config.write_text(TINY_SAC)
    figures = measure_learners(["sac"], rounds=2, round_steps=8, warmup_steps=4, config=str(config))
    assert figures["compare"] == "learners" and figures["rounds"] == 2
    sac = figures["algos"]["sac"]
    assert sac["round_steps"] == 8 and sac["n_envs"] == 2
    for library in ("sb3", "sbx"):
        warm = sac[library]["warmup"]
        assert warm["random_steps"] == 16 and warm["first_updates_steps"] == 4
        assert warm["random_s"] > 0 and warm["first_updates_s"] > 0
        rates = sac[library]["steps_per_s"]
        assert len(rates["rounds"]) == 2 and all(r > 0 for r in rates["rounds"])
        assert rates["min"] <= rates["median"] <= rates["max"]
    # the ratio of each round is SBX's rate over SB3's of the same round
    expected = [
        x / y
        for x, y in zip(
            sac["sbx"]["steps_per_s"]["rounds"], sac["sb3"]["steps_per_s"]["rounds"], strict=True
        )
    ]
    assert sac["ratio"]["rounds"] == pytest.approx(expected)
    assert figures["sac_ratio"] == sac["ratio"]["median"]
    assert figures["target_sac_ratio"] == 1.7


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--timesteps", "512"], "--timesteps is an option of --compare envs"),
        (["--compare", "envs", "--rounds", "2"], "--rounds is an option of --compare learners"),
        (["--algos", "crossq"], "'crossq' is not an algorithm of both libraries"),
        (["--algos", "sac,sac"], "names an algorithm twice"),
        (["--rounds", "0"], "--rounds must be >= 1"),
    ],
)
def test_bench_train_refuses_bad_options(capsys, argv, match):
    assert main(["bench", "train", *argv]) == 2
    assert match in capsys.readouterr().err


def _check_env_figures(figures: dict, resets: int) -> None:
    for key in ("travnav_steps_per_s", "ratio", "ratio_with_resets", "reset_median_ms"):
        assert figures[key] > 0, key
    assert figures["track"] is True
    assert 0 < figures["track_reset_median_ms"] <= figures["track_reset_max_ms"]
    assert figures["track_resets"] == resets
    assert figures["track_misses"] == 0  # every episode came from the store
    assert figures["track_memory_hits"] + figures["track_disk_hits"] == resets
    assert figures["target_track_reset_median_ms"] == 2.0
    assert figures["target_track_reset_max_ms"] == 50.0


def test_bench_env_plans_its_own_store(capsys):
    argv = ["bench", "env", "--steps", "200", "--rounds", "1", "--resets", "3"]
    figures = _run_json(
        capsys, [*argv, "--track-resets", "10", "--episode-pool", "2", "--terrain-bank", "5"]
    )
    _check_env_figures(figures, 10)
    assert figures["terrain_bank"] == 5
    assert figures["ratio_with_resets_bank"] > 0 and figures["reset_bank_median_ms"] > 0
    assert figures["track_planned_ahead"] == 2 and figures["track_plan_store"] is None
    assert figures["track_planning_s"] > 0


def test_bench_env_existing_store_and_no_track(capsys, tmp_path):
    plan_store_ahead(tmp_path, 2)
    argv = ["bench", "env", "--steps", "200", "--rounds", "1", "--resets", "3"]
    argv += ["--terrain-bank", "0"]
    store = ["--plan-store", str(tmp_path), "--episode-pool", "2", "--track-resets", "10"]
    figures = _run_json(capsys, [*argv, *store])
    _check_env_figures(figures, 10)
    assert figures["track_planned_ahead"] == 0 and figures["track_plan_store"] == str(tmp_path)
    figures = _run_json(capsys, [*argv, "--no-track"])
    assert figures["track"] is False and "track_reset_median_ms" not in figures
    assert figures["ratio_with_resets"] > 0
    assert figures["terrain_bank"] == 0 and figures["ratio_with_resets_bank"] is None


def test_bench_scale_refuses_a_ray_address(capsys, monkeypatch):
    monkeypatch.setenv("RAY_ADDRESS", "10.0.0.1:6379")
    assert main(["bench", "scale", "--episodes", "1"]) == 2
    assert "RAY_ADDRESS='10.0.0.1:6379' is set" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["bench", "vec", "--num-envs", "0"], "--num-envs must be >= 1"),
        (["bench", "vec", "--num-envs", "8193"], "--num-envs must be <= 8192"),
        (["bench", "vec", "--steps", "0"], "--steps must be >= 1"),
        (["bench", "vec", "--rounds", "101"], "--rounds must be <= 100"),
        (["bench", "vec", "--seed", "-1"], "--seed must be >= 0"),
        (["bench", "train", "--compare", "envs", "--timesteps", "0"], "--timesteps must be >= 1"),
        (["bench", "train", "--timesteps", "100"], "--timesteps is an option of --compare envs"),
        (["bench", "train", "--compare", "envs", "--num-envs", "0"], "--num-envs must be >= 1"),
        (
            ["bench", "train", "--compare", "envs", "--rollout-size", "100"],
            "--rollout-size must be a multiple",
        ),
        (["bench", "train", "--threads", "0"], "--threads must be >= 1"),
        (
            ["bench", "train", "--compare", "envs", "--numba-threads", "0"],
            "--numba-threads must be >= 1",
        ),
        (["bench", "env", "--track-resets", "0"], "--track-resets must be >= 1"),
        (["bench", "env", "--episode-pool", "0"], "--episode-pool must be >= 1"),
        (["bench", "env", "--episode-pool", "1001"], "--episode-pool must be <= 1000"),
        (["bench", "env", "--plan-store", "/nonexistent/store"], "is not a folder"),
        (["bench", "env", "--terrain-bank", "-1"], "--terrain-bank must be >= 0"),
        (["bench", "env", "--terrain-bank", "100001"], "--terrain-bank must be <= 100000"),
        (["bench", "scale", "--episodes", "0"], "--episodes must be >= 1"),
        (["bench", "scale", "--num-cpus", "257"], "--num-cpus must be <= 256"),
        (["bench", "scale", "--agent", "nope"], "unknown agent 'nope'"),
    ],
)
def test_bench_commands_reject_bad_arguments(capsys, argv, message):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_bench_planner_json(capsys, monkeypatch):
    """The planner bench at a small size: three rounds on the paper scenario, two random
    scenarios of two rounds; without gcc the JIT set-ups are skipped and said so."""
    pytest.importorskip("casadi")
    import shutil

    import numpy as np

    from trav_env.baselines.scvx import SCvxConfig
    from trav_env.scenarios import random_scenario
    from trav_env.spline import BSplineSurface
    from trav_env.training.commands.bench_planner import IPOPT_SETUPS, scenario_final_time

    monkeypatch.setattr(shutil, "which", lambda name: None)
    argv = ["bench", "planner", "--repeats", "3", "--scenarios", "2"]
    report = _run_json(capsys, [*argv, "--scenario-repeats", "2", "--robustness", "2"])
    setups = [name for name, s in IPOPT_SETUPS.items() if not s.get("jit")]
    assert list(report["setups"]) == setups and "ipopt_rk4" in setups
    assert report["skipped"] == [
        f"{name}: gcc is not on the PATH" for name, s in IPOPT_SETUPS.items() if s.get("jit")
    ]
    assert report["setups"]["ipopt_rk4"]["substeps"] == 1
    assert report["setups"]["ipopt_straight"]["substeps"] == SCvxConfig().substeps
    scvx = report["scvx"]
    for name in ("scvx", *setups):
        entry = report[name]
        assert entry["cold_s"] > 0 and entry["warm_s"] > 0 and entry["iterations"] >= 1
        assert entry["status"] == "converged"
    # each ratio is the median of the per-round ratios; the reference has the largest
    for name in ("scvx", *setups):
        assert len(report[name]["rounds_s"]) == len(report[name]["rounds_cpu_s"]) == 3
        assert report[name]["warm_s"] == pytest.approx(np.median(report[name]["rounds_s"]))
    for name in setups:
        for key, rounds in (("ratio", "rounds_s"), ("cpu_ratio", "rounds_cpu_s")):
            ratios = np.divide(scvx[rounds], report[name][rounds])
            assert report[name][key] == pytest.approx(np.median(ratios))
        q1, median, q3 = report[name]["ratio_quartiles"]
        assert q1 <= median <= q3 and median == pytest.approx(report[name]["ratio"])
    fastest = max(setups, key=lambda name: report[name]["ratio"])
    assert report["ipopt"]["setup"] == fastest
    assert report["ratio"] == report[fastest]["ratio"]
    gap = (scvx["cost"] - report[fastest]["cost"]) / report[fastest]["cost"]
    assert report["cost_gap"] == pytest.approx(gap)
    # one RK4 step per interval: the cost of the 10-substep set-up, to 0.5 %
    assert report["ipopt_rk4"]["cost"] == pytest.approx(report["ipopt_straight"]["cost"], rel=5e-3)
    polished = report["ipopt_from_scvx"]
    assert polished["cost_gap"] == pytest.approx(
        (scvx["cost"] - polished["cost"]) / polished["cost"]
    )

    random = report["random"]
    assert random["num_scenarios"] == 2 and random["repeats"] == 2
    scenarios = random["per_scenario"]
    config = SCvxConfig()
    for i, entry in enumerate(scenarios):
        scenario = random_scenario(np.random.default_rng([0, i]))
        assert entry["name"] == scenario.name
        spline = BSplineSurface.from_map(scenario.map)
        tf = scenario_final_time(scenario, spline, config.limits, config.epsilon)
        assert entry["final_time"] == pytest.approx(tf) and tf >= 8.0
    for name in ("scvx", *setups):
        assert random["successes"][name] == sum(s["plans"][name]["succeeded"] for s in scenarios)
    for name in setups:
        both = [s["plans"] for s in scenarios if s["plans"]["scvx"]["succeeded"]]
        both = [p for p in both if p[name]["succeeded"]]
        ratios = [np.median(np.divide(p["scvx"]["rounds_s"], p[name]["rounds_s"])) for p in both]
        assert random["setups"][name]["compared"] == len(both)
        if ratios:
            assert random["setups"][name]["ratio"] == pytest.approx(float(np.median(ratios)))
    compared = [name for name in setups if random["setups"][name]["compared"]]
    if compared:
        best = max(compared, key=lambda name: random["setups"][name]["ratio"])
        assert random["ipopt"] == best
        assert random["ratio"] == random["setups"][best]["ratio"]

    robustness = report["robustness"]
    assert robustness["num_scenarios"] == 2
    for init in ("straight", "astar"):
        counted = sum(robustness[init]["statuses"].values()) + len(robustness[init]["exceptions"])
        assert counted == 2
        assert 0 <= robustness[init]["successes"] <= 2


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--repeats", "0"], "--repeats must be >= 1, got 0"),
        (["--repeats", "1001"], "--repeats must be <= 1000 (MAX_REPEATS), got 1001"),
        (["--scenarios", "-1"], "--scenarios must be >= 0, got -1"),
        (["--scenarios", "1001"], "--scenarios must be <= 1000 (MAX_SCENARIOS), got 1001"),
        (["--scenario-repeats", "0"], "--scenario-repeats must be >= 1, got 0"),
        (["--robustness", "1001"], "--robustness must be <= 1000 (MAX_ROBUSTNESS), got 1001"),
    ],
)
def test_bench_planner_rejects_bad_arguments(capsys, argv, message):
    assert main(["bench", "planner", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
