"""Grid path search against a brute-force Dijkstra on an independently built graph."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from trav_env.baselines.astar import GridSearch, astar_path, grid_graph
from trav_env.maps import TraversabilityMap


def _grid_map(values: np.ndarray, h: float = 0.5) -> TraversabilityMap:
    nx, ny = values.shape
    return TraversabilityMap(values, np.arange(nx) * h, np.arange(ny) * h)


def _brute_force_graph(values: np.ndarray, h: float, limit: float, weight: float) -> sp.csr_array:
    """The 8-connected graph (no corner cutting), built here from scratch with loops."""
    nx, ny = values.shape
    free = values <= limit
    rows, cols, costs = [], [], []
    for i in range(nx):
        for j in range(ny):
            if not free[i, j]:
                continue
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    a, b = i + di, j + dj
                    if (di, dj) == (0, 0) or not (0 <= a < nx and 0 <= b < ny) or not free[a, b]:
                        continue
                    if di != 0 and dj != 0 and not (free[a, j] and free[i, b]):
                        continue
                    length = h * math.sqrt(di * di + dj * dj)
                    rows.append(i * ny + j)
                    cols.append(a * ny + b)
                    costs.append(length * (weight + 0.5 * (values[i, j] + values[a, b])))
    return sp.csr_array((costs, (rows, cols)), shape=(nx * ny, nx * ny))


def _brute_force_cost(
    values: np.ndarray, h: float, limit: float, start, goal, weight: float
) -> float:
    """Least cost from ``start`` to ``goal`` (grid indices) by Dijkstra on the brute-force graph."""
    ny = values.shape[1]
    graph = _brute_force_graph(values, h, limit, weight)
    dist = dijkstra(graph, indices=start[0] * ny + start[1])
    return float(dist[goal[0] * ny + goal[1]])


def _path_cost(path: np.ndarray, tmap: TraversabilityMap, weight: float) -> float:
    idx = np.rint((path - [tmap.x[0], tmap.y[0]]) / tmap.h).astype(int)
    total = 0.0
    for (i, j), (a, b) in itertools.pairwise(idx):
        assert max(abs(a - i), abs(b - j)) == 1, "consecutive waypoints must be grid neighbours"
        length = tmap.h * math.hypot(a - i, b - j)
        total += length * (weight + 0.5 * (tmap.values[i, j] + tmap.values[a, b]))
    return total


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("weight", [1.0, 0.2])
def test_astar_is_optimal_on_random_grids(seed: int, weight: float) -> None:
    rng = np.random.default_rng(seed)
    values = rng.uniform(0.0, 1.0, size=(9, 11))
    values[0, 0] = values[-1, -1] = 0.1
    limit = 0.8
    tmap = _grid_map(values)
    expected = _brute_force_cost(values, tmap.h, limit, (0, 0), (8, 10), weight)
    if not np.isfinite(expected):
        with pytest.raises(ValueError, match="no path"):
            astar_path(tmap, (0.0, 0.0), (4.0, 5.0), limit, length_weight=weight)
        return
    path = astar_path(tmap, (0.0, 0.0), (4.0, 5.0), limit, length_weight=weight)
    assert np.allclose(path[0], (0.0, 0.0)) and np.allclose(path[-1], (4.0, 5.0))
    idx = np.rint(path / tmap.h).astype(int)
    assert np.all(values[idx[:, 0], idx[:, 1]] <= limit)
    assert _path_cost(path, tmap, weight) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_grid_graph_equals_brute_force_graph(seed: int) -> None:
    rng = np.random.default_rng(seed)
    values = rng.uniform(0.0, 1.0, size=(7, 10))
    free = values <= 0.7
    graph = grid_graph(values, 0.3, free, 0.5)
    expected = _brute_force_graph(values, 0.3, 0.7, 0.5)
    assert graph.shape == expected.shape
    assert graph.nnz == expected.nnz
    assert np.allclose(graph.toarray(), expected.toarray(), rtol=1e-15, atol=0.0)


def test_astar_on_a_rectangular_map_between_interior_points() -> None:
    rng = np.random.default_rng(11)
    values = rng.uniform(0.0, 1.0, size=(30, 17))
    values[4, 3] = values[25, 12] = 0.0
    tmap = TraversabilityMap(values, np.linspace(-2.0, 2.35, 30), np.linspace(1.0, 3.4, 17))
    start, goal = (tmap.x[4] + 0.04, tmap.y[3] - 0.05), (tmap.x[25] - 0.06, tmap.y[12] + 0.03)
    path = astar_path(tmap, start, goal, 0.9)
    assert np.allclose(path[0], start) and np.allclose(path[-1], goal)
    nodes = np.column_stack([tmap.x[[4, 25]], tmap.y[[3, 12]]])
    inner = np.vstack([nodes[0], path[1:-1], nodes[1]])
    expected = _brute_force_cost(values, tmap.h, 0.9, (4, 3), (25, 12), 1.0)
    assert _path_cost(inner, tmap, 1.0) == pytest.approx(expected, rel=1e-12)


def test_astar_goes_around_a_wall_without_cutting_corners() -> None:
    values = np.zeros((7, 7))
    values[3, :6] = 1.0  # a wall with a gap at j = 6
    values[2, 5] = 1.0  # corner-cutting through (2,6)-(3,5)... must not happen
    tmap = _grid_map(values, h=1.0)
    path = astar_path(tmap, (0.0, 0.0), (6.0, 0.0), 0.5)
    idx = np.rint(path).astype(int)
    assert np.all(values[idx[:, 0], idx[:, 1]] <= 0.5)
    assert any(j == 6 for _, j in idx), "the only way through is the gap"
    expected = _brute_force_cost(values, 1.0, 0.5, (0, 0), (6, 0), 1.0)
    assert _path_cost(path, tmap, 1.0) == pytest.approx(expected)


def test_astar_errors() -> None:
    values = np.zeros((5, 5))
    values[2, :] = 1.0
    tmap = _grid_map(values, h=1.0)
    with pytest.raises(ValueError, match="no path"):
        astar_path(tmap, (0.0, 0.0), (4.0, 4.0), 0.5)
    with pytest.raises(ValueError, match="forbidden_above"):
        astar_path(tmap, (2.0, 1.0), (4.0, 4.0), 0.5)
    with pytest.raises(ValueError, match="outside the map bounds"):
        astar_path(tmap, (-3.0, 0.0), (4.0, 4.0), 0.5)
    with pytest.raises(ValueError, match="length_weight"):
        astar_path(tmap, (0.0, 0.0), (1.0, 1.0), 0.5, length_weight=0.0)
    with pytest.raises(ValueError, match="goal must be 2 finite numbers"):
        astar_path(tmap, (0.0, 0.0), (1.0, np.nan), 0.5)


def test_astar_start_and_goal_on_the_same_node() -> None:
    tmap = _grid_map(np.zeros((4, 4)), h=1.0)
    path = astar_path(tmap, (1.1, 0.9), (0.9, 1.2), 0.5)
    assert path.shape == (1, 2) and np.allclose(path[0], (0.9, 1.2))


def test_one_grid_search_serves_many_queries() -> None:
    """A GridSearch built once gives the optimal path (the brute-force cost) for every start
    and goal, and raises like astar_path for forbidden or unreachable ones."""
    rng = np.random.default_rng(3)
    values = rng.uniform(0.0, 1.0, size=(12, 9))
    tmap = _grid_map(values)
    search = GridSearch(tmap, 0.8, length_weight=0.5)
    free = np.argwhere(values <= 0.8)
    for _ in range(10):
        a, b = free[rng.choice(len(free), size=2, replace=False)]
        start, goal = (tmap.x[a[0]], tmap.y[a[1]]), (tmap.x[b[0]], tmap.y[b[1]])
        expected = _brute_force_cost(values, tmap.h, 0.8, a, b, 0.5)
        if not np.isfinite(expected):
            with pytest.raises(ValueError, match="no path"):
                search.path(start, goal)
            continue
        path = search.path(start, goal)
        assert _path_cost(path, tmap, 0.5) == pytest.approx(expected, rel=1e-12)
        assert np.array_equal(path, astar_path(tmap, start, goal, 0.8, length_weight=0.5))
    i, j = np.argwhere(values > 0.8)[0]
    with pytest.raises(ValueError, match="forbidden_above"):
        search.path((tmap.x[i], tmap.y[j]), (tmap.x[a[0]], tmap.y[a[1]]))
    with pytest.raises(ValueError, match="length_weight"):
        GridSearch(tmap, 0.8, length_weight=-1.0)


def test_goal_trees_are_kept_and_reused() -> None:
    """The graph is symmetric, so one search from a goal serves every start; the trees of
    the last TREES_KEPT goals are kept, the oldest dropped first."""
    rng = np.random.default_rng(4)
    values = rng.uniform(0.0, 1.0, size=(10, 10))
    tmap = _grid_map(values)
    search = GridSearch(tmap, 0.9)
    graph = search._graph
    assert abs(graph - graph.T).max() == 0.0  # moves and costs are the same both ways
    free = np.argwhere(values <= 0.9)
    goal = free[0]
    goal_xy = (tmap.x[goal[0]], tmap.y[goal[1]])
    for a in free[1:6]:
        start_xy = (tmap.x[a[0]], tmap.y[a[1]])
        path = search.path(start_xy, goal_xy)
        expected = _brute_force_cost(values, tmap.h, 0.9, a, goal, 1.0)
        assert _path_cost(path, tmap, 1.0) == pytest.approx(expected, rel=1e-12)
    assert len(search._trees) == 1
    tree = next(iter(search._trees.values()))
    for b in free[1 : GridSearch.TREES_KEPT + 2]:
        search.path(goal_xy, (tmap.x[b[0]], tmap.y[b[1]]))
    assert len(search._trees) == GridSearch.TREES_KEPT
    assert all(kept is not tree for kept in search._trees.values())
