"""Aggregate statistics for the leaderboard, as rliable defines them (Agarwal et al., NeurIPS
2021, "Deep RL at the Edge of the Statistical Precipice"; ``rliable/metrics.py`` and
``rliable/library.py``), written over numpy/scipy.

Scores are matrices of shape ``(runs, tasks)``: one normalised scalar per seed and task.
Intervals come from the *stratified* bootstrap: runs are resampled with replacement
independently within each task, so every bootstrap sample keeps every task.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import stats


def _matrix(scores: np.ndarray) -> np.ndarray:
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 2 or scores.shape[0] < 1 or scores.shape[1] < 1:
        raise ValueError(f"scores must be a (runs, tasks) matrix with at least one of each, got shape {scores.shape}")
    if not np.isfinite(scores).all():
        raise ValueError("scores contain NaN or infinity")
    return scores


def min_max_normalise(score: np.ndarray, low: float, high: float) -> np.ndarray:
    """``(score - low) / (high - low)``: 0 at ``low`` (random policy), 1 at ``high`` (best known)."""
    if not high > low:
        raise ValueError(f"normalisation bounds need high > low, got low={low}, high={high}")
    return (np.asarray(score, dtype=np.float64) - low) / (high - low)


def mean_and_standard_error(values: np.ndarray) -> tuple[float, float]:
    """Mean and standard error of the mean over seeds (ddof 1; 0 for a single seed)."""
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        raise ValueError("no values")
    error = float(values.std(ddof=1) / np.sqrt(values.size)) if values.size > 1 else 0.0
    return float(values.mean()), error


def interquartile_mean(scores: np.ndarray) -> float:
    """IQM: the 25%-trimmed mean of all run x task scores pooled."""
    return float(stats.trim_mean(_matrix(scores), proportiontocut=0.25, axis=None))


def mean_score(scores: np.ndarray) -> float:
    """Mean over tasks of the per-task mean."""
    return float(_matrix(scores).mean(axis=0).mean())


def median_score(scores: np.ndarray) -> float:
    """Median over tasks of the per-task mean."""
    return float(np.median(_matrix(scores).mean(axis=0)))


def optimality_gap(scores: np.ndarray, gamma: float = 1.0) -> float:
    """``gamma - mean(min(score, gamma))``: how far below the target, never rewarding above it."""
    return float(gamma - np.minimum(_matrix(scores), gamma).mean())


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y): the mean over tasks of the Mann-Whitney U of task m divided by n_x n_y
    (ties count one half)."""
    x, y = _matrix(x), _matrix(y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y must have the same tasks, got {x.shape[1]} and {y.shape[1]} columns")
    greater = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    ties = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return float((greater + 0.5 * ties).mean())


def _stratified_resample(scores: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    runs, tasks = scores.shape
    rows = rng.integers(0, runs, size=(runs, tasks))
    return scores[rows, np.arange(tasks)[None, :]]


def stratified_bootstrap_ci(
    scores: np.ndarray,
    statistic: Callable[[np.ndarray], float],
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``(point, low, high)``: the statistic and its percentile interval over ``reps``
    stratified bootstrap samples."""
    scores = _matrix(scores)
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if reps < 1:
        raise ValueError(f"reps must be >= 1, got {reps}")
    rng = np.random.default_rng(seed)
    samples = np.array([statistic(_stratified_resample(scores, rng)) for _ in range(reps)])
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(samples, [tail, 100 - tail])
    return float(statistic(scores)), float(low), float(high)


def probability_of_improvement_ci(
    x: np.ndarray, y: np.ndarray, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """P(X > Y) with a percentile interval from independent stratified bootstraps of X and Y."""
    x, y = _matrix(x), _matrix(y)
    rng = np.random.default_rng(seed)
    samples = np.array([
        probability_of_improvement(_stratified_resample(x, rng), _stratified_resample(y, rng)) for _ in range(reps)
    ])
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(samples, [tail, 100 - tail])
    return probability_of_improvement(x, y), float(low), float(high)


def performance_profile(
    scores: np.ndarray, taus: np.ndarray, reps: int = 1000, confidence: float = 0.95, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run-score distribution F(tau) = fraction of runs x tasks scoring above tau, with
    stratified-bootstrap percentile bands: ``(profile, low, high)`` over ``taus``."""
    scores = _matrix(scores)
    taus = np.asarray(taus, dtype=np.float64)

    def profile(s: np.ndarray) -> np.ndarray:
        return (s.reshape(-1)[:, None] > taus[None, :]).mean(axis=0)

    rng = np.random.default_rng(seed)
    samples = np.stack([profile(_stratified_resample(scores, rng)) for _ in range(reps)])
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(samples, [tail, 100 - tail], axis=0)
    return profile(scores), low, high
