"""BDQN and SMC-DQN against independent facts: the conjugate Gaussian posterior written as Gaussian
conditioning, systematic resampling and the tempered weight increment written out by hand, the EBO
fixed point of the appendix B.1 MDP (``ebo_bench.tabular``) for the likelihood each implements, and
their degenerate cases (SMC-DQN at tempering 0 is ``bootdqn``, at K = 1 ``dqn``, number for number)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from algorithms.bdqn import all_heads
from algorithms.smc_dqn import (
    draw_by_weight,
    effective_sample_size,
    normalized_weights,
    systematic_resample,
    tempered_log_likelihood,
    weight_entropy,
)
from ebo_bench import cli
from ebo_bench.agents import make_agent
from ebo_bench.deep.last_layer import LastLayerGaussian, blr_posterior
from ebo_bench.deep.nets import StackedMLP
from ebo_bench.tabular.bellman import AffineOperator
from ebo_bench.tabular.experiments import appendix_b1_setting
from ebo_bench.tabular.fixed_point import fixed_point_kronecker
from ebo_bench.tabular.mdp import appendix_b1_mdp
from tests.agents.test_value_agents import VALUE_TINY, env_factory, run, tiny

# ---- BDQN: the BLR posterior -------------------------------------------------------------------


def conditioned_gaussian(X: np.ndarray, y: np.ndarray, prior_var: float, noise_var: float):
    """The posterior of w ~ N(0, s_p I) given y = X w + N(0, s_n I) by conditioning the joint Gaussian
    of (w, y) (the n x n data-space form, not the d x d precision form the code solves)."""
    gram = prior_var * X @ X.T + noise_var * np.eye(len(y))
    gain = prior_var * X.T @ np.linalg.inv(gram)
    return gain @ y, prior_var * np.eye(X.shape[1]) - gain @ X * prior_var


def test_blr_posterior_is_the_conjugate_gaussian_per_action():
    rng = np.random.default_rng(0)
    S, n, d, A = 2, 9, 3, 2
    phi = rng.normal(size=(S, n, d))
    actions = rng.integers(0, A, size=(S, n))
    actions[:, :2] = [0, 1]  # both actions have data
    y = rng.normal(size=(S, n))
    prior_var, noise_var, kappa = 0.7, 0.3, 0.25
    mean, cov, factor, ok = blr_posterior(torch.from_numpy(phi).float(), torch.from_numpy(actions),
                                          torch.from_numpy(y).float(), A, prior_var, noise_var, kappa)
    assert ok.all() and mean.dtype == torch.float64
    for s in range(S):
        for a in range(A):
            rows = actions[s] == a
            X = phi[s, rows].astype(np.float32).astype(np.float64)  # the float32 features the agent passes
            want_mean, want_cov = conditioned_gaussian(X, y[s, rows].astype(np.float32), prior_var, noise_var)
            np.testing.assert_allclose(mean[s, a].numpy(), want_mean, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(cov[s, a].numpy(), kappa * want_cov, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose((factor[s, a] @ factor[s, a].T).numpy(), kappa * want_cov, rtol=1e-9,
                                       atol=1e-12)


def test_a_failed_factorisation_keeps_the_old_posterior_and_is_counted():
    S, A, d = 2, 2, 3
    head = LastLayerGaussian(StackedMLP(S, 1, 4, d, A, "relu"), A, prior_var=0.5, kappa=1.0)
    before = [t.clone() for t in (head.mean, head.cov, head.factor)]
    phi = torch.randn(S, 6, d)
    phi[1, 0, 0] = float("inf")  # seed 1's first transition, taken with action 0
    actions = torch.tensor([[0, 1, 0, 1, 0, 1]] * 2)
    posterior = blr_posterior(phi, actions, torch.randn(S, 6), A, 0.5, 1.0, 1.0)
    assert posterior[3].tolist() == [[True, True], [False, True]]
    assert head.set_posterior(*posterior).tolist() == [0, 1]
    for old, new in zip(before, (head.mean, head.cov, head.factor), strict=True):
        torch.testing.assert_close(new[1, 0], old[1, 0])  # kept, all three together
    for s, a in ((0, 0), (0, 1), (1, 1)):  # the others took the refit's posterior
        torch.testing.assert_close(head.mean[s, a], posterior[0][s, a])
        torch.testing.assert_close(head.factor[s, a], posterior[2][s, a])


def test_a_refit_that_cannot_factorise_warns_counts_and_the_run_goes_on(monkeypatch):
    import algorithms.bdqn as bdqn_module

    agent = make_agent("bdqn", env_factory(), [0, 1], tiny("bdqn"))
    run(agent, 1)
    real = bdqn_module.blr_posterior

    def failing(*args):
        mean, cov, factor, ok = real(*args)
        return mean, cov, factor, torch.zeros_like(ok)

    monkeypatch.setattr(bdqn_module, "blr_posterior", failing)
    mean = agent.online.mean.clone()
    with pytest.warns(RuntimeWarning, match="could not factorise"):
        rows = run(agent, 1)
    assert rows[0]["blr_refits"].tolist() == [4, 4]  # 32 updates, a refit every 2 syncs of 4
    assert rows[0]["cholesky_failures"].tolist() == [4 * 2, 4 * 2]  # every action of every refit
    torch.testing.assert_close(agent.online.mean, mean)
    assert np.isfinite(rows[0]["paper_metric"]).all()


# ---- BDQN: the EBO on the appendix B.1 MDP --------------------------------------------------------


def bdqn_on_appendix_b1(target_head: str, chains: int = 20_000, refits: int = 120):
    """BDQN's refit on the one-state, two-action MDP of appendix B.1 with the constant feature
    phi = 1 (so w_a is Q(a)), n transitions per action, policy-evaluation targets
    y = R_a + gamma pi^T w' with w' = mu^- (``mean``) or one draw of N(mu^-, Sigma^-) per refit
    (``sample``), over many independent chains (the seed axis). Returns one posterior sample per chain
    after ``refits`` refits, and the affine operator and noise of the EBO this implements."""
    mdp, pi = appendix_b1_mdp()
    n, prior_var, noise_var, kappa = 4, 1.0, 1.0, 1.0
    head = LastLayerGaussian(StackedMLP(chains, 1, 1, 1, 2, "relu"), 2, prior_var, kappa)
    actions = torch.tensor([0] * n + [1] * n).expand(chains, 2 * n)
    ones = torch.ones(chains, 2 * n, 1)
    R, policy = torch.from_numpy(mdp.R[0]), torch.from_numpy(pi[0])
    generator = torch.Generator().manual_seed(3)
    for _ in range(refits):
        noise = torch.randn(chains, 2, 1, generator=generator, dtype=torch.float64)
        w = head.sample_heads(noise) if target_head == "sample" else head.mean  # [chains, 2, 1]
        y = R[actions] + mdp.gamma * (w[..., 0] @ policy)[:, None]
        assert head.set_posterior(*blr_posterior(ones, actions, y, 2, prior_var, noise_var, kappa)).sum() == 0
    samples = head.sample_heads(torch.randn(chains, 2, 1, generator=generator, dtype=torch.float64))[..., 0]
    # The conjugate update of n equal targets: mu_a = c y_a, c = n s_p / (n s_p + s_n),
    # Sigma_a = kappa / (n / s_n + 1 / s_p).
    c = n * prior_var / (n * prior_var + noise_var)
    B = AffineOperator(A=c * mdp.gamma * np.ones((2, 1)) @ pi, b=c * mdp.R[0])
    noise_cov = np.eye(2) * kappa / (n / noise_var + 1 / prior_var)
    return samples.numpy(), B, noise_cov


def test_bdqn_with_sampled_target_heads_reaches_the_ebo_fixed_point_of_its_blr():
    """One target head drawn per refit: the chain of posteriors N(mu_t, Sigma) with
    mu_{t+1} = B_c(mu_t + L z) is the EBO of B_c with eps_D ~ N(0, Sigma), so its law is
    Theorem 4.3's fixed point (mean Q_{B_c}, covariance from the Lyapunov equation)."""
    samples, B, noise_cov = bdqn_on_appendix_b1("sample")
    expected = fixed_point_kronecker(B, noise_cov)
    assert np.allclose(noise_cov, appendix_b1_setting()[2])  # the appendix's Sigma_eps = 0.2 I, by the choice of n
    se = np.sqrt(np.diag(expected.cov) / len(samples))
    np.testing.assert_array_less(np.abs(samples.mean(0) - expected.mean), 5 * se)
    np.testing.assert_allclose(np.cov(samples.T), expected.cov, rtol=0.05, atol=0.01)


