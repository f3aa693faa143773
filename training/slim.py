"""Stable-Baselines3 model zips in the smallest form SB3's own loader accepts.

A model saved by SB3 (``model.save``) holds, besides the network weights, each optimizer's
state: Adam's two moment estimates per weight, twice the size of the weights they belong
to. Prediction needs none of it, but ``BaseAlgorithm.load`` requires an entry for every
optimizer. :func:`slim_model` rewrites a zip for shipping and inference:

- ``policy.pth`` (every network: for SAC the actor, the critic and the target critic) and
  ``pytorch_variables.pth`` (SAC's entropy coefficient) are copied byte for byte, so the
  loaded model predicts bitwise the same actions;
- each optimizer (``policy.optimizer.pth``, ``actor.optimizer.pth``,
  ``critic.optimizer.pth``, ``ent_coef_optimizer.pth``...) keeps its ``param_groups``
  (learning rate, betas, epsilon...) and loses its per-weight ``state``: the state of a
  freshly made optimizer. Training resumed from a slim zip restarts Adam's moments;
- the rollout state kept in ``data`` (the last observations of the training envs and the
  last 100 episodes' returns and successes) is dropped, and ``tensorboard_log`` (a folder of
  the training machine) is set to ``None``, SB3's defaults for a new model; the
  hyperparameters, spaces, policy class and step counts stay.

A SAC zip of the shipped policies goes from 4.0 MB to 1.8 MB, a PPO zip from 0.74 MB to
0.25 MB. Only the standard library and torch (the ``train`` extra) are needed, not the
algorithm: any SB3 or sb3-contrib algorithm's zip is handled the same way.

An SBX zip (the ``jax`` extra) pickles its whole policy, flax train states with their optax
optimizer states, into ``data``. It is loaded with its SBX algorithm, every train state's
optimizer state is set to its initial value (``tx.init(params)``: zeros, which compress to
nothing), the model's ``actor``/``qf`` entries become the policy's own modules, the rollout
state is dropped as above, and the members are written deflated: an SBX SAC zip goes from
11.3 MB to 3.8 MB, predicting bitwise the same actions. An SBX zip whose optimizer states
are initial and which has no rollout state is left as it is.
"""

from __future__ import annotations

import io
import json
import pickle
import zipfile
from pathlib import Path

from trav_env.fileio import atomic_write, check_writable_file
from trav_env.training.extras import require

__all__ = ["ROLLOUT_STATE", "slim_model"]

#: The entries of a model's ``data`` that only an interrupted ``learn`` uses (SB3 sets
#: them again when training starts).
ROLLOUT_STATE = (
    "_last_obs",
    "_last_original_obs",
    "_last_episode_starts",
    "ep_info_buffer",
    "ep_success_buffer",
)


def _is_optimizer_state(obj: object) -> bool:
    return isinstance(obj, dict) and set(obj) == {"state", "param_groups"}


