"""Scenarios: the paper's set-up and the solvable-by-construction random generator."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from trav_env.maps import PerlinTerrain, TraversabilityMap
from trav_env.paper import PAPER
from trav_env.robot import RobotLimits
from trav_env.scenarios import _draw_endpoints, check_endpoint, paper_scenario, random_scenario


def grid_components(free: np.ndarray) -> np.ndarray:
    """Component label per node of the 4-connected graph on ``free`` nodes (-1 elsewhere)."""
    index = np.full(free.shape, -1)
    index[free] = np.arange(np.count_nonzero(free))
    rows, cols = [], []
    for a, b in (
        (index[:-1, :], index[1:, :]),  # neighbours along x
        (index[:, :-1], index[:, 1:]),  # neighbours along y
    ):
        both = (a >= 0) & (b >= 0)
        rows.append(a[both])
        cols.append(b[both])
    n = int(free.sum())
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    out = np.full(free.shape, -1)
    out[free] = labels
    return out


def node_of(traversability_map, point):
    i = int(np.argmin(np.abs(traversability_map.x - point[0])))
    j = int(np.argmin(np.abs(traversability_map.y - point[1])))
    assert traversability_map.x[i] == point[0] and traversability_map.y[j] == point[1]
    return i, j


@pytest.mark.parametrize("seed", range(8))
def test_random_scenario_properties(seed):
    tau0, tau1, epsilon, min_distance, margin = 0.2, 0.9, 0.05, 8.0, 1.0
    scenario = random_scenario(seed)
    m = scenario.map
    assert scenario.name == f"random-{scenario.terrain.seed}"
    assert isinstance(scenario.terrain, PerlinTerrain)
    assert m.values.tobytes() == scenario.terrain.grid_values.tobytes()
    labels = grid_components(m.values < tau1 - epsilon)
    b = m.bounds
    ends = []
    for point in (scenario.start, scenario.goal):
        assert point.shape == (3,) and -np.pi <= point[2] < np.pi
        assert b[0] + margin <= point[0] <= b[1] - margin
        assert b[2] + margin <= point[1] <= b[3] - margin
        i, j = node_of(m, point)
        assert m.values[i, j] < tau0
        assert scenario.terrain.value_at(point[0], point[1]) < tau0
        ends.append(labels[i, j])
    assert ends[0] >= 0 and ends[0] == ends[1]
    assert np.hypot(*(scenario.goal[:2] - scenario.start[:2])) >= min_distance


def _endpoints_by_brute_force(values, x, y, tau0, free_below, inner, min_distance, a, b):
    """``_draw_endpoints`` from its docstring, with scipy's component labels."""
    box = (inner[0] <= x)[:, None] & (x <= inner[1])[:, None] & (inner[2] <= y) & (y <= inner[3])
    candidates = np.argwhere(box & (values < tau0))  # row-major: the scan order
    if len(candidates) < 2:
        return -1, -1, -1, -1
    si, sj = candidates[min(int(a * len(candidates)), len(candidates) - 1)]
    free = values < free_below
    free[si, sj] = True  # the fill starts at the start, free or not
    labels = grid_components(free)
    goals = [
        (i, j)
        for i, j in candidates
        if labels[i, j] == labels[si, sj]
        and (x[i] - x[si]) ** 2 + (y[j] - y[sj]) ** 2 >= min_distance**2
    ]
    if not goals:
        return -1, -1, -1, -1
    gi, gj = goals[min(int(b * len(goals)), len(goals) - 1)]
    return int(si), int(sj), int(gi), int(gj)


@pytest.mark.parametrize(
    "tau0, free_below, inner, min_distance",
    [
        (0.2, 0.85, (-6.5, 6.5, -6.5, 6.5), 8.0),  # the defaults
        (0.5, 0.3, (-6.5, 6.5, -6.5, 6.5), 2.0),  # candidates that are not free ground
        (0.3, 0.85, (-7.5, 7.5, -7.5, 7.5), 0.0),  # the whole map, the start a goal too
        (0.2, 0.85, (-1.0, 2.0, -3.0, 3.0), 1.0),  # a small box
        (0.2, 0.85, (3.0, 2.0, 0.0, 1.0), 1.0),  # an empty box
    ],
)
def test_endpoints_match_a_brute_force_draw(tau0, free_below, inner, min_distance):
    rng = np.random.default_rng(5)
    for seed in range(12):
        m, _ = TraversabilityMap.perlin(seed=seed, h=0.5)
        a, b = rng.random(2)
        args = (m.values, m.x, m.y, tau0, free_below, inner, min_distance, a, b)
        assert _draw_endpoints(*args) == _endpoints_by_brute_force(*args)


def test_random_scenario_reproducible():
    a, b = random_scenario(123), random_scenario(np.random.default_rng(123))
    assert a.map.values.tobytes() == b.map.values.tobytes()
    assert a.start.tobytes() == b.start.tobytes() and a.goal.tobytes() == b.goal.tobytes()
    c = random_scenario(124)
    assert c.terrain.seed != a.terrain.seed or c.start.tobytes() != a.start.tobytes()


