"""Tabular MDPs as arrays, in the paper's notation (Section 2.1).

Q-values are vectors in R^{|S||A|}, flattened state-major: index ``s * |A| + a``, so
``Q.reshape(S, A)[s, a] == Q[s * A + a]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Row sums of T and pi must be 1 to this tolerance; looser than float64 rounding so that
# Dirichlet draws and hand-typed probabilities (the appendix's pi) pass.
STOCHASTIC_ATOL = 1e-6


def check_gamma(gamma: float) -> float:
    """Return ``gamma`` as a float, or raise ``ValueError`` unless ``0 <= gamma < 1``."""
    gamma = float(gamma)
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1), got {gamma}")
    return gamma


def check_stochastic(matrix: np.ndarray, name: str) -> None:
    """Raise ``ValueError`` unless every row (last axis) of ``matrix`` is a probability vector."""
    if not np.all(np.isfinite(matrix)):
        raise ValueError(f"{name} must be finite, got non-finite entries")
    if np.any(matrix < 0):
        raise ValueError(f"{name} must be non-negative (it is a probability), min entry {matrix.min():.3g}")
    sums = matrix.sum(axis=-1)
    worst = np.abs(sums - 1.0).max()
    if worst > STOCHASTIC_ATOL:
        raise ValueError(
            f"{name} is not stochastic: its rows must sum to 1 over the last axis, worst sum {1 + worst:.6g}"
        )


@dataclass(frozen=True)
class TabularMDP:
    """An MDP (S, A, T, R, gamma) with reward ``R[s, a]`` and transition ``T[s, a, s']``."""

    R: np.ndarray
    T: np.ndarray
    gamma: float

    def __post_init__(self) -> None:
        R = np.asarray(self.R, dtype=np.float64)
        T = np.asarray(self.T, dtype=np.float64)
        if R.ndim != 2:
            raise ValueError(f"R must have shape (|S|, |A|), got shape {R.shape}")
        S, A = R.shape
        if T.shape != (S, A, S):
            raise ValueError(f"T must have shape (|S|, |A|, |S|) = {(S, A, S)} to match R {R.shape}, got {T.shape}")
        if not np.all(np.isfinite(R)):
            raise ValueError("R must be finite")
        check_stochastic(T, "T")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "T", T)
        object.__setattr__(self, "gamma", check_gamma(self.gamma))

    @property
    def num_states(self) -> int:
        return self.R.shape[0]

    @property
    def num_actions(self) -> int:
        return self.R.shape[1]

    @property
    def dim(self) -> int:
        """|S||A|, the dimension of a Q-vector."""
        return self.R.size


def check_policy(mdp: TabularMDP, pi: np.ndarray) -> np.ndarray:
    """Return ``pi`` as float64 ``(|S|, |A|)``, or raise ``ValueError`` if it is the wrong shape or not stochastic."""
    pi = np.asarray(pi, dtype=np.float64)
    if pi.shape != mdp.R.shape:
        raise ValueError(f"pi must have shape (|S|, |A|) = {mdp.R.shape}, got {pi.shape}")
    check_stochastic(pi, "pi")
    return pi


def state_action_transition(mdp: TabularMDP, pi: np.ndarray) -> np.ndarray:
    """T^pi, the |S||A| x |S||A| matrix of Equation 1: (T^pi)_{sa,s'a'} = T_{sas'} pi_{s'a'}."""
    pi = check_policy(mdp, pi)
    S, A = mdp.R.shape
    return (mdp.T[:, :, :, None] * pi[None, None, :, :]).reshape(S * A, S * A)


def q_pi(mdp: TabularMDP, pi: np.ndarray) -> np.ndarray:
    """Q^pi, the fixed point of B Q = R + gamma T^pi Q: solve (I - gamma T^pi) Q = R."""
    T_pi = state_action_transition(mdp, pi)
    return np.linalg.solve(np.eye(mdp.dim) - mdp.gamma * T_pi, mdp.R.reshape(-1))


def v_pi(mdp: TabularMDP, pi: np.ndarray) -> np.ndarray:
    """V^pi(s) = sum_a pi(a|s) Q^pi(s, a)."""
    pi = check_policy(mdp, pi)
    return (pi * q_pi(mdp, pi).reshape(mdp.R.shape)).sum(axis=1)


def random_mdp(
    rng: np.random.Generator,
    num_states: int,
    num_actions: int,
    gamma: float,
    reward_std: float = 1.0,
    concentration: float = 1.0,
) -> TabularMDP:
    """An MDP with T[s, a] ~ Dirichlet(concentration) and R[s, a] ~ N(0, reward_std^2), as in the appendix."""
    if num_states < 1 or num_actions < 1:
        raise ValueError(f"need at least one state and one action, got |S|={num_states}, |A|={num_actions}")
    T = rng.dirichlet(np.full(num_states, concentration), size=(num_states, num_actions))
    R = reward_std * rng.standard_normal((num_states, num_actions))
    return TabularMDP(R=R, T=T, gamma=gamma)


def random_policy(rng: np.random.Generator, num_states: int, num_actions: int) -> np.ndarray:
    """A stochastic policy with pi(.|s) ~ Dirichlet(1)."""
    return rng.dirichlet(np.ones(num_actions), size=num_states)


# Appendix B.1: one state, two actions (both return to the one state), gamma 0.9.
APPENDIX_B1_R = np.array([0.05192758, -0.7084503])
APPENDIX_B1_PI = np.array([0.4352794, 0.5647206])
APPENDIX_B1_GAMMA = 0.9
APPENDIX_B1_NOISE_COV = np.diag([0.2, 0.2])  # Sigma_eps of the likelihood p(Q | q') = B q' + eps
APPENDIX_B1_INIT_COV = np.diag([2.0, 2.0])  # the initial distribution N(0, diag(2, 2))


def appendix_b1_mdp() -> tuple[TabularMDP, np.ndarray]:
    """The MDP and evaluated policy of the paper's appendix B.1 (Figures 2 and 3)."""
    mdp = TabularMDP(R=APPENDIX_B1_R[None, :], T=np.ones((1, 2, 1)), gamma=APPENDIX_B1_GAMMA)
    return mdp, APPENDIX_B1_PI[None, :]
