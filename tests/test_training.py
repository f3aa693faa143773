"""Training: the zoo-format settings, a run's layout, resume to the same result, imitation,
and bad input."""

from __future__ import annotations

import io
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
    # the default warm-up: three rollouts of 64 steps in 4 envs, recorded
    args = yaml.safe_load((run / "TravNav-v1" / "args.yml").read_text())
    record = json.loads((run / "run.json").read_text())
    assert args["critic_warmup_steps"] == record["critic_warmup_steps"] == 3 * 64 * 4


def _state(policy) -> dict[str, torch.Tensor]:
    return {name: tensor.detach().clone() for name, tensor in policy.state_dict().items()}


def _same_weights(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return list(a) == list(b) and all(torch.equal(a[k], b[k]) for k in a)


def test_a_cloned_policy_file_is_a_ppo_zip_of_the_cloned_weights(tmp_path):
    import zipfile

    from stable_baselines3 import PPO

    env = gym.make("trav_env:TravNav-v1", patch_size=3)
    result = clone(_random_demonstrations(64, env), env, epochs=2, net_arch=(8, 8))
    path = tmp_path / "bc.zip"
    save_cloned_policy(result, path, {"env_id": "TravNav-v1", "env_kwargs": {"patch_size": 3}})
    model = PPO.load(path, device="cpu")  # SB3's own loader, nothing of trav-env's
    assert _same_weights(_state(model.policy), _state(result.policy))
    assert model.observation_space == env.observation_space
    assert model.action_space == env.action_space
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
        obs_rms = pickle.loads(archive.read("obs_rms.pkl"))
        meta = pickle.loads(archive.read("meta.pkl"))
        stored = torch.load(io.BytesIO(archive.read("policy.pth")), weights_only=True)
    sb3_members = {"data", "policy.pth", "pytorch_variables.pth", "_stable_baselines3_version"}
    assert sb3_members <= set(names)
    assert names[-2:] == ["obs_rms.pkl", "meta.pkl"]
    assert _same_weights(stored, _state(result.policy))
    np.testing.assert_array_equal(obs_rms.mean, result.obs_rms.mean)
    np.testing.assert_array_equal(obs_rms.var, result.obs_rms.var)
    assert meta == {
        "losses": result.losses,
        "env_id": "TravNav-v1",
        "env_kwargs": {"patch_size": 3},
    }
    policy, statistics = load_cloned_policy(path)
    assert _same_weights(_state(policy), _state(result.policy))
    np.testing.assert_array_equal(statistics.mean, result.obs_rms.mean)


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


def _rewritten(source: Path, target: Path, **members: bytes | None) -> Path:
    """``source``'s zip with the members named (``obs_rms`` for ``obs_rms.pkl``...)
    replaced, or dropped where ``None``."""
    import zipfile

    with zipfile.ZipFile(source) as old, zipfile.ZipFile(target, "w") as new:
        for name in old.namelist():
            key = name.rsplit(".", 1)[0] if name.endswith((".pkl", ".pth")) else name
            data = members.get(key, old.read(name))
            if data is not None:
                new.writestr(name, data)
    return target


def _written(target: Path, data: bytes) -> Path:
    target.write_bytes(data)
    return target


def _old_format(source: Path, target: Path) -> Path:
    """``source``'s clone in the custom zip of earlier versions: ``ActorCriticPolicy.save``'s
    ``policy.pth``, ``obs_rms.pkl`` and ``meta.pkl``, no SB3 ``data``."""
    import zipfile

    policy, _ = load_cloned_policy(source)
    buffer = io.BytesIO()
    policy.save(buffer)
    with zipfile.ZipFile(source) as old, zipfile.ZipFile(target, "w") as new:
        new.writestr("policy.pth", buffer.getvalue())
        for name in ("obs_rms.pkl", "meta.pkl"):
            new.writestr(name, old.read(name))
    return target


def _plain_ppo(source: Path, target: Path) -> Path:
    """A PPO zip of SB3's, without the clone's members."""
    from stable_baselines3 import PPO

    PPO.load(source, device="cpu").save(target)
    return target


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda bc, bad: _written(bad, b"not a zip"), "not a cloned policy"),
        (lambda bc, bad: _rewritten(bc, bad, obs_rms=None), "not a cloned policy.*obs_rms.pkl"),
        (lambda bc, bad: _rewritten(bc, bad, obs_rms=b"no pickle"), "not a cloned policy"),
        (lambda bc, bad: _rewritten(bc, bad, data=b"{]"), "not a cloned policy"),
        (lambda bc, bad: _rewritten(bc, bad, policy=b"not torch"), "not a cloned policy"),
        (lambda bc, bad: _rewritten(bc, bad, data=None), "not a cloned policy"),
        (lambda bc, bad: _old_format(bc, bad), "not a cloned policy"),
        (lambda bc, bad: _plain_ppo(bc, bad), "not a cloned policy.*obs_rms.pkl"),
        (
            lambda bc, bad: _rewritten(bc, bad, obs_rms=pickle.dumps(_statistics((3,)))),
            "its observation statistics are not a RunningMeanStd of the policy.s observation shape",
        ),
        (
            lambda bc, bad: _rewritten(bc, bad, obs_rms=pickle.dumps([0.0])),
            "its observation statistics are not a RunningMeanStd",
        ),
    ],
    ids=[
        "not-a-zip",
        "no-statistics",
        "statistics-not-a-pickle",
        "data-not-json",
        "weights-not-torch",
        "no-data",
        "old-format",
        "plain-ppo",
        "statistics-of-another-shape",
        "statistics-not-statistics",
    ],
)
def test_a_broken_cloned_policy_file_is_refused_naming_it(tmp_path, make, match):
    import re

    bad = make(_tiny_bc(tmp_path), tmp_path / "bad.zip")
    with pytest.raises(ValueError, match=f"^{re.escape(str(bad))}: {match}"):
        load_cloned_policy(bad)
    with pytest.raises(ValueError, match=re.escape(str(bad))):
        load_policy("bc", bad)


