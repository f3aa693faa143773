"""Named, disjoint terrain-seed splits and the seeded scenario suites built on them.

Policies are trained on ``train`` terrains, selected on ``val`` ones and scored on
``test`` ones; ``holdout`` is a fourth range, kept for a final check of a study's results
on scenarios no choice was made on (1,000 episodes in the package's results). The seed
ranges never overlap, so no scored terrain is ever trained on. A *suite* fixes each
episode's scenario by its index alone: episode ``i`` of suite ``s`` is the env's
``reset(seed=i)`` with ``terrain_seeds=s`` and no ``episode_pool`` (its terrain seed drawn
from the split by the reset's generator), the same for every agent, worker and backend.
``paper`` is the paper's scenario at its four final times.

The DEM splits ``dem-train``, ``dem-val`` and ``dem-test`` are windows of real elevation
data from disjoint bands of the tiles (:mod:`trav_env.dem`): their suites are alike,
episode ``i`` of ``dem-test`` the env's ``reset(seed=i)`` with ``terrain_seeds="dem-test"``.
"""

from __future__ import annotations

from typing import Any

from trav_env.paper import PAPER

__all__ = [
    "DEM_SPLITS",
    "SPLITS",
    "SUITES",
    "split_seeds",
    "suite_episode",
    "validation_terrains",
]

#: Terrain seeds of each split.
SPLITS: dict[str, range] = {
    "train": range(0, 2**31),
    "val": range(2**31, 2**31 + 2**24),
    "test": range(2**32, 2**32 + 2**24),
    "holdout": range(2**33, 2**33 + 2**24),
}
#: The splits of the real-terrain family (:mod:`trav_env.dem`): disjoint bands of DEM tiles.
DEM_SPLITS = ("dem-train", "dem-val", "dem-test")
#: Suites of the evaluation: the splits, ``paper`` and the DEM splits.
SUITES = (*SPLITS, "paper", *DEM_SPLITS)


def split_seeds(name: str) -> range:
    """The terrain seeds of split ``name``; ValueError naming the valid ones otherwise."""
    if name not in SPLITS:
        raise ValueError(f"unknown seed split {name!r}; splits are {sorted(SPLITS)}")
    return SPLITS[name]


#: The validation split of each training split.
_VALIDATION = {"train": "val", "dem-train": "dem-val"}


def validation_terrains(terrain_seeds: Any) -> str:
    """The ``terrain_seeds`` a policy trained on ``terrain_seeds`` is selected on: ``val``
    for the Perlin ``train`` split (and for anything that is not a named split, such as a
    seed list), ``dem-val`` for ``dem-train``, and each part's for a mix
    (``"train+dem-train"`` gives ``"val+dem-val"``)."""
    if not isinstance(terrain_seeds, str):
        return "val"
    parts = [_VALIDATION.get(part, "val") for part in terrain_seeds.split("+")]
    return "+".join(dict.fromkeys(parts))


def suite_episode(suite: str, index: int) -> tuple[dict[str, Any], int]:
    """``(env config overrides, reset seed)`` of episode ``index`` of ``suite``.

    Raises:
        ValueError: for an unknown suite or an index out of its range (``paper`` has
            one episode per final time of the paper).
    """
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise ValueError(f"episode index must be a non-negative integer, got {index!r}")
    if suite == "paper":
        if index >= len(PAPER.final_times):
            raise ValueError(
                f"suite 'paper' has {len(PAPER.final_times)} episodes (tf = "
                f"{', '.join(f'{t:g}' for t in PAPER.final_times)} s), got index {index}"
            )
        return {"scenario": "paper", "final_time": PAPER.final_times[index]}, 0
    if suite not in DEM_SPLITS:
        split_seeds(suite)
    # episode i is reset(seed=i) itself, whatever training pool a policy's config names
    return {
        "scenario": "random",
        "terrain_seeds": suite,
        "episode_pool": None,
        "terrain_bank": 0,
        "dem_path": None,
    }, index