def slim_model(path: str | Path, out: str | Path | None = None) -> tuple[int, int]:
    """Write the slim form (module doc) of the SB3 model zip ``path`` to ``out`` (default:
    ``path`` itself); returns the sizes before and after, in bytes.

    The file is written atomically: on any error the original stays as it was. Slimming a
    slim zip changes nothing.

    Raises:
        ValueError: naming the file, if it is missing or not an SB3 model zip, or if
            ``out`` is a folder or in a folder that cannot be written.
        MissingExtraError: without the ``train`` extra (torch).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no model zip at {str(path)!r}")
    target = path if out is None else check_writable_file(out, "slim model output")
    require("train", f"slimming {path}")
    import torch

    members: list[tuple[zipfile.ZipInfo, bytes]] = []
    try:
        with zipfile.ZipFile(path) as archive:
            infos = archive.infolist()
            names = [info.filename for info in infos]
            if "data" in names and "policy.pth" not in names and _is_sbx(archive.read("data")):
                return _slim_sbx(path, target)
            if "data" not in names or "policy.pth" not in names:
                raise ValueError(
                    f"{path}: not a Stable-Baselines3 model zip (members {names}; "
                    "a model has 'data' and 'policy.pth')"
                )
            for info in infos:
                raw = archive.read(info)
                if info.filename == "data":
                    raw = _slim_data(raw, path)
                elif info.filename.endswith(".pth") and info.filename not in (
                    "policy.pth",
                    "pytorch_variables.pth",
                ):
                    state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
                    if _is_optimizer_state(state) and state["state"]:
                        buffer = io.BytesIO()
                        torch.save({"state": {}, "param_groups": state["param_groups"]}, buffer)
                        raw = buffer.getvalue()
                members.append((info, raw))
    except (
        zipfile.BadZipFile,
        EOFError,
        RuntimeError,
        UnicodeDecodeError,
        pickle.UnpicklingError,
    ) as err:
        raise ValueError(
            f"{path}: not a readable model zip ({type(err).__name__}: {err})"
        ) from None
    before = path.stat().st_size

    def write(handle) -> None:
        with zipfile.ZipFile(handle, "w") as archive:
            for info, raw in members:
                archive.writestr(info, raw)

    atomic_write(target, write)
    return before, target.stat().st_size


def _slim_data(raw: bytes, path: Path) -> bytes:
    """The ``data`` member (SB3's JSON) without :data:`ROLLOUT_STATE` and its TensorBoard
    folder."""
    try:
        data = json.loads(raw.decode())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: its 'data' member is not SB3's JSON ({err})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: its 'data' member is not SB3's JSON object")
    if not any(key in data for key in ROLLOUT_STATE) and data.get("tensorboard_log") is None:
        return raw  # already slim: the bytes stay as they are
    for key in ROLLOUT_STATE:
        data.pop(key, None)
    if "tensorboard_log" in data:
        data["tensorboard_log"] = None
    return json.dumps(data, indent=4).encode()


def _is_sbx(raw: bytes) -> bool:
    """Whether SB3's JSON ``raw`` is an SBX model's (its policy class in a ``sbx`` module)."""
    try:
        module = json.loads(raw.decode())["policy_class"]["__module__"]
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError):
        return False
    return isinstance(module, str) and module.split(".")[0] == "sbx"


def _train_states(model: object) -> list[tuple[object, str]]:
    """``(owner, attribute)`` of every flax train state of an SBX model and its policy."""
    from flax.training.train_state import TrainState

    owners = (model, model.policy)  # type: ignore[attr-defined]
    return [
        (owner, name)
        for owner in owners
        for name, value in vars(owner).items()
        if isinstance(value, TrainState)
    ]


def _slim_sbx(path: Path, target: Path) -> tuple[int, int]:
    """The slim form of the SBX model zip ``path`` (module doc), written to ``target``."""
    require("jax", f"slimming the SBX model {path}")
    import jax
    import numpy as np

    from trav_env.training.hyperparams import LIBRARY_ALGORITHMS, algorithm_class
    from trav_env.training.policies import saved_algorithm

    kind = saved_algorithm(path)
    if kind is None or kind not in LIBRARY_ALGORITHMS["sbx"]:
        raise ValueError(f"{path}: an SBX zip of no algorithm SBX has (policy kind {kind!r})")
    model = algorithm_class(kind, "sbx").load(path, device="cpu")
    states = _train_states(model)
    initial = {
        (id(owner), name): getattr(owner, name).tx.init(getattr(owner, name).params)
        for owner, name in states
    }
    fresh = all(
        all(
            np.array_equal(a, b)
            for a, b in zip(
                jax.tree_util.tree_leaves(getattr(owner, name).opt_state),
                jax.tree_util.tree_leaves(initial[(id(owner), name)]),
                strict=True,
            )
        )
        for owner, name in states
    )
    rollout = any(getattr(model, key, None) is not None for key in ROLLOUT_STATE)
    before = path.stat().st_size
    if fresh and not rollout and model.tensorboard_log is None:
        if target != path:
            raw = path.read_bytes()
            atomic_write(target, lambda handle: handle.write(raw))
        return before, target.stat().st_size
    for owner, name in states:
        setattr(owner, name, getattr(owner, name).replace(opt_state=initial[(id(owner), name)]))
    for module in ("actor", "qf", "vf"):
        if hasattr(model, module) and hasattr(model.policy, module):
            setattr(model, module, getattr(model.policy, module))
    for key in ROLLOUT_STATE:
        setattr(model, key, None)
    model.tensorboard_log = None
    buffer = io.BytesIO()
    model.save(buffer)
    with zipfile.ZipFile(io.BytesIO(buffer.getvalue())) as archive:
        members = [(info.filename, archive.read(info)) for info in archive.infolist()]

    def write(handle) -> None:
        with zipfile.ZipFile(handle, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            for name, raw in members:
                archive.writestr(name, raw)

    atomic_write(target, write)
    return before, target.stat().st_size
