"""The reference policies shipped with the package, in ``training/reference_policies``.

Each is listed in the folder's ``index.json`` with its kind (``ppo``, ``sac``, ``bc``...),
its path (a ``trav-env train`` run folder or a cloned-policy zip, relative to the folder),
its env and env configuration, the command that trained it, the git commit of the source
it trained with and the steps of the shipped model (its library is its run record's); the
folder's README gives the commands and their scores. ``trav-env evaluate --agents NAME``
scores one by its index name (``sac-travnav``), labelled by that name; ``trav-env demo``
scores them all.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["POLICIES_DIR", "ShippedPolicy", "shipped_policies"]

#: Where the reference policies are.
POLICIES_DIR = Path(__file__).resolve().parent / "reference_policies"


@dataclass(frozen=True)
class ShippedPolicy:
    """A reference policy: its index ``name`` names it as an agent of ``trav-env evaluate``."""

    name: str
    kind: str
    path: Path
    env_id: str
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    command: str = ""
    #: The git commit of the source the policy was trained with.
    commit: str = ""
    #: The library it was trained with and loads with: ``sb3``, or ``sbx`` (the ``jax``
    #: extra), as the ``run.json`` beside the model records it.
    library: str = "sb3"
    #: The environment steps the shipped model was trained for (the run's last, or its
    #: checkpoint selected on ``val``); None for a cloned policy.
    steps: int | None = None


def shipped_policies(folder: Path = POLICIES_DIR) -> list[ShippedPolicy]:
    """The policies of ``folder/index.json`` (none if there is no index).

    Raises:
        ValueError: naming the index, when it is malformed or names a missing file.
    """
    index = folder / "index.json"
    if not index.is_file():
        return []
    try:
        entries = json.loads(index.read_text())
        policies = [
            ShippedPolicy(
                name=str(e["name"]),
                kind=str(e["kind"]),
                path=folder / e["path"],
                env_id=str(e["env_id"]),
                env_kwargs=dict(e.get("env_kwargs", {})),
                command=str(e.get("command", "")),
                commit=str(e.get("commit", "")),
                library=_library(folder / e["path"]),
                steps=None if e.get("steps") is None else int(e["steps"]),
            )
            for e in entries
        ]
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{index}: malformed index of reference policies ({err})") from None
    missing = [str(p.path) for p in policies if not p.path.exists()]
    if missing:
        raise ValueError(f"{index}: names missing files {missing}")
    return policies


def _library(model: Path) -> str:
    """The library of the run record beside ``model`` (``sb3`` for a record that names
    none, as runs before SBX, and for a cloned policy, which has no record)."""
    record = model.parent / "run.json"
    if not record.is_file():
        return "sb3"
    return str(json.loads(record.read_text()).get("library", "sb3"))
