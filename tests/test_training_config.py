"""Training configs: zoo YAML checked before anything is made (types, ranges, known keys,
the env's info keys, memory), each error naming the file, the key and the value; configs
named by path or by their name in the package."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import pytest
import yaml

import trav_env  # noqa: F401  (registers the environments)
from trav_env.training.hyperparams import (
    HYPERPARAMS_DIR,
    check_against_env,
    config_name,
    load_hyperparams,
    memory_estimate,
    resolve_config,
    shipped_configs,
)
from trav_env.training.train import train

BASE = {
    "ppo": {
        "n_timesteps": 256,
        "policy": "MlpPolicy",
        "n_envs": 2,
        "env_kwargs": {"patch_size": 3},
        "n_steps": 64,
        "batch_size": 64,
        "n_epochs": 1,
        "policy_kwargs": "dict(net_arch=[8])",
    },
    "sac": {
        "n_timesteps": 64,
        "policy": "MlpPolicy",
        "n_envs": 1,
        "env_kwargs": {"patch_size": 3},
        "buffer_size": 1000,
        "batch_size": 16,
        "learning_starts": 16,
        "train_freq": 4,
        "gradient_steps": 1,
        "policy_kwargs": "dict(net_arch=[8])",
    },
}
BASE["td3"] = BASE["tqc"] = BASE["sac"]
DROP = object()


def _config(tmp_path: Path, algo: str, name: str = "bad.yml", **changes) -> Path:
    entry = {**BASE[algo], **changes}
    entry = {k: v for k, v in entry.items() if v is not DROP}
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"TravNav-v1": entry}, sort_keys=False))
    return path


def _refused(algo: str, path: Path, *fragments: str) -> str:
    with pytest.raises(ValueError) as info:
        load_hyperparams(algo, "TravNav-v1", path)
    message = str(info.value)
    for fragment in (str(path), "TravNav-v1", *fragments):
        assert fragment in message, (fragment, message)
    return message


@pytest.mark.parametrize(
    ("algo", "changes", "fragments"),
    [
        ("ppo", {"batch_size": 0}, ("batch_size", "0")),
        ("ppo", {"batch_size": 1}, ("batch_size", "normalize_advantage", "1")),
        ("ppo", {"batch_size": True}, ("batch_size", "True")),
        ("ppo", {"n_steps": 0}, ("n_steps", "0")),
        ("ppo", {"n_steps": "x"}, ("n_steps", "'x'")),
        ("ppo", {"n_steps": 1, "n_envs": 1}, ("n_steps * n_envs", "1")),
        ("ppo", {"n_epochs": 0}, ("n_epochs", "0")),
        ("ppo", {"n_timesteps": math.inf}, ("n_timesteps", "inf")),
        ("ppo", {"n_timesteps": math.nan}, ("n_timesteps", "nan")),
        ("ppo", {"n_timesteps": 10**400}, ("n_timesteps", "(401 characters)")),
        ("ppo", {"n_timesteps": 1000.5}, ("n_timesteps", "1000.5")),
        ("ppo", {"n_timesteps": 2 * 10**9}, ("n_timesteps", "2000000000")),
        ("ppo", {"n_timesteps": DROP}, ("n_timesteps", "None")),
        ("ppo", {"gamma": 5}, ("gamma", "5")),
        ("ppo", {"gamma": 0}, ("gamma", "0")),
        ("ppo", {"gae_lambda": 1.5}, ("gae_lambda", "1.5")),
        ("ppo", {"clip_range": 0}, ("clip_range", "0")),
        ("ppo", {"ent_coef": "auto"}, ("ent_coef", "'auto'")),
        ("ppo", {"max_grad_norm": -1}, ("max_grad_norm", "-1")),
        ("ppo", {"learning_rate": math.nan}, ("learning_rate", "nan")),
        ("ppo", {"learning_rate": -1e-3}, ("learning_rate", "-0.001")),
        ("ppo", {"learning_rate": "lin_-3e-4"}, ("learning_rate", "lin_-3e-4")),
        ("ppo", {"learning_rate": "lin_nan"}, ("learning_rate", "lin_nan")),
        ("ppo", {"learning_rate": "fast"}, ("learning_rate", "fast")),
        ("ppo", {"policy": "CnnPolicy"}, ("policy", "CnnPolicy", "vectors", "MlpPolicy")),
        ("ppo", {"policy": "BogusPolicy"}, ("policy", "BogusPolicy", "MlpPolicy")),
        ("ppo", {"policy_kwargs": {"net_arch": [-1]}}, ("net_arch", "-1")),
        ("ppo", {"policy_kwargs": "dict(net_arch=['a'])"}, ("net_arch", "'a'")),
        ("ppo", {"policy_kwargs": {"net_arch": {"pi": [8], "qf": [8]}}}, ("net_arch", "qf")),
        ("ppo", {"policy_kwargs": {"bogus": 1}}, ("policy_kwargs", "bogus", "ortho_init")),
        ("ppo", {"policy_kwargs": {"activation_fn": 3}}, ("activation_fn", "3")),
        ("ppo", {"policy_kwargs": {"log_std_init": math.nan}}, ("log_std_init", "nan")),
        ("ppo", {"policy_kwargs": "[8, 8]"}, ("policy_kwargs", "[8, 8]")),
        ("ppo", {"normalize": {"bogus": 1}}, ("normalize", "bogus", "norm_obs")),
        ("ppo", {"normalize": "{'clip_obs': -1}"}, ("normalize.clip_obs", "-1")),
        ("ppo", {"normalize": "{'norm_obs': 'yes'}"}, ("normalize.norm_obs", "'yes'")),
        ("ppo", {"normalize": 3}, ("normalize", "3")),
        ("ppo", {"monitor_kwargs": {"filename": "x"}}, ("monitor_kwargs", "filename")),
        ("ppo", {"monitor_kwargs": "dict(info_keywords='is_success')"}, ("info_keywords",)),
        ("ppo", {"env_kwargs": {1: 2}}, ("env_kwargs", "string keys")),
        ("ppo", {"seed": 3}, ("seed", "--seed")),
        ("ppo", {"device": "cuda"}, ("device",)),
        ("ppo", {"normalize_kwargs": {}}, ("unknown key", "normalize_kwargs")),
        ("ppo", {"noise_type": "normal", "noise_std": 0.1}, ("noise_type", "off-policy")),
        ("ppo", {"rollout_buffer_class": "RolloutBuffer"}, ("rollout_buffer_class",)),
        ("sac", {"train_freq": [4, "hour"]}, ("train_freq", "'hour'", "episode")),
        ("sac", {"train_freq": "(4, 'hour')"}, ("train_freq", "'hour'")),
        ("sac", {"train_freq": [0, "step"]}, ("train_freq", "0")),
        ("sac", {"train_freq": [4, "episode"], "n_envs": 2}, ("train_freq", "n_envs", "2")),
        ("sac", {"action_noise": "x"}, ("action_noise", "'x'", "noise_type")),
        ("sac", {"action_noise": 0.1}, ("action_noise", "0.1")),
        ("sac", {"noise_type": "pink", "noise_std": 0.1}, ("noise_type", "'pink'")),
        ("sac", {"noise_type": "normal"}, ("noise_std",)),
        ("sac", {"noise_type": "normal", "noise_std": -1}, ("noise_std", "-1")),
        ("sac", {"ent_coef": "auto_-1"}, ("ent_coef", "'auto_-1'")),
        ("sac", {"ent_coef": "autox"}, ("ent_coef", "'autox'")),
        ("sac", {"tau": 0}, ("tau", "0")),
        ("sac", {"buffer_size": 0}, ("buffer_size", "0")),
        ("sac", {"gradient_steps": 0}, ("gradient_steps", "0")),
        ("sac", {"learning_starts": -1}, ("learning_starts", "-1")),
        ("sac", {"target_entropy": "high"}, ("target_entropy", "'high'")),
        ("sac", {"replay_buffer_kwargs": {"bogus": 1}}, ("replay_buffer_kwargs", "bogus")),
        ("sac", {"optimize_memory_usage": True}, ("optimize_memory_usage",)),
        ("sac", {"n_epochs": 3}, ("unknown key", "n_epochs")),
        ("sac", {"policy_kwargs": {"net_arch": {"pi": [8], "vf": [8]}}}, ("net_arch", "vf")),
        ("sac", {"policy_kwargs": {"ortho_init": True}}, ("policy_kwargs", "ortho_init")),
        ("td3", {"policy_delay": 0}, ("policy_delay", "0")),
        ("td3", {"target_policy_noise": -0.1}, ("target_policy_noise", "-0.1")),
        ("tqc", {"top_quantiles_to_drop_per_net": 25}, ("top_quantiles_to_drop_per_net", "25")),
        ("tqc", {"policy_kwargs": {"n_quantiles": 0}}, ("n_quantiles", "0")),
    ],
)
def test_a_bad_value_names_the_file_the_key_and_the_value(tmp_path, algo, changes, fragments):
    _refused(algo, _config(tmp_path, algo, **changes), *fragments)


def test_values_as_sb3_takes_them(tmp_path):
    params = load_hyperparams(
        "sac",
        "TravNav-v1",
        _config(tmp_path, "sac", train_freq=[4, "episode"], learning_rate="3e-4"),
    )
    assert params.algo_kwargs["train_freq"] == (4, "episode")  # a tuple, as SB3 takes it
    assert params.algo_kwargs["learning_rate"] == 3e-4
    params = load_hyperparams("ppo", "TravNav-v1", _config(tmp_path, "ppo", n_timesteps=2e6))
    assert params.n_timesteps == 2_000_000 and isinstance(params.n_timesteps, int)
    assert params.algo_kwargs["policy_kwargs"] == {"net_arch": [8]}
    params = load_hyperparams(
        "sac", "TravNav-v1", _config(tmp_path, "sac", noise_type="normal", noise_std=[0.1, 0.2])
    )
    assert params.noise == ("normal", [0.1, 0.2]) and "noise_std" not in params.algo_kwargs


def test_deeply_nested_yaml_and_values_are_refused(tmp_path):
    path = tmp_path / "deep.yml"
    path.write_text("TravNav-v1:\n  env_kwargs: " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ValueError, match="nested too deeply") as info:
        load_hyperparams("ppo", "TravNav-v1", path)
    assert str(path) in str(info.value)
    for text in ("dict(net_arch=" + "[" * 3000 + "]" * 3000 + ")", "-" * 100_000 + "1"):
        _refused("ppo", _config(tmp_path, "ppo", policy_kwargs=text), "policy_kwargs")


def test_non_string_keys_are_refused(tmp_path):
    path = tmp_path / "keys.yml"
    path.write_text("TravNav-v1:\n  n_timesteps: 10\n  policy: MlpPolicy\n  1: 2\n  bogus: 3\n")
    with pytest.raises(ValueError, match="keys must be names"):
        load_hyperparams("ppo", "TravNav-v1", path)
    path.write_text("1: {}\nOther-v0: {}\n")
    with pytest.raises(ValueError, match="no settings"):
        load_hyperparams("ppo", "TravNav-v1", path)


# ---------------------------------------------------------------------- against the env


def _train_refused(tmp_path: Path, algo: str, *fragments: str, **changes) -> str:
    path = _config(tmp_path, algo, **changes)
    out = tmp_path / "runs"
    with pytest.raises(ValueError) as info:
        train(algo, "TravNav-v1", config=path, out=out, eval_freq=0, progress=False)
    message = str(info.value)
    for fragment in (str(path), *fragments):
        assert fragment in message, (fragment, message)
    assert not out.exists()  # nothing made for a refused config
    return message


def test_info_keywords_must_be_in_the_info_of_an_episodes_end(tmp_path):
    message = _train_refused(
        tmp_path,
        "ppo",
        "info_keywords",
        "'bogus'",
        monitor_kwargs="dict(info_keywords=('is_success', 'bogus'))",
    )
    assert "'is_success'" in message and "'nta'" in message  # what the info has


def test_a_buffer_beyond_the_machines_memory_is_refused_with_the_numbers(tmp_path):
    message = _train_refused(tmp_path, "sac", "buffer_size 1000000000", "GiB", buffer_size=10**9)
    assert "of memory" in message
    _train_refused(
        tmp_path, "sac", "net_arch", "GiB", policy_kwargs="dict(net_arch=[1000000, 1000000])"
    )
    _train_refused(tmp_path, "ppo", "n_steps 1000000000 x n_envs 2", "GiB", n_steps=10**9)
    _train_refused(tmp_path, "ppo", "net_arch", policy_kwargs={"net_arch": [10**400]})


def test_the_policy_must_read_the_envs_observations(tmp_path):
    _train_refused(
        tmp_path,
        "sac",
        "MultiInputPolicy",
        "goal",
        env_kwargs={"patch_size": 3, "obs_mode": "goal"},
    )
    _train_refused(tmp_path, "sac", "'MultiInputPolicy'", "MlpPolicy", policy="MultiInputPolicy")
    _train_refused(
        tmp_path, "sac", "HerReplayBuffer", "goal", replay_buffer_class="HerReplayBuffer"
    )
    _train_refused(tmp_path, "sac", "noise_std", "per action", noise_type="normal", noise_std=[1.0])


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_the_memory_estimate_is_what_sb3_allocates(algo):
    """The buffer estimate equals the bytes of the arrays of SB3's own buffer."""
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.env_util import make_vec_env

    env = make_vec_env(lambda: gym.make("trav_env:TravNav-v1", patch_size=3), n_envs=2)
    params = load_hyperparams(algo, "TravNav-v1", None)
    if algo == "ppo":
        params.algo_kwargs.update(n_steps=32, batch_size=32, policy_kwargs={"net_arch": [8]})
        model = PPO(params.policy, env, device="cpu", **params.algo_kwargs)
        buffer = model.rollout_buffer
        names = ("observations", "actions", "rewards", "returns", "episode_starts", "values")
        names += ("log_probs", "advantages")
    else:
        params.algo_kwargs.update(buffer_size=500, policy_kwargs={"net_arch": [8]})
        model = SAC(params.policy, env, device="cpu", **params.algo_kwargs)
        buffer = model.replay_buffer
        names = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
    params.n_envs = 2
    allocated = sum(getattr(buffer, name).nbytes for name in names)
    estimate = memory_estimate(params, env.observation_space, env.action_space)
    key = "rollout buffer" if algo == "ppo" else "replay buffer"
    assert estimate[key] == allocated
    weights = sum(p.numel() for p in model.policy.parameters())
    assert estimate["networks"] >= 4 * 4 * weights  # weights, gradients, Adam's moments
    # refused exactly when the estimate exceeds the memory given
    total = sum(estimate.values())
    space = (env.observation_space, env.action_space, {"is_success"})
    check_against_env(params, *space, memory=total)
    with pytest.raises(ValueError, match="GiB"):
        check_against_env(params, *space, memory=total - 1)


