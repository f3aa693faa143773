"""The shipped reference policies and the slim form they ship in.

Each policy of ``index.json`` loads with SB3's own loader from the path the index gives,
acts in the env its index entry names, and carries a complete record of how it was made
(the command, the config file inside the package, no path of the training machine).
:func:`~trav_env.training.slim.slim_model` keeps a model's predictions bitwise and drops
its optimizers' moments.
"""

from __future__ import annotations

import argparse
import io
import json
import pickle
import re
import shlex
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import tomllib
import torch
import yaml
from stable_baselines3 import PPO, SAC

import trav_env  # noqa: F401  (registers the environments)
from trav_env.suites import SPLITS
from trav_env.training.commands import imitate as imitate_command
from trav_env.training.commands import train as train_command
from trav_env.training.hyperparams import HYPERPARAMS_DIR, algorithm_class
from trav_env.training.imitation import ZIP_DATE
from trav_env.training.policies import TRAINING_ONLY, load_policy
from trav_env.training.shipped import POLICIES_DIR, shipped_policies
from trav_env.training.slim import ROLLOUT_STATE, slim_model

ROOT = Path(__file__).resolve().parents[1]
POLICIES = shipped_policies()
SB3_POLICIES = [p for p in POLICIES if p.kind != "bc"]
#: a path of some machine: what no shipped record may hold
ABSOLUTE = re.compile(r"(?<![\w.])/(tmp|work|home|root|Users|mnt|var)/|[A-Za-z]:\\\\")


def _ids(policies):
    return [p.name for p in policies]


def _optimizers(model) -> dict[str, torch.optim.Optimizer]:
    names = model._get_torch_save_params()[0]
    found = {}
    for name in names:
        obj = model
        for part in name.split("."):
            obj = getattr(obj, part)
        if isinstance(obj, torch.optim.Optimizer):
            found[name] = obj
    return found


def _parse(command: str, program: str, add_arguments) -> argparse.Namespace:
    """The arguments of the ``trav-env <program>`` part of an index command."""
    parts = [shlex.split(p) for p in command.split("&&")]
    words = next(p for p in parts if p[:2] == ["trav-env", program])
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(words[2:])


def test_the_index_lists_the_documented_policies():
    names = {p.name for p in POLICIES}
    assert {
        "ppo-travnav",
        "sac-geo-travnav",
        "sac-geo-control1.5-travnav",
        "ppo-travtrack",
    } <= names
    assert len(names) == len(POLICIES)


@pytest.mark.parametrize("policy", POLICIES, ids=_ids(POLICIES))
def test_a_shipped_policy_loads_and_acts_in_its_env(policy):
    assert policy.path.is_file()  # a model file, not a run folder
    loaded = load_policy(policy.kind, policy.path)
    assert loaded.env_id == policy.env_id
    if policy.env_id.startswith("TravTrack"):
        observed = {k: v for k, v in loaded.env_kwargs.items() if k not in TRAINING_ONLY}
        assert observed == policy.env_kwargs
        return  # its env plans a reference at reset: scored by the demo and the evaluation tests
    make = f"trav_env:{policy.env_id}"
    env = gym.make(make, terrain_seeds="val", **policy.env_kwargs)
    observed = {k: v for k, v in loaded.env_kwargs.items() if k not in TRAINING_ONLY}
    trained = gym.make(make, terrain_seeds="val", **observed)
    assert env.unwrapped.config == trained.unwrapped.config  # what the index says it was trained on
    loaded.check_env(env)
    observation, info = env.reset(seed=0)
    loaded.agent.reset(env, info)
    action, _ = loaded.agent.predict(observation, deterministic=True)
    assert env.action_space.contains(np.asarray(action, dtype=env.action_space.dtype))


