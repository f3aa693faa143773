"""SBX (JAX) learners beside SB3's: settings checked against SBX's classes, runs in the zoo
layout that resume to the same result, loaded and scored like SB3's, and bad input."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import trav_env  # noqa: F401  (registers the environments)
from trav_env.training import extras, hyperparams
from trav_env.training.cli import main
from trav_env.training.hyperparams import (
    XLA_ONE_THREAD,
    algorithm_class,
    jax_on_one_thread,
    load_hyperparams,
)
from trav_env.training.policies import load_policy
from trav_env.training.scoring import agent_specs, evaluate_suite
from trav_env.training.slim import ROLLOUT_STATE, slim_model
from trav_env.training.train import resume, train

pytest.importorskip("sbx")

SAC = """
TravNav-v1:
  n_timesteps: 320
  policy: 'MlpPolicy'
  n_envs: 2
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  env_kwargs: {patch_size: 3}
  buffer_size: 1000
  batch_size: 16
  learning_starts: 64
  train_freq: 2
  gradient_steps: 2
  policy_kwargs: "dict(net_arch=[16, 16], activation_fn=nn.ReLU)"
"""

PPO = """
TravNav-v1:
  n_timesteps: 256
  policy: 'MlpPolicy'
  n_envs: 2
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  env_kwargs: {patch_size: 3}
  n_steps: 32
  batch_size: 32
  n_epochs: 2
  learning_rate: lin_3e-4
  policy_kwargs: "dict(net_arch=[16, 16], activation_fn=nn.Tanh)"