def _statistics(shape: tuple[int, ...]):
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    return RunningMeanStd(shape=shape)


#: Clones a policy of random demonstrations and saves it to ``sys.argv[1]``.
_SAVE_A_CLONE = """
import sys
import gymnasium as gym
import numpy as np
import trav_env
from trav_env.training.demonstrations import Demonstrations
from trav_env.training.imitation import clone, save_cloned_policy

env = gym.make("trav_env:TravNav-v1", patch_size=3)
rng = np.random.default_rng(0)
n = 64
observations = rng.normal(size=(n, *env.observation_space.shape)).astype(np.float32)
actions = np.clip(rng.normal(size=(n, 2)), -1, 1).astype(np.float32)
demos = Demonstrations(observations, actions, np.zeros(n), np.zeros(n, bool), [{}] * n)
result = clone(demos, env, epochs=1, net_arch=(8,))
save_cloned_policy(result, sys.argv[1], {"env_id": "TravNav-v1"})
"""


def test_a_cloned_policy_file_has_the_same_bytes_in_another_process(tmp_path):
    import subprocess
    import sys

    for name in ("a.zip", "b.zip"):
        subprocess.run(
            [sys.executable, "-c", _SAVE_A_CLONE, str(tmp_path / name)], check=True, timeout=300
        )
    env = gym.make("trav_env:TravNav-v1", patch_size=3)
    result = clone(_random_demonstrations(64, env), env, epochs=1, net_arch=(8,))
    save_cloned_policy(result, tmp_path / "c.zip", {"env_id": "TravNav-v1"})
    a, b, c = ((tmp_path / n).read_bytes() for n in ("a.zip", "b.zip", "c.zip"))
    assert a == b == c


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


# --- the critic's warm-up of a run from a cloned policy -------------------------------