@pytest.mark.parametrize("policy", SB3_POLICIES, ids=_ids(SB3_POLICIES))
def test_a_shipped_model_loads_with_sb3s_loader_in_its_slim_form(policy, tmp_path):
    record = json.loads((policy.path.parent / "run.json").read_text())
    assert policy.library == record.get("library", "sb3")  # the index says how to load it
    model = algorithm_class(policy.kind, policy.library).load(policy.path, device="cpu")
    # the run's last model, or a checkpoint of it that was evaluated on val
    assert model.num_timesteps == policy.steps <= record["num_timesteps"]
    assert record["num_timesteps"] >= record["n_timesteps"]
    if policy.steps < record["n_timesteps"]:
        evaluations = np.load(policy.path.parent / "evaluations.npz")
        assert policy.steps in evaluations["timesteps"]
    if policy.library == "sb3":
        assert all(not o.state_dict()["state"] for o in _optimizers(model).values())
    # already slim: slimming it again writes the same bytes
    copy = tmp_path / "model.zip"
    slim_model(policy.path, copy)
    assert copy.read_bytes() == policy.path.read_bytes()
    # its normalisation statistics sit beside it, where SB3's VecNormalize.load finds them
    assert (policy.path.parent / "vecnormalize.pkl").is_file()


@pytest.mark.parametrize("policy", SB3_POLICIES, ids=_ids(SB3_POLICIES))
def test_a_shipped_runs_record_is_its_index_command(policy):
    folder = policy.path.parent
    record = json.loads((folder / "run.json").read_text())
    args = yaml.safe_load((folder / policy.env_id / "args.yml").read_text())
    config = yaml.safe_load((folder / policy.env_id / "config.yml").read_text())
    for name in ("run.json", f"{policy.env_id}/args.yml", f"{policy.env_id}/config.yml"):
        assert not ABSOLUTE.search((folder / name).read_text()), name
    # the config is a file of the package, named relative to its hyperparams folder
    assert args["conf_file"] == record["hyperparams"]
    source = HYPERPARAMS_DIR / record["hyperparams"]
    assert source.is_file(), source
    settings = yaml.safe_load(source.read_text())[policy.env_id]
    assert config["n_timesteps"] == record["n_timesteps"] == args["n_timesteps"]
    assert {**settings, "n_timesteps": config["n_timesteps"]} == config
    assert record["env_kwargs"] == settings.get("env_kwargs", {})
    # the index keeps what the policy observes, not what chose its training episodes
    observed = {k: v for k, v in record["env_kwargs"].items() if k not in TRAINING_ONLY}
    assert observed == policy.env_kwargs
    # the index's command gives these settings
    command = _parse(policy.command, "train", train_command.add_arguments)
    assert (command.algo, command.env, command.seed) == (
        record["algo"],
        record["env_id"],
        record["seed"],
    )
    assert str(command.config or f"{record['algo']}.yml") == record["hyperparams"]
    assert (command.timesteps or settings["n_timesteps"]) == record["n_timesteps"]
    assert command.eval_freq == record["eval_freq"] == args["eval_freq"]
    assert command.eval_episodes == record["eval_episodes"] == args["eval_episodes"]
    assert command.checkpoint_freq == record["checkpoint_freq"]
    assert command.init_from == record["init_from"] == args["init_from"]
    if record["init_from"] is not None:  # a shipped policy, named by its path in the folder
        kind, _, path = record["init_from"].partition(":")
        assert (kind, POLICIES_DIR / path) in {(p.kind, p.path) for p in POLICIES}


def test_the_cloned_policy_loads_with_sb3s_loader_as_the_clone_it_holds():
    (policy,) = [p for p in POLICIES if p.kind == "bc"]
    model = PPO.load(policy.path, device="cpu")
    with zipfile.ZipFile(policy.path) as archive:
        infos = archive.infolist()
        stored = torch.load(io.BytesIO(archive.read("policy.pth")), weights_only=True)
        meta = pickle.loads(archive.read("meta.pkl"))
    assert {i.filename for i in infos} >= {"data", "policy.pth", "obs_rms.pkl", "meta.pkl"}
    assert {i.date_time for i in infos} == {ZIP_DATE}  # rewritten for the same bytes
    weights = model.policy.state_dict()
    assert list(weights) == list(stored)
    assert all(torch.equal(weights[k], stored[k]) for k in stored)  # bitwise
    layers = model.policy.mlp_extractor.policy_net.children()
    assert [m.out_features for m in layers if isinstance(m, torch.nn.Linear)] == meta["net_arch"]
    # trav-env's agent of it is SB3's policy on the observations normalised by obs_rms
    loaded = load_policy("bc", policy.path)
    env = gym.make(f"trav_env:{policy.env_id}", terrain_seeds="val", **policy.env_kwargs)
    rms = loaded.agent.obs_rms
    for seed in range(20):
        observation, _ = env.reset(seed=seed)
        scaled = np.clip((observation - rms.mean) / np.sqrt(rms.var + 1e-8), -10, 10)
        expected, _ = model.predict(scaled.astype(np.float32), deterministic=True)
        action, _ = loaded.agent.predict(observation, deterministic=True)
        assert np.asarray(action).tobytes() == expected.tobytes()


