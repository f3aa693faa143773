"""Least-cost 8-connected grid path, cost = integral of ``(length_weight + T) ds``.

Nodes are the map's grid nodes ``(x[i], y[j])``; a node with ``T > forbidden_above``
is forbidden. Moves go to the 8 neighbours; a diagonal move also needs both
orthogonal neighbours it passes between to be free (no corner cutting through
forbidden ground). The cost of a move of length ``l`` between nodes ``a`` and ``b``
is ``l * (length_weight + (T_a + T_b) / 2)`` (trapezoidal rule). The graph is built
with vectorised numpy as a :mod:`scipy.sparse` matrix and searched from the goal (the
graph is symmetric) with :func:`scipy.sparse.csgraph.dijkstra`, which returns a
minimum-cost path of this graph (the same cost A* with the admissible heuristic
``length_weight * distance`` finds; among equal-cost paths the one returned may differ).
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.csgraph import dijkstra

from trav_env.maps import TraversabilityMap

__all__ = ["NEIGHBOURS", "GridSearch", "astar_path", "edge_cost", "grid_graph"]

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


def edge_cost(length: ArrayLike, t_a: ArrayLike, t_b: ArrayLike, length_weight: float) -> ArrayLike:
    """Cost of moves of ``length`` metres between nodes of traversability ``t_a`` and ``t_b``
    (floats or broadcasting arrays)."""
    return length * (length_weight + 0.5 * (t_a + t_b))


def grid_graph(
    values: NDArray[np.float64], h: float, free: NDArray[np.bool_], length_weight: float
) -> sp.csr_array:
    """Directed 8-connected graph of the free nodes of a grid, shape ``(nx * ny, nx * ny)``.

    Node ``(i, j)`` is index ``i * ny + j``; ``values`` and ``free`` have shape ``(nx, ny)``,
    ``h`` is the node spacing in metres. An edge joins two free neighbours (a diagonal one
    only if both orthogonal nodes it passes between are free) with weight :func:`edge_cost`.
    The CSR arrays are built directly, each row's neighbours in increasing index order.
    """
    nx, ny = values.shape
    padded_free = np.zeros((nx + 2, ny + 2), dtype=bool)
    padded_free[1:-1, 1:-1] = free
    padded_values = np.zeros((nx + 2, ny + 2))
    padded_values[1:-1, 1:-1] = values
    moves = sorted(NEIGHBOURS)  # increasing target index di * ny + dj

    def shifted(padded: NDArray, di: int, dj: int) -> NDArray:
        return padded[1 + di : nx + 1 + di, 1 + dj : ny + 1 + dj]

    node = np.arange(nx * ny, dtype=np.int32).reshape(nx, ny)
    allowed = np.empty((nx, ny, len(moves)), dtype=bool)
    target = np.empty((nx, ny, len(moves)), dtype=np.int32)
    cost = np.empty((nx, ny, len(moves)))
    for k, (di, dj) in enumerate(moves):
        allowed[..., k] = free & shifted(padded_free, di, dj)
        if di and dj:
            allowed[..., k] &= shifted(padded_free, di, 0) & shifted(padded_free, 0, dj)
        target[..., k] = node + (di * ny + dj)
        length = h * math.hypot(di, dj)
        cost[..., k] = edge_cost(length, values, shifted(padded_values, di, dj), length_weight)
    indptr = np.zeros(nx * ny + 1, dtype=np.int32)
    np.cumsum(allowed.sum(axis=2).ravel(), out=indptr[1:])
    return sp.csr_array((cost[allowed], target[allowed], indptr), shape=(nx * ny, nx * ny))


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


class GridSearch:
    """The graph of a map's free nodes (:func:`grid_graph`), built once, and minimum-cost
    paths on it (:meth:`path`): searches from many starts and goals on one map share it.

    The graph is symmetric (moves and their costs are the same both ways), so one
    Dijkstra search from a goal gives the least-cost path to it from every node; the
    trees of the last :attr:`TREES_KEPT` goals are kept, and a search from a new start
    toward one of them (a robot re-planning on its way) reads its path off the tree.

    Args:
        traversability_map: the grid (its values are read-only, so the graph stays valid).
        forbidden_above: nodes with ``T`` above this are forbidden.
        length_weight: cost per metre on top of ``T`` per metre; positive.

    Raises:
        ValueError: for a non-positive ``length_weight``.
    """

    def __init__(
        self,
        traversability_map: TraversabilityMap,
        forbidden_above: float,
        *,
        length_weight: float = 1.0,
    ) -> None:
        if not (math.isfinite(length_weight) and length_weight > 0):
            raise ValueError(f"length_weight must be positive, got {length_weight!r}")
        self.map = traversability_map
        self.forbidden_above = float(forbidden_above)
        self.length_weight = float(length_weight)
        self._free = traversability_map.values <= forbidden_above
        self._graph = grid_graph(
            traversability_map.values, traversability_map.h, self._free, length_weight
        )
        # goal node -> (distance to it, next node toward it), most recent last
        self._trees: OrderedDict[int, tuple[NDArray[np.float64], NDArray[np.int32]]] = OrderedDict()

    #: goals whose shortest-path trees are kept
    TREES_KEPT = 8

    def _tree(self, goal: int) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
        """Distances to node ``goal`` and the next node toward it, from every node."""
        tree = self._trees.pop(goal, None)
        if tree is None:
            tree = dijkstra(self._graph, indices=goal, return_predecessors=True)
            if len(self._trees) >= self.TREES_KEPT:
                self._trees.popitem(last=False)
        self._trees[goal] = tree
        return tree

    def path(self, start_xy: ArrayLike, goal_xy: ArrayLike) -> NDArray[np.float64]:
        """Minimum-cost 8-connected grid path from ``start_xy`` to ``goal_xy`` (metres).

        Start and goal snap to their nearest grid nodes; the returned waypoints, shape
        ``(K, 2)`` in metres, begin at ``start_xy`` and end at ``goal_xy`` exactly, with the
        grid nodes of the path in between.

        Raises:
            ValueError: for a start or goal out of bounds or on a forbidden node, or when
                no path exists.
        """
        grid = self.map
        values = grid.values
        ny = values.shape[1]
        si, sj = _nearest_node(grid, start_xy, "start")
        gi, gj = _nearest_node(grid, goal_xy, "goal")
        for label, (i, j) in (("start", (si, sj)), ("goal", (gi, gj))):
            if not self._free[i, j]:
                raise ValueError(
                    f"{label} node ({i}, {j}) has T = {values[i, j]:.3f} > forbidden_above = "
                    f"{self.forbidden_above:g}"
                )
        start, goal = si * ny + sj, gi * ny + gj
        distance, toward_goal = self._tree(goal)
        if not np.isfinite(distance[start]):
            raise ValueError(
                f"no path from {tuple(np.asarray(start_xy, float))} to "
                f"{tuple(np.asarray(goal_xy, float))} "
                f"through nodes with T <= {self.forbidden_above:g}"
            )
        nodes = [start]
        while nodes[-1] != goal:
            nodes.append(int(toward_goal[nodes[-1]]))
        idx = np.array(nodes)
        path = np.column_stack([grid.x[idx // ny], grid.y[idx % ny]])
        path[0] = np.asarray(start_xy, dtype=float)
        path[-1] = np.asarray(goal_xy, dtype=float)
        return path


def astar_path(
    traversability_map: TraversabilityMap,
    start_xy: ArrayLike,
    goal_xy: ArrayLike,
    forbidden_above: float,
    *,
    length_weight: float = 1.0,
) -> NDArray[np.float64]:
    """Minimum-cost 8-connected grid path from ``start_xy`` to ``goal_xy`` (metres): one
    :meth:`GridSearch.path` (build a :class:`GridSearch` to search one map many times).

    Raises:
        ValueError: for a start or goal out of bounds or on a forbidden node, a
            non-positive ``length_weight``, or when no path exists.
    """
    search = GridSearch(traversability_map, forbidden_above, length_weight=length_weight)
    return search.path(start_xy, goal_xy)
