"""One EBO step: Theorem 4.2's contraction (property tests) and Gaussian vs particle moments."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ebo_bench.tabular.bellman import lambda_return, optimality, policy_evaluation
from ebo_bench.tabular.distributions import (
    GaussianQ,
    ParticleQ,
    ebo_gaussian,
    ebo_particles,
    ebo_particles_exact,
)
from ebo_bench.tabular.experiments import iterate_gaussian_ebo
from ebo_bench.tabular.fixed_point import fixed_point_lyapunov
from ebo_bench.tabular.wasserstein import w2_gaussian, wasserstein_particles
from tests.tabular.helpers import mdp_and_policy, random_covariance

PROPERTY = settings(max_examples=40, deadline=None)
TOL = 1e-9

mdp_shapes = st.tuples(
    st.integers(0, 2**32 - 1),  # seed of the MDP, policy and distributions
    st.integers(1, 4),  # |S|
    st.integers(1, 3),  # |A|
    st.floats(0.0, 0.99),  # gamma
)


def operator(kind: str, mdp, pi):
    if kind == "policy_evaluation":
        return policy_evaluation(mdp, pi)
    if kind == "lambda_return":
        return lambda_return(mdp, pi, 0.6)
    return optimality(mdp)


def noise_atoms(rng: np.random.Generator, dim: int, m: int) -> ParticleQ:
    """A discrete noise law: m draws of N(0, Sigma_eps), equal weights (the same law for P and Q)."""
    cov = random_covariance(rng, dim, scale=rng.uniform(0.01, 2.0))
    return GaussianQ(np.zeros(dim), cov).to_particles(rng, m)


@PROPERTY
@given(
    shape=mdp_shapes,
    kind=st.sampled_from(["policy_evaluation", "lambda_return", "optimality"]),
    n=st.integers(1, 6),
    m=st.integers(1, 4),
    p=st.sampled_from([1.0, 2.0, 3.5]),
    spread=st.floats(0.01, 10.0),
)
def test_particle_ebo_is_a_gamma_contraction_in_sup_norm_wasserstein(shape, kind, n, m, p, spread):
    # Theorem 4.2 with Q = (R^{|S||A|}, ||.||_inf): W_p(B P, B Q) <= gamma W_p(P, Q). The EBO is
    # computed exactly (discrete noise), so the inequality must hold with no sampling slack.
    seed, S, A, gamma = shape
    mdp, pi = mdp_and_policy(seed, S, A, gamma)
    B = operator(kind, mdp, pi)
    rng = np.random.default_rng(seed + 1)
    P = ParticleQ.equal_weights(spread * rng.standard_normal((n, S * A)))
    Q = ParticleQ.equal_weights(rng.standard_normal((n, S * A)) + rng.standard_normal(S * A))
    noise = noise_atoms(rng, S * A, m)
    before = wasserstein_particles(P, Q, p=p, norm="sup")
    after = wasserstein_particles(ebo_particles_exact(P, B, noise), ebo_particles_exact(Q, B, noise), p=p, norm="sup")
    assert after <= gamma * before + TOL * (1 + before)


@PROPERTY
@given(shape=mdp_shapes, n=st.integers(2, 6), m=st.integers(1, 4), p=st.sampled_from([1.0, 2.0]))
def test_gaussian_ebo_contracts_in_sup_norm_wasserstein_via_samples(shape, n, m, p):
    # Gaussians P, Q are represented by samples, and eps by samples of N(0, Sigma_eps); the EBO of
    # these empirical laws is exact, so Theorem 4.2 holds for them exactly.
    seed, S, A, gamma = shape
    mdp, pi = mdp_and_policy(seed, S, A, gamma)
    B = policy_evaluation(mdp, pi)
    rng = np.random.default_rng(seed + 2)
    d = S * A
    P = GaussianQ(rng.standard_normal(d), random_covariance(rng, d)).to_particles(rng, n)
    Q = GaussianQ(3 * rng.standard_normal(d), random_covariance(rng, d, scale=4.0)).to_particles(rng, n)
    noise = noise_atoms(rng, d, m)
    before = wasserstein_particles(P, Q, p=p, norm="sup")
    after = wasserstein_particles(ebo_particles_exact(P, B, noise), ebo_particles_exact(Q, B, noise), p=p, norm="sup")
    assert after <= gamma * before + TOL * (1 + before)


@PROPERTY
@given(shape=mdp_shapes, lam=st.floats(0.0, 1.0))
def test_gaussian_ebo_w2_is_bounded_by_the_euclidean_lipschitz_constant(shape, lam):
    # The proof's coupling argument in the Euclidean norm: B is ||A||_2-Lipschitz, so
    # W2(B P, B Q) <= ||A||_2 W2(P, Q), in closed form. (||A||_2 may exceed gamma; see the MDP tests.)
    seed, S, A, gamma = shape
    mdp, pi = mdp_and_policy(seed, S, A, gamma)
    B = lambda_return(mdp, pi, lam)
    rng = np.random.default_rng(seed + 3)
    d = S * A
    P = GaussianQ(rng.standard_normal(d), random_covariance(rng, d))
    Q = GaussianQ(rng.standard_normal(d), random_covariance(rng, d, scale=3.0))
    noise_cov = random_covariance(rng, d, scale=0.5)
    before = w2_gaussian(P, Q)
    after = w2_gaussian(ebo_gaussian(P, B, noise_cov), ebo_gaussian(Q, B, noise_cov))
    assert after <= B.euclidean_modulus() * before + 1e-7 * (1 + before)


@pytest.mark.parametrize("seed, S, A, gamma", [(0, 4, 2, 0.9), (1, 3, 3, 0.5), (2, 5, 2, 0.95)])
def test_euclidean_w2_contracts_asymptotically_at_rate_gamma(seed, S, A, gamma):
    # W2(B^n P, P_B) is dominated by the mean error A^n (mu - Q^pi), whose rate is A's spectral
    # radius: gamma, since T^pi is stochastic.
    mdp, pi = mdp_and_policy(seed, S, A, gamma)
    B = policy_evaluation(mdp, pi)
    noise_cov = 0.2 * np.eye(S * A)
    n = int(np.ceil(np.log(1e-4) / np.log(gamma)))
    path = iterate_gaussian_ebo(GaussianQ(np.zeros(S * A), 2.0 * np.eye(S * A)), B, noise_cov, n + 1)
    fixed = fixed_point_lyapunov(B, noise_cov)
    ratio = w2_gaussian(path[n + 1], fixed) / w2_gaussian(path[n], fixed)
    assert ratio == pytest.approx(gamma, rel=0.01)


def symmetric_noise_atoms(cov: np.ndarray) -> ParticleQ:
    """2d atoms +-sqrt(d) L e_i: mean exactly 0 and covariance exactly L L^T = Sigma_eps."""
    d = cov.shape[0]
    eigenvalues, eigenvectors = np.linalg.eigh(cov)
    L = eigenvectors * np.sqrt(eigenvalues)
    return ParticleQ.equal_weights(np.sqrt(d) * np.concatenate([L.T, -L.T]))


@pytest.mark.parametrize("k", [1, 2, 3])
def test_gaussian_and_exact_particle_ebo_agree_on_two_moments(k):
    # For affine B, mean A mu + b and covariance A Sigma A^T + Sigma_eps hold for any P, so a
    # weighted particle set pushed forward exactly must match the Gaussian EBO to rounding.
    mdp, pi = mdp_and_policy(4, 2, 2, 0.9)
    B = policy_evaluation(mdp, pi)
    rng = np.random.default_rng(5)
    noise_cov = random_covariance(rng, 4, scale=0.3)
    particles = ParticleQ(rng.standard_normal((7, 4)) ** 3, rng.dirichlet(np.ones(7)))  # skewed, unequal weights
    gaussian = GaussianQ(particles.mean(), particles.cov())
    noise = symmetric_noise_atoms(noise_cov)
    for _ in range(k):
        particles, gaussian = ebo_particles_exact(particles, B, noise), ebo_gaussian(gaussian, B, noise_cov)
    np.testing.assert_allclose(particles.mean(), gaussian.mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(particles.cov(), gaussian.cov, rtol=1e-9, atol=1e-12)


def test_gaussian_and_monte_carlo_particle_ebo_agree_after_k_steps():
    mdp, pi = mdp_and_policy(6, 3, 2, 0.9)
    B = policy_evaluation(mdp, pi)
    rng = np.random.default_rng(7)
    noise_cov = random_covariance(rng, 6, scale=0.2)
    gaussian = GaussianQ(rng.standard_normal(6), random_covariance(rng, 6, scale=2.0))
    particles = gaussian.to_particles(rng, 100_000)
    for _ in range(5):
        particles, gaussian = ebo_particles(particles, B, noise_cov, rng), ebo_gaussian(gaussian, B, noise_cov)
    n, mean, cov = 100_000, gaussian.mean, gaussian.cov
    mean_z = np.abs(particles.mean() - mean) / np.sqrt(np.diag(cov) / n)
    cov_z = np.abs(particles.cov() - cov) / np.sqrt((np.outer(np.diag(cov), np.diag(cov)) + cov**2) / n)
    assert mean_z.max() < 5 and cov_z.max() < 5


def test_particle_ebo_pushes_through_the_max_operator():
    mdp, _ = mdp_and_policy(8, 2, 3, 0.8)
    B_star = optimality(mdp)
    values = np.random.default_rng(9).standard_normal((5, 6))
    P = ParticleQ(values, np.full(5, 0.2))
    out = ebo_particles(P, B_star, np.zeros((6, 6)), np.random.default_rng(0))  # no noise: B*(q_i) exactly
    V = values.reshape(5, 2, 3).max(axis=-1)
    np.testing.assert_allclose(out.values, mdp.R.reshape(-1) + 0.8 * np.einsum("sat,nt->nsa", mdp.T, V).reshape(5, 6))
    np.testing.assert_array_equal(out.weights, P.weights)


def test_mismatched_distribution_shapes_are_rejected():
    mdp, pi = mdp_and_policy(0, 2, 2, 0.9)
    B = policy_evaluation(mdp, pi)
    with pytest.raises(ValueError, match="acts on R\\^4 but the distribution is over R\\^3"):
        ebo_gaussian(GaussianQ(np.zeros(3), np.eye(3)), B, np.eye(3))
    with pytest.raises(ValueError, match=r"noise_cov \(Sigma_eps\) must have shape \(4, 4\)"):
        ebo_gaussian(GaussianQ(np.zeros(4), np.eye(4)), B, np.eye(2))
    with pytest.raises(ValueError, match=r"Q must have shape \(\.\.\., 4\)"):
        ebo_particles(ParticleQ.equal_weights(np.zeros((3, 5))), B, np.eye(5), np.random.default_rng(0))
    with pytest.raises(ValueError, match="weights must have shape"):
        ParticleQ(np.zeros((3, 4)), np.ones(2) / 2)
    with pytest.raises(ValueError, match="sum to 1"):
        ParticleQ(np.zeros((2, 4)), np.array([0.5, 0.6]))
    with pytest.raises(ValueError, match="noise is over R\\^2"):
        ebo_particles_exact(ParticleQ.equal_weights(np.zeros((3, 4))), B, ParticleQ.equal_weights(np.zeros((1, 2))))
