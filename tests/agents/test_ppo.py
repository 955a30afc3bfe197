"""PPO / ECPPO: the paper's equations against hand computations, and the agent's invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import ebo_bench  # noqa: F401  (registers the ids)
from algorithms import ppo as P
from envs.core import TaskVectorEnv
from envs.registry import task_path

# A CI-sized configuration: 8 envs x 16 steps, 2 minibatches of 64.
SMALL = {"num_envs": 8, "num_steps": 16, "num_minibatches": 2, "total_timesteps": 8 * 16 * 4}


def cartpole(gymnax_compat: str = "0.0.x", **params):
    return lambda n: TaskVectorEnv(task_path("CartPole-v1"), num_envs=n, gymnax_compat=gymnax_compat, **params)


# ---- GAE ------------------------------------------------------------------------------


def reference_gae(rewards, values, next_values, terminated, done, gamma, lam):
    """GAE written out from its definition, one env, plain Python."""
    T = len(rewards)
    out = [0.0] * T
    for t in range(T):
        total, weight = 0.0, 1.0
        for j in range(t, T):
            delta = rewards[j] + gamma * (0.0 if terminated[j] else next_values[j]) - values[j]
            total += weight * delta
            if done[j]:
                break
            weight *= gamma * lam
        out[t] = total
    return out


def test_gae_matches_reference_with_dones():
    rng = np.random.default_rng(0)
    T = 12
    rewards = rng.normal(size=T).tolist()
    values = rng.normal(size=T + 1).tolist()
    done = [False, False, True, False, False, False, True, True, False, False, False, False]
    next_values = values[1:]
    expected = reference_gae(rewards, values[:T], next_values, done, done, 0.99, 0.95)
    got = P.generalized_advantages(
        torch.tensor(rewards, dtype=torch.float64), torch.tensor(values[:T], dtype=torch.float64),
        torch.tensor(next_values, dtype=torch.float64), torch.tensor(done), torch.tensor(done), 0.99, 0.95)
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-12)
    # A done step's advantage is its own TD error with no bootstrap: r - V(s).
    assert got[2].item() == pytest.approx(rewards[2] - values[2])


def test_gae_bootstraps_a_truncation_but_cuts_the_trace():
    rewards = [1.0, 1.0, 1.0, 1.0]
    values = [0.5, 0.2, 0.3, 0.4]
    final_value = 7.0  # V(final_obs) of the truncated step 1
    next_values = [0.2, final_value, 0.4, 0.6]
    terminated = [False, False, False, False]
    done = [False, True, False, False]
    expected = reference_gae(rewards, values, next_values, terminated, done, 0.9, 0.8)
    got = P.generalized_advantages(*(torch.tensor(x, dtype=torch.float64) for x in (rewards, values, next_values)),
                                   torch.tensor(terminated), torch.tensor(done), 0.9, 0.8)
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-12)
    assert got[1].item() == pytest.approx(1.0 + 0.9 * final_value - 0.2)


def test_per_member_gae_uses_each_members_own_values():
    rng = np.random.default_rng(1)
    T, E, K = 10, 3, 5
    rewards = torch.tensor(rng.normal(size=(T, 1, E)))
    values = torch.tensor(rng.normal(size=(T + 1, K, E)))
    done = torch.tensor(rng.random((T, 1, E)) < 0.2)
    got = P.generalized_advantages(rewards, values[:-1], values[1:], done, done, 0.99, 0.95)  # [T, K, E]
    assert got.shape == (T, K, E)
    for k in range(K):
        for e in range(E):
            expected = reference_gae(rewards[:, 0, e].tolist(), values[:T, k, e].tolist(),
                                     values[1:, k, e].tolist(), done[:, 0, e].tolist(), done[:, 0, e].tolist(),
                                     0.99, 0.95)
            np.testing.assert_allclose(got[:, k, e].numpy(), expected, rtol=1e-12)


# ---- phi, U_t, normalisation, clipping ------------------------------------------------


def test_phi_on_known_inputs():
    u = torch.tensor([0.3, 0.0, 10.0, 0.3 + math.log(3) / 15], dtype=torch.float64)
    expected = [0.5 + 1.5 * 0.5, 0.5 + 1.5 / (1 + math.exp(-4.5)), 0.5 + 1.5 / (1 + math.exp(15 * 9.7)),
                0.5 + 1.5 * 0.25]
    np.testing.assert_allclose(P.phi(u).numpy(), expected, rtol=1e-12)
    grid = P.phi(torch.linspace(0, 2, 101, dtype=torch.float64))
    assert (grid > 0.5).all() and (grid < 2.0).all() and (grid.diff() < 0).all()  # decreasing, in (0.5, 2)


def test_advantages_are_normalised_jointly_over_minibatch_and_members():
    # One seed, 2 members x 2 samples ([S, K, B]): values 0, 2, 4, 6 -> mean 3, population std sqrt(5).
    advantages = torch.tensor([[[0.0, 4.0], [2.0, 6.0]]], dtype=torch.float64)
    normalised = P.normalise_advantages(advantages, eps=0.0)
    s = math.sqrt(5.0)
    np.testing.assert_allclose(normalised[0].numpy(), [[-3 / s, 1 / s], [-1 / s, 3 / s]], rtol=1e-12)
    # U_t = population std over members: |a1 - a2| / 2 = 1/sqrt(5) for both samples.
    np.testing.assert_allclose(P.epistemic_uncertainty(normalised)[0].numpy(), [1 / s, 1 / s], rtol=1e-12)
    # The same, against numpy's population std, on random members.
    rng = np.random.default_rng(0)
    draws = rng.normal(size=(3, 5, 7))
    normalised = P.normalise_advantages(torch.tensor(draws), eps=0.0).numpy()
    expected = (draws - draws.mean(axis=(1, 2), keepdims=True)) / draws.std(axis=(1, 2), keepdims=True)
    np.testing.assert_allclose(normalised, expected, rtol=1e-10)
    np.testing.assert_allclose(P.epistemic_uncertainty(torch.tensor(normalised)).numpy(), expected.std(axis=1),
                               rtol=1e-10)
    # Statistics are per seed: a second seed at another scale gets the same normalised values.
    two = torch.cat([advantages, 100 * advantages + 7])
    per_seed = P.normalise_advantages(two, eps=0.0)
    np.testing.assert_allclose(per_seed[1].numpy(), per_seed[0].numpy(), rtol=1e-12)
    np.testing.assert_allclose(per_seed[0].numpy(), [[-3 / s, 1 / s], [-1 / s, 3 / s]], rtol=1e-12)


def test_clip_range_is_applied_per_sample():
    ratio = torch.tensor([1.5, 1.5, 0.5, 0.5, 1.1], dtype=torch.float64)
    advantage = torch.tensor([1.0, 1.0, -1.0, -1.0, 1.0], dtype=torch.float64)
    clip_range = torch.tensor([0.2, 0.6, 0.2, 0.6, 0.2], dtype=torch.float64)
    loss = P.clipped_surrogate_loss(ratio, advantage, clip_range)
    # min(rho A, clip(rho) A): 1.2, 1.5 (not clipped at 1.6), -0.8, -0.5 (clip at 0.4 is below 0.5), 1.1
    np.testing.assert_allclose(loss.numpy(), [-1.2, -1.5, 0.8, 0.5, -1.1], rtol=1e-12)
    # Pessimism: where clipping would help, the unclipped term is used.
    np.testing.assert_allclose(P.clipped_surrogate_loss(torch.tensor([0.5]), torch.tensor([1.0]), 0.2).numpy(), [-0.5])


def test_value_clipping():
    old = torch.tensor([1.0, 1.0, 1.0], dtype=torch.float64)
    new = torch.tensor([2.0, 1.1, 0.0], dtype=torch.float64)
    target = torch.tensor([3.0, 0.0, 2.0], dtype=torch.float64)
    loss = P.clipped_value_loss(new, old, target, clip_eps=0.2)
    # clipped predictions 1.2, 1.1, 0.8: max((2-3)^2, (1.2-3)^2) = 3.24; max(1.21, 1.21); max(4, 1.44)
    np.testing.assert_allclose(loss.numpy(), [0.5 * 3.24, 0.5 * 1.21, 0.5 * 4.0], rtol=1e-12)


def test_categorical_sampling_by_inverse_cdf():
    probs = torch.tensor([[0.2, 0.5, 0.3]]).expand(5, 3)
    u = torch.tensor([0.0, 0.19, 0.2, 0.69, 0.99])
    assert P.sample_categorical(probs, u).tolist() == [0, 0, 1, 1, 2]


def test_per_seed_gradient_clipping():
    a = torch.zeros(2, 3, requires_grad=True)
    a.grad = torch.tensor([[3.0, 4.0, 0.0], [0.3, 0.0, 0.0]])
    norms = P.clip_grad_norm_per_seed_([a], 2, max_norm=0.5)
    np.testing.assert_allclose(norms.numpy(), [5.0, 0.3], rtol=1e-6)
    np.testing.assert_allclose(a.grad.numpy(), [[0.3, 0.4, 0.0], [0.3, 0.0, 0.0]], rtol=1e-6)


# ---- the agent ------------------------------------------------------------------------


def test_orthogonal_init_and_prior_biases():
    agent = P.ecppo(cartpole(), [3], SMALL)
    w2 = agent.critic.w2.detach()  # [K, 64, 64]
    for k in range(5):
        np.testing.assert_allclose((w2[k].T @ w2[k]).numpy(), 2.0 * np.eye(64), atol=1e-4)  # gain sqrt 2
    head = agent.actor.w3.detach()[0]  # [64, A]: orthonormal columns times 0.01
    np.testing.assert_allclose((head.T @ head).numpy(), 1e-4 * np.eye(2), atol=1e-8)
    assert (agent.critic.b1 == 0).all() and (agent.critic.b2 == 0).all()
    biases = torch.cat([agent.prior.b1.flatten(), agent.prior.b2.flatten()])
    assert 0.07 < biases.std().item() < 0.13 and abs(biases.mean().item()) < 0.02  # N(0, 0.1^2)


def test_prior_networks_get_no_gradient_and_enter_the_values():
    agent = P.ecppo(cartpole(), [0, 1], SMALL)
    prior_before = [p.detach().clone() for p in agent.prior.layers()]
    critic_before = agent.critic.w2.detach().clone()
    agent.run_iteration()
    # The stored values are f_k + beta p_k: the trainable part alone differs by the prior.
    obs = agent.rollout["obs"].view(2, -1, 4)[:, :5].float()
    with torch.no_grad():
        f = agent.critic(obs)[..., 0]
        p = agent.prior(obs)[..., 0]
    np.testing.assert_allclose(agent.rollout["values"][:, :, :5].numpy(), (f + p).numpy(), rtol=1e-5, atol=1e-6)
    assert p.abs().max() > 1e-3
    agent.finish_iteration()
    for before, p in zip(prior_before, agent.prior.layers(), strict=True):
        assert not p.requires_grad and p.grad is None
        assert torch.equal(before, p)
    assert not torch.equal(critic_before, agent.critic.w2)  # the trainable critic did learn
    assert all(p is not q for p in agent.parameters for q in agent.prior.layers())


def test_seed_independence():
    """Seed 1 trained beside seed 0 samples the same actions and has the same losses as seed 1
    trained alone, before and after an update."""
    together = P.ecppo(cartpole(), [0, 1], SMALL)
    alone = P.ecppo(cartpole(), [1], SMALL)
    for update in range(2):
        m_together = {**together.run_iteration()}
        m_alone = {**alone.run_iteration()}
        assert torch.equal(together.rollout["actions"][1], alone.rollout["actions"][0]), f"update {update}"
        np.testing.assert_allclose(together.rollout["advantages"][1].numpy(), alone.rollout["advantages"][0].numpy(),
                                   rtol=1e-5, atol=1e-6)
        m_together.update(together.finish_iteration())
        m_alone.update(alone.finish_iteration())
        for name in ("paper_metric", "policy_loss", "value_loss", "entropy", "total_loss", "grad_norm",
                     "uncertainty_mean", "clip_range_mean", "clip_fraction"):
            np.testing.assert_allclose(m_together[name][1], m_alone[name][0], rtol=1e-5, atol=1e-7, err_msg=name)
    # ... and the two seeds of one job are different runs.
    assert not torch.equal(together.rollout["actions"][0], together.rollout["actions"][1])


def test_ecppo_metrics_and_clip_range_bounds():
    agent = P.ecppo(cartpole(), [0], SMALL)
    agent.run_iteration()
    metrics = agent.finish_iteration()
    c = agent.config.clip_eps
    assert 0.5 * c < metrics["clip_range_mean"][0] < 2.0 * c
    assert metrics["uncertainty_mean"][0] > 0
    assert agent.rollout["values"].shape == (1, 5, SMALL["num_envs"] * SMALL["num_steps"])


def test_learning_rate_anneals_as_purejaxrl():
    agent = P.ppo(cartpole(), [0], SMALL)  # 4 updates
    rates = []
    for _ in range(4):
        agent.run_iteration()
        rates.append(agent.finish_iteration()["learning_rate"][0])
    np.testing.assert_allclose(rates, [5e-3 * (1 - u / 4) for u in range(4)])


def test_truncation_bootstraps_from_the_final_observation():
    finals: list[tuple[int, np.ndarray, np.ndarray]] = []

    class Recording(TaskVectorEnv):
        def step(self, actions):
            out = super().step(actions)
            if "final_obs" in out[4]:
                finals.append((len(finals), out[4]["_final_obs"].copy(), out[4]["final_obs"].copy()))
            else:
                finals.append((len(finals), None, None))
            return out

    make_env = lambda n: Recording(task_path("CartPole-v1"), num_envs=n, max_steps_in_episode=5)  # noqa: E731
    agent = P.ppo(make_env, [0], {**SMALL, "bootstrap_truncation": True})
    agent.run_iteration()
    ro, c = agent.rollout, agent.config
    E = c.num_envs
    advantages = ro["advantages"][0, 0].view(c.num_steps, E)
    values = ro["values"][0, 0].view(c.num_steps, E)
    checked = 0
    for t, mask, final_obs in finals:
        if mask is None:
            continue
        for e in np.flatnonzero(mask):
            # Every episode lasts at most 5 steps; t = 4, 9, ... are truncations unless the pole fell.
            with torch.no_grad():
                v_final = agent.critic(torch.from_numpy(final_obs[e]).view(1, 1, 4))[0, 0, 0, 0].item()
            expected = 1.0 + c.gamma * v_final - values[t, e].item()
            if (t + 1) % 5 == 0:
                assert advantages[t, e].item() == pytest.approx(expected, rel=1e-4, abs=1e-5)
                checked += 1
    assert checked >= E


def test_bootstrap_truncation_needs_gymnax_1():
    with pytest.raises(ValueError, match="bootstrap_truncation needs Gymnax 1.0.1"):
        P.ppo(cartpole("0.0.x"), [0], {**SMALL, "bootstrap_truncation": True})


def test_config_errors_name_the_bad_value():
    with pytest.raises(ValueError, match="unknown PPO setting"):
        P.PPO_CONFIG.replace(clip=0.3)
    with pytest.raises(ValueError, match="num_minibatches=7 must divide"):
        P.PPO_CONFIG.replace(num_minibatches=7)
    with pytest.raises(ValueError, match="activation='gelu'"):
        P.PPO_CONFIG.replace(activation="gelu")


def test_laplace_ecppo_updates_its_fisher():
    agent = P.laplace_ecppo(cartpole(), [0, 1], SMALL)
    fisher_before = [f.clone() for f in agent.laplace.fisher]
    agent.run_iteration()
    assert agent.rollout["values"].shape[1] == 6  # mean critic + 5 candidates
    metrics = agent.finish_iteration()
    assert metrics["uncertainty_mean"][0] > 0
    for before, after in zip(fisher_before, agent.laplace.fisher, strict=True):
        assert (after >= 0.5 * before).all()  # the EMA keeps at least (1 - alpha)^steps of the prior...
        assert not torch.equal(before, after)  # ...and adds gradient information


def test_laplace_squared_gradients_match_per_sample_autograd():
    """The one-matmul Fisher term equals the mean of per-sample squared gradients from autograd."""
    torch.manual_seed(0)
    agent = P.laplace_ecppo(cartpole(), [0], SMALL)
    critic, laplace = agent.critic, agent.laplace
    obs = torch.randn(1, 6, 4)
    laplace.fisher = [torch.zeros_like(f) for f in laplace.fisher]
    laplace.prior_precision = [torch.zeros_like(f) for f in laplace.prior_precision]
    laplace.adaptive_sigma, laplace.target_sigma, laplace.fisher_lr = False, 1.0, 0.0
    laplace.update(obs, samples_seen=1)
    expected = [torch.zeros_like(p) for p in critic.layers()]
    for i in range(6):
        value = critic(obs[:, i:i + 1])[0, 0, 0, 0]
        grads = torch.autograd.grad(value, critic.layers())
        for e, g in zip(expected, grads, strict=True):
            e += g.square() / 6
    for e, f in zip(expected, laplace.fisher, strict=True):
        np.testing.assert_allclose(f.numpy(), e.numpy(), rtol=1e-4, atol=1e-7)


def test_short_cartpole_run_beats_the_random_policy():
    # The random policy's mean CartPole return, measured on the same env: about 22.
    env = TaskVectorEnv(task_path("CartPole-v1"), num_envs=64, gymnax_compat="0.0.x")
    env.reset(seed=12345)
    rng = np.random.default_rng(0)
    returns, running = [], np.zeros(64)
    for _ in range(500):
        _, reward, terminated, truncated, _ = env.step(rng.integers(0, 2, 64))
        running += reward
        ended = terminated | truncated
        returns.extend(running[ended])
        running[ended] = 0
    random_return = float(np.mean(returns))
    assert 15 < random_return < 30

    agent = P.ppo(cartpole(), [0, 1], {"total_timesteps": 64 * 128 * 5})
    for _ in range(5):
        metrics = agent.run_iteration()
        agent.finish_iteration()
    # After 5 updates of the paper's configuration both seeds' finished episodes average well
    # above the random policy (and so does the paper's metric, which lags behind them).
    assert (metrics["episode_return_mean"] > 2.5 * random_return).all(), metrics["episode_return_mean"]
    assert (metrics["paper_metric"] > 2 * random_return).all(), metrics["paper_metric"]


def test_adam_matches_torch_adam():
    """optax's Adam and torch's agree (eps outside the square root); ours must too."""
    torch.manual_seed(0)
    ours = [torch.randn(3, 4, requires_grad=True), torch.randn(5, requires_grad=True)]
    theirs = [p.detach().clone().requires_grad_() for p in ours]
    adam = P.Adam(ours, eps=1e-5)
    reference = torch.optim.Adam(theirs, lr=1e-2, eps=1e-5)
    for step in range(20):
        lr = 1e-2 * (1 - step / 20)
        grads = [torch.randn_like(p) * 10 ** (step % 3 - 1) for p in ours]
        for p, q, g in zip(ours, theirs, grads, strict=True):
            p.grad, q.grad = g.clone(), g.clone()
        adam.step(lr)
        for group in reference.param_groups:
            group["lr"] = lr
        reference.step()
    for p, q in zip(ours, theirs, strict=True):
        np.testing.assert_allclose(p.detach().numpy(), q.detach().numpy(), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("variant", ["ppo", "ecppo", "laplace_ecppo"])
def test_restored_agent_continues_identically(variant):
    make = getattr(P, variant)
    original = make(cartpole(), [2, 5], SMALL)
    original.run_iteration()
    original.finish_iteration()
    restored = make(cartpole(), [2, 5], SMALL)
    restored.restore(original.save())
    for agent in (original, restored):
        agent.metrics = {**agent.run_iteration(), **agent.finish_iteration()}
    assert torch.equal(original.rollout["actions"], restored.rollout["actions"])
    for name, value in original.metrics.items():
        np.testing.assert_array_equal(value, restored.metrics[name], err_msg=name)
    assert restored.update_index == 2 and restored.optimizer_steps == original.optimizer_steps


def test_binary_observations_are_stored_in_a_byte_without_changing_training(monkeypatch):
    from envs.bsuite.catch import Catch

    def catch(n):
        return TaskVectorEnv(task_path("Catch-bsuite"), num_envs=n, gymnax_compat="0.0.x")

    def run():
        agent = P.ecppo(catch, [0, 1], SMALL)
        metrics = {**agent.run_iteration(), **agent.finish_iteration()}
        return agent, metrics

    compact, compact_metrics = run()
    assert compact.rollout["obs"].dtype == torch.uint8
    monkeypatch.setattr(Catch, "binary_observation", False)
    full, full_metrics = run()
    assert full.rollout["obs"].dtype == torch.float32
    assert torch.equal(compact.rollout["obs"].float(), full.rollout["obs"])
    for name, value in full_metrics.items():
        np.testing.assert_array_equal(compact_metrics[name], value, err_msg=name)
