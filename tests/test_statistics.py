"""The evaluation's statistics against their definitions: rliable's own functions on
hand-made score matrices, counts by hand, and the geodesic optimal time of BARN."""

from __future__ import annotations

import numpy as np
import pytest

from trav_env.geodesic import geodesic_length
from trav_env.maps import TraversabilityMap
from trav_env.training.metrics import (
    aggregate_mean,
    aggregate_median,
    barn_score,
    bootstrap_interval,
    improvement_interval,
    iqm,
    paired_cost_statistics,
    performance_profile,
    probability_of_improvement,
    spread,
)

rly_metrics = pytest.importorskip("rliable.metrics")
rly_library = pytest.importorskip("rliable.library")

#: hand-made (runs, tasks) matrices: 5 seeds of 2 tasks, ties included; one task of 3 runs
MATRICES = [
    np.array([[0.99, 0.95], [0.97, 0.97], [1.0, 0.9], [0.98, 0.97], [0.6, 1.0]]),
    np.array([[0.5], [0.75], [0.75]]),
    np.random.default_rng(3).uniform(size=(7, 4)),
]


@pytest.mark.parametrize("scores", MATRICES, ids=["seeds5x2", "ties3x1", "random7x4"])
def test_point_estimates_are_rliables(scores):
    assert iqm(scores) == pytest.approx(rly_metrics.aggregate_iqm(scores), abs=1e-12)
    assert aggregate_mean(scores) == pytest.approx(rly_metrics.aggregate_mean(scores))
    assert aggregate_median(scores) == pytest.approx(rly_metrics.aggregate_median(scores))
    taus = np.linspace(0.0, 1.0, 11)
    profile = performance_profile(scores, taus)
    assert np.allclose(profile, rly_library.score_distributions(scores, taus))


def test_the_iqm_of_runs_is_not_saturated_by_per_episode_outcomes():
    """Three seeds at 97.5, 98.9 and 100 % success: the IQM over runs is their middle
    run's, not the 100 % that per-episode 0/1 outcomes give."""
    runs = np.array([[0.975], [0.989], [1.0]])
    assert iqm(runs) == pytest.approx(np.mean(runs))  # 3 runs: nothing is trimmed
    five = np.array([[0.95], [0.97], [0.98], [0.99], [1.0]])
    assert iqm(five) == pytest.approx(np.mean([0.97, 0.98, 0.99]))  # one cut per side


def test_probability_of_improvement_is_rliables_and_counts_ties_half():
    x = np.array([[1.0, 0.5], [0.8, 0.5], [0.9, 0.7]])
    y = np.array([[0.9, 0.5], [0.7, 0.6]])
    assert probability_of_improvement(x, y) == pytest.approx(
        rly_metrics.probability_of_improvement(x, y)
    )
    # by hand, task 0: x beats y in 4 of 6 pairs and ties once (0.9, 0.9);
    # task 1: 0.5 ties 0.5 twice and loses to 0.6 twice, 0.7 beats both
    by_hand = np.mean([4.5 / 6, (0.5 + 0 + 0.5 + 0 + 1 + 1) / 6])
    assert probability_of_improvement(x, y) == pytest.approx(by_hand)
    assert probability_of_improvement(x, x) == pytest.approx(0.5)


def test_bootstrap_intervals_agree_with_rliables_stratified_bootstrap():
    scores = MATRICES[0]
    ours = bootstrap_interval(scores, iqm, reps=4000, seed=1)
    _, theirs = rly_library.get_interval_estimates(
        {"a": scores}, lambda s: np.array([rly_metrics.aggregate_iqm(s)]), reps=4000
    )
    assert ours == pytest.approx(tuple(theirs["a"][:, 0]), abs=0.02)
    x, y = MATRICES[0], MATRICES[0][::-1] * 0.98
    ours = improvement_interval(x, y, reps=2000, seed=1)
    _, theirs = rly_library.get_interval_estimates(
        {"xy": (x, y)},
        lambda a, b: np.array([rly_metrics.probability_of_improvement(a, b)]),
        reps=2000,
    )
    assert ours == pytest.approx(tuple(theirs["xy"][:, 0]), abs=0.05)
    low, high = ours
    assert low <= probability_of_improvement(x, y) <= high