def _actor_and_critic(state: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """The actor's weights (policy_net, action_net, log_std) and the critic's (value_net)
    of an ``ActorCriticPolicy``'s state dict, each flattened into one tensor."""
    actor = [k for k in state if k.startswith(("mlp_extractor.policy_net.", "action_net."))]
    critic = [k for k in state if k.startswith(("mlp_extractor.value_net.", "value_net."))]
    assert actor and critic and "log_std" in state
    assert len(actor) + len(critic) + 1 == len(state)  # nothing else learns
    return (
        torch.cat([state[k].flatten() for k in [*actor, "log_std"]]),
        torch.cat([state[k].flatten() for k in critic]),
    )


def _checkpoint_weights(run: Path, steps: int) -> tuple[torch.Tensor, torch.Tensor]:
    from stable_baselines3 import PPO

    model = PPO.load(run / "checkpoints" / f"checkpoint_{steps:010d}.zip", device="cpu")
    return _actor_and_critic(model.policy.state_dict())


def test_the_critic_warms_up_alone_then_the_actor_learns_and_resume_keeps_it(tmp_path, tiny_config):
    from stable_baselines3 import PPO

    bc = _tiny_bc(tmp_path, net_arch=(16, 16))
    clone_actor, clone_critic = _actor_and_critic(load_cloned_policy(bc)[0].state_dict())
    # rollouts of 64 steps in 4 envs (256), a checkpoint at each rollout's start after the
    # first; the updates of the first two rollouts (steps 0-511) train the critic alone
    common = dict(
        config=tiny_config,
        init_from=f"bc:{bc}",
        critic_warmup_steps=400,  # rounded up to whole rollouts: 512
        timesteps=1024,
        eval_freq=0,
        checkpoint_freq=256,
        progress=False,
    )
    run = train("ppo", "TravNav-v1", out=tmp_path / "a", **common)
    record = json.loads((run / "run.json").read_text())
    args = yaml.safe_load((run / "TravNav-v1" / "args.yml").read_text())
    assert record["critic_warmup_steps"] == args["critic_warmup_steps"] == 400
    critics = [clone_critic]
    for steps in (256, 512):
        actor, critic = _checkpoint_weights(run, steps)
        assert torch.equal(actor, clone_actor), steps  # bitwise the clone's
        assert not torch.equal(critic, critics[-1]), steps  # the critic learns
        critics.append(critic)
    actor, critic = _checkpoint_weights(run, 768)
    assert not torch.equal(actor, clone_actor)  # released after the warm-up
    assert not torch.equal(critic, critics[-1])
    final = _actor_and_critic(PPO.load(run / "TravNav-v1.zip", device="cpu").policy.state_dict())
    # the same run "killed" during the warm-up, resumed: frozen as before, the same end
    broken = train("ppo", "TravNav-v1", out=tmp_path / "b", **common)
    for late in (broken / "checkpoints").glob("checkpoint_000000051*"):
        late.unlink()
    for late in (broken / "checkpoints").glob("checkpoint_000000076*"):
        late.unlink()
    (broken / "TravNav-v1.zip").unlink()
    resumed = resume(broken, progress=False)
    actor, _ = _checkpoint_weights(resumed, 512)
    assert torch.equal(actor, clone_actor)
    again = PPO.load(resumed / "TravNav-v1.zip", device="cpu").policy.state_dict()
    assert all(torch.equal(a, b) for a, b in zip(final, _actor_and_critic(again), strict=True))
    # without the warm-up the first update moves the actor
    plain = train("ppo", "TravNav-v1", out=tmp_path / "c", **{**common, "critic_warmup_steps": 0})
    assert not torch.equal(_checkpoint_weights(plain, 256)[0], clone_actor)
    assert json.loads((plain / "run.json").read_text())["critic_warmup_steps"] == 0


@pytest.mark.parametrize(
    ("algo", "value", "with_clone", "match"),
    [
        ("ppo", -1, True, "critic_warmup_steps must be an integer in \\[0, 1e9\\], got -1"),
        ("ppo", 2.5, True, "critic_warmup_steps must be an integer in \\[0, 1e9\\], got 2.5"),
        ("ppo", True, True, "critic_warmup_steps must be an integer in \\[0, 1e9\\], got True"),
        ("ppo", "256", True, "critic_warmup_steps must be an integer .*got '256'"),
        ("ppo", 2 * 10**9, True, "critic_warmup_steps must be an integer .*got 2000000000"),
        ("ppo", 256, False, "critic_warmup_steps 256 keeps the actor .*needs init_from"),
        ("sac", 256, True, "critic_warmup_steps 256 .*on-policy algorithm \\(ppo\\), got 'sac'"),
        ("sac", 256, False, "critic_warmup_steps 256 .*on-policy algorithm \\(ppo\\), got 'sac'"),
    ],
)
def test_a_bad_critic_warmup_is_refused_naming_it_before_any_folder(
    tmp_path, tiny_config, algo, value, with_clone, match
):
    from trav_env.training.train import train_seeds

    config = tiny_config
    if algo == "sac":
        config = tmp_path / "sac.yml"
        config.write_text(
            "TravNav-v1:\n  n_timesteps: 48\n  policy: MlpPolicy\n  env_kwargs: {patch_size: 3}\n"
        )
    init_from = f"bc:{_tiny_bc(tmp_path, net_arch=(16, 16))}" if with_clone else None
    out = tmp_path / "runs"
    common = dict(config=config, out=out, init_from=init_from, critic_warmup_steps=value)
    with pytest.raises(ValueError, match=match):
        train(algo, "TravNav-v1", library="sb3", eval_freq=0, progress=False, **common)
    with pytest.raises(ValueError, match=match):
        train_seeds(algo, "TravNav-v1", [1, 2], library="sb3", eval_freq=0, **common)
    assert not out.exists()


def test_the_train_command_checks_its_critic_warmup(tmp_path, capsys):
    from trav_env.training.cli import main

    out = tmp_path / "runs"
    for argv, message in (
        (["--init-from", "bc:x.zip", "--critic-warmup", "-5"], "--critic-warmup must be >= 0"),
        (["--critic-warmup", "256"], "--critic-warmup 256 trains the critic of a cloned policy"),
        (["--resume", str(tmp_path), "--critic-warmup", "0"], "drop ['--critic-warmup']"),
    ):
        assert main(["train", "--algo", "ppo", "--out", str(out), *argv]) == 2
        assert message in capsys.readouterr().err
    assert not out.exists()
