"""The appendix's overestimation experiment: Thompson sampling on the max-operator EBO.

Many chains iterate Q <- R + gamma T max Q + eps (the particle EBO of the optimality operator)
until they reach its fixed point. The Thompson-sampling policy picks, in each state, the greedy
action of a random chain. Its value as the chains imagine it, sum_a pi_ts(a|s) E[Q(s, a)],
exceeds its true value V^{pi_ts}: E max >= max E (Jensen), and the gap grows with sigma_eps.
The double-sample EBO (two tables, each evaluated at the action the other selects) removes it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ebo_bench.tabular.bellman import double_sample, optimality
from ebo_bench.tabular.mdp import TabularMDP, random_mdp, v_pi

SAMPLERS = ("ebo", "double_sample_ebo")


@dataclass(frozen=True)
class OverestimationConfig:
    """The appendix setting.

    The authors' ``thompson_sampling.py`` runs 10 MDPs x 10 noise levels x 500 chains x 200
    iterations; the defaults here are smaller so that ``ebo-bench tabular`` stays well under a
    minute on 2 busy cores. The gap is linear in sigma_eps with a small spread, so they suffice.
    """

    num_states: int = 30
    num_actions: int = 5
    gamma: float = 0.9
    reward_std: float = 0.1  # R(s, a) ~ N(0, 0.1^2), the appendix's "Gaussian rewards"
    concentration: float = 1.0  # T(s, a) ~ Dirichlet(1)
    noise_levels: tuple[float, ...] = tuple(np.linspace(0.0, 2.0, 9))  # sigma_eps, eps ~ N(0, sigma_eps^2 I)
    num_mdps: int = 5
    chains: int = 200
    iterations: int = 100  # from Q = 0, gamma^100 ~ 3e-5: every chain is at the EBO's fixed point

    def __post_init__(self) -> None:
        for name in ("num_states", "num_actions", "num_mdps", "chains", "iterations"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if min(self.noise_levels) < 0:
            raise ValueError(f"noise levels (sigma_eps) must be >= 0, got {self.noise_levels}")


def thompson_policy(Q: np.ndarray) -> np.ndarray:
    """pi_ts(a|s) = P(a is greedy in s) over the chains; ``Q`` has shape (chains, S, A), ties split evenly."""
    greedy = Q == Q.max(axis=-1, keepdims=True)
    return (greedy / greedy.sum(axis=-1, keepdims=True)).mean(axis=0)


def value_gap(mdp: TabularMDP, Q: np.ndarray) -> float:
    """Mean over states of the imagined value sum_a pi_ts E[Q] minus the true value V^{pi_ts}."""
    pi_ts = thompson_policy(Q)
    imagined = (pi_ts * Q.mean(axis=0)).sum(axis=-1)
    return float((imagined - v_pi(mdp, pi_ts)).mean())


def run_chains(
    mdp: TabularMDP, noise_levels: np.ndarray, chains: int, iterations: int, rng: np.random.Generator, sampler: str
) -> np.ndarray:
    """Iterate the particle EBO for every noise level at once; returns Q of shape (levels, chains, S, A).

    All levels share the standard-normal draws z (eps = sigma_eps z): each level is still an exact
    sample, and the gap curve over sigma_eps is smoother for it.
    """
    S, A = mdp.R.shape
    sigma = np.asarray(noise_levels, dtype=np.float64)[:, None, None]  # eps = sigma_eps z, z ~ N(0, I)
    Q = np.zeros((len(sigma), chains, S * A))
    if sampler == "ebo":
        B_star = optimality(mdp)
        for _ in range(iterations):
            Q = B_star(Q) + sigma * rng.standard_normal((chains, S * A))
    elif sampler == "double_sample_ebo":
        B_double = double_sample(mdp)
        Q_sel = np.zeros_like(Q)
        for _ in range(iterations):
            z, z_sel = rng.standard_normal((2, chains, S * A))
            Q, Q_sel = B_double(Q, Q_sel) + sigma * z, B_double(Q_sel, Q) + sigma * z_sel
    else:
        raise ValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
    return Q.reshape(len(sigma), chains, S, A)


def run_overestimation(config: OverestimationConfig, seed: int | np.random.Generator = 0) -> dict[str, np.ndarray]:
    """The value gap per sampler, noise level and MDP: arrays of shape (levels, num_mdps)."""
    rng = np.random.default_rng(seed)
    levels = np.asarray(config.noise_levels, dtype=np.float64)
    gaps = {name: np.empty((len(levels), config.num_mdps)) for name in SAMPLERS}
    for m in range(config.num_mdps):
        mdp = random_mdp(
            rng, config.num_states, config.num_actions, config.gamma, config.reward_std, config.concentration
        )
        for name in SAMPLERS:
            Q = run_chains(mdp, levels, config.chains, config.iterations, rng, name)
            gaps[name][:, m] = [value_gap(mdp, Q[level]) for level in range(len(levels))]
    return {"noise_levels": levels, **gaps}
