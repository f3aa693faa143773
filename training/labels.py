"""Short, unique labels of the agents of one evaluation, for its tables, files and plots.

An agent is named on the command line as ``scvx`` (a classical agent), ``kind:PATH`` (a
trained policy), a shipped policy's index name (``sac-travnav``), or any of these as
``NAME=AGENT`` to give it the label ``NAME``. Without a ``NAME``, a classical agent and a
shipped policy are labelled by their names and ``kind:PATH`` by its kind and the last part
of its path that tells runs apart: the run folder (``sac:TravNav-v1_2``), or the zip's
stem (``bc:bc-travnav``); a zip named after its env or ``best_model`` keeps its folder's
name (``ppo:ppo-travnav``, ``ppo:TravNav-v1_2/best_model``). Two such labels that
coincide take more of their paths (``sac:a/TravNav-v1_1``, ``sac:b/TravNav-v1_1``).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

__all__ = ["LABEL_PATTERN", "MAX_LABEL", "expand_path", "path_label", "split_label"]

#: What a ``NAME`` of ``NAME=AGENT`` may be: a letter or digit, then letters, digits and
#: ``_ . + - @`` (``sac+safe@0.02``).
LABEL_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+@-]*")
#: Labels are at most this many characters (tables and plots stay readable).
MAX_LABEL = 40
#: The stem of a model zip named after its env (``TravNav-v1.zip``).
_ENV_STEM = re.compile(r"[A-Za-z][A-Za-z0-9]*-v\d+")


def split_label(text: str) -> tuple[str | None, str]:
    """``(NAME, AGENT)`` of ``NAME=AGENT``, ``(None, text)`` of an agent without a name.

    A ``=`` after a ``:`` or ``/`` belongs to a path (``ppo:runs/a=b``).

    Raises:
        ValueError: naming ``text``, for an empty or malformed ``NAME`` or an empty ``AGENT``.
    """
    name, sep, agent = text.partition("=")
    if not sep or ":" in name or "/" in name:
        return None, text
    if not LABEL_PATTERN.fullmatch(name) or len(name) > MAX_LABEL:
        raise ValueError(
            f"{text!r}: a label NAME of NAME=AGENT is 1 to {MAX_LABEL} letters, digits and "
            f"'_.+-@', starting with a letter or digit, got {name!r}"
        )
    if not agent:
        raise ValueError(f"{text!r}: give the agent after the label, NAME=AGENT")
    return name, agent


def expand_path(text: str) -> Path:
    """``text`` as a path with ``~`` and ``~user`` expanded.

    Raises:
        ValueError: naming ``text``, when the home folder it names is unknown.
    """
    try:
        return Path(text).expanduser()
    except RuntimeError:  # pathlib: "Could not determine home directory."
        raise ValueError(f"{text!r}: no such home folder") from None


def path_label(kind: str, path: Path, parts: int = 1) -> str:
    """``kind:TAIL``, ``TAIL`` the last ``parts`` meaningful parts of the absolute ``path``
    (module doc)."""
    tail = list(Path(os.path.abspath(path)).parts[1:]) or ["root"]
    if tail[-1].endswith(".zip"):
        stem = tail[-1][: -len(".zip")]
        if _ENV_STEM.fullmatch(stem) and len(tail) > 1:
            tail.pop()
        else:
            tail[-1] = stem
    if tail[-1] == "best_model":
        parts = max(parts, 2)
    return f"{kind}:{'/'.join(tail[-parts:])}"
