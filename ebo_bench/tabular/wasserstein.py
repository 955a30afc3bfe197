"""Wasserstein distances: W2 between Gaussians in closed form, exact W_p between particle sets.

W_p(P, Q) = (inf over couplings of E ||X - Y||^p)^(1/p). For two sets of n equal-weight particles
an optimal coupling is a permutation (Birkhoff-von Neumann), so W_p is an assignment problem.
Theorem 4.2 is stated for the sup-norm ground cost, so that one is offered beside the Euclidean.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import scipy.optimize

from ebo_bench.tabular.distributions import GaussianQ, ParticleQ

GroundNorm = Literal["euclidean", "sup"]


def psd_sqrt(matrix: np.ndarray) -> np.ndarray:
    """The symmetric square root of a symmetric PSD matrix (eigh, with rounding negatives clipped to 0)."""
    eigenvalues, eigenvectors = np.linalg.eigh(matrix)
    return (eigenvectors * np.sqrt(np.clip(eigenvalues, 0.0, None))) @ eigenvectors.T


def w2_gaussian(P: GaussianQ, Q: GaussianQ) -> float:
    """W2 with Euclidean cost: ||mu_1 - mu_2||^2 + tr(Sigma_1 + Sigma_2 - 2 (Sigma_2^1/2 Sigma_1 Sigma_2^1/2)^1/2)."""
    if P.dim != Q.dim:
        raise ValueError(f"distributions over different spaces: R^{P.dim} and R^{Q.dim}")
    root_2 = psd_sqrt(Q.cov)
    cross = root_2 @ P.cov @ root_2
    # tr of the square root of a PSD matrix is the sum of the roots of its eigenvalues.
    trace_cross = np.sqrt(np.clip(np.linalg.eigvalsh((cross + cross.T) / 2), 0.0, None)).sum()
    bures_squared = np.trace(P.cov) + np.trace(Q.cov) - 2.0 * trace_cross
    mean_squared = float(np.sum((P.mean - Q.mean) ** 2))
    return float(np.sqrt(max(mean_squared + bures_squared, 0.0)))


def ground_distances(x: np.ndarray, y: np.ndarray, norm: GroundNorm = "euclidean") -> np.ndarray:
    """The (n, m) matrix of ||x_i - y_j|| for the Euclidean or the sup (max-abs) norm."""
    differences = np.abs(x[:, None, :] - y[None, :, :])
    if norm == "euclidean":
        return np.sqrt((differences**2).sum(axis=-1))
    if norm == "sup":
        return differences.max(axis=-1)
    raise ValueError(f"norm must be 'euclidean' or 'sup', got {norm!r}")


def as_equal_weight_values(P: ParticleQ | np.ndarray, name: str) -> np.ndarray:
    """The particle array of an equal-weight set, or ``ValueError`` if the weights differ."""
    if isinstance(P, ParticleQ):
        if not np.allclose(P.weights, P.weights[0], rtol=1e-9, atol=0.0):
            raise ValueError(f"{name} has unequal weights; exact W_p by assignment needs equal-weight particles")
        return P.values
    values = np.asarray(P, dtype=np.float64)
    if values.ndim != 2:
        raise ValueError(f"{name} must have shape (n, |S||A|), got {values.shape}")
    return values


def wasserstein_particles(
    P: ParticleQ | np.ndarray,
    Q: ParticleQ | np.ndarray,
    p: float = 2.0,
    norm: GroundNorm = "euclidean",
) -> float:
    """Exact W_p between two sets of n equal-weight particles, by optimal assignment.

    W_p^p = min over permutations sigma of (1/n) sum_i ||x_i - y_sigma(i)||^p.
    """
    x, y = as_equal_weight_values(P, "P"), as_equal_weight_values(Q, "Q")
    if x.shape != y.shape:
        raise ValueError(f"particle sets must have the same shape (n, |S||A|), got {x.shape} and {y.shape}")
    if p < 1:
        raise ValueError(f"p must be >= 1, got {p}")
    cost = ground_distances(x, y, norm) ** p
    rows, cols = scipy.optimize.linear_sum_assignment(cost)
    return float(cost[rows, cols].mean() ** (1.0 / p))
