"""Geodesic distance to a goal across a map: the shortest path length through free ground.

:func:`geodesic_distance` runs Dijkstra's algorithm on the map's 8-connected grid (edges
``h`` and ``h sqrt 2`` metres between nodes that are both free, ``T <= blocked_above``),
from the nodes of the goal's cell (each at its straight-line distance to the goal), so that
the field is the length of the shortest grid path to the goal. Blocked nodes take their
nearest free neighbour's distance plus the step to it (the robot may stand on them
between ``tau1 - epsilon`` and ``tau1``); nodes that cannot reach the goal take the largest
finite distance plus the domain's diagonal. The environments use it as the potential of
their progress reward (``progress_metric="geodesic"``): progress around an obstacle is
progress, unlike the straight-line distance (Habitat's PointNav reward is built alike).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from trav_env.maps import TraversabilityMap, bilinear

__all__ = ["geodesic_distance", "geodesic_length", "map_geodesic_field"]

_SQRT2 = float(np.sqrt(2.0))


@numba.njit(cache=True)
def _push(
    keys: NDArray[np.float64], items: NDArray[np.int64], size: int, key: float, item: int
) -> int:
    """Push ``(key, item)`` on the binary min-heap ``keys[:size], items[:size]``; new size."""
    c = size
    while c > 0:
        parent = (c - 1) >> 1
        if keys[parent] <= key:
            break
        keys[c], items[c] = keys[parent], items[parent]
        c = parent
    keys[c], items[c] = key, item
    return size + 1


@numba.njit(cache=True)
def _pop(keys: NDArray[np.float64], items: NDArray[np.int64], size: int) -> int:
    """Remove the heap's top (read ``keys[0], items[0]`` first); the new size."""
    size -= 1
    if size > 0:
        key, item, c = keys[size], items[size], 0
        while True:
            child = 2 * c + 1
            if child >= size:
                break
            if child + 1 < size and keys[child + 1] < keys[child]:
                child += 1
            if keys[child] >= key:
                break
            keys[c], items[c] = keys[child], items[child]
            c = child
        keys[c], items[c] = key, item
    return size


@numba.njit(cache=True)
def geodesic_distance(
    values: NDArray[np.float64],
    x0: float,
    y0: float,
    h: float,
    goal_x: float,
    goal_y: float,
    blocked_above: float,
) -> NDArray[np.float64]:
    """Geodesic distance field to ``(goal_x, goal_y)`` (module doc), shape ``values.shape``,
    metres; ``values[i, j]`` is ``T`` at ``(x0 + i h, y0 + j h)``."""
    nx, ny = values.shape
    n = nx * ny
    free = values.ravel() <= blocked_above
    distance = np.full(n, np.inf)
    done = np.zeros(n, np.bool_)
    keys = np.empty(8 * n + 4)
    items = np.empty(8 * n + 4, np.int64)
    size = 0
    gi = min(max(int(np.floor((goal_x - x0) / h)), 0), nx - 2)
    gj = min(max(int(np.floor((goal_y - y0) / h)), 0), ny - 2)
    for i in range(gi, gi + 2):
        for j in range(gj, gj + 2):
            k = i * ny + j
            if free[k]:
                distance[k] = np.hypot(x0 + i * h - goal_x, y0 + j * h - goal_y)
                size = _push(keys, items, size, distance[k], k)
    diagonal = h * _SQRT2
    while size > 0:
        d, k = keys[0], items[0]
        size = _pop(keys, items, size)
        if done[k]:
            continue
        done[k] = True
        i, j = divmod(k, ny)
        for di in range(-1, 2):
            a = i + di
            if a < 0 or a >= nx:
                continue
            for dj in range(-1, 2):
                b = j + dj
                if b < 0 or b >= ny or (di == 0 and dj == 0):
                    continue
                q = a * ny + b
                if done[q] or not free[q]:
                    continue
                candidate = d + (diagonal if di != 0 and dj != 0 else h)
                if candidate < distance[q]:
                    distance[q] = candidate
                    size = _push(keys, items, size, candidate, q)
    # blocked nodes: from their nearest free neighbour; unreachable ones: beyond everything
    largest = 0.0
    for k in range(n):
        if done[k] and distance[k] > largest:
            largest = distance[k]
    far = largest + h * np.hypot(nx - 1.0, ny - 1.0)
    out = distance.copy()
    for k in range(n):
        if done[k]:
            continue
        i, j = divmod(k, ny)
        best = far
        for di in range(-1, 2):
            for dj in range(-1, 2):
                a, b = i + di, j + dj
                if 0 <= a < nx and 0 <= b < ny and done[a * ny + b]:
                    step = diagonal if di != 0 and dj != 0 else h
                    best = min(best, distance[a * ny + b] + step)
        out[k] = best
    return out.reshape((nx, ny))


def map_geodesic_field(
    traversability_map: TraversabilityMap, goal: ArrayLike, blocked_above: float
) -> NDArray[np.float64]:
    """:func:`geodesic_distance` to ``goal`` (``(x, y, ...)``, metres) on the nodes of a
    map, through ground with ``T <= blocked_above``; shape ``traversability_map.shape``."""
    m = traversability_map
    goal_xy = np.asarray(goal, dtype=float)[:2]
    return geodesic_distance(
        m.values,
        float(m.x[0]),
        float(m.y[0]),
        m.h,
        float(goal_xy[0]),
        float(goal_xy[1]),
        blocked_above,
    )


def geodesic_length(
    traversability_map: TraversabilityMap,
    start: ArrayLike,
    goal: ArrayLike,
    blocked_above: float,
) -> float:
    """Length of the shortest path from ``start`` to ``goal`` (``(x, y, ...)``, metres)
    through ground with ``T <= blocked_above``: the geodesic field to the goal
    (:func:`map_geodesic_field`) interpolated bilinearly at the start, metres.

    The grid path is 8-connected, so the length is at most about 8 % above the shortest
    continuous path (4 % on average over headings); it is exact along the grid's axes and
    diagonals.
    """
    m = traversability_map
    start_xy = np.asarray(start, dtype=float)[:2]
    field = map_geodesic_field(m, goal, blocked_above)
    return float(bilinear(field, m.x, m.y, start_xy[0], start_xy[1]))
