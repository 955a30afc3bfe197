"""MDPs, T^pi and the Bellman operators against facts derived independently of the code under test."""

from __future__ import annotations

import numpy as np
import pytest

from ebo_bench.tabular.bellman import AffineOperator, double_sample, lambda_return, optimality, policy_evaluation
from ebo_bench.tabular.mdp import TabularMDP, appendix_b1_mdp, q_pi, state_action_transition
from tests.tabular.helpers import mdp_and_policy, q_pi_via_state_values


def test_state_action_transition_is_stochastic_and_matches_equation_1():
    mdp, pi = mdp_and_policy(0, num_states=4, num_actions=3, gamma=0.9)
    T_pi = state_action_transition(mdp, pi)
    assert T_pi.shape == (12, 12)
    np.testing.assert_allclose(T_pi.sum(axis=1), 1.0)
    # (T^pi)_{sa,s'a'} = T_{sas'} pi_{s'a'}, entry by entry with the flattening s * |A| + a.
    s, a, s2, a2 = 2, 1, 3, 0
    assert T_pi[s * 3 + a, s2 * 3 + a2] == pytest.approx(mdp.T[s, a, s2] * pi[s2, a2])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_q_pi_equals_the_state_value_route(seed):
    mdp, pi = mdp_and_policy(seed, num_states=5, num_actions=3, gamma=0.95)
    np.testing.assert_allclose(q_pi(mdp, pi), q_pi_via_state_values(mdp, pi), rtol=1e-10, atol=1e-12)


def test_appendix_b1_q_pi_by_hand():
    # One state, both actions return to it: V^pi = pi . R / (1 - gamma), Q^pi = R + gamma V^pi.
    mdp, pi = appendix_b1_mdp()
    V = pi[0] @ mdp.R[0] / (1 - mdp.gamma)
    np.testing.assert_allclose(q_pi(mdp, pi), mdp.R[0] + mdp.gamma * V, rtol=1e-12)


def test_policy_evaluation_affine_form_and_fixed_point():
    mdp, pi = mdp_and_policy(3, num_states=4, num_actions=2, gamma=0.8)
    B = policy_evaluation(mdp, pi)
    Q = np.random.default_rng(0).standard_normal((7, 8))
    # B Q = R + gamma T^pi Q, written out from the definition rather than from (A, b).
    V_next = np.einsum("tb,ntb->nt", pi, Q.reshape(7, 4, 2))
    expected = mdp.R.reshape(-1) + mdp.gamma * np.einsum("sat,nt->nsa", mdp.T, V_next).reshape(7, 8)
    np.testing.assert_allclose(B(Q), expected, rtol=1e-12)
    np.testing.assert_allclose(B.fixed_point(), q_pi_via_state_values(mdp, pi), rtol=1e-10)
    assert B.sup_norm_modulus() == pytest.approx(mdp.gamma)


def test_euclidean_modulus_can_exceed_gamma_on_appendix_b1():
    # Why the contraction tests use the sup-norm: ||gamma T^pi||_2 = gamma sqrt(2 |pi|^2) > gamma here.
    mdp, pi = appendix_b1_mdp()
    B = policy_evaluation(mdp, pi)
    assert B.euclidean_modulus() == pytest.approx(mdp.gamma * np.sqrt(2 * pi[0] @ pi[0]))
    assert B.euclidean_modulus() > mdp.gamma