def test_bdqn_with_the_mean_target_head_keeps_only_the_blr_width():
    """The faithful plug-in target mu^-: the mean is the fixed point of B_c, but the covariance is the
    BLR's alone, short of the EBO's by the propagated target uncertainty (sum_k A^k Sigma A^kT - Sigma)."""
    samples, B, noise_cov = bdqn_on_appendix_b1("mean")
    expected = fixed_point_kronecker(B, noise_cov)
    np.testing.assert_allclose(samples.mean(0), expected.mean, atol=0.02)
    np.testing.assert_allclose(np.cov(samples.T), noise_cov, rtol=0.05, atol=0.01)
    assert np.all(np.diag(expected.cov) > 1.4 * np.diag(noise_cov))  # so the two are told apart


# ---- BDQN: the agent ------------------------------------------------------------------------------


def test_bdqn_feature_target_and_loss_by_hand():
    agent = make_agent("bdqn", env_factory(), [0, 1], tiny("bdqn"))
    run(agent, 1)
    with torch.no_grad():
        agent.target.mean += 0.1 * torch.randn_like(agent.target.mean)  # mu^- apart from mu
        for p in agent.target.net.layers():
            p.add_(0.05 * torch.randn_like(p))
    batch = agent.replay.sample(np.random.default_rng(0).random((2, 8)), 1, 0.99, False, torch.device("cpu"))
    net, target = agent.online.net, agent.target.net
    with torch.no_grad():
        def phi(network, x):  # the MLP's last hidden layer
            h = torch.relu(x @ network.w1 + network.b1)
            return torch.relu(h @ network.w2 + network.b2).double()

        a_star = torch.einsum("sbd,sad->sba", phi(net, batch["next_obs"]), agent.heads[:, 0]).argmax(-1)
        evaluate = torch.einsum("sbd,sad->sba", phi(target, batch["next_obs"]), agent.target.mean)
        want = batch["reward"] + batch["discount"] * evaluate.gather(-1, a_star[..., None])[..., 0].float()
        q = torch.einsum("sbd,sad->sba", phi(net, batch["obs"]), agent.online.mean)
        q_sa = q.gather(-1, batch["action"][..., None])[..., 0].float()
    y = agent.td_targets(batch)[:, 0]
    torch.testing.assert_close(y, want, rtol=1e-5, atol=1e-6)
    loss, _ = agent.loss(batch)
    torch.testing.assert_close(loss.detach(), (q_sa - y).square().mean(1), rtol=1e-5, atol=1e-6)