# ---------------------------------------------------------------------- refused before a folder


@pytest.mark.parametrize(
    ("changes", "fragment"),
    [
        ({"learning_rate": math.nan}, "learning_rate"),
        ({"learning_rate": -1.0}, "learning_rate"),
        ({"policy": "NoSuchPolicy"}, "policy"),
        ({"train_freq": [1, "fortnight"]}, "train_freq"),
        ({"env_kwargs": {"tau1": 3.0}}, "tau1"),
    ],
)
def test_a_refused_config_leaves_no_run_folder(tmp_path, changes, fragment):
    out = tmp_path / "runs"
    (out / "sac" / "TravNav-v1_1").mkdir(parents=True)  # an earlier run, kept
    with pytest.raises(ValueError, match=fragment):
        train(
            "sac",
            "TravNav-v1",
            config=_config(tmp_path, "sac", **changes),
            out=out,
            eval_freq=0,
            progress=False,
        )
    assert [p.name for p in (out / "sac").iterdir()] == ["TravNav-v1_1"]


# ---------------------------------------------------------------------- names


def test_a_package_config_is_found_by_name_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    name = "reward_study/sac-geodesic-control-1.5.yml"
    expected = HYPERPARAMS_DIR / "reward_study" / "sac-geodesic-control-1.5.yml"
    assert expected.is_file()
    for form in (name, f"training/hyperparams/{name}", f"trav_env/training/hyperparams/{name}"):
        assert resolve_config(form) == expected
        params = load_hyperparams("sac", "TravNav-v1", form)
        assert params.env_kwargs["control_cost"] == 1.5
    assert resolve_config("ppo.yml") == HYPERPARAMS_DIR / "ppo.yml"
    assert config_name(expected) == name  # how a run records it: found again anywhere
    # a file of the user's own, in the working folder, comes first
    (tmp_path / "ppo.yml").write_text(yaml.safe_dump({"TravNav-v1": BASE["ppo"]}))
    assert resolve_config("ppo.yml") == tmp_path / "ppo.yml"
    assert load_hyperparams("ppo", "TravNav-v1", "ppo.yml").n_timesteps == 256
    assert config_name(tmp_path / "ppo.yml") == str((tmp_path / "ppo.yml").resolve())