def test_one_run_has_a_degenerate_interval():
    """With one run there is nothing to resample: the interval is the point."""
    scores = np.array([[0.9, 0.8]])
    assert bootstrap_interval(scores, iqm, reps=50) == pytest.approx((iqm(scores),) * 2)


def test_paired_cost_statistics_by_hand():
    agent = np.array([90.0, 110.0, 100.0, 300.0])
    expert = np.array([100.0, 100.0, 100.0, 200.0])
    stats = paired_cost_statistics(agent, expert, reps=500, seed=0)
    assert stats["ratio_of_means"][0] == pytest.approx(600 / 500)
    assert stats["median_ratio"][0] == pytest.approx(np.median([0.9, 1.1, 1.0, 1.5]))
    assert stats["fraction_cheaper"][0] == pytest.approx(0.25)
    for value, low, high in stats.values():
        assert low <= value <= high
    # the mean can hide the typical episode: cheap on the costly tail, dearer elsewhere
    agent = np.array([106.0] * 9 + [745.0])
    expert = np.array([100.0] * 9 + [1000.0])
    stats = paired_cost_statistics(agent, expert, reps=200)
    assert stats["ratio_of_means"][0] < 1.0 < stats["median_ratio"][0]


@pytest.mark.parametrize(
    ("costs", "reference", "match"),
    [
        ([1.0], [1.0, 2.0], "paired"),
        ([], [], "paired"),
        ([1.0, np.nan], [1.0, 1.0], "finite"),
        ([1.0], [0.0], "positive"),
    ],
)
def test_paired_cost_statistics_refuse_bad_input(costs, reference, match):
    with pytest.raises(ValueError, match=match):
        paired_cost_statistics(costs, reference)


def test_spread_is_median_p95_max():
    values = np.arange(1.0, 101.0)
    assert spread(values) == (50.5, pytest.approx(95.05), 100.0)
    with pytest.raises(ValueError):
        spread([])


def _open_map(n: int = 41) -> TraversabilityMap:
    axis = np.linspace(-5.0, 5.0, n)
    return TraversabilityMap(np.zeros((n, n)), axis, axis.copy())


def test_geodesic_length_on_hand_made_maps():
    free = _open_map()
    assert geodesic_length(free, (-4, 0), (4, 0), 0.5) == pytest.approx(8.0)
    assert geodesic_length(free, (-4, -4, 1.0), (4, 4, 0.0), 0.5) == pytest.approx(8 * 2**0.5)
    walled = free.values.copy()
    walled[20, :] = 1.0  # a wall along x = 0 ...
    walled[20, 36] = 0.0  # ... with a gap at y = 4
    wall = TraversabilityMap(walled, free.x, free.y)
    # through the gap: two diagonals of length 4 sqrt 2
    assert geodesic_length(wall, (-4, 0), (4, 0), 0.5) == pytest.approx(2 * 4 * 2**0.5)


def test_barn_separates_two_successes_by_their_time():
    """OT from the shortest path at the top speed: 8 m at 4 m/s is 2 s; an agent that
    takes 4 s scores 0.5, one that takes 8 s scores 0.25."""
    optimal = geodesic_length(_open_map(), (-4, 0), (4, 0), 0.5) / 4.0
    assert barn_score(True, 4.0, optimal) == pytest.approx(0.5)
    assert barn_score(True, 8.0, optimal) == pytest.approx(0.25)
    assert barn_score(True, 1.0, optimal) == pytest.approx(0.5)  # no faster than 2 OT
    assert barn_score(True, 100.0, optimal) == pytest.approx(1 / 8)
    assert barn_score(False, 4.0, optimal) == 0.0
