"""Statistics of the evaluation: BARN, rliable's protocol, and paired cost statistics.

* :func:`barn_score`: the BARN navigation challenge's per-episode score, with the optimal
  time ``OT`` of each scenario (its shortest traversable path at the maximum speed).
* rliable's protocol (Agarwal et al., "Deep RL at the edge of the statistical
  precipice", NeurIPS 2021) on a score matrix ``(runs, tasks)``, one score per training
  seed and task: :func:`iqm`, :func:`aggregate_mean`, :func:`aggregate_median`,
  :func:`performance_profile` and :func:`probability_of_improvement`, each with the
  stratified bootstrap interval over runs (:func:`bootstrap_interval`,
  :func:`improvement_interval`).
* :func:`paired_cost_statistics`: two agents' costs on the episodes both solve, with
  paired bootstrap intervals; :func:`spread`: median, p95 and max.

The definitions are rliable's (the tests compare them with rliable itself); rliable is
not a dependency of the package: it needs ``arch``, ``statsmodels`` and ``pandas``, for
a few lines of numpy.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "aggregate_mean",
    "aggregate_median",
    "barn_score",
    "bootstrap_interval",
    "improvement_interval",
    "iqm",
    "mean_and_std",
    "paired_cost_statistics",
    "performance_profile",
    "probability_of_improvement",
    "spread",
]


def barn_score(success: bool, actual_time: float, optimal_time: float) -> float:
    """``1[success] * OT / clip(AT, 2 OT, 8 OT)``: 0.5 for a success within twice the
    optimal time ``OT`` (seconds), down to 1/16 at eight times or more; 0 for a failure."""
    if not (np.isfinite(optimal_time) and optimal_time > 0):
        raise ValueError(f"optimal_time must be a positive number of seconds, got {optimal_time!r}")
    if not success:
        return 0.0
    if not (np.isfinite(actual_time) and actual_time >= 0):
        raise ValueError(
            f"actual_time must be a non-negative number of seconds, got {actual_time!r}"
        )
    return float(optimal_time / np.clip(actual_time, 2.0 * optimal_time, 8.0 * optimal_time))


def iqm(scores: ArrayLike) -> float:
    """The interquartile mean: the mean of the middle 50 % of all ``scores`` (flattened),
    as rliable's ``aggregate_iqm`` (``scipy.stats.trim_mean(..., 0.25)``)."""
    values = np.sort(np.asarray(scores, dtype=float).ravel())
    if values.size == 0:
        raise ValueError("iqm of no scores")
    cut = int(np.floor(0.25 * values.size))  # trim_mean's count per side
    return float(values[cut : values.size - cut].mean())