def test_bdqn_refit_regresses_online_features_on_max_mean_targets():
    agent = make_agent("bdqn", env_factory(), [0], {**tiny("bdqn"), "refit_size": 64, "prior_var": 0.5,
                                                    "noise_var": 0.2, "kappa": 1.0})
    run(agent, 1)
    with torch.no_grad():
        for p in agent.target.net.layers():
            p.add_(0.05 * torch.randn_like(p))  # theta^- apart from theta
        agent.target.mean += 0.1 * torch.randn_like(agent.target.mean)
    everything = agent.replay.sample((np.arange(64)[None] + 0.5) / 64, 1, 0.99, False, torch.device("cpu"))
    with torch.no_grad():
        phi = agent.online.features(everything["obs"]).double()[0].numpy()
        next_q = torch.einsum("sbd,sad->sba", agent.target.features(everything["next_obs"]).double(),
                              agent.target.mean)
        y = (everything["reward"].double() + everything["discount"].double() * next_q.max(-1).values)[0].numpy()
    agent.refit()  # on all 64 stored transitions (refit_size = capacity), in an order that does not matter
    actions = everything["action"][0].numpy()
    for a in range(2):
        rows = actions == a
        want_mean, want_cov = conditioned_gaussian(phi[rows], y[rows], 0.5, 0.2)
        np.testing.assert_allclose(agent.online.mean[0, a].numpy(), want_mean, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(agent.online.cov[0, a].numpy(), want_cov, rtol=1e-5, atol=1e-8)
    torch.testing.assert_close(agent.target.mean, agent.online.mean)  # mu^- is mu after a refit


def test_bdqn_thompson_heads_per_episode_every_step_and_period():
    for mode in ("episode", "every_step", "period"):
        agent = make_agent("bdqn", env_factory(), [0, 1], {**tiny("bdqn"), "num_envs": 4, "ts_mode": mode,
                                                           "ts_period": 8})
        heads, dones = [], []
        real_step, real_values = agent.env.step, agent.acting_values

        def values(obs, agent=agent, real_values=real_values, heads=heads):
            out = real_values(obs)
            heads.append(agent.heads.clone())
            return out

        def step(actions, real_step=real_step, dones=dones):
            out = real_step(actions)
            dones.append((out[2] | out[3]).reshape(2, 4))
            return out

        agent.acting_values, agent.env.step = values, step
        run(agent, 1)
        changed = np.array([(a != b).any(-1).any(-1).numpy() for a, b in zip(heads[1:], heads[:-1], strict=True)])
        ended = np.array(dones[:-1])
        if mode == "episode":
            assert ended.any() and changed.any() and not (changed & ~ended).any()
        elif mode == "every_step":
            assert changed.all()  # a fresh head for every env at every step: the official code's behaviour
        else:  # 4 env steps per seed per vector step: every env redraws when 8 more have passed
            assert changed[1::2].all() and not changed[0::2].any()


@pytest.mark.parametrize("setting, message", [
    ({"prior_var": 0.0}, r"prior_var must be a finite number > 0 .*, got 0.0"),
    ({"noise_var": -1.0}, r"noise_var must be a finite number > 0 .*, got -1.0"),
    ({"kappa": 0.0}, r"kappa must be a finite number > 0 .*, got 0.0"),
    ({"refit_size": 65}, r"refit_size=65 is larger than replay_capacity=64.*give refit_size <= 64"),
    ({"ts_mode": "sometimes"}, r"ts_mode='sometimes' is not one of \['episode', 'every_step', 'period'\]"),
    ({"ensemble_size": 2}, "bdqn is one torso with a Bayesian head: ensemble_size must be 1"),
])
def test_bad_bdqn_settings_name_the_value(setting, message):
    with pytest.raises(ValueError, match=message):
        make_agent("bdqn", env_factory(), [0], {**tiny("bdqn"), **setting})


# ---- SMC-DQN: the equations ---------------------------------------------------------------------


def test_systematic_resampling_written_out():
    weights = torch.tensor([[0.1, 0.2, 0.3, 0.4], [0.1, 0.2, 0.3, 0.4], [0.0, 0.0, 1.0, 0.0]], dtype=torch.float64)
    # u = 0.5: positions 0.125, 0.375, 0.625, 0.875 against the cumulative 0.1, 0.3, 0.6, 1.0.
    # u = 0: positions 0, 0.25, 0.5, 0.75 -> one of each. One particle carrying all: K copies of it.
    index = systematic_resample(weights, torch.tensor([0.5, 0.0, 0.3], dtype=torch.float64))
    assert index.tolist() == [[1, 2, 3, 3], [0, 1, 2, 3], [2, 2, 2, 2]]


def test_tempered_weight_increment_ess_and_entropy_by_hand():
    q_sa = torch.tensor([[[1.0, 2.0], [0.0, 0.0]]])  # [S=1, K=2, n=2]
    y = torch.tensor([[[0.0, 0.0], [1.0, -1.0]]])
    # -tau sum_i (q - y)^2 / (2 sigma^2), tau = 0.5, sigma = 2: particle 0 -> -0.5 * 5 / 8, particle 1 -> -0.5 * 2 / 8.
    increment = tempered_log_likelihood(q_sa, y, 0.5, 2.0)
    torch.testing.assert_close(increment, torch.tensor([[-5 / 16, -2 / 16]], dtype=torch.float64))
    weights = normalized_weights(increment)
    w1 = 1 / (1 + math.exp(-3 / 16))  # exp(-2/16) / (exp(-5/16) + exp(-2/16))
    torch.testing.assert_close(weights, torch.tensor([[1 - w1, w1]], dtype=torch.float64))
    assert effective_sample_size(weights).item() == pytest.approx(1 / ((1 - w1) ** 2 + w1**2))
    assert weight_entropy(weights).item() == pytest.approx(-(1 - w1) * math.log(1 - w1) - w1 * math.log(w1))
    equal = normalized_weights(torch.zeros(1, 5))
    assert effective_sample_size(equal).item() == pytest.approx(5) and weight_entropy(equal).item() == pytest.approx(
        math.log(5))
    assert weight_entropy(torch.tensor([[0.0, 1.0]])).item() == 0.0  # 0 log 0 = 0


def test_drawing_by_weight():
    draws = np.array([[0.05, 0.35, 0.95], [0.05, 0.35, 0.95]])
    weights = np.array([[0.25, 0.25, 0.25, 0.25], [0.1, 0.2, 0.3, 0.4]])
    # Equal weights: floor(u K). Else the inverse CDF on 0.1, 0.3, 0.6, 1.0: 0.35 falls in particle 2's interval.
    assert draw_by_weight(draws, weights).tolist() == [[0, 1, 3], [0, 2, 3]]
    assert draw_by_weight(np.array([[0.31]]), np.array([[0.1, 0.2, 0.7]])).tolist() == [[2]]  # 0.31 > 0.3


def smc_on_appendix_b1(tempering: float, particles: int = 20_000, stages: int = 150):
    """SMC-DQN's stage on the appendix B.1 MDP with tabular particles: each particle refitted
    exactly to its paired target with a perturbation (Q_k = B Q_k^- + eps_k, eps ~ N(0, 0.2 I): the
    exact draw from p(Q | D, q') of the core's paired-ensemble test), reweighted by the agent's
    tempered likelihood of n transitions per action under its own target, resampled whenever its
    ESS is below K (threshold 1), then copied to the targets (weights reset)."""
    B, _, noise_cov = appendix_b1_setting()
    mdp, pi = appendix_b1_mdp()
    n, sigma = 4, 1.0
    generator = torch.Generator().manual_seed(5)
    factor = torch.from_numpy(np.linalg.cholesky(noise_cov))
    A, b = torch.from_numpy(B.A), torch.from_numpy(B.b)
    q = torch.zeros(particles, 2, dtype=torch.float64)
    for _ in range(stages):
        target = q.clone()
        q = target @ A.T + b + torch.randn(particles, 2, generator=generator, dtype=torch.float64) @ factor.T
        y = (target @ A.T + b)[None].repeat_interleave(n, -1)  # n transitions of each action: y_i = R_a + gamma pi^T q'
        increment = tempered_log_likelihood(q.repeat_interleave(n, -1)[None], y, tempering, sigma)  # [1, K]
        weights = normalized_weights(increment)
        if effective_sample_size(weights).item() < particles:
            q = q[systematic_resample(weights, torch.rand(1, generator=generator, dtype=torch.float64))[0]]
    return q.numpy(), B, noise_cov, n * tempering / sigma**2


@pytest.mark.parametrize("tempering", [0.0, 1.0])
def test_smc_stage_reaches_the_ebo_fixed_point_of_its_tempered_likelihood(tempering):
    """Weighting the perturbed refits by exp(-tau n |eps|^2 / (2 sigma^2)) and resampling makes the
    EBO's noise N(0, (Sigma_eps^-1 + tau n / sigma^2 I)^-1): the particles reach Theorem 4.3's fixed
    point with that covariance (tau = 0: the paired ensemble's own)."""
    samples, B, noise_cov, precision = smc_on_appendix_b1(tempering)
    tempered_cov = np.linalg.inv(np.linalg.inv(noise_cov) + precision * np.eye(2))
    expected = fixed_point_kronecker(B, tempered_cov)
    se = np.sqrt(np.diag(expected.cov) / len(samples))
    np.testing.assert_array_less(np.abs(samples.mean(0) - expected.mean), 6 * se)
    np.testing.assert_allclose(np.cov(samples.T), expected.cov, rtol=0.06, atol=0.01)
    if tempering > 0:  # told apart from the untempered fixed point
        assert np.all(np.diag(fixed_point_kronecker(B, noise_cov).cov) > 1.3 * np.diag(expected.cov))


# ---- SMC-DQN: the agent --------------------------------------------------------------------------


def final_parameters(agent) -> list[torch.Tensor]:
    return [p.detach().clone() for p in agent.online.net.layers()]


def test_smc_dqn_at_tempering_0_is_bootdqn_number_for_number():
    shared = {**VALUE_TINY, "ensemble_size": 3, "prior_scale": 2.0, "mask_prob": 0.5, "target_period": 4,
              "batch_size": 8}
    boot = make_agent("bootdqn", env_factory(), [0, 1], shared)
    smc = make_agent("smc-dqn", env_factory(), [0, 1], {**shared, "tempering": 0.0, "reweight_every": 2})
    rows_boot, rows_smc = run(boot, 2), run(smc, 2)
    for a, b in zip(rows_boot, rows_smc, strict=True):
        for key in a:
            np.testing.assert_array_equal(b[key], a[key], err_msg=key)
        assert b["resamplings"].tolist() == [0, 0] and b["ess_min"].tolist() == [3.0, 3.0]
    for p, q in zip(final_parameters(boot), final_parameters(smc), strict=True):
        assert torch.equal(p, q)


def test_smc_dqn_with_one_particle_is_the_point_agent_number_for_number():
    shared = {**VALUE_TINY, "epsilon_start": 0.05, "epsilon_end": 0.05, "batch_size": 8, "target_period": 4,
              "hidden_size": 16, "learning_starts": 16}
    point = make_agent("dqn", env_factory(), [0, 1], shared)
    smc = make_agent("smc-dqn", env_factory(), [0, 1], {**shared, "ensemble_size": 1, "prior_scale": 0.0,
                                                        "mask_prob": 1.0, "tempering": 1.0, "reweight_every": 2})
    rows_point, rows_smc = run(point, 2), run(smc, 2)
    for a, b in zip(rows_point, rows_smc, strict=True):
        for key in a:
            np.testing.assert_array_equal(b[key], a[key], err_msg=key)
        assert b["ess_min"].tolist() == [1.0, 1.0] and b["resamplings"].tolist() == [0, 0]
    for p, q in zip(final_parameters(point), final_parameters(smc), strict=True):
        assert torch.equal(p, q)


def test_resampling_moves_parameters_target_optimiser_state_and_prior_together():
    agent = make_agent("smc-dqn", env_factory(), [0, 1], {**tiny("smc-dqn"), "ensemble_size": 4})
    run(agent, 1)
    net = agent.online.net

    def per_member(tensors):
        from algorithms.smc_dqn import member_views_of
        return [v.clone() for v in member_views_of(net, tensors)]

    groups = lambda: [per_member(net.layers()), per_member(agent.target.net.layers()),  # noqa: E731
                      per_member(agent.online.prior.layers()), per_member(agent.optimizer.mu),
                      per_member(agent.optimizer.nu)]
    before = groups()
    index = torch.tensor([[3, 3, 0, 1], [0, 1, 2, 3]])
    agent.move_particles(index)
    after = groups()
    for old_views, new_views in zip(before, after, strict=True):
        for old, new in zip(old_views, new_views, strict=True):
            for s in range(2):
                for k in range(4):
                    assert torch.equal(new[s, k], old[s, index[s, k]])
    x = torch.rand(2, 5, net.shape[2])
    q = agent.online.values(x)
    torch.testing.assert_close(q[0, 0], q[0, 1])  # the two copies of particle 3, prior included
    torch.testing.assert_close(agent.target.values(x)[0, 0], agent.target.values(x)[0, 1])


def test_weights_carry_the_stage_and_reset_at_each_sync():
    agent = make_agent("smc-dqn", env_factory(), [0, 1], {**tiny("smc-dqn"), "tempering": 0.01})
    seen = []
    real = agent.learn_step

    def learn_step(u):
        real(u)
        seen.append((agent.gradient_updates, agent.log_weights.clone()))

    agent.learn_step = learn_step
    rows = run(agent, 1)
    assert rows[0]["resamplings"].tolist() == [0, 0]  # tempered enough that no seed resampled
    by_update = dict(seen)
    for u, log_weights in seen:
        if u % 8 == 0:
            assert not log_weights.any()  # a sync: a new stage
        elif u % 2 == 0:
            assert (log_weights < 0).any(1).all()  # the stage's evidence so far (max-normalised)
            if u % 8 > 2:
                assert not torch.equal(log_weights, by_update[u - 2])  # accumulated over the stage
        else:
            assert torch.equal(log_weights, by_update.get(u - 1, log_weights))  # no reweight between


@pytest.mark.parametrize("setting, message", [
    ({"ensemble_size": 0}, "ensemble_size must be a positive integer, got 0"),
    ({"tempering": -0.1}, r"tempering must be in \[0, 1\] .*, got -0.1"),
    ({"tempering": 1.5}, r"tempering must be in \[0, 1\] .*, got 1.5"),
    ({"ess_threshold": 0.0}, r"ess_threshold must be in \(0, 1\] .*, got 0.0"),
    ({"ess_threshold": 1.5}, r"ess_threshold must be in \(0, 1\] .*, got 1.5"),
    ({"likelihood_std": 0.0}, r"likelihood_std must be a finite number > 0 .*, got 0.0"),
    ({"target_coupling": "mean"}, "target_coupling must be 'paired'"),
])
def test_bad_smc_settings_name_the_value(setting, message):
    with pytest.raises(ValueError, match=message):
        make_agent("smc-dqn", env_factory(), [0], {**tiny("smc-dqn"), **setting})


@pytest.mark.parametrize("algo, setting, message", [
    ("bdqn", "refit_size=20000", "refit_size=20000 is larger than replay_capacity=10000"),
    ("smc-dqn", "tempering=2", r"tempering must be in [0, 1]"),
])
def test_cli_refuses_a_bad_setting_in_one_line_before_any_database(tmp_path, capsys, algo, setting, message):
    db = tmp_path / "never.db"
    assert cli.main(["train", "--algo", algo, "--set", setting, "--db", str(db), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not db.exists()


def test_heads_for_all_seeds_come_from_each_seeds_stream():
    head = LastLayerGaussian(StackedMLP(2, 1, 3, 4, 2, "relu"), 2, prior_var=1.0, kappa=1.0)
    from ebo_bench.seeding import torch_generators

    both = all_heads(head, torch_generators([5, 6], "x"), 3)
    alone = all_heads(LastLayerGaussian(StackedMLP(1, 1, 3, 4, 2, "relu"), 2, 1.0, 1.0),
                      torch_generators([6], "x"), 3)
    torch.testing.assert_close(both[1], alone[0])
    assert both.shape == (2, 3, 2, 4)
