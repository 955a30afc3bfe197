"""The fixed point of the EBO for an affine contraction B Q = A Q + b (Theorem 4.3).

Its mean is Q_B, the fixed point of B, and its covariance Sigma_Q solves the discrete Lyapunov
equation Sigma_Q = A Sigma_Q A^T + Sigma_eps, i.e. Vec(Sigma_Q) = (I - A (x) A)^{-1} Vec(Sigma_eps).
Two routes are given, which must agree: the paper's Kronecker formula (O(d^6), small d only)
and scipy's Lyapunov solver (O(d^3)).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from ebo_bench.tabular.bellman import AffineOperator
from ebo_bench.tabular.distributions import GaussianQ, check_covariance


def check_contraction(B: AffineOperator) -> None:
    """Raise ``ValueError`` unless A's spectral radius is < 1; otherwise I - A (x) A is singular, no fixed point."""
    radius = float(np.abs(np.linalg.eigvals(B.A)).max())
    if radius >= 1.0:
        raise ValueError(f"B is not a contraction: the spectral radius of A is {radius:.6g}, it must be < 1")


def fixed_point_kronecker(B: AffineOperator, noise_cov: np.ndarray) -> GaussianQ:
    """Theorem 4.3 as written: mean Q_B, Vec(Sigma_Q) = (I - A (x) A)^{-1} Vec(Sigma_eps)."""
    check_contraction(B)
    d = B.dim
    noise_cov = check_covariance(noise_cov, d, "noise_cov (Sigma_eps)")
    # Vec stacks columns, and Vec(A X A^T) = (A (x) A) Vec(X); order="F" is column-stacking.
    vec_sigma = np.linalg.solve(np.eye(d * d) - np.kron(B.A, B.A), noise_cov.reshape(-1, order="F"))
    sigma_q = vec_sigma.reshape(d, d, order="F")
    return GaussianQ(mean=B.fixed_point(), cov=(sigma_q + sigma_q.T) / 2)  # symmetrise rounding only


def fixed_point_lyapunov(B: AffineOperator, noise_cov: np.ndarray) -> GaussianQ:
    """The same fixed point by scipy's discrete Lyapunov solve of Sigma_Q = A Sigma_Q A^T + Sigma_eps."""
    check_contraction(B)
    noise_cov = check_covariance(noise_cov, B.dim, "noise_cov (Sigma_eps)")
    sigma_q = scipy.linalg.solve_discrete_lyapunov(B.A, noise_cov)
    return GaussianQ(mean=B.fixed_point(), cov=(sigma_q + sigma_q.T) / 2)
