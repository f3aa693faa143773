"""The Ray backend on this machine (2 CPUs): the same results as the local backend, and a
clear, bounded error for an address where no cluster answers."""

from __future__ import annotations

import json
import re
import time

import numpy as np
import pytest

from trav_env.training.backends import check_address
from trav_env.training.cli import main
from trav_env.training.datasets import DatasetRequest, generate_dataset
from trav_env.training.evaluation import TIMING_FIELDS
from trav_env.training.scoring import evaluate_suite, parse_agent

ray = pytest.importorskip("ray")
minari = pytest.importorskip("minari")

# one Ray session for the module (its workers stay warm); one xdist worker runs them all
pytestmark = pytest.mark.xdist_group("ray")


@pytest.fixture(scope="module", autouse=True)
def _ray_session():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def _untimed(result):
    timing = set(TIMING_FIELDS)
    return repr({k: v for k, v in result.row().items() if k not in timing})  # nan == nan


def test_evaluation_on_ray_is_the_local_evaluation():
    agents = [parse_agent(name) for name in ("straight", "random", "astar-pp")]
    local = evaluate_suite(agents, "TravNav-v1", "val", 4, progress=False)
    remote = evaluate_suite(agents, "TravNav-v1", "val", 4, backend="ray", progress=False)
    assert [_untimed(r) for r in local] == [_untimed(r) for r in remote]
    for a, b in zip(local, remote, strict=True):
        assert a.record.path.tobytes() == b.record.path.tobytes()


def test_a_dataset_on_ray_is_the_local_dataset(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    common = dict(agent="straight", episodes=4, shard_size=2, ref_episodes=1)
    generate_dataset(DatasetRequest("trav-env/local-v0", **common), progress=False)
    generate_dataset(
        DatasetRequest("trav-env/ray-v0", **common), backend="ray", workers=2, progress=False
    )
    local = list(minari.load_dataset("trav-env/local-v0").iterate_episodes())
    remote = list(minari.load_dataset("trav-env/ray-v0").iterate_episodes())
    assert len(local) == len(remote) == 4
    for a, b in zip(local, remote, strict=True):
        np.testing.assert_array_equal(a.observations, b.observations)
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.rewards, b.rewards)


def test_bench_scale_times_every_backend_on_the_same_episodes(capsys):
    """``bench scale`` on the module's Ray session: four runs, each with a rate, a ratio to
    the one local worker, and the same episodes."""
    assert main(["bench", "scale", "--agent", "straight", "--episodes", "3", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    runs = figures["runs"]
    assert list(runs) == ["local_1", "local_2", "ray_2_cpus", "ray_2_cpus_warm"]
    assert runs["ray_2_cpus"]["ray_started_here"] is False  # the module's session
    assert runs["local_1"]["ratio"] == 1.0
    for run in runs.values():
        assert run["identical"] and run["episodes_per_s"] > 0
        assert run["episodes_per_s"] == pytest.approx(3 / run["seconds"])
    assert figures["identical"]


def test_a_running_cluster_s_address_passes_the_check():
    """The protocol-level check against the GCS of the module's Ray session."""
    address = ray.get_runtime_context().gcs_address
    host, port = check_address(address)
    assert f"{host}:{port}" == address


def test_an_address_where_no_cluster_answers_is_a_clear_error_in_bounded_time(capsys):
    started = time.monotonic()
    with pytest.raises(ValueError, match=re.escape("no Ray cluster answers at '127.0.0.1:9'")):
        check_address("127.0.0.1:9", timeout=2.0)
    for bad in ("no-port", "host:abc", "ray://host:10001"):
        with pytest.raises(ValueError, match="address"):
            check_address(bad)
    ray.shutdown()  # the CLI then joins the address instead of the fixture's session
    try:
        argv = ["evaluate", "--agents", "straight", "--episodes", "1", "--backend", "ray"]
        assert main([*argv, "--address", "127.0.0.1:9"]) == 2
        assert "no Ray cluster answers at '127.0.0.1:9'" in capsys.readouterr().err
    finally:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    assert time.monotonic() - started < 60
