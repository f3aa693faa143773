"""What ``trav-env evaluate`` accepts: env kwargs, backend options and policy files, each
bad one a one-line error before any work; and strict JSON in every JSON file it writes."""

from __future__ import annotations

import json
import math
import pickle
import re
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3.common.running_mean_std import RunningMeanStd

import trav_env  # noqa: F401  (registers the environments)
from trav_env.training import cli
from trav_env.training.labels import expand_path
from trav_env.training.policies import load_policy
from trav_env.training.report import strict_json
from trav_env.training.scoring import Workspace, check_env_kwargs
from trav_env.training.shipped import POLICIES_DIR

FAST = ["--episodes", "1", "--no-progress"]


def strict_load(text: str):
    """JSON as RFC 8259 has it: ``NaN``, ``Infinity`` and ``-Infinity`` are refused."""

    def refuse(constant):
        raise ValueError(f"not JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


def evaluate(argv, capsys):
    code = cli.main(["evaluate", *argv])
    return code, capsys.readouterr()


# --- strict JSON ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv",
    [
        ["--agents", "random", "straight"],  # no success: no cost, path, time to goal
        ["--agents", "random", "--env-kwargs", "final_time=1e-9"],
        ["--agents", "scvx", "random", "--suite", "paper"],  # cost / scvx of no success
    ],
)
def test_every_json_the_evaluation_writes_is_strict(argv, tmp_path, capsys):
    out, scores = tmp_path / "out", tmp_path / "scores.json"
    code, _ = evaluate(
        [*argv, *FAST, "--out", str(out), "--json", str(scores), "--no-plots"], capsys
    )
    assert code == 0
    written = [scores, *out.glob("*.json")]
    assert {p.name for p in written} == {"scores.json", "results.json"}
    for path in written:
        document = strict_load(path.read_text())
        random = next(s for s in document["summary"] if s["agent"] == "random")
        assert random["rates"]["success"] == 0.0
        assert random["cost"] is None and random["time_to_goal_s"] is None
        assert random["vs_expert"] == {"episodes": 0}
        assert all(isinstance(row["spec"], str) for row in document["episodes"])


def test_strict_json_writes_null_for_what_json_lacks():
    document = {
        "nan": math.nan,
        "inf": [math.inf, -math.inf, 1.5],
        "numpy": {"f32": np.float32("nan"), "array": np.array([1.0, np.inf]), "i": np.int64(3)},
        "path": Path("a/b"),
        7: (True, None),
    }
    assert strict_load(strict_json(document)) == {
        "nan": None,
        "inf": [None, None, 1.5],
        "numpy": {"f32": None, "array": [1.0, None], "i": 3},
        "path": "a/b",
        "7": [True, None],
    }


# --- env kwargs ----------------------------------------------------------------------------


def test_list_valued_env_kwargs_are_scored(tmp_path, capsys):
    code, captured = evaluate(
        ["--agents", "straight", *FAST, "--env-kwargs", "bounds=[-10,10,-10,10]"], capsys
    )
    assert code == 0, captured.err
    workspace = Workspace()
    first = workspace.env("TravNav-v1", {"bounds": [-10, 10, -10, 10], "h": 0.25})
    again = workspace.env("TravNav-v1", {"h": 0.25, "bounds": [-10, 10, -10, 10]})
    other = workspace.env("TravNav-v1", {"bounds": [-9, 9, -9, 9], "h": 0.25})
    assert first is again and first is not other
    assert tuple(first.unwrapped.config["bounds"]) == (-10, 10, -10, 10)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--env-kwargs", "bounds=[0,1]"], "bounds"),
        (["--env-kwargs", "steering_bias=NaN"], "steering_bias=nan: not a finite number"),
        (["--env-kwargs", "steering_bias=-Infinity"], "steering_bias=-inf: not a finite"),
        (["--env-kwargs", "bounds=[-10,NaN,-10,10]"], "bounds=.*not a finite number"),
        (["--env-kwargs", "terrain_seeds=[]"], "terrain_seeds: the suite sets it.*--suite"),
        (["--env-kwargs", "terrain_seeds=train"], "terrain_seeds: the suite sets it"),
        (["--env-kwargs", "scenario=paper"], "scenario: the suite sets it"),
        (["--env-kwargs", "episode_pool=5", "terrain_bank=2"], "episode_pool, terrain_bank"),
        (["--suite", "paper", "--env-kwargs", "final_time=3"], "final_time: the suite sets it"),
        (["--env-kwargs", "bogus=1"], "bogus"),
        (["--address", "127.0.0.1:6379"], "--address is an option of --backend ray"),
        (["--num-cpus", "2"], "--num-cpus is an option of --backend ray"),
    ],
)
def test_bad_settings_are_one_error_before_any_work(argv, match, tmp_path, capsys):
    out = tmp_path / "out"
    code, captured = evaluate(["--agents", "straight", *FAST, "--out", str(out), *argv], capsys)
    assert code == 2
    assert captured.err.startswith("trav-env evaluate: error: ")
    assert len(captured.err.strip().splitlines()) == 1
    assert re.search(match, captured.err), captured.err
    assert not out.exists()
    assert "success" not in captured.out  # no table: nothing was scored


