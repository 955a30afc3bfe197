"""Exact tabular Epistemic Bellman Operators: the reference the agents are checked against.

- ``mdp``: tabular MDPs (R, T, gamma) and policies pi as arrays, Q^pi by a direct solve;
- ``bellman``: the contractions B_D (policy evaluation with its affine form (A, b), lambda-return,
  optimality/max, double-sample);
- ``distributions``: Gaussian and weighted-particle distributions over Q and one EBO step for each;
- ``fixed_point``: Theorem 4.3's fixed point, by the Kronecker formula and by a Lyapunov solve;
- ``wasserstein``: W2 between Gaussians, exact W_p between equal-weight particle sets;
- ``experiments``, ``overestimation``, ``figures``, ``command``: the paper's Figures 1-3 and the
  appendix overestimation experiment (``ebo-bench tabular``).
"""
