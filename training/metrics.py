"""Scores of the evaluation: the BARN score, and rliable's aggregate with its interval.

:func:`barn_score` is the BARN navigation challenge's per-episode score with the planner's
time as the optimal one. :func:`iqm` is the interquartile mean and
:func:`bootstrap_interval` rliable's stratified bootstrap confidence interval (Agarwal et
al., "Deep RL at the edge of the statistical precipice"): runs are resampled with
replacement, independently for each episode (task). rliable itself is not a dependency:
its release needs ``arch``, ``statsmodels`` and ``pandas<3``, for these two functions.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["barn_score", "bootstrap_interval", "iqm", "mean_and_std"]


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
