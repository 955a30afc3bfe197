"""Theorem 4.3: the EBO's fixed point for affine B, by formula, by Lyapunov solve and by Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

from ebo_bench.tabular.bellman import AffineOperator, lambda_return, policy_evaluation
from ebo_bench.tabular.distributions import GaussianQ, ebo_particles
from ebo_bench.tabular.experiments import appendix_b1_setting
from ebo_bench.tabular.fixed_point import fixed_point_kronecker, fixed_point_lyapunov
from ebo_bench.tabular.mdp import appendix_b1_mdp
from tests.tabular.helpers import mdp_and_policy, q_pi_via_state_values, random_covariance


@pytest.mark.parametrize("seed, S, A, gamma", [(0, 3, 2, 0.9), (1, 4, 3, 0.99), (2, 1, 4, 0.5)])
def test_mean_is_q_pi_and_both_covariance_routes_agree(seed, S, A, gamma):
    mdp, pi = mdp_and_policy(seed, S, A, gamma)
    B = policy_evaluation(mdp, pi)
    noise_cov = random_covariance(np.random.default_rng(seed), S * A, scale=0.3)
    kron, lyap = fixed_point_kronecker(B, noise_cov), fixed_point_lyapunov(B, noise_cov)
    np.testing.assert_allclose(kron.mean, q_pi_via_state_values(mdp, pi), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(kron.mean, lyap.mean, rtol=1e-12)
    np.testing.assert_allclose(kron.cov, lyap.cov, rtol=1e-8, atol=1e-10 * np.abs(lyap.cov).max())
    # The defining equation Sigma_Q = A Sigma_Q A^T + Sigma_eps, and the series sum_k A^k Sigma_eps (A^k)^T.
    np.testing.assert_allclose(kron.cov, B.A @ kron.cov @ B.A.T + noise_cov, rtol=1e-8, atol=1e-12)
    series, term = np.zeros_like(noise_cov), noise_cov
    for _ in range(5000):
        series, term = series + term, B.A @ term @ B.A.T
        if np.abs(term).max() < 1e-14:
            break
    np.testing.assert_allclose(kron.cov, series, rtol=1e-6, atol=1e-10)


def test_lambda_return_fixed_point_has_mean_q_pi():
    # Theorem 4.3 holds for any affine contraction: B_lambda has the same fixed point Q^pi as B^pi.
    mdp, pi = mdp_and_policy(3, 3, 2, 0.9)
    noise_cov = 0.2 * np.eye(6)
    B = lambda_return(mdp, pi, 0.8)
    kron, lyap = fixed_point_kronecker(B, noise_cov), fixed_point_lyapunov(B, noise_cov)
    np.testing.assert_allclose(kron.mean, q_pi_via_state_values(mdp, pi), rtol=1e-9)
    np.testing.assert_allclose(kron.cov, lyap.cov, rtol=1e-8)


def test_appendix_b1_fixed_point_by_hand():
    # A = gamma 1 pi^T, so Sigma_Q = Sigma_eps + (pi^T Sigma_eps pi) gamma^2 / (1 - gamma^2) 1 1^T.
    mdp, pi = appendix_b1_mdp()
    B, _, noise_cov = appendix_b1_setting()
    g, p = mdp.gamma, pi[0]
    expected = noise_cov + (p @ noise_cov @ p) * g**2 / (1 - g**2) * np.ones((2, 2))
    np.testing.assert_allclose(fixed_point_kronecker(B, noise_cov).cov, expected, rtol=1e-10)


def within_sampling_error(samples: np.ndarray, target: GaussianQ, z: float = 5.0) -> None:
    """Sample mean and covariance of iid draws against N(mean, cov), entry by entry in standard errors."""
    n = samples.shape[0]
    mean, cov = target.mean, target.cov
    mean_se = np.sqrt(np.diag(cov) / n)
    # Var of a sample covariance entry of a Gaussian: (Sigma_ii Sigma_jj + Sigma_ij^2) / n.
    cov_se = np.sqrt((np.outer(np.diag(cov), np.diag(cov)) + cov**2) / n)
    mean_z = np.abs(samples.mean(axis=0) - mean) / mean_se
    cov_z = np.abs(np.cov(samples, rowvar=False) - cov) / cov_se
    assert mean_z.max() < z, f"sample mean off by {mean_z.max():.1f} standard errors"
    assert cov_z.max() < z, f"sample covariance off by {cov_z.max():.1f} standard errors"


@pytest.mark.parametrize("case", ["appendix_b1", "random_3x2"])
def test_monte_carlo_particle_ebo_reaches_the_theorem_4_3_fixed_point(case):
    rng = np.random.default_rng(10)
    if case == "appendix_b1":
        B, P, noise_cov = appendix_b1_setting()
        iterations = 100  # 0.9^100 ~ 3e-5 of the initial distance: below the sampling error
    else:
        mdp, pi = mdp_and_policy(11, 3, 2, 0.6)
        B, noise_cov = policy_evaluation(mdp, pi), random_covariance(rng, 6, scale=0.2)
        P, iterations = GaussianQ(np.zeros(6), 2.0 * np.eye(6)), 30  # 0.6^30 ~ 2e-7
    particles = P.to_particles(rng, 100_000)
    for _ in range(iterations):
        particles = ebo_particles(particles, B, noise_cov, rng)
    within_sampling_error(particles.values, fixed_point_lyapunov(B, noise_cov))


def test_non_contraction_is_rejected():
    B = AffineOperator(A=np.array([[1.0, 0.0], [0.0, 0.5]]), b=np.zeros(2))
    with pytest.raises(ValueError, match="not a contraction"):
        fixed_point_kronecker(B, np.eye(2))
    with pytest.raises(ValueError, match="not a contraction"):
        fixed_point_lyapunov(B, np.eye(2))


def test_bad_noise_covariance_is_rejected():
    B, _, _ = appendix_b1_setting()
    with pytest.raises(ValueError, match=r"must have shape \(2, 2\)"):
        fixed_point_kronecker(B, np.eye(3))
    with pytest.raises(ValueError, match="symmetric"):
        fixed_point_lyapunov(B, np.array([[1.0, 0.5], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="positive semi-definite"):
        fixed_point_lyapunov(B, np.array([[1.0, 0.0], [0.0, -1.0]]))