@pytest.mark.parametrize("policy", POLICIES, ids=_ids(POLICIES))
def test_a_shipped_policy_names_the_commit_it_trained_with(policy):
    assert re.fullmatch(r"[0-9a-f]{40}", policy.commit), policy.commit
    if policy.kind == "bc":
        return
    record = json.loads((policy.path.parent / "run.json").read_text())
    if "commit" in record:  # recorded by the run: the index says the same, clean or not
        assert record["commit"].removesuffix("+dirty") == policy.commit


def test_the_cloned_policys_record_is_its_index_command():
    (policy,) = [p for p in POLICIES if p.kind == "bc"]
    with zipfile.ZipFile(policy.path) as archive:
        meta = pickle.loads(archive.read("meta.pkl"))
    command = _parse(policy.command, "imitate", imitate_command.add_arguments)
    assert (command.env, command.expert, command.episodes, command.dagger_rounds) == (
        meta["env_id"],
        meta["expert"],
        meta["episodes"],
        meta["dagger_rounds"],
    )
    assert meta["env_kwargs"] == policy.env_kwargs


def _package_data() -> set[Path]:
    """The files of ``training/`` that pyproject's package-data puts in the wheel."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    folder = ROOT / config["package-dir"]["trav_env.training"]
    return {
        p.resolve()
        for pattern in config["package-data"]["trav_env.training"]
        for p in folder.glob(pattern)
        if p.is_file()
    }


def test_every_file_a_shipped_record_names_is_package_data():
    shipped = _package_data()
    named = {POLICIES_DIR / "index.json"}
    for policy in POLICIES:
        named.add(policy.path)
        if policy.kind == "bc":
            continue
        folder = policy.path.parent
        record = json.loads((folder / "run.json").read_text())
        named |= {folder / "run.json", folder / "vecnormalize.pkl"}
        named |= {folder / policy.env_id / n for n in ("args.yml", "config.yml")}
        named.add(HYPERPARAMS_DIR / record["hyperparams"])
        config = _parse(policy.command, "train", train_command.add_arguments).config
        if config is not None:
            named.add(HYPERPARAMS_DIR / config)
    missing = sorted(str(p) for p in named if p.resolve() not in shipped)
    assert not missing


# --- slim_model, on small freshly trained models -------------------------------------


@pytest.fixture(scope="module", params=["ppo", "sac"])
def trained(request, tmp_path_factory):
    """``(class, zip path)`` of a model trained a few steps (its optimizers have moments)."""
    env = gym.make("Pendulum-v1")
    kwargs = {"policy_kwargs": {"net_arch": [16, 16]}, "seed": 0, "device": "cpu"}
    if request.param == "ppo":
        model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=1, **kwargs)
    else:
        model = SAC("MlpPolicy", env, buffer_size=500, learning_starts=16, batch_size=16, **kwargs)
    model.learn(128)
    path = tmp_path_factory.mktemp(request.param) / "model.zip"
    model.save(path)
    return type(model), path


def _observations(n: int = 200) -> np.ndarray:
    space = gym.make("Pendulum-v1").observation_space
    space.seed(0)
    return np.array([space.sample() for _ in range(n)])


def test_slimming_keeps_predictions_bitwise_and_drops_the_moments(trained, tmp_path):
    cls, path = trained
    slim = tmp_path / "slim.zip"
    before, after = slim_model(path, slim)
    assert before == path.stat().st_size and after == slim.stat().st_size
    assert after < 0.6 * before
    full, lean = cls.load(path, device="cpu"), cls.load(slim, device="cpu")
    # the full model has moments to drop; the slim one's optimizers are fresh ones
    full_opt, lean_opt = _optimizers(full), _optimizers(lean)
    assert full_opt.keys() == lean_opt.keys() and full_opt
    assert all(o.state_dict()["state"] for o in full_opt.values())
    assert all(not o.state_dict()["state"] for o in lean_opt.values())
    for name, optimizer in full_opt.items():
        assert optimizer.state_dict()["param_groups"] == lean_opt[name].state_dict()["param_groups"]
    weights, kept = full.policy.state_dict(), lean.policy.state_dict()
    assert weights.keys() == kept.keys()
    assert all(torch.equal(weights[k], kept[k]) for k in weights)
    obs = _observations()
    assert np.array_equal(
        full.predict(obs, deterministic=True)[0], lean.predict(obs, deterministic=True)[0]
    )
    assert (lean.num_timesteps, lean._n_updates) == (full.num_timesteps, full._n_updates)
    assert full._last_obs is not None and lean._last_obs is None
    assert lean.tensorboard_log is None
    with zipfile.ZipFile(slim) as archive:
        data = json.loads(archive.read("data"))
    assert not set(ROLLOUT_STATE) & set(data)


def test_a_slim_model_trains_on(trained, tmp_path):
    cls, path = trained
    slim = tmp_path / "slim.zip"
    slim_model(path, slim)
    model = cls.load(slim, env=gym.make("Pendulum-v1"), device="cpu")
    steps = model.num_timesteps
    model.learn(64, reset_num_timesteps=False)
    assert model.num_timesteps >= steps + 64
    assert all(o.state_dict()["state"] for o in _optimizers(model).values())


def test_slimming_in_place_is_idempotent(trained, tmp_path):
    _, path = trained
    copy = tmp_path / "model.zip"
    copy.write_bytes(path.read_bytes())
    first = slim_model(copy)
    once = copy.read_bytes()
    assert slim_model(copy) == (first[1], first[1])
    assert copy.read_bytes() == once
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.zip"]


def test_slimming_a_missing_or_foreign_file_is_a_value_error(trained, tmp_path):
    _, path = trained
    with pytest.raises(ValueError, match="no model zip at"):
        slim_model(tmp_path / "absent.zip")
    text = tmp_path / "notes.zip"
    text.write_text("not a zip")
    with pytest.raises(ValueError, match=r"notes\.zip: not a readable model zip"):
        slim_model(text)
    assert text.read_text() == "not a zip"
    other = tmp_path / "other.zip"
    with zipfile.ZipFile(other, "w") as archive:
        archive.writestr("weights.bin", b"\0" * 8)
    with pytest.raises(ValueError, match=r"other\.zip: not a Stable-Baselines3 model zip"):
        slim_model(other)
    truncated = tmp_path / "truncated.zip"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(ValueError, match=r"truncated\.zip"):
        slim_model(truncated)
    with pytest.raises(ValueError, match="is a folder"):
        slim_model(path, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "notes.zip",
        "other.zip",
        "truncated.zip",
    ]


@pytest.mark.parametrize("policy", POLICIES, ids=_ids(POLICIES))
def test_a_shipped_policy_loads_in_one_call_with_its_env(policy):
    """``load_policy(name)``: the agent with its normalisation, and an env for a split with
    the index's observation settings and none of the training-only ones."""
    loaded = load_policy(policy.name)
    assert loaded.agent.name == policy.name
    if (policy.path.parent / "vecnormalize.pkl").is_file():
        assert loaded.agent.obs_rms is not None
    with pytest.raises(ValueError, match="split"):
        loaded.make_env("nope")
    if policy.env_id.startswith("TravTrack"):
        return  # its env plans a reference at reset: scored by the demo and the evaluation tests
    env = loaded.make_env("test")
    config = env.unwrapped.config
    assert config["terrain_seeds"] == SPLITS["test"] and config["episode_pool"] is None
    for key, value in policy.env_kwargs.items():
        assert config[key] == value, key
    loaded.check_env(env)
    observation, info = env.reset(seed=0)
    loaded.agent.reset(env, info)
    action, _ = loaded.agent.predict(observation, deterministic=True)
    assert env.action_space.contains(np.asarray(action, dtype=env.action_space.dtype))


def test_an_unknown_shipped_name_lists_the_shipped_ones():
    with pytest.raises(ValueError, match=r"sac-geo-control1\.5-travnav"):
        load_policy("no-such-policy")
