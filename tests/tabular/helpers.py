"""Random inputs for the tabular tests, built from a seed so hypothesis can drive them."""

from __future__ import annotations

import numpy as np

from ebo_bench.tabular.mdp import TabularMDP, random_mdp, random_policy


def random_covariance(rng: np.random.Generator, dim: int, scale: float = 1.0) -> np.ndarray:
    """A random symmetric positive-definite matrix (Wishart-like, well conditioned)."""
    M = rng.standard_normal((dim, dim + 2))
    return scale * (M @ M.T) / (dim + 2) + 1e-3 * scale * np.eye(dim)


def mdp_and_policy(seed: int, num_states: int, num_actions: int, gamma: float) -> tuple[TabularMDP, np.ndarray]:
    rng = np.random.default_rng(seed)
    return random_mdp(rng, num_states, num_actions, gamma), random_policy(rng, num_states, num_actions)


def q_pi_via_state_values(mdp: TabularMDP, pi: np.ndarray) -> np.ndarray:
    """Q^pi by another route than (I - gamma T^pi)^{-1} R: V^pi = (I - gamma P_pi)^{-1} r_pi on states,
    then Q^pi(s, a) = R(s, a) + gamma sum_s' T(s, a, s') V^pi(s')."""
    P_pi = np.einsum("sa,sat->st", pi, mdp.T)
    r_pi = (pi * mdp.R).sum(axis=1)
    V = np.linalg.solve(np.eye(mdp.num_states) - mdp.gamma * P_pi, r_pi)
    return (mdp.R + mdp.gamma * mdp.T @ V).reshape(-1)