def test_random_scenario_options():
    scenario = random_scenario(0, terrain_seed=77, min_distance=5.0, tau0=0.3, h=0.5, octaves=2)
    assert scenario.terrain.seed == 77 and scenario.terrain.octaves == 2
    assert scenario.map.h == pytest.approx(0.5)
    assert np.hypot(*(scenario.goal[:2] - scenario.start[:2])) >= 5.0
    with pytest.raises(RuntimeError, match="min_distance"):
        random_scenario(0, terrain_seed=77, min_distance=100.0)


def test_a_terrain_bank_serves_a_terrain_drawn_again_as_the_same_map():
    """With ``terrain_bank`` a terrain is made once: drawn again, the same immutable object,
    and every scenario is bitwise the one made without the bank."""
    seeds = range(1000, 1004)  # four terrains, drawn again and again
    made: dict[int, object] = {}
    for k in range(12):
        banked = random_scenario(k, terrain_seeds=seeds, terrain_bank=4)
        fresh = random_scenario(k, terrain_seeds=seeds)
        assert banked.map is not fresh.map
        assert banked.map.values.tobytes() == fresh.map.values.tobytes()
        assert banked.start.tobytes() == fresh.start.tobytes()
        assert banked.goal.tobytes() == fresh.goal.tobytes()
        assert banked.terrain.value_at(0.3, -1.7) == fresh.terrain.value_at(0.3, -1.7)
        assert made.setdefault(banked.terrain.seed, banked.map) is banked.map
    assert len(made) > 1
    # least recently used out: a bank of one keeps the last map only
    a, b = list(made)[:2]
    first = random_scenario(0, terrain_seeds=[a], terrain_bank=1).map
    assert random_scenario(1, terrain_seeds=[a], terrain_bank=1).map is first
    random_scenario(0, terrain_seeds=[b], terrain_bank=1)
    assert random_scenario(0, terrain_seeds=[a], terrain_bank=1).map is not first


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"tau0": 0.9, "tau1": 0.5}, "tau0 < tau1"),
        ({"tau1": 1.5}, "tau0 < tau1"),
        ({"epsilon": -0.1}, "epsilon"),
        ({"min_distance": np.nan}, "min_distance"),
        ({"min_distance": 10**400}, "min_distance"),  # beyond float: not an OverflowError
        ({"border_margin": -1.0}, "border_margin"),
        ({"max_tries": 0}, "max_tries"),
        ({"h": 0.0}, "h"),
        ({"terrain_bank": -1}, "bank's size"),
        ({"terrain_bank": 2.5}, "bank's size"),
    ],
)
def test_random_scenario_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        random_scenario(0, **kwargs)


def test_paper_scenario(paper):
    assert paper.name == "paper"
    np.testing.assert_array_equal(paper.start, [-4.0, -7.0, 0.0])
    np.testing.assert_array_equal(paper.goal, [4.0, 5.0, 0.0])
    assert paper.map.bounds == (-7.5, 7.5, -7.5, 7.5)
    assert paper.map.h == pytest.approx(0.2) and paper.map.shape == (76, 76)
    assert paper.terrain.octaves == 4 and paper.terrain.seed == 10
    assert paper.map.params["octaves"] == 4 and paper.map.params["seed"] == 10
    limits = RobotLimits()
    assert limits == RobotLimits() and (limits.tau0, limits.tau1) == (0.2, 0.9)
    assert (limits.speed_gain, limits.max_speed, limits.omega_max) == (5.0, 20 / 3.6, np.pi / 3)
    assert PAPER.epsilon == 0.05 and PAPER.num_intervals == 40
    assert PAPER.final_times == (8.0, 9.0, 10.0, 11.0)
    for point in (paper.start, paper.goal):
        assert paper.terrain.value_at(point[0], point[1]) < limits.tau1
    again = paper_scenario()
    assert again.map.values.tobytes() == paper.map.values.tobytes()


def test_check_endpoint(paper):
    terrain, bounds = paper.terrain, paper.map.bounds
    np.testing.assert_array_equal(
        check_endpoint([1, 2, 3], terrain, bounds, 0.9, "goal"), [1, 2, 3]
    )
    with pytest.raises(ValueError, match="start must be 3 finite"):
        check_endpoint([1, 2], terrain, bounds, 0.9, "start")
    with pytest.raises(ValueError, match="goal must be 3 finite"):
        check_endpoint([1, np.nan, 0], terrain, bounds, 0.9, "goal")
    with pytest.raises(ValueError, match="outside the map bounds"):
        check_endpoint([8.0, 0, 0], terrain, bounds, 0.9, "start")
    i, j = np.unravel_index(np.argmax(paper.map.values), paper.map.shape)
    with pytest.raises(ValueError, match="non-traversable"):
        check_endpoint([paper.map.x[i], paper.map.y[j], 0], terrain, bounds, 0.9, "goal")