def test_a_missing_config_lists_where_it_looked(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FileNotFoundError) as info:
        resolve_config("reward_study/nope.yml")
    message = str(info.value)
    assert repr("reward_study/nope.yml") in message
    assert str(HYPERPARAMS_DIR / "reward_study" / "nope.yml") in message
    assert "reward_study/sac-geodesic-control-1.5.yml" in message  # the names there are
    with pytest.raises(FileNotFoundError) as info:
        resolve_config("training/hyperparams/nope.yml")
    assert str(HYPERPARAMS_DIR / "nope.yml") in str(info.value)
    (tmp_path / "folder").mkdir()
    with pytest.raises(ValueError, match="folder"):
        resolve_config("folder")


def test_the_command_takes_a_package_configs_name(tmp_path, monkeypatch, capsys):
    from trav_env.training.cli import main

    monkeypatch.chdir(tmp_path)
    code = main(["train", "--algo", "sac", "--config", "reward_study/nope.yml"])
    assert code == 2
    assert "reward_study/nope.yml" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_every_package_config_loads_and_its_header_names_it_by_its_package_name():
    names = shipped_configs()
    assert "ppo.yml" in names and "reward_study/sac-geodesic-control-1.5.yml" in names
    for name in names:
        text = (HYPERPARAMS_DIR / name).read_text()
        document = yaml.safe_load(text)
        for env_id in document:
            algo = name.split("/")[-1].split("-")[0].split(".")[0]
            algo = algo if algo in ("ppo", "sac", "tqc") else "ppo"
            load_hyperparams(algo, env_id, name)
        for line in text.splitlines():
            if line.startswith("#") and "--config" in line:
                given = line.split("--config", 1)[1].split()[0]
                assert given == name, (name, line)  # the installable form
                assert f"--algo {algo}" in line