"""


def _config(tmp_path: Path, text: str, **changes) -> Path:
    entry = yaml.safe_load(text)["TravNav-v1"]
    entry.update(changes)
    path = tmp_path / "config.yml"
    path.write_text(yaml.safe_dump({"TravNav-v1": entry}))
    return path


def _weights(algo: str, run: Path) -> np.ndarray:
    """Every parameter of the final model's networks, flattened, read with SBX's loader."""
    import jax

    model = algorithm_class(algo, "sbx").load(run / "TravNav-v1.zip", device="cpu")
    policy = model.policy
    states = [policy.actor_state.params]
    states.append(policy.qf_state.params if algo == "sac" else policy.vf_state.params)
    return np.concatenate([np.asarray(x).ravel() for x in jax.tree_util.tree_leaves(states)])


def _whole_and_resumed(tmp_path: Path, algo: str, config: Path, every: int) -> tuple[Path, Path]:
    """The same seed's run uninterrupted, and checkpointed every ``every`` steps, "killed"
    after its first checkpoint, then resumed."""
    common = dict(
        config=config, seed=5, eval_freq=every, eval_episodes=2, progress=False, library="sbx"
    )
    whole = train(algo, "TravNav-v1", out=tmp_path / "a", checkpoint_freq=0, **common)
    broken = train(algo, "TravNav-v1", out=tmp_path / "b", checkpoint_freq=every, **common)
    steps = sorted({p.name[11:21] for p in (broken / "checkpoints").glob("checkpoint_*")})
    assert len(steps) >= 2, steps
    for late in (broken / "checkpoints").glob("checkpoint_*"):
        if late.name[11:21] != steps[0]:
            late.unlink()
    (broken / "TravNav-v1.zip").unlink()
    return whole, resume(broken, progress=False)


def test_an_sbx_sac_run_has_the_zoo_layout_resumes_bitwise_and_is_scored(tmp_path):
    config = _config(tmp_path, SAC)
    whole, resumed = _whole_and_resumed(tmp_path, "sac", config, every=128)
    for name in ("TravNav-v1.zip", "best_model.zip", "evaluations.npz", "run.json"):
        assert (whole / name).is_file(), name
    for name in ("config.yml", "args.yml", "vecnormalize.pkl", "best_vecnormalize.pkl"):
        assert (whole / "TravNav-v1" / name).is_file(), name
    record = json.loads((whole / "run.json").read_text())
    assert record["library"] == "sbx" and record["library_version"]
    assert yaml.safe_load((whole / "TravNav-v1" / "args.yml").read_text())["library"] == "sbx"
    assert not list(whole.rglob(".*"))  # no temporary file of the atomic writes left
    # JAX on the CPU is deterministic here: the resumed run ends with the same weights
    np.testing.assert_array_equal(_weights("sac", whole), _weights("sac", resumed))
    with np.load(whole / "evaluations.npz") as a, np.load(resumed / "evaluations.npz") as b:
        assert list(a["timesteps"]) == [128, 256]
        np.testing.assert_array_equal(a["results"], b["results"])

    # loaded by the run record's library, and by the zip's policy class without a record
    loaded = load_policy("sac", whole / "TravNav-v1.zip")
    assert type(loaded.agent.model).__module__.startswith("sbx.")
    bare = tmp_path / "bare" / "model.zip"
    bare.parent.mkdir()
    shutil.copy(whole / "TravNav-v1.zip", bare)
    alone = load_policy("sac", bare)
    assert type(alone.agent.model).__module__.startswith("sbx.") and alone.agent.obs_rms is None
    observation = np.zeros(loaded.agent.model.observation_space.shape, np.float32)
    np.testing.assert_array_equal(
        loaded.agent.model.predict(observation, deterministic=True)[0],
        alone.agent.model.predict(observation, deterministic=True)[0],
    )
    with pytest.raises(ValueError, match="a SAC model, not a PPO one"):
        load_policy("ppo", bare)
    # scored like an SB3 run: the final model with its normalisation
    (spec,) = agent_specs([f"sac:{whole / 'TravNav-v1.zip'}"])
    results = evaluate_suite([spec], "TravNav-v1", "val", 2, progress=False)
    assert [r.task.index for r in results] == [0, 1]
    assert all(r.record.steps > 0 for r in results)


@pytest.mark.parametrize(("algo", "text"), [("sac", SAC), ("ppo", PPO)])
def test_an_sbx_zip_slims_to_initial_optimizer_states_predicting_bitwise(tmp_path, algo, text):
    import jax

    run = train(
        algo,
        "TravNav-v1",
        config=_config(tmp_path, text),
        out=tmp_path / "runs",
        eval_freq=0,
        checkpoint_freq=0,
        progress=False,
        library="sbx",
    )
    model_zip, slim = run / "TravNav-v1.zip", tmp_path / "slim.zip"
    before, after = slim_model(model_zip, slim)
    assert after < before == model_zip.stat().st_size
    original = algorithm_class(algo, "sbx").load(model_zip, device="cpu")
    slimmed = algorithm_class(algo, "sbx").load(slim, device="cpu")
    shape = original.observation_space.shape
    observations = np.random.default_rng(0).normal(size=(64, *shape)).astype(np.float32)
    np.testing.assert_array_equal(
        original.predict(observations, deterministic=True)[0],
        slimmed.predict(observations, deterministic=True)[0],
    )
    # every optimizer state is its optimizer's initial one (as a new model's), params kept
    states = [
        (name, value)
        for owner in (slimmed, slimmed.policy)
        for name, value in vars(owner).items()
        if type(value).__name__ == "TrainState"
    ]
    assert states
    for name, state in states:
        fresh = jax.tree_util.tree_leaves(state.tx.init(state.params))
        assert all(
            np.array_equal(a, b)
            for a, b in zip(jax.tree_util.tree_leaves(state.opt_state), fresh, strict=True)
        ), name
    assert all(getattr(slimmed, key, None) is None for key in ROLLOUT_STATE)
    # slimming again leaves the bytes as they are
    again = tmp_path / "again.zip"
    slim_model(slim, again)
    assert again.read_bytes() == slim.read_bytes()


def test_an_sbx_ppo_run_resumes_bitwise_and_its_activation_is_flaxs(tmp_path):
    import flax.linen

    config = _config(tmp_path, PPO)
    params = load_hyperparams("ppo", "TravNav-v1", config, "sbx")
    assert params.algo_kwargs["policy_kwargs"]["activation_fn"] is flax.linen.tanh
    assert load_hyperparams("ppo", "TravNav-v1", config).library == "sb3"
    whole, resumed = _whole_and_resumed(tmp_path, "ppo", config, every=64)
    np.testing.assert_array_equal(_weights("ppo", whole), _weights("ppo", resumed))
    loaded = load_policy("ppo", whole)
    assert loaded.path.name == "best_model.zip"
    assert type(loaded.agent.model).__module__.startswith("sbx.")


@pytest.mark.parametrize(
    ("algo", "changes", "library", "match"),
    [
        # an SB3 argument SBX's SAC does not take, named with its value
        ("sac", {"optimize_memory_usage": True}, "sbx", r"optimize_memory_usage=True.*SAC \(SBX\)"),
        # an SB3 policy key SBX's does not take
        (
            "ppo",
            {"policy_kwargs": "dict(net_arch=[8], full_std=True)"},
            "sbx",
            r"policy_kwargs has unknown key\(s\) full_std=True; MlpPolicy of PPO \(SBX\)",
        ),
        # an SBX policy key SB3's does not take
        (
            "sac",
            {"policy_kwargs": "dict(net_arch=[8], layer_norm=True)"},
            "sb3",
            r"layer_norm=True; MlpPolicy of SAC \(SB3\)",
        ),
        # an SBX argument SB3's does not take
        ("sac", {"qf_learning_rate": 1e-3}, "sb3", r"qf_learning_rate=0.001"),
        ("sac", {"qf_learning_rate": -1.0}, "sbx", r"qf_learning_rate -1.0 must lie in \(0"),
        (
            "sac",
            {"policy_kwargs": "dict(activation_fn=nn.Hardtanh)"},
            "sbx",
            r"activation_fn nn.Hardtanh must be one of the activations SBX takes: nn.ReLU",
        ),
        (
            "sac",
            {"policy_kwargs": "dict(dropout_rate=2.0)"},
            "sbx",
            r"dropout_rate 2.0 must lie in \[0.0, 1.0\]",
        ),
        (
            "sac",
            {"policy": "SimbaPolicy"},
            "sb3",
            r"policy 'SimbaPolicy' is not one of SAC \(SB3\)",
        ),
        ("crossq", {}, "sb3", r"sb3 has no algorithm 'crossq'.*use --library sbx"),
        ("sac", {}, "jax", r"unknown library 'jax'"),
    ],
)
def test_settings_are_checked_against_the_chosen_librarys_classes(
    tmp_path, algo, changes, library, match
):
    config = _config(tmp_path, SAC if algo != "ppo" else PPO, **changes)
    with pytest.raises(ValueError, match=match) as err:
        load_hyperparams(algo, "TravNav-v1", config, library)
    if "library" not in match and "crossq" not in match:
        assert str(config) in str(err.value)  # the file is named


def test_crossq_loads_its_settings_and_sbxs_simba_policy_is_known(tmp_path):
    config = _config(tmp_path, SAC, policy_kwargs="dict(net_arch=[16], batch_norm_momentum=0.9)")
    params = load_hyperparams("crossq", "TravNav-v1", config, "sbx")
    assert params.algo_kwargs["policy_kwargs"]["batch_norm_momentum"] == 0.9
    assert (
        load_hyperparams(
            "sac", "TravNav-v1", _config(tmp_path, SAC, policy="SimbaPolicy"), "sbx"
        ).policy
        == "SimbaPolicy"
    )


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--algo", "crossq", "--library", "sb3"], "sb3 has no algorithm 'crossq'"),
        (["--algo", "crossq"], None),  # the default library of crossq is SBX: runs
        (["--algo", "sac", "--library", "sbx", "--init-from", "bc:x.zip"], "needs library 'sb3'"),
        (["--resume", "somewhere", "--library", "sbx"], r"drop \['--library'\]"),
    ],
)
def test_bad_library_choices_are_one_line_errors(tmp_path, capsys, argv, match):
    out = tmp_path / "runs"
    if match is None:
        argv = [
            *argv,
            "--config",
            str(_config(tmp_path, SAC, n_timesteps=8, learning_starts=100)),
            "--eval-freq",
            "0",
            "--no-progress",
            "--out",
            str(out),
        ]
        assert main(["train", *argv]) == 0
        record = json.loads((out / "crossq" / "TravNav-v1_1" / "run.json").read_text())
        assert record["library"] == "sbx"
        return
    assert main(["train", *argv, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("trav-env train: error: ") and len(err.strip().splitlines()) == 1
    assert match.replace("\\", "") in err or pytest.fail(err)
    assert not out.exists()


def test_without_the_jax_extra_sbx_is_one_line_naming_its_install(tmp_path, capsys, monkeypatch):
    real = extras.importlib.util.find_spec
    monkeypatch.setattr(
        extras.importlib.util,
        "find_spec",
        lambda name, *args: None if name == "sbx" else real(name, *args),
    )
    monkeypatch.setattr(hyperparams, "ALGORITHMS", {})
    out = tmp_path / "runs"
    assert main(["train", "--algo", "sac", "--library", "sbx", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert 'pip install "trav-env[jax]"' in err and "'sbx'" in err
    assert not out.exists()


def test_xla_runs_on_one_thread_unless_the_user_set_its_flags(monkeypatch):
    monkeypatch.delitem(sys.modules, "jax", raising=False)  # as before JAX's first import
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    jax_on_one_thread()
    import os

    assert os.environ["XLA_FLAGS"] == XLA_ONE_THREAD
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")
    jax_on_one_thread()
    assert os.environ["XLA_FLAGS"] == "--xla_dump_to=/tmp/x"


def test_flags_are_left_alone_once_jax_is_imported(monkeypatch):
    import jax  # noqa: F401  (XLA has read its flags)

    monkeypatch.delenv("XLA_FLAGS", raising=False)
    jax_on_one_thread()
    import os

    assert "XLA_FLAGS" not in os.environ
