"""Scenarios: a terrain, its map, a start and a goal.

:func:`paper_scenario` is the set-up of the paper's section V; :func:`random_scenario`
is the generator behind ``TravNav-v1``'s ``scenario="random"``: every scenario it
returns is solvable on the grid (start and goal on free ground, connected through
ground below ``tau1 - epsilon``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from trav_env.maps import DEFAULT_PERLIN_SCALE, Terrain, TraversabilityMap
from trav_env.paper import PAPER

__all__ = [
    "Scenario",
    "check_endpoint",
    "paper_scenario",
    "random_scenario",
]


@dataclass(frozen=True, eq=False)
class Scenario:
    """A navigation problem.

    Attributes:
        terrain: the true traversability field the robot drives on.
        map: its sampling on the grid, what planners and policies perceive.
        start: ``(x, y, theta)`` in metres and radians, shape ``(3,)``.
        goal: ``(x, y, theta)``, shape ``(3,)``.
        name: a label (``"paper"``, ``"random-<seed>"``, ``"custom"``).
    """

    terrain: Terrain
    map: TraversabilityMap
    start: NDArray[np.float64]
    goal: NDArray[np.float64]
    name: str = "custom"


def check_endpoint(
    point: ArrayLike, terrain: Terrain, bounds: ArrayLike, tau1: float, label: str
) -> NDArray[np.float64]:
    """Validate a start or goal ``(x, y, theta)``: finite, in bounds, outside the NTA.

    Returns it as a float array of shape ``(3,)``; raises :class:`ValueError` naming
    ``label`` and the bad value otherwise.
    """
    p = np.asarray(point, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{label} must be 3 finite numbers (x, y, theta), got {point!r}")
    b = tuple(float(v) for v in bounds)
    if not (b[0] <= p[0] <= b[1] and b[2] <= p[1] <= b[3]):
        raise ValueError(f"{label} ({p[0]:g}, {p[1]:g}) is outside the map bounds {b}")
    t = terrain.value_at(float(p[0]), float(p[1]))
    if t > tau1:
        raise ValueError(
            f"{label} ({p[0]:g}, {p[1]:g}) is in the non-traversable area: "
            f"T = {t:.3f} > tau1 = {tau1:g}"
        )
    return p


def paper_scenario(h: float = PAPER.h, **terrain_kwargs: Any) -> Scenario:
    """The paper's map (octaves 4, seed 10, [-7.5, 7.5]^2), start (-4, -7, 0) and goal (4, 5, 0)."""
    traversability_map, terrain = TraversabilityMap.perlin(
        octaves=PAPER.octaves, seed=PAPER.seed, h=h, bounds=PAPER.bounds, **terrain_kwargs
    )
    tau1 = PAPER.tau1
    start = check_endpoint(PAPER.start, terrain, PAPER.bounds, tau1, "start")
    goal = check_endpoint(PAPER.goal, terrain, PAPER.bounds, tau1, "goal")
    return Scenario(terrain, traversability_map, start, goal, "paper")


def random_scenario(
    rng: np.random.Generator | int,
    *,
    terrain_seed: int | None = None,
    terrain_seeds: Sequence[int] | None = None,
    bounds: ArrayLike = PAPER.bounds,
    h: float = PAPER.h,
    octaves: int = PAPER.octaves,
    scale: float = DEFAULT_PERLIN_SCALE,
    tau0: float = PAPER.tau0,
    tau1: float = PAPER.tau1,
    epsilon: float = PAPER.epsilon,
    min_distance: float = 8.0,
    border_margin: float = 1.0,
    max_tries: int = 20,
) -> Scenario:
    """Draw a solvable scenario.

    The terrain is a :class:`PerlinTerrain` with ``terrain_seed``, or else one drawn by
    ``rng`` from ``terrain_seeds`` (a range or a list; default ``[0, 2^31 - 1)``), a new
    one on each retry. Start and goal are grid nodes
    with ``T < tau0``, at least ``border_margin`` metres inside the bounds and
    ``min_distance`` metres apart, in the same 4-connected component of the
    nodes with ``T < tau1 - epsilon``; headings are uniform in ``[-pi, pi)``.

    Raises:
        ValueError: for invalid thresholds, distances or ``max_tries``.
        RuntimeError: if ``max_tries`` terrains give no such pair (parameters too strict).
    """
    if not (0.0 <= tau0 < tau1 <= 1.0):
        raise ValueError(f"thresholds must satisfy 0 <= tau0 < tau1 <= 1, got {tau0!r}, {tau1!r}")
    for name, value in (
        ("epsilon", epsilon),
        ("min_distance", min_distance),
        ("border_margin", border_margin),
    ):
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a non-negative number, got {value!r}")
    if isinstance(max_tries, bool) or not isinstance(max_tries, (int, np.integer)) or max_tries < 1:
        raise ValueError(f"max_tries must be a positive integer, got {max_tries!r}")
    rng = np.random.default_rng(rng)
    seeds = range(0, 2**31 - 1) if terrain_seeds is None else terrain_seeds
    if len(seeds) == 0:
        raise ValueError("terrain_seeds must not be empty")
    for _ in range(max_tries):
        seed = int(seeds[int(rng.integers(len(seeds)))]) if terrain_seed is None else terrain_seed
        traversability_map, terrain = TraversabilityMap.perlin(
            octaves=octaves, seed=seed, h=h, bounds=bounds, scale=scale
        )
        values = traversability_map.values
        labels, _ = ndimage.label(values < tau1 - epsilon)
        gx, gy = np.meshgrid(traversability_map.x, traversability_map.y, indexing="ij")
        b = traversability_map.bounds
        inside = (
            (gx >= b[0] + border_margin)
            & (gx <= b[1] - border_margin)
            & (gy >= b[2] + border_margin)
            & (gy <= b[3] - border_margin)
        )
        candidates = np.flatnonzero((values < tau0) & inside & (labels > 0))
        if candidates.size >= 2:
            start_idx = int(rng.choice(candidates))
            same = candidates[labels.flat[candidates] == labels.flat[start_idx]]
            far = same[
                np.hypot(gx.flat[same] - gx.flat[start_idx], gy.flat[same] - gy.flat[start_idx])
                >= min_distance
            ]
            if far.size:
                goal_idx = int(rng.choice(far))
                headings = rng.uniform(-math.pi, math.pi, size=2)
                start = np.array([gx.flat[start_idx], gy.flat[start_idx], headings[0]])
                goal = np.array([gx.flat[goal_idx], gy.flat[goal_idx], headings[1]])
                return Scenario(terrain, traversability_map, start, goal, f"random-{seed}")
        if terrain_seed is not None:
            break
    raise RuntimeError(
        f"no start/goal pair at least {min_distance} m apart on connected free ground "
        f"after {max_tries} terrains; relax min_distance, tau0 or border_margin"
    )
