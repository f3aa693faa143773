"""Several training seeds as parallel jobs (``trav-env train --seeds``): the seed lists, the
same weights on any backend and worker count, run folders in seed order that are safe to
claim concurrently, scoring them as one agent, and bad input."""

from __future__ import annotations

import json
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest
import torch

import trav_env  # noqa: F401  (registers the environments)
from trav_env.training import train as train_module
from trav_env.training.cli import main
from trav_env.training.scoring import agent_specs
from trav_env.training.train import (
    _claim_run_directory,
    parse_seeds,
    source_commit,
    train,
    train_seeds,
)

TINY = """
TravNav-v1:
  n_timesteps: 128
  policy: 'MlpPolicy'
  n_envs: 2
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  env_kwargs: {patch_size: 3}
  n_steps: 32
  batch_size: 32
  n_epochs: 1
  policy_kwargs: "dict(net_arch=[8])"
"""


@pytest.fixture
def tiny(tmp_path) -> Path:
    path = tmp_path / "tiny.yml"
    path.write_text(TINY)
    return path


def _weights(run: Path) -> list[np.ndarray]:
    from stable_baselines3 import PPO

    model = PPO.load(run / "TravNav-v1.zip", device="cpu")
    return [t.numpy().copy() for t in model.policy.state_dict().values()]


def _seeds_of(runs) -> dict[int, list[np.ndarray]]:
    return {run.seed: _weights(run.run_dir) for run in runs}


def _same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for seed in a:
        for x, y in zip(a[seed], b[seed], strict=True):
            assert x.tobytes() == y.tobytes(), seed  # bitwise


@pytest.mark.parametrize(
    ("text", "seeds"),
    [("1-5", [1, 2, 3, 4, 5]), ("1,3,5", [1, 3, 5]), ("7", [7]), ("0-2, 9", [0, 1, 2, 9])],
)
def test_seed_lists_are_read_as_written(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("5-1", "'5-1' runs backwards"),
        ("1-x", "'1-x' is not a seed or a range"),
        ("", "'' is not a seed"),
        ("1,,2", "'' is not a seed"),
        ("-1", "'-1' is not a seed"),
        ("1-3,2", "seed 2 is named twice"),
        (f"0-{2**31}", "outside"),
        ("1-2000", "more than 1000 seeds"),
    ],
)
def test_bad_seed_lists_name_the_bad_part(text, match):
    with pytest.raises(ValueError, match=match):
        parse_seeds(text)


def test_seeds_give_the_same_weights_on_one_worker_two_and_a_single_run(tmp_path, tiny):
    finished = []
    common = dict(config=tiny, eval_freq=64, eval_episodes=1, checkpoint_freq=0, library="sb3")
    one = train_seeds(
        "ppo", "TravNav-v1", [2, 1], out=tmp_path / "one", on_done=finished.append, **common
    )
    # run folders in the order of the seeds, not of the jobs' start
    assert [(r.seed, r.run_dir.name) for r in one] == [(2, "TravNav-v1_1"), (1, "TravNav-v1_2")]
    assert sorted(r.seed for r in finished) == [1, 2]
    assert all(r.seconds > 0 and 0 <= r.val_success <= 1 for r in finished)
    for run in one:
        record = json.loads((run.run_dir / "run.json").read_text())
        assert record["seed"] == run.seed and record["library"] == "sb3"
        assert record["commit"] == source_commit()
    two = train_seeds("ppo", "TravNav-v1", [2, 1], out=tmp_path / "two", workers=2, **common)
    _same(_seeds_of(one), _seeds_of(two))
    # and each job is the run that `trav-env train --seed N` makes, on one torch thread
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        alone = train("ppo", "TravNav-v1", seed=1, out=tmp_path / "alone", progress=False, **common)
    finally:
        torch.set_num_threads(threads)
    _same({1: _weights(alone)}, {1: _seeds_of(one)[1]})


@pytest.mark.xdist_group("ray")
def test_seeds_on_ray_give_the_local_weights(tmp_path, tiny):
    pytest.importorskip("ray")
    common = dict(config=tiny, eval_freq=0, eval_episodes=1, checkpoint_freq=0, library="sb3")
    local = train_seeds("ppo", "TravNav-v1", [3, 4], out=tmp_path / "local", **common)
    remote = train_seeds(
        "ppo", "TravNav-v1", [3, 4], out=tmp_path / "ray", backend="ray", num_cpus=2, **common
    )
    assert [r.run_dir.name for r in remote] == ["TravNav-v1_1", "TravNav-v1_2"]
    _same(_seeds_of(local), _seeds_of(remote))


