"""The ``info`` of a step (or reset), read from the kernel's work row: one mapping for the
single envs (a dict) and the native vector envs (a dict of arrays over the sub-envs).

A work row is the :data:`~trav_env.envs.kernel.STATE` fields then the
:data:`~trav_env.envs.kernel.INFO` fields (:func:`trav_env.envs.kernel.step`).
:data:`INFO_KEYS` names each info key's column and kind; ``previous_position`` (two
columns) and ``rewards`` (a dict of the weighted :data:`~trav_env.envs.kernel.REWARD_TERMS`)
complete it. TravTrack adds :data:`TRACKING_KEYS` and its episode's reference figures
(``episode`` below: constant during an episode).
"""

from __future__ import annotations

import operator
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from trav_env.envs.kernel import INFO, REWARD_TERMS, STATE
from trav_env.physics import EVENT_GOAL, EVENT_NTA, EVENT_OUT_OF_BOUNDS, PERIOD

__all__ = ["INFO_KEYS", "TRACKING_KEYS", "info_arrays", "info_dict"]

_I = INFO.at
_P = PERIOD.at
_S = STATE.at
_W = STATE.size  # the info's offset in a work row

#: info key -> (work row column, kind): ``"float"``, ``"flag"`` (nonzero) or an event
#: (``"goal"``, ``"nta"``, ``"out_of_bounds"``: the period's event is that one).
INFO_KEYS: dict[str, tuple[int, str]] = {
    "is_success": (_W + _I.period + _P.event, "goal"),
    "nta": (_W + _I.period + _P.event, "nta"),
    "out_of_bounds": (_W + _I.period + _P.event, "out_of_bounds"),
    "time_limit_reached": (_W + _I.truncated, "flag"),
    "speed_limit": (_W + _I.period + _P.speed_limit, "float"),
    "speed": (_W + _I.speed, "float"),
    "speed_command": (_W + _I.speed_command, "float"),
    "turn_rate": (_W + _I.turn_rate, "float"),
    "speed_excess": (_W + _I.period + _P.max_speed_excess, "float"),
    "speed_clipped_time": (_W + _I.period + _P.clipped_time, "float"),
    "speed_clip_max": (_W + _I.period + _P.max_clip, "float"),
    "traversability": (_W + _I.period + _P.traversability, "float"),
    "max_traversability": (_W + _I.period + _P.max_traversability, "float"),
    "cost_control": (_W + _I.cost_control, "float"),
    "cost_traversability": (_W + _I.cost_traversability, "float"),
    "spline_traversability": (_W + _I.spline_traversability, "float"),
    "distance_to_goal": (_W + _I.distance_to_goal, "float"),
    "time": (_S.time, "float"),
}
#: TravTrack's keys: the errors to the reference now (m, rad).
TRACKING_KEYS: dict[str, tuple[int, str]] = {
    "tracking_error": (_W + _I.tracking_error, "float"),
    "heading_error": (_W + _I.heading_error, "float"),
}
_EVENTS = {"goal": float(EVENT_GOAL), "nta": float(EVENT_NTA)}
_EVENTS["out_of_bounds"] = float(EVENT_OUT_OF_BOUNDS)
_PREVIOUS = slice(_W + _I.previous_x, _W + _I.previous_y + 1)
_REWARDS = slice(_W + _I.rewards, _W + _I.rewards + len(REWARD_TERMS))


class _Reader:
    """The dict builder of a key table: its float columns read by one itemgetter."""

    def __init__(self, keys: Mapping[str, tuple[int, str]]) -> None:
        self.floats = tuple(k for k, (_, kind) in keys.items() if kind == "float")
        self.get = operator.itemgetter(*(keys[k][0] for k in self.floats))
        self.others = tuple((k, c, kind) for k, (c, kind) in keys.items() if kind != "float")


_READERS = {False: _Reader(INFO_KEYS), True: _Reader({**INFO_KEYS, **TRACKING_KEYS})}


def info_dict(
    row: list[float], tracking: bool = False, episode: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """The ``info`` dict of a work row as a list (``work.tolist()``): every key of
    :data:`INFO_KEYS` (and :data:`TRACKING_KEYS` with ``tracking``), ``previous_position``
    ``(x, y)``, ``rewards``, then the ``episode`` entries."""
    reader = _READERS[tracking]
    info = dict(zip(reader.floats, reader.get(row), strict=True))
    for key, column, kind in reader.others:
        info[key] = row[column] != 0.0 if kind == "flag" else row[column] == _EVENTS[kind]
    info["previous_position"] = tuple(row[_PREVIOUS])
    info["rewards"] = dict(zip(REWARD_TERMS, row[_REWARDS], strict=True))
    if episode:
        info.update(episode)
    return info


def info_arrays(
    work: NDArray[np.float64],
    mask: NDArray[np.bool_],
    tracking: bool = False,
    episode: Mapping[str, NDArray[Any]] | None = None,
) -> dict[str, Any]:
    """:func:`info_dict` of every row of ``work`` ``(M, STATE.size + INFO.size)``, as arrays
    ``(M,)`` (``previous_position (M, 2)``, ``rewards`` a dict of ``(M,)``, ``episode``'s
    arrays copied), each key with gymnasium's ``_key`` mask ``mask``."""
    keys = {**INFO_KEYS, **TRACKING_KEYS} if tracking else INFO_KEYS
    infos: dict[str, Any] = {}
    for key, (column, kind) in keys.items():
        values = work[:, column]
        if kind == "float":
            infos[key] = values.copy()
        elif kind == "flag":
            infos[key] = values != 0.0
        else:
            infos[key] = values == _EVENTS[kind]
        infos[f"_{key}"] = mask
    infos["previous_position"] = work[:, _PREVIOUS].copy()
    infos["_previous_position"] = mask
    terms = work[:, _REWARDS]
    infos["rewards"] = {name: terms[:, k].copy() for k, name in enumerate(REWARD_TERMS)}
    infos["_rewards"] = mask
    for key, values in (episode or {}).items():
        infos[key] = values.copy()
        infos[f"_{key}"] = mask
    return infos
