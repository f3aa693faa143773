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

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from trav_env.maps import DEFAULT_PERLIN_SCALE, Terrain, TraversabilityMap, check_bounds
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
    p = None
    if not isinstance(point, (str, bytes)):
        try:  # numbers only: no strings ("1"), None, booleans or ragged nested lists
            raw = np.asarray(point)
            if raw.dtype.kind in "iuf":
                p = raw.astype(float)
        except (TypeError, ValueError, OverflowError):
            pass
    if p is None or p.shape != (3,) or not np.all(np.isfinite(p)):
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
    terrain_bank: int = 0,
) -> Scenario:
    """Draw a solvable scenario.

    The terrain is a :class:`~trav_env.maps.PerlinTerrain` with ``terrain_seed``, or else one
    drawn by
    ``rng`` from ``terrain_seeds`` (a range or a list; default ``[0, 2^31 - 1)``), a new
    one on each retry. Start and goal are grid nodes
    with ``T < tau0``, at least ``border_margin`` metres inside the bounds and
    ``min_distance`` metres apart, in the same 4-connected component of the
    nodes with ``T < tau1 - epsilon``; headings are uniform in ``[-pi, pi)``.
    ``terrain_bank > 0`` takes the maps from :meth:`TraversabilityMap.perlin_bank` of that
    size, so a terrain drawn again is not made anew (the scenario is the same bitwise).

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
        try:
            valid = math.isfinite(value) and value >= 0
        except (TypeError, OverflowError):  # not a number; an integer beyond float's range
            valid = False
        if not valid:
            raise ValueError(f"{name} must be a non-negative number, got {value!r}")
    if isinstance(max_tries, bool) or not isinstance(max_tries, (int, np.integer)) or max_tries < 1:
        raise ValueError(f"max_tries must be a positive integer, got {max_tries!r}")
    bounds = check_bounds(bounds)  # a tuple: hashable, a bank's key
    make_map = (
        TraversabilityMap.perlin_bank(terrain_bank) if terrain_bank else TraversabilityMap.perlin
    )
    rng = np.random.default_rng(rng)
    seeds = range(0, 2**31 - 1) if terrain_seeds is None else terrain_seeds
    if len(seeds) == 0:
        raise ValueError("terrain_seeds must not be empty")
    for _ in range(max_tries):
        seed = int(seeds[int(rng.integers(len(seeds)))]) if terrain_seed is None else terrain_seed
        traversability_map, terrain = make_map(
            octaves=octaves, seed=seed, h=h, bounds=bounds, scale=scale
        )
        x, y = traversability_map.x, traversability_map.y
        b = traversability_map.bounds
        m = border_margin
        draws = rng.random(2)
        si, sj, gi, gj = _draw_endpoints(
            traversability_map.values,
            x,
            y,
            tau0,
            tau1 - epsilon,
            (b[0] + m, b[1] - m, b[2] + m, b[3] - m),
            min_distance,
            draws[0],
            draws[1],
        )
        if si >= 0:
            headings = rng.uniform(-math.pi, math.pi, size=2)
            start = np.array([x[si], y[sj], headings[0]])
            goal = np.array([x[gi], y[gj], headings[1]])
            return Scenario(terrain, traversability_map, start, goal, f"random-{seed}")
        if terrain_seed is not None:
            break
    raise RuntimeError(
        f"no start/goal pair at least {min_distance} m apart on connected free ground "
        f"(T < tau1 - epsilon = {tau1 - epsilon:.6g}) after {max_tries} terrains; relax "
        "min_distance, tau0, epsilon or border_margin"
    )


@numba.njit(cache=True)
def _draw_endpoints(
    values: NDArray[np.float64],
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    tau0: float,
    free_below: float,
    inner: tuple[float, float, float, float],
    min_distance: float,
    draw_start: float,
    draw_goal: float,
) -> tuple[int, int, int, int]:
    """Grid indices ``(si, sj, gi, gj)`` of a start and a goal (``-1`` each if none).

    The candidates are the nodes with ``T < tau0`` inside ``inner = (x_lo, x_hi, y_lo,
    y_hi)``. The start is the candidate at ``draw_start`` in ``[0, 1)`` of their scan
    order; the goal, the one at ``draw_goal`` among the candidates at least
    ``min_distance`` metres from it in its 4-connected component of the nodes with ``T <
    free_below`` (flood-filled from the start)."""
    nx, ny = values.shape
    # the inner box's index ranges (the axes increase)
    i_lo, i_hi, j_lo, j_hi = nx, -1, ny, -1
    for i in range(nx):
        if inner[0] <= x[i] <= inner[1]:
            i_lo, i_hi = min(i_lo, i), max(i_hi, i)
    for j in range(ny):
        if inner[2] <= y[j] <= inner[3]:
            j_lo, j_hi = min(j_lo, j), max(j_hi, j)
    # nodes as flat indices of the grid padded by one blocked node each side, so the
    # flood fill needs no bounds checks
    w = ny + 2
    candidates = np.empty(max(0, (i_hi - i_lo + 1) * (j_hi - j_lo + 1)), np.int64)
    count = 0
    for i in range(i_lo, i_hi + 1):
        for j in range(j_lo, j_hi + 1):
            if values[i, j] < tau0:
                candidates[count] = (i + 1) * w + j + 1
                count += 1
    if count < 2:
        return -1, -1, -1, -1
    start = candidates[min(int(draw_start * count), count - 1)]
    free, reached = 1, 2  # node states; 0: blocked
    state = np.zeros((nx + 2) * w, np.uint8)
    for i in range(nx):
        row = (i + 1) * w + 1
        for j in range(ny):
            if values[i, j] < free_below:
                state[row + j] = free
    stack = np.empty(nx * ny + 1, np.int64)
    state[start] = reached
    stack[0] = start
    top = 1
    while top > 0:
        top -= 1
        k = stack[top]
        for m in (k + w, k - w, k + 1, k - 1):
            if state[m] == free:
                state[m] = reached
                stack[top] = m
                top += 1
    si, sj = start // w - 1, start % w - 1
    min_squared = min_distance * min_distance
    far = 0  # the goal candidates, in scan order, packed at the front
    for c in range(count):
        k = candidates[c]
        if state[k] == reached:
            i, j = k // w - 1, k % w - 1
            if (x[i] - x[si]) ** 2 + (y[j] - y[sj]) ** 2 >= min_squared:
                candidates[far] = k
                far += 1
    if far == 0:
        return -1, -1, -1, -1
    goal = candidates[min(int(draw_goal * far), far - 1)]
    return si, sj, goal // w - 1, goal % w - 1
