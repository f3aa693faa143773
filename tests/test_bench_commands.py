"""The bench vec, bench train and bench env (TravTrack section) commands at tiny sizes, run
in-process through trav_env.training.cli.main."""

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
    best = figures["best_threads"]
    suffix = f"{best}_thread" if best == 1 else f"{best}_threads"
    assert figures["ratio_with_resets"] == figures[f"ratio_with_resets_{suffix}"]
    assert figures["vector_mean_episode_steps"] > 0
    assert figures["target_ratio"] == 8.0


def test_bench_train_json(capsys):
    argv = ["bench", "train", "--timesteps", "512", "--num-envs", "8", "--rollout-size", "256"]
    figures = _run_json(capsys, argv)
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
        (["bench", "train", "--timesteps", "0"], "--timesteps must be >= 1"),
        (["bench", "train", "--num-envs", "0"], "--num-envs must be >= 1"),
        (["bench", "train", "--rollout-size", "100"], "--rollout-size must be a multiple"),
        (["bench", "train", "--threads", "0"], "--threads must be >= 1"),
        (["bench", "train", "--numba-threads", "0"], "--numba-threads must be >= 1"),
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
