"""The data behind the paper's Figures 1-3, as arrays (plotting is in ``figures.py``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import norm

from ebo_bench.tabular.bellman import AffineOperator, policy_evaluation
from ebo_bench.tabular.distributions import GaussianQ, ParticleQ, ebo_gaussian, ebo_particles
from ebo_bench.tabular.fixed_point import fixed_point_lyapunov
from ebo_bench.tabular.mdp import APPENDIX_B1_INIT_COV, APPENDIX_B1_NOISE_COV, appendix_b1_mdp
from ebo_bench.tabular.wasserstein import w2_gaussian


def iterate_gaussian_ebo(P: GaussianQ, B: AffineOperator, noise_cov: np.ndarray, iterations: int) -> list[GaussianQ]:
    """[P, B P, ..., B^n P] by the exact Gaussian EBO."""
    path = [P]
    for _ in range(iterations):
        path.append(ebo_gaussian(path[-1], B, noise_cov))
    return path


def appendix_b1_setting() -> tuple[AffineOperator, GaussianQ, np.ndarray]:
    """Appendix B.1: B Q = R + gamma T^pi Q, the initial N(0, diag(2, 2)) and Sigma_eps = diag(0.2, 0.2)."""
    mdp, pi = appendix_b1_mdp()
    return policy_evaluation(mdp, pi), GaussianQ(np.zeros(2), APPENDIX_B1_INIT_COV), APPENDIX_B1_NOISE_COV


def contraction_curve(
    B: AffineOperator, P: GaussianQ, noise_cov: np.ndarray, gamma: float, iterations: int
) -> dict[str, np.ndarray]:
    """Figure 3: W2(B^n P, P_B) for n = 0..iterations, beside gamma^n."""
    fixed_point = fixed_point_lyapunov(B, noise_cov)
    path = iterate_gaussian_ebo(P, B, noise_cov, iterations)
    n = np.arange(iterations + 1)
    return {
        "iteration": n,
        "w2_to_fixed_point": np.array([w2_gaussian(Q, fixed_point) for Q in path]),
        "gamma_pow": gamma**n,
    }


def particle_path(
    B: AffineOperator, P: GaussianQ, noise_cov: np.ndarray, iterations: int, n: int, rng: np.random.Generator
) -> list[ParticleQ]:
    """The same iteration by the Monte Carlo particle EBO, from n draws of P."""
    path = [P.to_particles(rng, n)]
    for _ in range(iterations):
        path.append(ebo_particles(path[-1], B, noise_cov, rng))
    return path


@dataclass(frozen=True)
class Figure1Setting:
    """One state-action with B q' = r + gamma q' and likelihood p(q | D, q') = N(r + gamma q', sigma^2)."""

    r: float = 1.0
    gamma: float = 0.9
    sigma: float = 0.5
    # The idealised p_target: a two-component mixture, so that it is visibly not Gaussian.
    mixture_weights: tuple[float, ...] = (0.6, 0.4)
    mixture_means: tuple[float, ...] = (0.0, 3.5)
    mixture_stds: tuple[float, ...] = (0.6, 0.8)
    ensemble_size: int = 6


def mixture_density(q: np.ndarray, weights, means, stds) -> np.ndarray:
    return sum(w * norm.pdf(q, m, s) for w, m, s in zip(weights, means, stds, strict=True))


def figure1_data(setting: Figure1Setting, q: np.ndarray, rng: np.random.Generator) -> dict[str, dict[str, np.ndarray]]:
    """Densities on the grid ``q`` (and atoms) for the three rows of Figure 1.

    - idealised: p_main(q) = int N(q; r + gamma q', sigma^2) dp_target(q'). For a Gaussian-mixture
      p_target this is the mixture with components N(r + gamma m_k, gamma^2 s_k^2 + sigma^2).
    - ensemble (BootDQN): p_target = (1/K) sum_k delta_{q'_k} gives the mixture (1/K) sum_k
      N(r + gamma q'_k, sigma^2); each member keeps its own mode, r + gamma q'_k.
    - Laplace (EVE): p_target = N(m, s^2) (moment-matched to the idealised one); one sample
      q~' ~ p_target and the Laplace approximation around the mode: N(r + gamma q~', sigma^2).
      The exact marginal N(r + gamma m, gamma^2 s^2 + sigma^2) is given for comparison.
    """
    s = setting
    w, m, sd = (np.asarray(x, dtype=np.float64) for x in (s.mixture_weights, s.mixture_means, s.mixture_stds))
    ideal_target = mixture_density(q, w, m, sd)
    ideal_main = mixture_density(q, w, s.r + s.gamma * m, np.sqrt(s.gamma**2 * sd**2 + s.sigma**2))

    component = rng.choice(len(w), size=s.ensemble_size, p=w)
    members = rng.normal(m[component], sd[component])  # q'_k ~ p_target
    weights = np.full(s.ensemble_size, 1.0 / s.ensemble_size)
    ensemble_main = mixture_density(q, weights, s.r + s.gamma * members, np.full(s.ensemble_size, s.sigma))

    target_mean = float(w @ m)
    target_std = float(np.sqrt(w @ (sd**2 + m**2) - target_mean**2))
    one_sample = rng.normal(target_mean, target_std)  # q~' ~ p_target
    return {
        "idealised": {"target": ideal_target, "main": ideal_main},
        "ensemble": {
            "target_atoms": members,
            "main_mixture": ensemble_main,
            "main_atoms": s.r + s.gamma * members,
            "atom_weights": weights,
        },
        "laplace": {
            "target": norm.pdf(q, target_mean, target_std),
            "one_sample": np.array([one_sample]),
            "main_exact": norm.pdf(q, s.r + s.gamma * target_mean, np.sqrt(s.gamma**2 * target_std**2 + s.sigma**2)),
            "main_laplace": norm.pdf(q, s.r + s.gamma * one_sample, s.sigma),
        },
    }
