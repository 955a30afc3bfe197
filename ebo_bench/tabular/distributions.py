"""Distributions over Q-values and one application of the EBO to each (Equation 9).

The EBO maps P to Law(B_D(Q) + eps_D), Q ~ P, with eps_D independent of Q:

- a Gaussian P with an affine B Q = A Q + b stays Gaussian, exactly:
  N(A mu + b, A Sigma A^T + Sigma_eps);
- a weighted particle set P = sum_i w_i delta_{q_i} is pushed forward through any B (max too):
  either one noise draw per particle (a Monte Carlo sample of the EBO), or, for a discrete noise
  law sum_k v_k delta_{e_k}, exactly: sum_{i,k} w_i v_k delta_{B(q_i) + e_k}.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ebo_bench.tabular.bellman import AffineOperator, Operator, check_q_batch

# Symmetry and positive-semidefiniteness are checked to this (relative) tolerance.
COVARIANCE_RTOL = 1e-9


def check_covariance(cov: np.ndarray, dim: int, name: str) -> np.ndarray:
    """Return ``cov`` as float64, or raise ``ValueError`` unless it is a symmetric PSD ``(dim, dim)`` matrix."""
    cov = np.asarray(cov, dtype=np.float64)
    if cov.shape != (dim, dim):
        raise ValueError(f"{name} must have shape ({dim}, {dim}) (|S||A| = {dim}), got {cov.shape}")
    scale = max(1.0, float(np.abs(cov).max()))
    if not np.allclose(cov, cov.T, atol=COVARIANCE_RTOL * scale, rtol=0.0):
        raise ValueError(f"{name} must be symmetric")
    smallest = float(np.linalg.eigvalsh(cov).min())
    if smallest < -COVARIANCE_RTOL * scale:
        raise ValueError(f"{name} must be positive semi-definite, smallest eigenvalue {smallest:.3g}")
    return cov


def covariance_factor(cov: np.ndarray) -> np.ndarray:
    """L with L L^T = cov; by eigh rather than Cholesky so that singular covariances (e.g. 0) work."""
    eigenvalues, eigenvectors = np.linalg.eigh(cov)
    return eigenvectors * np.sqrt(np.clip(eigenvalues, 0.0, None))


def sample_gaussian(rng: np.random.Generator, mean: np.ndarray, cov: np.ndarray, n: int) -> np.ndarray:
    """n draws from N(mean, cov), shape (n, d)."""
    return mean + rng.standard_normal((n, mean.shape[0])) @ covariance_factor(cov).T


@dataclass(frozen=True)
class GaussianQ:
    """N(mean, cov) over Q-vectors in R^{|S||A|}."""

    mean: np.ndarray
    cov: np.ndarray

    def __post_init__(self) -> None:
        mean = np.asarray(self.mean, dtype=np.float64)
        if mean.ndim != 1:
            raise ValueError(f"mean must be a vector of shape (|S||A|,), got shape {mean.shape}")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "cov", check_covariance(self.cov, mean.shape[0], "cov"))

    @property
    def dim(self) -> int:
        return self.mean.shape[0]

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return sample_gaussian(rng, self.mean, self.cov, n)

    def to_particles(self, rng: np.random.Generator, n: int) -> ParticleQ:
        return ParticleQ.equal_weights(self.sample(rng, n))


@dataclass(frozen=True)
class ParticleQ:
    """sum_i w_i delta_{q_i}: ``values`` of shape (n, |S||A|) and ``weights`` (n,) summing to 1."""

    values: np.ndarray
    weights: np.ndarray

    def __post_init__(self) -> None:
        values = np.asarray(self.values, dtype=np.float64)
        weights = np.asarray(self.weights, dtype=np.float64)
        if values.ndim != 2 or values.shape[0] == 0:
            raise ValueError(f"values must have shape (n, |S||A|) with n >= 1, got {values.shape}")
        if weights.shape != (values.shape[0],):
            raise ValueError(
                f"weights must have shape ({values.shape[0]},) to match values {values.shape}, got {weights.shape}"
            )
        if np.any(weights < 0) or abs(weights.sum() - 1.0) > 1e-9:
            raise ValueError(f"weights must be non-negative and sum to 1, got sum {weights.sum():.6g}")
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "weights", weights)

    @classmethod
    def equal_weights(cls, values: np.ndarray) -> ParticleQ:
        values = np.asarray(values, dtype=np.float64)
        return cls(values, np.full(values.shape[0], 1.0 / values.shape[0]))

    @property
    def dim(self) -> int:
        return self.values.shape[1]

    def mean(self) -> np.ndarray:
        return self.weights @ self.values

    def cov(self) -> np.ndarray:
        """The covariance of the weighted measure itself (normalised by 1, not n - 1)."""
        centred = self.values - self.mean()
        return (centred * self.weights[:, None]).T @ centred


def ebo_gaussian(P: GaussianQ, B: AffineOperator, noise_cov: np.ndarray) -> GaussianQ:
    """Exact EBO of a Gaussian under affine B Q = A Q + b: N(A mu + b, A Sigma A^T + Sigma_eps)."""
    if B.dim != P.dim:
        raise ValueError(f"operator acts on R^{B.dim} but the distribution is over R^{P.dim}")
    noise_cov = check_covariance(noise_cov, P.dim, "noise_cov (Sigma_eps)")
    return GaussianQ(mean=B.A @ P.mean + B.b, cov=B.A @ P.cov @ B.A.T + noise_cov)


def ebo_particles(P: ParticleQ, B: Operator, noise_cov: np.ndarray, rng: np.random.Generator) -> ParticleQ:
    """One Monte Carlo EBO step: q_i <- B(q_i) + eps_i with eps_i ~ N(0, Sigma_eps) iid, weights kept."""
    noise_cov = check_covariance(noise_cov, P.dim, "noise_cov (Sigma_eps)")
    eps = sample_gaussian(rng, np.zeros(P.dim), noise_cov, P.values.shape[0])
    return ParticleQ(B(P.values) + eps, P.weights)


def ebo_particles_exact(P: ParticleQ, B: Operator, noise: ParticleQ) -> ParticleQ:
    """The exact EBO for a discrete noise law: every particle B(q_i) shifted by every noise atom e_k.

    Returns n * m particles (particle-major) with weights w_i v_k; this is Law(B(Q) + eps) itself,
    not a sample of it, so Theorem 4.2's inequality holds for it with no sampling error.
    """
    if noise.dim != P.dim:
        raise ValueError(f"noise is over R^{noise.dim} but the distribution is over R^{P.dim}")
    pushed = check_q_batch(B(P.values), P.dim, "B(Q)")
    values = (pushed[:, None, :] + noise.values[None, :, :]).reshape(-1, P.dim)
    weights = (P.weights[:, None] * noise.weights[None, :]).reshape(-1)
    return ParticleQ(values, weights)