def test_env_kwargs_the_suite_leaves_alone_are_accepted():
    check_env_kwargs({"final_time": 9.0, "bounds": [-8, 8, -8, 8], "render_mode": None}, "test")
    check_env_kwargs({"terrain_seeds": "val", "octaves": 3}, "paper")  # paper draws no terrain
    with pytest.raises(ValueError, match="final_time"):
        check_env_kwargs({"final_time": 9.0}, "paper")


# --- policy files --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kind", "path", "saved"),
    [
        ("tqc", "sac-travnav/TravNav-v1.zip", "SAC"),
        ("td3", "sac-travnav/TravNav-v1.zip", "SAC"),
        ("sac", "ppo-travnav", "PPO"),
        ("ppo", "sac-travnav/TravNav-v1.zip", "SAC"),
    ],
)
def test_a_model_of_another_algorithm_names_both(kind, path, saved, capsys):
    code, captured = evaluate(["--agents", f"{kind}:{POLICIES_DIR / path}", *FAST], capsys)
    assert code == 2
    assert f"a {saved} model, not a {kind.upper()} one; name it {saved.lower()}:" in captured.err


def _cloned_copy(tmp_path: Path, **members: bytes) -> Path:
    """The shipped cloned policy with some archive members replaced."""
    source = POLICIES_DIR / "bc-travnav.zip"
    target = tmp_path / "bc-copy.zip"
    with zipfile.ZipFile(source) as old, zipfile.ZipFile(target, "w") as new:
        for name in old.namelist():
            new.writestr(name, members.get(name.removesuffix(".pkl"), old.read(name)))
    return target


@pytest.mark.parametrize(
    ("members", "match"),
    [
        ({"meta": pickle.dumps([1, 2])}, "metadata of a cloned policy is a mapping"),
        ({"meta": pickle.dumps({"env_kwargs": [1]})}, "env_kwargs must be a mapping"),
        ({"meta": pickle.dumps({"env_id": 3})}, "env_id must be a string"),
        ({"meta": b"not a pickle"}, "not a cloned policy"),
        (
            {"obs_rms": pickle.dumps(RunningMeanStd(shape=(3,)))},
            r"statistics are not .* observation shape \(90,\)",
        ),
        ({"obs_rms": pickle.dumps(7)}, r"statistics are not .* observation shape \(90,\)"),
    ],
)
def test_broken_cloned_policy_archives_are_named(members, match, tmp_path, capsys):
    archive = _cloned_copy(tmp_path, **members)
    with pytest.raises(ValueError, match=match) as error:
        load_policy("bc", archive)
    assert str(archive) in str(error.value)
    code, captured = evaluate(["--agents", f"bc:{archive}", *FAST], capsys)
    assert code == 2 and str(archive) in captured.err


def test_an_intact_copy_of_the_cloned_policy_loads(tmp_path):
    loaded = load_policy("bc", _cloned_copy(tmp_path))
    assert loaded.env_id == "TravNav-v1" and loaded.agent.obs_rms.mean.shape == (90,)


@pytest.mark.parametrize(
    ("record", "match"),
    [
        ("[]", "a run record is a JSON object, got list"),
        ('"x"', "a run record is a JSON object, got str"),
        ('{"env_id": "TravNav-v1", "env_kwargs": [1, 2]}', "env_kwargs must be a mapping"),
        ('{"env_id": 1}', "env_id must be a string"),
    ],
)
def test_a_run_folder_with_a_malformed_record_is_named(record, match, tmp_path, capsys):
    run = tmp_path / "TravNav-v1_1"
    shutil.copytree(POLICIES_DIR / "ppo-travnav", run)
    (run / "run.json").write_text(record)
    for target in (run, run / "TravNav-v1.zip"):
        code, captured = evaluate(["--agents", f"ppo:{target}", *FAST], capsys)
        assert code == 2
        assert match in captured.err and str(run / "run.json") in captured.err


def test_an_unknown_home_folder_is_a_clear_error(capsys):
    code, captured = evaluate(["--agents", "ppo:~no-such-user-h20/x.zip", *FAST], capsys)
    assert code == 2
    assert "'~no-such-user-h20/x.zip': no such home folder" in captured.err
    assert expand_path("~") == Path.home()
    with pytest.raises(ValueError, match="no such home folder"):
        load_policy("sac", "~no-such-user-h20/m.zip")
