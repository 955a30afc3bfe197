"""Bellman operators B_D on batches of Q-vectors: the contractions inside an EBO.

Every operator maps an array of Q-vectors of shape ``(..., |S||A|)`` to one of the same shape,
so the particle EBO is one call on all particles.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ebo_bench.tabular.mdp import TabularMDP, state_action_transition

# Any B_D: (..., |S||A|) -> (..., |S||A|).
Operator = Callable[[np.ndarray], np.ndarray]


def check_q_batch(Q: np.ndarray, dim: int, name: str = "Q") -> np.ndarray:
    """Return ``Q`` as float64, or raise ``ValueError`` unless its last axis has length ``dim``."""
    Q = np.asarray(Q, dtype=np.float64)
    if Q.ndim < 1 or Q.shape[-1] != dim:
        raise ValueError(f"{name} must have shape (..., {dim}) (|S||A| = {dim}), got {Q.shape}")
    return Q


@dataclass(frozen=True)
class AffineOperator:
    """B Q = A Q + b (Theorem 4.3's affine form)."""

    A: np.ndarray
    b: np.ndarray

    def __post_init__(self) -> None:
        A = np.asarray(self.A, dtype=np.float64)
        b = np.asarray(self.b, dtype=np.float64)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise ValueError(f"A must be a square matrix, got shape {A.shape}")
        if b.shape != (A.shape[0],):
            raise ValueError(f"b must have shape ({A.shape[0]},) to match A {A.shape}, got {b.shape}")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "b", b)

    @property
    def dim(self) -> int:
        return self.b.shape[0]

    def __call__(self, Q: np.ndarray) -> np.ndarray:
        Q = check_q_batch(Q, self.dim)
        return Q @ self.A.T + self.b

    def fixed_point(self) -> np.ndarray:
        """Q_B, solving Q = A Q + b."""
        return np.linalg.solve(np.eye(self.dim) - self.A, self.b)

    def sup_norm_modulus(self) -> float:
        """||A||_inf, the Lipschitz constant of B in the sup-norm (the max absolute row sum)."""
        return float(np.abs(self.A).sum(axis=1).max())

    def euclidean_modulus(self) -> float:
        """||A||_2, the Lipschitz constant of B in the Euclidean norm (largest singular value)."""
        return float(np.linalg.norm(self.A, 2))


def policy_evaluation(mdp: TabularMDP, pi: np.ndarray) -> AffineOperator:
    """B^pi Q = R + gamma T^pi Q, so A = gamma T^pi and b = R."""
    return AffineOperator(A=mdp.gamma * state_action_transition(mdp, pi), b=mdp.R.reshape(-1))


def lambda_return(mdp: TabularMDP, pi: np.ndarray, lam: float) -> AffineOperator:
    """The lambda-return operator B_lambda = (1 - lambda) sum_n lambda^(n-1) (B^pi)^n.

    Summing the geometric series gives B_lambda Q = (I - gamma lambda T^pi)^{-1} (R + gamma (1 - lambda) T^pi Q):
    lambda = 0 is the one-step B^pi, lambda -> 1 the Monte Carlo return Q^pi. Its sup-norm modulus is
    gamma (1 - lambda) / (1 - gamma lambda) <= gamma.
    """
    lam = float(lam)
    if not 0.0 <= lam <= 1.0:
        raise ValueError(f"lambda must be in [0, 1], got {lam}")
    T_pi = state_action_transition(mdp, pi)
    resolvent = np.linalg.inv(np.eye(mdp.dim) - mdp.gamma * lam * T_pi)  # sum_k (gamma lambda T^pi)^k
    return AffineOperator(A=mdp.gamma * (1.0 - lam) * resolvent @ T_pi, b=resolvent @ mdp.R.reshape(-1))


def optimality(mdp: TabularMDP) -> Operator:
    """B* Q = R + gamma T max_a' Q(., a'): not affine, but a gamma-contraction in the sup-norm."""
    S, A = mdp.R.shape
    R, T_flat = mdp.R.reshape(-1), mdp.T.reshape(S * A, S)

    def apply(Q: np.ndarray) -> np.ndarray:
        Q = check_q_batch(Q, S * A)
        # max_a' Q(s', a'), as a max over |A| strided views: several times faster than .max(axis=-1)
        V = np.maximum.reduce([Q[..., a::A] for a in range(A)])
        return R + mdp.gamma * V @ T_flat.T

    return apply


def double_sample(mdp: TabularMDP) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """B(Q, Q_sel) = R + gamma T Q(., argmax_a' Q_sel(., a')): evaluate Q at the action another sample selects.

    With Q and Q_sel independent draws from P this is the double-sample EBO's target, the
    tabular analogue of Double DQN; with Q_sel = Q it is the optimality operator.
    """
    S, A = mdp.R.shape
    R, T_flat = mdp.R.reshape(-1), mdp.T.reshape(S * A, S)

    def apply(Q: np.ndarray, Q_sel: np.ndarray) -> np.ndarray:
        Q, Q_sel = check_q_batch(Q, S * A), check_q_batch(Q_sel, S * A, "Q_sel")
        if Q.shape != Q_sel.shape:
            raise ValueError(f"Q and Q_sel must have the same shape, got {Q.shape} and {Q_sel.shape}")
        Q, Q_sel = Q.reshape(*Q.shape[:-1], S, A), Q_sel.reshape(*Q.shape[:-1], S, A)
        selected = np.argmax(Q_sel, axis=-1)[..., None]  # first maximum on ties, e.g. all-zero tables
        V = np.take_along_axis(Q, selected, axis=-1)[..., 0]
        return R + mdp.gamma * V @ T_flat.T

    return apply