def bootstrap_interval(
    scores: ArrayLike,
    statistic: Callable[[NDArray[np.float64]], float] = iqm,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """The percentile interval of ``statistic`` over ``reps`` stratified bootstrap samples of
    ``scores (runs, tasks)``: each task's column resampled over runs with replacement."""
    matrix = np.asarray(scores, dtype=float)
    if matrix.ndim == 1:
        matrix = matrix[:, None]
    if matrix.ndim != 2 or matrix.size == 0:
        raise ValueError(f"scores must be a (runs, tasks) array, got shape {matrix.shape}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    if isinstance(reps, bool) or not isinstance(reps, int) or reps < 1:
        raise ValueError(f"reps must be a positive integer, got {reps!r}")
    rng = np.random.default_rng(seed)
    runs, tasks = matrix.shape
    columns = np.arange(tasks)
    values = np.empty(reps)
    for k in range(reps):
        rows = rng.integers(0, runs, size=(runs, tasks))
        values[k] = statistic(matrix[rows, columns])
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(values, [tail, 100.0 - tail])
    return float(low), float(high)


def mean_and_std(values: ArrayLike) -> tuple[float, float]:
    """Mean and (population) standard deviation."""
    array = np.asarray(values, dtype=float)
    if array.size == 0:
        return float("nan"), float("nan")
    return float(array.mean()), float(array.std())


def _matrix(scores: ArrayLike, name: str = "scores") -> NDArray[np.float64]:
    """``scores`` as a finite ``(runs, tasks)`` float array (a 1-D array is one task)."""
    matrix = np.asarray(scores, dtype=float)
    if matrix.ndim == 1:
        matrix = matrix[:, None]
    if matrix.ndim != 2 or matrix.size == 0:
        raise ValueError(f"{name} must be a (runs, tasks) array, got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise ValueError(f"{name} must be finite")
    return matrix


def aggregate_mean(scores: ArrayLike) -> float:
    """The mean over tasks of each task's mean over runs (rliable's ``aggregate_mean``)."""
    return float(np.mean(np.mean(_matrix(scores), axis=0)))


def aggregate_median(scores: ArrayLike) -> float:
    """The median over tasks of each task's mean over runs (rliable's
    ``aggregate_median``; with one task, the mean over runs)."""
    return float(np.median(np.mean(_matrix(scores), axis=0)))


def performance_profile(scores: ArrayLike, taus: ArrayLike) -> NDArray[np.float64]:
    """The fraction of run scores above each threshold of ``taus`` (rliable's score
    distribution, ``np.mean(scores > tau)`` over runs and tasks); shape ``taus``."""
    matrix = _matrix(scores)
    return np.array([np.mean(matrix > tau) for tau in np.asarray(taus, dtype=float).ravel()])


def probability_of_improvement(scores_x: ArrayLike, scores_y: ArrayLike) -> float:
    """``P(X > Y)``: for each task, the probability that a run of X scores above a run of Y
    (ties count half: the Mann-Whitney U statistic over ``runs_x * runs_y``), averaged over
    tasks (rliable's ``probability_of_improvement``)."""
    x, y = _matrix(scores_x, "scores_x"), _matrix(scores_y, "scores_y")
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"X has {x.shape[1]} tasks and Y {y.shape[1]}: they must match")
    above = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    ties = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return float(np.mean(above + 0.5 * ties))


def _check_bootstrap(reps: int, confidence: float) -> None:
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    if isinstance(reps, bool) or not isinstance(reps, int) or reps < 1:
        raise ValueError(f"reps must be a positive integer, got {reps!r}")


def _percentiles(values: NDArray[np.float64], confidence: float) -> tuple[float, float]:
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(values, [tail, 100.0 - tail], axis=0)
    return low, high


def improvement_interval(
    scores_x: ArrayLike,
    scores_y: ArrayLike,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """The percentile interval of :func:`probability_of_improvement` over ``reps``
    bootstrap samples in which X's and Y's runs are resampled independently within each
    task (rliable's ``StratifiedIndependentBootstrap``)."""
    x, y = _matrix(scores_x, "scores_x"), _matrix(scores_y, "scores_y")
    _check_bootstrap(reps, confidence)
    rng = np.random.default_rng(seed)
    columns = np.arange(x.shape[1])
    values = np.empty(reps)
    for k in range(reps):
        rows_x = rng.integers(0, x.shape[0], size=x.shape)
        rows_y = rng.integers(0, y.shape[0], size=y.shape)
        values[k] = probability_of_improvement(x[rows_x, columns], y[rows_y, columns])
    low, high = _percentiles(values, confidence)
    return float(low), float(high)


def paired_cost_statistics(
    costs: ArrayLike,
    reference_costs: ArrayLike,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> dict[str, tuple[float, float, float]]:
    """An agent's costs against a reference's on the same episodes (those both solve),
    each statistic as ``(value, low, high)`` with a paired bootstrap interval (episodes
    resampled with replacement, the same for both):

    * ``ratio_of_means``: ``sum(costs) / sum(reference_costs)``;
    * ``median_ratio``: the median of the per-episode ratios ``costs / reference_costs``;
    * ``fraction_cheaper``: the fraction of episodes where the agent's cost is lower.

    Costs must be positive (the planner's objective is: it sums ``T`` over periods).
    """
    a = np.asarray(costs, dtype=float).ravel()
    b = np.asarray(reference_costs, dtype=float).ravel()
    if a.shape != b.shape or a.size == 0:
        raise ValueError(
            f"costs and reference_costs must be paired and non-empty, got {a.size} and {b.size}"
        )
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.all(b > 0)):
        raise ValueError("costs must be finite and the reference's positive")
    _check_bootstrap(reps, confidence)

    def statistics(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.array([x.sum() / y.sum(), np.median(x / y), np.mean(x < y)])

    point = statistics(a, b)
    rng = np.random.default_rng(seed)
    samples = np.empty((reps, 3))
    for k in range(reps):
        index = rng.integers(0, a.size, size=a.size)
        samples[k] = statistics(a[index], b[index])
    low, high = _percentiles(samples, confidence)
    names = ("ratio_of_means", "median_ratio", "fraction_cheaper")
    return {name: (float(point[i]), float(low[i]), float(high[i])) for i, name in enumerate(names)}


def spread(values: ArrayLike) -> tuple[float, float, float]:
    """``(median, p95, max)`` of ``values`` (p95 by linear interpolation, numpy's default)."""
    array = np.asarray(values, dtype=float).ravel()
    if array.size == 0:
        raise ValueError("spread of no values")
    return float(np.median(array)), float(np.percentile(array, 95)), float(array.max())