@pytest.mark.parametrize("lam", [0.0, 0.3, 0.7, 0.95])
def test_lambda_return_is_the_geometric_mixture_of_n_step_operators(lam):
    mdp, pi = mdp_and_policy(4, num_states=3, num_actions=2, gamma=0.9)
    one_step = policy_evaluation(mdp, pi)
    B_lam = lambda_return(mdp, pi, lam)
    Q = np.random.default_rng(1).standard_normal(6)
    # (1 - lambda) sum_n lambda^(n-1) B^n Q, truncated where lambda^n is negligible.
    total, BnQ = np.zeros(6), Q
    for n in range(1, 400):
        BnQ = one_step(BnQ)
        total += (1 - lam) * lam ** (n - 1) * BnQ
    np.testing.assert_allclose(B_lam(Q), total, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(B_lam.fixed_point(), q_pi(mdp, pi), rtol=1e-10)
    assert B_lam.sup_norm_modulus() == pytest.approx(mdp.gamma * (1 - lam) / (1 - mdp.gamma * lam))


def test_lambda_one_is_the_monte_carlo_return():
    mdp, pi = mdp_and_policy(5, num_states=3, num_actions=2, gamma=0.9)
    B = lambda_return(mdp, pi, 1.0)
    np.testing.assert_allclose(B.A, 0.0, atol=1e-15)
    np.testing.assert_allclose(B.b, q_pi(mdp, pi), rtol=1e-10)


def test_optimality_fixed_point_is_the_value_of_its_greedy_policy():
    mdp, _ = mdp_and_policy(6, num_states=6, num_actions=3, gamma=0.9)
    B_star = optimality(mdp)
    Q = np.zeros(18)
    for _ in range(400):
        Q = B_star(Q)
    greedy = np.eye(3)[Q.reshape(6, 3).argmax(axis=1)]
    np.testing.assert_allclose(Q, q_pi_via_state_values(mdp, greedy), rtol=1e-9, atol=1e-9)
    # Q* dominates the value of any other policy.
    _, other = mdp_and_policy(7, num_states=6, num_actions=3, gamma=0.9)
    assert np.all(Q >= q_pi_via_state_values(mdp, other) - 1e-9)


def test_double_sample_selects_with_the_other_table():
    mdp, _ = mdp_and_policy(8, num_states=3, num_actions=2, gamma=0.9)
    B_double, B_star = double_sample(mdp), optimality(mdp)
    rng = np.random.default_rng(2)
    Q, Q_sel = rng.standard_normal((4, 6)), rng.standard_normal((4, 6))
    np.testing.assert_allclose(B_double(Q, Q), B_star(Q), rtol=1e-12)
    a = Q_sel.reshape(4, 3, 2).argmax(axis=-1)
    V = np.take_along_axis(Q.reshape(4, 3, 2), a[..., None], axis=-1)[..., 0]
    expected = mdp.R.reshape(-1) + mdp.gamma * np.einsum("sat,nt->nsa", mdp.T, V).reshape(4, 6)
    np.testing.assert_allclose(B_double(Q, Q_sel), expected, rtol=1e-12)


# ---- bad input -------------------------------------------------------------------------


def test_non_stochastic_transition_is_rejected():
    T = np.full((2, 2, 2), 0.5)
    T[1, 0] = [0.7, 0.7]
    with pytest.raises(ValueError, match="T is not stochastic"):
        TabularMDP(R=np.zeros((2, 2)), T=T, gamma=0.9)
    T[1, 0] = [1.5, -0.5]
    with pytest.raises(ValueError, match="T must be non-negative"):
        TabularMDP(R=np.zeros((2, 2)), T=T, gamma=0.9)


def test_non_stochastic_policy_is_rejected():
    mdp, _ = mdp_and_policy(0, num_states=2, num_actions=2, gamma=0.9)
    with pytest.raises(ValueError, match="pi is not stochastic"):
        policy_evaluation(mdp, np.array([[0.5, 0.6], [0.5, 0.5]]))
    with pytest.raises(ValueError, match="pi must have shape"):
        policy_evaluation(mdp, np.array([0.5, 0.5]))


@pytest.mark.parametrize("gamma", [1.0, -0.1, 1.5, float("nan")])
def test_gamma_outside_unit_interval_is_rejected(gamma):
    with pytest.raises(ValueError, match=r"gamma must be in \[0, 1\)"):
        TabularMDP(R=np.zeros((1, 1)), T=np.ones((1, 1, 1)), gamma=gamma)


def test_mismatched_shapes_are_rejected():
    with pytest.raises(ValueError, match="T must have shape"):
        TabularMDP(R=np.zeros((2, 3)), T=np.full((2, 2, 2), 0.5), gamma=0.9)
    with pytest.raises(ValueError, match="R must have shape"):
        TabularMDP(R=np.zeros(4), T=np.full((2, 2, 2), 0.5), gamma=0.9)
    mdp, pi = mdp_and_policy(0, num_states=2, num_actions=2, gamma=0.9)
    with pytest.raises(ValueError, match=r"Q must have shape \(\.\.\., 4\)"):
        policy_evaluation(mdp, pi)(np.zeros((3, 5)))
    with pytest.raises(ValueError, match=r"Q must have shape \(\.\.\., 4\)"):
        optimality(mdp)(np.zeros(3))
    with pytest.raises(ValueError, match="b must have shape"):
        AffineOperator(A=np.eye(3), b=np.zeros(2))
    with pytest.raises(ValueError, match=r"lambda must be in \[0, 1\]"):
        lambda_return(mdp, pi, 1.5)