def test_concurrent_claims_get_distinct_run_folders(tmp_path):
    claimed: list[Path] = []
    barrier = threading.Barrier(8)

    def claim():
        barrier.wait()
        for _ in range(4):
            claimed.append(_claim_run_directory(tmp_path / "out", "sac", "TravNav-v1")[0])

    workers = [threading.Thread(target=claim) for _ in range(8)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join()
    names = sorted(int(p.name.rsplit("_", 1)[1]) for p in claimed)
    assert names == list(range(1, 33))


def test_the_command_prints_each_seed_and_its_runs_score_as_one_agent(tmp_path, tiny, capsys):
    out = tmp_path / "runs"
    argv = ["train", "--algo", "ppo", "--library", "sb3", "--config", str(tiny), "--seeds", "1-2"]
    argv += ["--out", str(out)]
    assert main([*argv, "--eval-freq", "64", "--eval-episodes", "1", "--workers", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    first, second = out / "ppo" / "TravNav-v1_1", out / "ppo" / "TravNav-v1_2"
    assert lines[0].startswith(f"seed 1: {first} (") and lines[1].startswith(f"seed 2: {second}")
    assert lines[-1] == (
        f"score them as one agent: trav-env evaluate --agents ppo:{first} --seeds 2"
    )
    specs = agent_specs([f"ppo:{first}"], seeds=2)
    assert [Path(s.path) for s in specs] == [first, second]
    assert len({s.group for s in specs}) == 1  # one agent
    # beside a shipped policy (one run) and a classical agent, each scored once
    mixed = agent_specs([f"ppo:{first}", "ppo-travnav", "astar-pp"], seeds=2)
    assert [s.group for s in mixed].count("ppo-travnav") == 1
    assert [s.name for s in mixed][2:] == ["ppo-travnav", "astar-pp"]
    # a folder with other runs: the hint says what --seeds takes
    assert main([*argv, "--eval-freq", "0", "--seeds", "5"]) == 0
    assert "holds other runs too" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--seeds", "1-2", "--address", "127.0.0.1:1"], "--address is an option of --backend ray"),
        (["--seeds", "1-2", "--num-cpus", "2"], "--num-cpus is an option of --backend ray"),
        (["--workers", "2"], "--workers: options of --seeds"),
        (["--backend", "ray"], "--backend: options of --seeds"),
        (["--seeds", "1-2", "--seed", "3"], "give --seed or --seeds, not both"),
        (["--seeds", "1-2", "--workers", "0"], "--workers must be >= 1"),
        (["--seeds", "3-1"], "'3-1' runs backwards"),
        (["--seeds", "a"], "'a' is not a seed"),
        (["--resume", "x", "--seeds", "1-2"], r"drop \['--seeds'\]"),
    ],
)
def test_bad_seed_options_are_one_line_errors_with_nothing_made(
    tmp_path, tiny, capsys, extra, match
):
    out = tmp_path / "runs"
    argv = ["train", "--algo", "ppo", "--config", str(tiny), "--out", str(out), *extra]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("trav-env train: error: ") and len(err.strip().splitlines()) == 1
    import re

    assert re.search(match, err), err
    assert not out.exists()


def test_a_bad_config_claims_no_folder_for_any_seed(tmp_path):
    bad = tmp_path / "bad.yml"
    bad.write_text(TINY.replace("n_epochs: 1", "n_epochs: 0"))
    with pytest.raises(ValueError, match="n_epochs 0"):
        train_seeds("ppo", "TravNav-v1", [1, 2], config=bad, out=tmp_path / "runs", library="sb3")
    assert not (tmp_path / "runs").exists()
    with pytest.raises(ValueError, match="named twice"):
        train_seeds("ppo", "TravNav-v1", [1, 1], out=tmp_path / "runs")
    with pytest.raises(ValueError, match="address is an option of the ray backend"):
        train_seeds("ppo", "TravNav-v1", [1], address="h:1", out=tmp_path / "runs")
    pytest.importorskip("ray")
    with pytest.raises(ValueError, match=r"127\.0\.0\.1:1"):  # no cluster there: before any folder
        train_seeds(
            "ppo", "TravNav-v1", [1], backend="ray", address="127.0.0.1:1", out=tmp_path / "runs"
        )
    assert not (tmp_path / "runs").exists()


def test_a_run_records_the_commit_of_its_source(tmp_path):
    """The checkout's HEAD by git itself (``+dirty`` when a tracked file differs); None
    outside a git checkout."""
    source = Path(train_module.__file__).resolve().parent
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=source, capture_output=True, text=True)
    if head.returncode != 0:
        assert source_commit() is None
        return
    status = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=no"],
        cwd=source,
        capture_output=True,
        text=True,
        check=True,
    )
    expected = head.stdout.strip() + ("+dirty" if status.stdout.strip() else "")
    assert source_commit() == expected
