"""Expert datasets (``trav-env dataset``): Minari's format, determinism across workers and
backends, survival of a SIGKILL, and the errors."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import trav_env  # noqa: F401
from trav_env.training.cli import main
from trav_env.training.datasets import (
    DatasetRequest,
    datasets_root,
    generate_dataset,
    load_demonstrations,
    load_npz_dataset,
)
from trav_env.training.imitation import clone

minari = pytest.importorskip("minari")


@pytest.fixture(autouse=True)
def _root(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))


def request(dataset_id="trav-env/test-v0", **kwargs):
    defaults = dict(agent="straight", episodes=6, shard_size=2, ref_episodes=2)
    return DatasetRequest(dataset_id=dataset_id, **{**defaults, **kwargs})


def episodes_of(dataset_id):
    return list(minari.load_dataset(dataset_id).iterate_episodes())


def assert_same_episodes(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.observations, y.observations)
        np.testing.assert_array_equal(x.actions, y.actions)
        np.testing.assert_array_equal(x.rewards, y.rewards)
        np.testing.assert_array_equal(x.terminations, y.terminations)
        np.testing.assert_array_equal(x.truncations, y.truncations)
        np.testing.assert_array_equal(x.infos["distance_to_goal"], y.infos["distance_to_goal"])


def leftovers(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if ".trav-env-" in str(p)]


def test_a_dataset_is_minari_s_with_every_field_and_its_metadata():
    generate_dataset(request(), progress=False)
    dataset = minari.load_dataset("trav-env/test-v0")
    assert dataset.total_episodes == 6
    meta = dataset.storage.metadata
    assert meta["algorithm_name"] == "straight"
    assert "straight" in meta["description"] and meta["requirements"][0].startswith("trav-env==")
    assert meta["ref_min_score"] < meta["ref_max_score"]  # random below the SCvx expert
    env = gym.make("trav_env:TravNav-v1", terrain_seeds="train")
    for k, episode in enumerate(dataset.iterate_episodes()):
        steps = len(episode.actions)
        assert episode.observations.shape == (steps + 1, *env.observation_space.shape)
        assert len(episode.rewards) == len(episode.terminations) == len(episode.truncations)
        assert episode.infos["distance_to_goal"].shape == (steps + 1,)  # reset + every step
        assert set(episode.infos["rewards"]) >= {"control_cost", "progress_reward"}
        # the first observation is the suite episode's reset, as a fresh env gives it
        first, _ = env.reset(seed=k)
        np.testing.assert_array_equal(episode.observations[0], first)
        assert episode.terminations[-1] or episode.truncations[-1]
    recovered = dataset.recover_environment()
    assert recovered.spec.entry_point == "trav_env.envs.travnav:TravNavEnv"
    assert recovered.observation_space == env.observation_space
    assert not leftovers(datasets_root())


def test_one_worker_and_two_give_the_same_dataset():
    generate_dataset(request("trav-env/one-v0", agent="random"), progress=False)
    generate_dataset(request("trav-env/two-v0", agent="random"), workers=2, progress=False)
    assert_same_episodes(episodes_of("trav-env/one-v0"), episodes_of("trav-env/two-v0"))


def test_npz_has_the_same_fields_without_minari():
    generate_dataset(request("trav-env/same-v0"), progress=False)
    path = generate_dataset(request("trav-env/same-v0", data_format="npz"), progress=False)
    episodes, meta = load_npz_dataset(path)
    assert meta["total_episodes"] == 6 and meta["algorithm_name"] == "straight"
    for ours, theirs in zip(episodes, episodes_of("trav-env/same-v0"), strict=True):
        np.testing.assert_array_equal(ours["observations"], theirs.observations)
        np.testing.assert_array_equal(ours["actions"], theirs.actions)
        np.testing.assert_array_equal(ours["rewards"], theirs.rewards)
        np.testing.assert_array_equal(
            ours["infos"]["rewards"]["control_cost"], theirs.infos["rewards"]["control_cost"]
        )


def test_behaviour_cloning_reads_a_dataset():
    generate_dataset(request("trav-env/bc-v0", agent="astar-pp", episodes=4), progress=False)
    env = gym.make("trav_env:TravNav-v1")
    demonstrations = load_demonstrations("trav-env/bc-v0", env)
    steps = sum(len(e.actions) for e in episodes_of("trav-env/bc-v0"))
    assert len(demonstrations) == steps and demonstrations.episode_starts.sum() == 4
    result = clone(demonstrations, env, epochs=15)
    assert result.losses[-1] < result.losses[0]
    with pytest.raises(ValueError, match="observation space"):
        load_demonstrations("trav-env/bc-v0", gym.make("trav_env:TravNav-v1", patch_size=5))


def _command(dataset_id, episodes):
    return [
        sys.executable,
        "-m",
        "trav_env.training.cli",
        "dataset",
        "--agent",
        "astar-pp",
        "--episodes",
        str(episodes),
        "--shard-size",
        "1",
        "--ref-episodes",
        "1",
        "--id",
        dataset_id,
        "--no-progress",
    ]


def test_a_run_killed_with_sigkill_resumes_to_exactly_the_uninterrupted_dataset():
    root = datasets_root()
    work = root / ".trav-env-partial" / "trav-env" / "killed-v0"
    process = subprocess.Popen(
        _command("trav-env/killed-v0", 30), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    try:
        deadline = time.monotonic() + 240
        while len(list(work.glob("shard-*.npz"))) < 2:
            assert process.poll() is None, process.stderr.read().decode()
            assert time.monotonic() < deadline, "no shard written in time"
            time.sleep(0.05)
    finally:
        os.kill(process.pid, signal.SIGKILL)
        process.wait()
    written = len(list(work.glob("shard-*.npz")))
    assert 2 <= written < 30
    # killed: the id is not listed (nothing half-made is visible to Minari)
    assert "trav-env/killed-v0" not in minari.list_local_datasets()
    # a killed merge leaves a staging folder: the next run removes it
    stale = root / ".trav-env-staging" / "trav-env" / "killed-v0-999999"
    (stale / "data").mkdir(parents=True)
    subprocess.run(_command("trav-env/killed-v0", 30), check=True, capture_output=True)
    resumed = episodes_of("trav-env/killed-v0")
    assert len(resumed) == 30
    whole = DatasetRequest(
        "trav-env/whole-v0", agent="astar-pp", episodes=30, shard_size=1, ref_episodes=1
    )
    generate_dataset(whole, progress=False)
    assert_same_episodes(resumed, episodes_of("trav-env/whole-v0"))
    assert not leftovers(root)


def test_errors_are_clear_and_lose_nothing(capsys):
    generate_dataset(request("trav-env/kept-v0"), progress=False)
    before = episodes_of("trav-env/kept-v0")
    # the same id with other settings
    with pytest.raises(ValueError, match=r"exists with other settings.*episodes: 6 -> 7"):
        generate_dataset(request("trav-env/kept-v0", episodes=7), progress=False)
    assert_same_episodes(before, episodes_of("trav-env/kept-v0"))
    # the same settings again: nothing to do
    generate_dataset(request("trav-env/kept-v0"), progress=False)
    # bad worker counts, ids, agents
    with pytest.raises(ValueError, match="workers"):
        generate_dataset(request("trav-env/w-v0"), workers=0)
    for bad in ("no-version", "a/b/c/d-v0", "../x-v0", ""):
        with pytest.raises(ValueError, match="dataset id"):
            request(bad)
    with pytest.raises(ValueError, match="unknown agent"):
        request(agent="nonsense")
    with pytest.raises(ValueError, match="no model"):
        generate_dataset(request("trav-env/m-v0", agent="ppo:/nonexistent/model.zip"))
    # on the command line: exit 2, one line
    assert main(["dataset", "--episodes", "0", "--id", "trav-env/x-v0"]) == 2
    assert "--episodes must be >= 1" in capsys.readouterr().err
    assert (
        main(["dataset", "--episodes", "3", "--id", "trav-env/kept-v0", "--agent", "straight"]) == 2
    )
    assert "other settings" in capsys.readouterr().err


def test_a_damaged_shard_is_named_and_kept():
    root = datasets_root()
    work = root / ".trav-env-partial" / "trav-env" / "damaged-v0"
    generate_dataset(request("trav-env/first-v0"), progress=False)  # a complete one
    work.mkdir(parents=True)
    # an interrupted run's manifest and a shard damaged on disk
    from trav_env.training.datasets import _check_manifest

    _check_manifest(work, request("trav-env/damaged-v0"))
    shard = work / "shard-000001.npz"
    shard.write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(ValueError, match=r"shard-000001\.npz.*damaged"):
        generate_dataset(request("trav-env/damaged-v0"), progress=False)
    assert shard.read_bytes() == b"PK\x03\x04 not a zip"  # kept for the user to look at
    # an interrupted run with other settings
    with pytest.raises(ValueError, match=r"interrupted run .* other settings"):
        generate_dataset(request("trav-env/damaged-v0", episodes=8), progress=False)
    shard.unlink()
    generate_dataset(request("trav-env/damaged-v0"), progress=False)
    assert_same_episodes(episodes_of("trav-env/damaged-v0"), episodes_of("trav-env/first-v0"))


def everything_under(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*")) if root.exists() else []


@pytest.mark.parametrize("bad", ["t/x-v0", "a.b/x-v0", "ab/x.y-v0", "ab//x-v0", "é1/x-v0"])
def test_an_id_minari_would_refuse_is_refused_before_any_work(bad, capsys):
    """Minari wants a namespace of 2+ characters without '.': refused at once (one line
    naming the id, exit 2), with nothing recorded and no folder left; the same run with a
    good id then finishes."""
    root = datasets_root()
    argv = ["dataset", "--agent", "straight", "--episodes", "2", "--shard-size", "1"]
    argv += ["--ref-episodes", "1", "--no-progress"]
    assert main([*argv, "--id", bad]) == 2
    err = capsys.readouterr().err
    assert err.startswith("trav-env dataset: error: dataset id must be") and repr(bad) in err
    assert err.count("\n") == 1
    assert everything_under(root) == []
    for fmt in ("npz", "hdf5"):  # the plain format keeps the same rule
        with pytest.raises(ValueError, match="dataset id must be"):
            request(bad, data_format=fmt)
    good = "ab/x-v0"
    assert main([*argv, "--id", good]) == 0
    assert len(episodes_of(good)) == 2 and not leftovers(root)


def test_every_id_the_package_accepts_is_one_minari_accepts():
    """Ids drawn at random from the characters that matter: the package's rule is at least
    as strict as Minari's own parser."""
    from minari.dataset.minari_dataset import parse_dataset_id

    rng = np.random.default_rng(0)
    alphabet = [*"ab1_-./", "-v0", "-v12", "é"]
    accepted = 0
    for _ in range(5000):
        dataset_id = "".join(rng.choice(alphabet, size=rng.integers(1, 10)))
        try:
            request(dataset_id)
        except ValueError:
            continue
        accepted += 1
        namespace, name, version = parse_dataset_id(dataset_id)  # raises if Minari refuses
        ours, _, rest = dataset_id.rpartition("/")
        our_name, _, digits = rest.rpartition("-v")
        assert (namespace or "", name, version) == (ours, our_name, int(digits))
    assert accepted > 100


