"""Grid A* on a traversability map: 8-connected, cost = integral of ``(length_weight + T) ds``.

Nodes are the map's grid nodes ``(x[i], y[j])``; a node with ``T > forbidden_above``
is forbidden. Moves go to the 8 neighbours; a diagonal move also needs both
orthogonal neighbours it passes between to be free (no corner cutting through
forbidden ground). The cost of a move of length ``l`` between nodes ``a`` and ``b``
is ``l * (length_weight + (T_a + T_b) / 2)`` (trapezoidal rule), so the heuristic
``length_weight * euclidean distance`` is admissible and consistent and A* returns
a minimum-cost path of this graph.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trav_env.maps import TraversabilityMap

__all__ = ["NEIGHBOURS", "astar_path", "edge_cost"]

#: the 8 grid moves ``(di, dj)``
NEIGHBOURS: tuple[tuple[int, int], ...] = (
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
)


def edge_cost(length: float, t_a: float, t_b: float, length_weight: float) -> float:
    """Cost of a move of ``length`` metres between nodes of traversability ``t_a`` and ``t_b``."""
    return length * (length_weight + 0.5 * (t_a + t_b))


def _nearest_node(
    traversability_map: TraversabilityMap, point: ArrayLike, label: str
) -> tuple[int, int]:
    p = np.asarray(point, dtype=float)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{label} must be 2 finite numbers (x, y), got {point!r}")
    b = traversability_map.bounds
    if not (b[0] <= p[0] <= b[1] and b[2] <= p[1] <= b[3]):
        raise ValueError(f"{label} ({p[0]:g}, {p[1]:g}) is outside the map bounds {b}")
    h = traversability_map.h
    i = round((p[0] - b[0]) / h)
    j = round((p[1] - b[2]) / h)
    return min(max(i, 0), traversability_map.shape[0] - 1), min(
        max(j, 0), traversability_map.shape[1] - 1
    )


def astar_path(
    traversability_map: TraversabilityMap,
    start_xy: ArrayLike,
    goal_xy: ArrayLike,
    forbidden_above: float,
    *,
    length_weight: float = 1.0,
) -> NDArray[np.float64]:
    """Minimum-cost 8-connected grid path from ``start_xy`` to ``goal_xy`` (metres).

    Start and goal snap to their nearest grid nodes; the returned waypoints, shape
    ``(K, 2)`` in metres, begin at ``start_xy`` and end at ``goal_xy`` exactly, with the
    grid nodes of the path in between.

    Raises:
        ValueError: for a start or goal out of bounds or on a forbidden node, a
            non-positive ``length_weight``, or when no path exists.
    """
    if not (math.isfinite(length_weight) and length_weight > 0):
        raise ValueError(f"length_weight must be positive, got {length_weight!r}")
    values = traversability_map.values
    nx, ny = values.shape
    free = values <= forbidden_above
    si, sj = _nearest_node(traversability_map, start_xy, "start")
    gi, gj = _nearest_node(traversability_map, goal_xy, "goal")
    for label, (i, j) in (("start", (si, sj)), ("goal", (gi, gj))):
        if not free[i, j]:
            raise ValueError(
                f"{label} node ({i}, {j}) has T = {values[i, j]:.3f} > forbidden_above = "
                f"{forbidden_above:g}"
            )
    h = traversability_map.h
    vals = values.tolist()
    ok = free.tolist()
    goal = (gi, gj)
    best = {(si, sj): 0.0}
    parent: dict[tuple[int, int], tuple[int, int]] = {}
    heap = [(length_weight * h * math.hypot(si - gi, sj - gj), 0.0, (si, sj))]
    closed: set[tuple[int, int]] = set()
    while heap:
        _, g, node = heapq.heappop(heap)
        if node in closed:
            continue
        if node == goal:
            break
        closed.add(node)
        i, j = node
        for di, dj in NEIGHBOURS:
            a, b = i + di, j + dj
            if not (0 <= a < nx and 0 <= b < ny) or not ok[a][b] or (a, b) in closed:
                continue
            if di and dj and not (ok[i + di][j] and ok[i][j + dj]):
                continue
            new = g + edge_cost(h * math.hypot(di, dj), vals[i][j], vals[a][b], length_weight)
            if new < best.get((a, b), math.inf):
                best[(a, b)] = new
                parent[(a, b)] = node
                heapq.heappush(
                    heap, (new + length_weight * h * math.hypot(a - gi, b - gj), new, (a, b))
                )
    else:
        raise ValueError(
            f"no path from {tuple(np.asarray(start_xy, float))} to "
            f"{tuple(np.asarray(goal_xy, float))} "
            f"through nodes with T <= {forbidden_above:g}"
        )
    nodes = [goal]
    while nodes[-1] != (si, sj):
        nodes.append(parent[nodes[-1]])
    nodes.reverse()
    idx = np.array(nodes)
    path = np.column_stack([traversability_map.x[idx[:, 0]], traversability_map.y[idx[:, 1]]])
    path[0] = np.asarray(start_xy, dtype=float)
    path[-1] = np.asarray(goal_xy, dtype=float)
    return path
