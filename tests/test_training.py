"""Training: the zoo-format settings, a run's layout, resume to the same result, imitation,
and bad input."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml

import trav_env  # noqa: F401  (registers the environments)
from trav_env.baselines.registry import make_agent
from trav_env.training.hyperparams import HYPERPARAMS_DIR, load_hyperparams, parse_value
from trav_env.training.imitation import (
    clone,
    collect_demonstrations,
    dagger,
    load_cloned_policy,
    save_cloned_policy,
)
from trav_env.training.policies import load_policy
from trav_env.training.train import resume, train

TINY = """
TravNav-v1:
  n_timesteps: 1024
  policy: 'MlpPolicy'
  n_envs: 4
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  env_kwargs: {patch_size: 3}
  monitor_kwargs: "dict(info_keywords=('is_success',))"
  n_steps: 64
  batch_size: 64
  n_epochs: 1
  learning_rate: lin_3e-4
  policy_kwargs: "dict(net_arch=[16, 16], activation_fn=nn.Tanh)"
"""


@pytest.fixture
def tiny_config(tmp_path) -> Path:
    path = tmp_path / "tiny.yml"
    path.write_text(TINY)
    return path


def test_the_package_files_are_read_as_the_zoo_reads_them():
    for algo in ("ppo", "sac", "tqc"):
        params = load_hyperparams(algo, "TravNav-v1")
        raw = yaml.safe_load((HYPERPARAMS_DIR / f"{algo}.yml").read_text())["TravNav-v1"]
        assert params.n_timesteps == int(float(raw["n_timesteps"]))
        assert params.policy == raw["policy"] and params.n_envs == raw.get("n_envs", 1)
        assert params.monitor_kwargs["info_keywords"] == (
            "is_success",
        )  # a tuple, as the zoo needs
    assert load_hyperparams("ppo", "TravTrack-v1").env_kwargs["steering_bias"] == 0.2


def test_values_as_the_zoo_evaluates_them():
    kwargs = parse_value("policy_kwargs", "dict(net_arch=[64, 64], activation_fn=nn.ReLU)")
    assert kwargs == {"net_arch": [64, 64], "activation_fn": torch.nn.ReLU}
    assert parse_value("normalize", "{'norm_obs': True, 'norm_reward': False}")["norm_obs"]
    schedule = parse_value("learning_rate", "lin_3e-4")
    assert schedule(1.0) == pytest.approx(3e-4) and schedule(0.5) == pytest.approx(1.5e-4)
    for bad in ("__import__('os').system('true')", "dict(1, 2)", "nn.NotAModule", "open('x')"):
        with pytest.raises(ValueError):
            parse_value("policy_kwargs", bad)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("TravNav-v1:\n  n_timesteps: 10\n  policy: MlpPolicy\n  bogus_key: 1\n", "bogus_key"),
        ("TravNav-v1:\n  n_timesteps: -5\n  policy: MlpPolicy\n", "n_timesteps"),
        ("TravNav-v1:\n  n_timesteps: 10\n  policy: 3\n", "policy"),
        ("TravNav-v1:\n  n_timesteps: 10\n  policy: MlpPolicy\n  n_envs: 0\n", "n_envs"),
        ("TravNav-v1:\n  n_timesteps: 10\n  policy: MlpPolicy\n  env_kwargs: [1]\n", "env_kwargs"),
        ("OtherEnv-v0:\n  n_timesteps: 10\n", "no settings"),
        ("[unbalanced", "not a YAML"),
        ("- a list", "mapping"),
    ],
)
def test_bad_settings_name_the_file_and_key(tmp_path, text, match):
    path = tmp_path / "bad.yml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        load_hyperparams("ppo", "TravNav-v1", path)


def test_unknown_algorithm_and_missing_file(tmp_path):
    with pytest.raises(ValueError, match="unknown algorithm"):
        load_hyperparams("dqn", "TravNav-v1")
    with pytest.raises(FileNotFoundError):
        load_hyperparams("ppo", "TravNav-v1", tmp_path / "none.yml")


def _params(run: Path) -> torch.Tensor:
    from stable_baselines3 import PPO

    model = PPO.load(run / "TravNav-v1.zip", device="cpu")
    return torch.cat([t.flatten() for t in model.policy.state_dict().values()])


def test_a_run_writes_the_zoo_layout_and_resumes_to_the_same_result(tmp_path, tiny_config):
    common = dict(
        config=tiny_config, seed=3, eval_freq=256, eval_episodes=2, progress=False, library="sb3"
    )
    whole = train("ppo", "TravNav-v1", out=tmp_path / "a", checkpoint_freq=0, **common)
    assert whole == tmp_path / "a" / "ppo" / "TravNav-v1_1"
    for name in ("TravNav-v1.zip", "best_model.zip", "evaluations.npz", "run.json"):
        assert (whole / name).is_file(), name
    for name in ("config.yml", "args.yml", "vecnormalize.pkl", "best_vecnormalize.pkl"):
        assert (whole / "TravNav-v1" / name).is_file(), name

    # best_model.zip is scored with the statistics saved with it, not the final ones
    def statistics(name):  # SB3 pickles VecNormalize without its env
        with open(whole / "TravNav-v1" / name, "rb") as handle:
            return pickle.load(handle).obs_rms.mean

    best, final = load_policy("ppo", whole), load_policy("ppo", whole / "TravNav-v1.zip")
    assert best.path.name == "best_model.zip"
    np.testing.assert_array_equal(best.agent.obs_rms.mean, statistics("best_vecnormalize.pkl"))
    np.testing.assert_array_equal(final.agent.obs_rms.mean, statistics("vecnormalize.pkl"))
    assert any((whole / "tb").rglob("events.out.tfevents.*"))
    assert not list(whole.rglob(".*"))  # no temporary file of the atomic writes left
    with np.load(whole / "evaluations.npz") as data:
        assert list(data["timesteps"]) == [256, 512, 768, 1024]
        assert data["successes"].shape == (4, 2)
    # the same run, checkpointed every 256 steps and "killed" after 512: resumed, the same
    broken = train("ppo", "TravNav-v1", out=tmp_path / "b", checkpoint_freq=256, **common)
    checkpoints = sorted((broken / "checkpoints").glob("*_state.pkl"))
    assert len(checkpoints) == 3
    for late in sorted((broken / "checkpoints").glob("checkpoint_00000007*")):
        late.unlink()
    (broken / "TravNav-v1.zip").unlink()
    resumed = resume(broken, progress=False)
    assert torch.equal(_params(whole), _params(resumed))
    with np.load(whole / "evaluations.npz") as a, np.load(resumed / "evaluations.npz") as b:
        np.testing.assert_array_equal(a["results"], b["results"])
    second = train("ppo", "TravNav-v1", out=tmp_path / "a", checkpoint_freq=0, **common)
    assert second.name == "TravNav-v1_2"  # the zoo's next run number


def test_bad_runs_and_checkpoints(tmp_path, tiny_config):
    with pytest.raises(ValueError, match="not a trav-env run"):
        resume(tmp_path)
    run = tmp_path / "run"
    run.mkdir()
    record = {
        "algo": "ppo",
        "env_id": "TravNav-v1",
        "hyperparams": str(tiny_config),
        "n_timesteps": 1024,
        "eval_freq": 0,
        "eval_episodes": 1,
        "checkpoint_freq": 0,
    }
    (run / "run.json").write_text(json.dumps(record))
    with pytest.raises(ValueError, match="no checkpoint"):
        resume(run)
    (run / "checkpoints").mkdir()
    (run / "checkpoints" / "checkpoint_0000000001_state.pkl").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="corrupt checkpoint"):
        resume(run)
    with pytest.raises(ValueError, match="tau1"):
        bad = tmp_path / "bad.yml"
        bad.write_text(TINY.replace("{patch_size: 3}", "{tau1: 3.0}"))
        train("ppo", "TravNav-v1", config=bad, out=tmp_path / "c", progress=False, library="sb3")
    assert not (tmp_path / "c").exists()  # nothing written for a bad config
    with pytest.raises(ValueError, match="init_from"):
        train(
            "ppo",
            "TravNav-v1",
            config=tiny_config,
            out=tmp_path / "d",
            init_from="ppo:x",
            progress=False,
        )


def test_behaviour_cloning_lowers_its_loss_and_starts_ppo(tmp_path, tiny_config):
    env = gym.make("trav_env:TravNav-v1", patch_size=3, scenario="paper")
    demos = collect_demonstrations(make_agent("straight"), env, seeds=[0, 1])
    assert len(demos) > 10 and demos.episode_starts[0]
    result = clone(demos, env, epochs=40, batch_size=32, learning_rate=3e-3, net_arch=(16, 16))
    assert result.losses[-1] < 0.7 * result.losses[0]
    path = tmp_path / "bc.zip"
    save_cloned_policy(result, path, {"env_id": "TravNav-v1", "env_kwargs": {"patch_size": 3}})
    policy, obs_rms = load_cloned_policy(path)
    observation = demos.observations[:5]

    def normalized(rms):
        return ((observation - rms.mean) / np.sqrt(rms.var + 1e-8)).astype(np.float32)

    a = policy.predict(normalized(obs_rms), deterministic=True)[0]
    b = result.policy.predict(normalized(result.obs_rms), deterministic=True)[0]
    np.testing.assert_array_equal(a, b)
    run = train(
        "ppo",
        "TravNav-v1",
        config=tiny_config,
        out=tmp_path / "runs",
        init_from=f"bc:{path}",
        timesteps=256,
        eval_freq=0,
        checkpoint_freq=0,
        progress=False,
    )
    assert (run / "TravNav-v1.zip").is_file()
    (tmp_path / "broken.zip").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a cloned policy"):
        load_cloned_policy(tmp_path / "broken.zip")


def test_dagger_aggregates_expert_labels_on_the_policys_states():
    env = gym.make("trav_env:TravNav-v1", patch_size=3, scenario="paper")
    expert = make_agent("straight")
    demos = collect_demonstrations(expert, env, seeds=[0])
    result, data = dagger(
        expert, env, demos, rounds=2, episodes_per_round=1, epochs=2, net_arch=(8, 8)
    )
    assert len(data) > len(demos)
    added = data.observations[len(demos) :]
    assert not np.array_equal(added[: len(demos)], demos.observations[: len(added)])
    assert np.all(np.abs(data.actions) <= 1.0)  # labels are actions of the action space
    assert result.losses and np.all(np.isfinite(result.losses))


def _tiny_bc(tmp_path: Path, net_arch=(8,), name="bc.zip") -> Path:
    env = gym.make("trav_env:TravNav-v1", patch_size=3, scenario="paper")
    demos = collect_demonstrations(make_agent("straight"), env, seeds=[0])
    result = clone(demos, env, epochs=1, batch_size=32, net_arch=net_arch)
    path = tmp_path / name
    save_cloned_policy(result, path, {"env_id": "TravNav-v1", "env_kwargs": {"patch_size": 3}})
    return path


def test_a_bad_init_from_leaves_no_run_folder(tmp_path, tiny_config):
    (tmp_path / "broken.zip").write_bytes(b"not a zip")
    misfit = _tiny_bc(tmp_path, net_arch=(4,))  # tiny_config's policy is [16, 16]
    out = tmp_path / "runs"
    cases = [
        ("ppo:x", ValueError, "init_from"),
        ("bc:", ValueError, "init_from"),
        (f"bc:{tmp_path / 'missing.zip'}", FileNotFoundError, "missing.zip"),
        (f"bc:{tmp_path / 'broken.zip'}", ValueError, "not a cloned policy"),
        (f"bc:{misfit}", ValueError, "does not fit"),
    ]
    for init_from, error, match in cases:
        with pytest.raises(error, match=match):
            train(
                "ppo",
                "TravNav-v1",
                config=tiny_config,
                out=out,
                init_from=init_from,
                eval_freq=0,
                progress=False,
            )
        assert not out.exists(), init_from


def test_a_failure_while_the_run_folder_is_written_removes_only_what_the_run_made(
    tmp_path, tiny_config, monkeypatch
):
    import trav_env.training.train as training

    out = tmp_path / "runs"
    kept = out / "ppo" / "TravNav-v1_1"
    kept.mkdir(parents=True)
    (kept / "run.json").write_text("{}")

    def full_disk(path, data):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(training, "_write_json", full_disk)
    with pytest.raises(OSError, match="No space"):
        train(
            "ppo",
            "TravNav-v1",
            config=tiny_config,
            out=out,
            eval_freq=0,
            progress=False,
            library="sb3",
        )
    assert sorted(p.name for p in (out / "ppo").iterdir()) == ["TravNav-v1_1"]
    assert (kept / "run.json").read_text() == "{}"
    fresh = tmp_path / "fresh"
    with pytest.raises(OSError, match="No space"):
        train(
            "ppo",
            "TravNav-v1",
            config=tiny_config,
            out=fresh,
            eval_freq=0,
            progress=False,
            library="sb3",
        )
    assert not fresh.exists()  # the folders it made, removed up to --out


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[1, 2]", "JSON object"),
        ('{"algo": "ppo"}', "missing key"),
        (
            '{"algo": "ppo", "env_id": "TravNav-v1", "hyperparams": "ppo.yml", '
            '"n_timesteps": "many", "eval_freq": 0, "eval_episodes": 1, "checkpoint_freq": 0}',
            "n_timesteps",
        ),
    ],
)
def test_resume_refuses_a_run_record_that_is_not_a_runs(tmp_path, text, match):
    (tmp_path / "run.json").write_text(text)
    (tmp_path / "checkpoints").mkdir()
    state = {"env": None, "evaluation": {}, "checkpoint_last": 1, "rng": {}, "num_timesteps": 1}
    (tmp_path / "checkpoints" / "checkpoint_0000000001_state.pkl").write_bytes(pickle.dumps(state))
    with pytest.raises(ValueError, match=match):
        resume(tmp_path)


def test_resume_refuses_a_checkpoint_state_of_another_shape(tmp_path, tiny_config):
    record = {
        "algo": "ppo",
        "env_id": "TravNav-v1",
        "hyperparams": str(tiny_config),
        "n_timesteps": 1024,
        "eval_freq": 0,
        "eval_episodes": 1,
        "checkpoint_freq": 0,
    }
    (tmp_path / "run.json").write_text(json.dumps(record))
    (tmp_path / "checkpoints").mkdir()
    state = tmp_path / "checkpoints" / "checkpoint_0000000001_state.pkl"
    for payload in ([1, 2], {"env": None}):
        state.write_bytes(pickle.dumps(payload))
        with pytest.raises(ValueError, match="corrupt checkpoint"):
            resume(tmp_path)


def _failing_after(written: int):
    """A ``torch.save`` that writes ``written`` bytes, then fails (a kill while saving)."""

    def save(obj, handle, *args, **kwargs):
        handle.write(b"\0" * written)
        raise OSError(5, "Input/output error")

    return save


def test_a_failure_while_the_model_is_saved_leaves_no_half_written_zip(
    tmp_path, tiny_config, monkeypatch
):
    monkeypatch.setattr(torch, "save", _failing_after(1000))
    with pytest.raises(OSError, match="Input/output"):
        train(
            "ppo",
            "TravNav-v1",
            config=tiny_config,
            out=tmp_path,
            timesteps=256,
            eval_freq=0,
            checkpoint_freq=0,
            progress=False,
            library="sb3",
        )
    run = tmp_path / "ppo" / "TravNav-v1_1"
    assert run.is_dir()  # the run's record stays, for a rerun to see
    assert not (run / "TravNav-v1.zip").exists()  # absent, not half-written
    assert not list(run.rglob(".*"))


def test_a_failure_while_the_statistics_are_saved_leaves_the_last_good_file(tmp_path, monkeypatch):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from trav_env.training.train import save_statistics

    env = VecNormalize(DummyVecEnv([lambda: gym.make("trav_env:TravNav-v1", patch_size=3)]))
    path = tmp_path / "vecnormalize.pkl"
    save_statistics(env, path)
    good = path.read_bytes()
    assert pickle.loads(good).obs_rms.mean.shape == env.observation_space.shape

    def broken(self):
        raise RuntimeError("killed")

    monkeypatch.setattr(VecNormalize, "__getstate__", broken)
    with pytest.raises(RuntimeError, match="killed"):
        save_statistics(env, path)
    assert path.read_bytes() == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["vecnormalize.pkl"]


def _random_demonstrations(n: int, env: gym.Env):
    from trav_env.training.demonstrations import Demonstrations

    rng = np.random.default_rng(0)
    observations = rng.normal(size=(n, *env.observation_space.shape)).astype(np.float32)
    actions = np.clip(rng.normal(size=(n, 2)), -1, 1).astype(np.float32)
    return Demonstrations(observations, actions, np.zeros(n), np.zeros(n, bool), [{}] * n)


def test_cloning_gives_the_same_weights_under_any_thread_count():
    env = gym.make("trav_env:TravNav-v1")
    demos = _random_demonstrations(2000, env)  # large enough batches for torch to split
    threads = torch.get_num_threads()
    weights = []
    try:
        for count in (1, 2):
            torch.set_num_threads(count)
            result = clone(demos, env, epochs=2, batch_size=256, net_arch=(128, 128))
            weights.append(torch.cat([t.flatten() for t in result.policy.state_dict().values()]))
            assert torch.get_num_threads() == count  # the caller's count, restored
    finally:
        torch.set_num_threads(threads)
    assert torch.equal(weights[0], weights[1])


def test_a_cloned_policy_file_has_the_same_bytes_at_any_time(tmp_path, monkeypatch):
    import time

    env = gym.make("trav_env:TravNav-v1", patch_size=3)
    result = clone(_random_demonstrations(64, env), env, epochs=1, net_arch=(8,))
    meta = {"env_id": "TravNav-v1"}
    save_cloned_policy(result, tmp_path / "a.zip", meta)
    now = time.time()
    monkeypatch.setattr(time, "time", lambda: now + 400 * 86400)  # a later day
    save_cloned_policy(result, tmp_path / "b.zip", meta)
    assert (tmp_path / "a.zip").read_bytes() == (tmp_path / "b.zip").read_bytes()


def test_imitate_writes_the_same_bytes_for_the_same_command(tmp_path, monkeypatch):
    import time

    from trav_env.training.cli import main

    command = ["imitate", "--expert", "straight", "--episodes", "2", "--epochs", "3"]
    command += ["--net-arch", "16", "--config", str(_tiny_yaml(tmp_path))]
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        assert main([*command, "--out", str(tmp_path / "a.zip")]) == 0
        torch.set_num_threads(2)
        now = time.time()
        monkeypatch.setattr(time, "time", lambda: now + 86400)
        assert main([*command, "--out", str(tmp_path / "b.zip")]) == 0
    finally:
        torch.set_num_threads(threads)
    assert (tmp_path / "a.zip").read_bytes() == (tmp_path / "b.zip").read_bytes()


def _tiny_yaml(tmp_path: Path) -> Path:
    path = tmp_path / "imitate.yml"
    path.write_text(TINY.replace("{patch_size: 3}", "{patch_size: 3, scenario: paper}"))
    return path


def test_a_cloned_policy_with_statistics_of_another_shape_is_refused(tmp_path):
    import zipfile

    from stable_baselines3.common.running_mean_std import RunningMeanStd

    path = _tiny_bc(tmp_path)
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(path) as source, zipfile.ZipFile(bad, "w") as target:
        for name in source.namelist():
            data = source.read(name)
            if name == "obs_rms.pkl":
                data = pickle.dumps(RunningMeanStd(shape=(3,)))
            target.writestr(name, data)
    with pytest.raises(ValueError, match="observation statistics"):
        load_cloned_policy(bad)


def test_sac_with_the_zoos_action_noise_trains(tmp_path):
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import DummyVecEnv

    import trav_env.training.train as training

    config = tmp_path / "sac.yml"
    config.write_text(
        "TravNav-v1:\n  n_timesteps: 48\n  policy: MlpPolicy\n  env_kwargs: {patch_size: 3}\n"
        "  buffer_size: 100\n  batch_size: 8\n  learning_starts: 16\n"
        "  noise_type: normal\n  noise_std: [0.1, 0.3]\n"
        '  policy_kwargs: "dict(net_arch=[8])"\n'
    )
    run = train(
        "sac", "TravNav-v1", config=config, out=tmp_path, eval_freq=0, progress=False, library="sb3"
    )
    assert (run / "TravNav-v1.zip").is_file()
    env = DummyVecEnv([lambda: gym.make("trav_env:TravNav-v1", patch_size=3)])
    noise = training._action_noise(load_hyperparams("sac", "TravNav-v1", config), env)
    assert isinstance(noise, NormalActionNoise)
    np.testing.assert_array_equal(noise._sigma, [0.1, 0.3])