def test_minari_s_own_parser_is_asked_before_any_work(monkeypatch):
    """An id the package's rule accepts but the installed Minari refuses (a later Minari
    may be stricter) is refused before any episode is recorded, leaving nothing."""
    import minari.dataset.minari_dataset as minari_ids

    def stricter(dataset_id):
        raise ValueError(f"Malformed dataset ID: {dataset_id}.")

    monkeypatch.setattr(minari_ids, "parse_dataset_id", stricter)
    with pytest.raises(ValueError, match=r"'ab/strict-v0' is refused by Minari: Malformed"):
        generate_dataset(request("ab/strict-v0"), progress=False)
    assert everything_under(datasets_root()) == []


def test_a_refused_run_leaves_no_work_folder():
    """Refusals after the id's lock is taken (a dataset of the id with other settings, an
    agent whose model is missing) leave no folder behind."""
    root = datasets_root()
    generate_dataset(request("trav-env/kept-v0"), progress=False)
    before = everything_under(root)
    with pytest.raises(ValueError, match="exists with other settings"):
        generate_dataset(request("trav-env/kept-v0", episodes=7), progress=False)
    with pytest.raises(ValueError, match="no model"):
        generate_dataset(request("trav-env/m-v0", agent="ppo:/nonexistent/model.zip"))
    with pytest.raises(ValueError, match="unknown backend"):
        generate_dataset(request("trav-env/b-v0"), backend="nope")
    assert everything_under(root) == before and not leftovers(root)
