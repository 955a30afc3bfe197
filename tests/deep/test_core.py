"""The deep EBO core against independent facts: the tabular operators and Theorem 4.3's fixed
point, n-step returns written out by hand, exploration's tie-breaking, the networks' layouts."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ebo_bench.deep.distributions import Ensemble
from ebo_bench.deep.explore import greedy_random_ties, linear_epsilon
from ebo_bench.deep.nets import StackedConvNet, StackedMLP, fan_in_init_
from ebo_bench.deep.optim import Adam, CenteredRMSprop
from ebo_bench.deep.replay import Replay
from ebo_bench.deep.targets import bootstrap_values, couple, expected_values, td_target
from ebo_bench.seeding import torch_generators
from ebo_bench.tabular.bellman import double_sample, optimality
from ebo_bench.tabular.experiments import appendix_b1_setting
from ebo_bench.tabular.fixed_point import fixed_point_kronecker
from ebo_bench.tabular.mdp import appendix_b1_mdp, random_mdp

# ---- targets against the tabular operators -------------------------------------------------


def expected_td_targets(mdp, Q_eval, Q_select):
    """The core's one-step targets for every (s, a, s') as a batch, averaged over s' ~ T(s, a)."""
    S, A = mdp.R.shape
    s, a, s_next = np.meshgrid(np.arange(S), np.arange(A), np.arange(S), indexing="ij")
    s, a, s_next = s.ravel(), a.ravel(), s_next.ravel()
    as_batch = lambda q: torch.from_numpy(q.reshape(S, A)[s_next])[None, None]  # noqa: E731  [1, 1, N, A]
    evaluate = as_batch(Q_eval)
    select = evaluate if Q_select is Q_eval else as_batch(Q_select)
    reward = torch.from_numpy(mdp.R[s, a])[None, None]
    discount = torch.full_like(reward, mdp.gamma)
    y = td_target(reward, discount, bootstrap_values(evaluate, select))[0, 0].numpy()
    return (y * mdp.T[s, a, s_next]).reshape(S, A, S).sum(-1).ravel()


def test_one_hot_targets_are_the_tabular_bellman_operators():
    """With one-hot features a Q-network is a table: the expected TD target of the core is the
    optimality operator, and with another table selecting the action the double-sample operator."""
    rng = np.random.default_rng(0)
    mdp = random_mdp(rng, 6, 3, 0.9)
    Q, Q_sel = rng.normal(size=18), rng.normal(size=18)
    np.testing.assert_allclose(expected_td_targets(mdp, Q, Q), optimality(mdp)(Q), rtol=1e-12)
    np.testing.assert_allclose(expected_td_targets(mdp, Q, Q_sel), double_sample(mdp)(Q, Q_sel), rtol=1e-12)


def test_paired_ensemble_with_noise_reaches_theorem_4_3s_fixed_point():
    """Appendix B.1 (one state, two actions, policy evaluation): K members, each refitted exactly to
    its paired target ``R + eps_k + gamma pi^T Q'_k`` (one-hot features fit a table exactly), then
    copied to the targets, reach the fixed point's mean and covariance."""
    B, _, noise_cov = appendix_b1_setting()
    mdp, pi = appendix_b1_mdp()
    expected = fixed_point_kronecker(B, noise_cov)
    K = 20_000
    generator = torch.Generator().manual_seed(1)
    q = torch.zeros(1, K, 1, 2, dtype=torch.float64)  # [S, K, B, A]: one seed, one state
    reward = torch.from_numpy(mdp.R[0])
    noise_factor = torch.from_numpy(np.linalg.cholesky(noise_cov))
    policy = torch.from_numpy(pi[0])
    for _ in range(150):
        target = q.clone()  # p_target <- p_main
        evaluate = couple(target, "paired")
        eps = torch.randn(K, 2, generator=generator, dtype=torch.float64) @ noise_factor.T
        bootstrap = expected_values(evaluate, policy)[..., None]  # [1, K, 1, 1]: the same successor state
        q = td_target((reward + eps)[None, :, None, :], torch.tensor(mdp.gamma, dtype=torch.float64), bootstrap)
    samples = q[0, :, 0].numpy()
    se = np.sqrt(np.diag(expected.cov) / K)
    np.testing.assert_array_less(np.abs(samples.mean(0) - expected.mean), 5 * se)
    np.testing.assert_allclose(np.cov(samples.T), expected.cov, rtol=0.05, atol=0.01)


def test_couplings():
    target = torch.arange(2 * 3 * 4 * 2, dtype=torch.float64).view(2, 3, 4, 2)
    assert torch.equal(couple(target, "paired"), target)
    assert torch.equal(couple(target, "mean"), target.mean(1, keepdim=True).expand_as(target))
    u = torch.tensor([[[0.0, 0.5, 0.99, 0.34]] * 3] * 2)  # members floor(3 u) = 0, 1, 2, 1
    got = couple(target, "independent", u)
    for member, k in enumerate([0, 1, 2, 1]):
        assert torch.equal(got[:, :, member], target[:, k, member][:, None].expand(2, 3, 2))


def test_double_q_bootstrap_by_hand():
    evaluate = torch.tensor([[[[1.0, 5.0, 2.0]]]])
    select = torch.tensor([[[[9.0, 0.0, 3.0]]]])
    assert bootstrap_values(evaluate, evaluate).item() == 5.0  # max
    assert bootstrap_values(evaluate, select).item() == 1.0  # evaluated at the selector's argmax (action 0)


# ---- replay ----------------------------------------------------------------------------------


def written_out_n_step(rewards, terminated, done, t, n, gamma, bootstrap_truncation):
    """One env's n-step target pieces from step t, by the definition."""
    total, scale = 0.0, 1.0
    for i in range(n):
        if t + i >= len(rewards):
            break
        total += scale * rewards[t + i]
        scale *= gamma
        last = t + i
        if done[t + i]:
            break
    terminal = terminated[last] if bootstrap_truncation else done[last]
    return total, 0.0 if terminal else scale, last


@pytest.mark.parametrize("bootstrap_truncation", [False, True])
@pytest.mark.parametrize("n", [1, 3])
def test_n_step_returns_match_the_written_out_definition(n, bootstrap_truncation):
    rng = np.random.default_rng(n)
    T, E = 40, 2
    rewards = rng.normal(size=(T, E)).astype(np.float32)
    done = rng.random((T, E)) < 0.2
    terminated = done & (rng.random((T, E)) < 0.5)  # the other ends are truncations
    replay = Replay(1, E, capacity=T * E, obs_shape=(1,), obs_dtype=np.float32, binary=False)
    for t in range(T):
        obs = np.full((1, E, 1), t, np.float32)
        replay.add(obs, np.zeros(E, np.int64), rewards[t], obs + 0.5, terminated[t], done[t])
    flat = np.arange(T * E)
    uniforms = ((flat + 0.5) / (T * E))[None]
    batch = replay.sample(uniforms, n, 0.9, bootstrap_truncation, torch.device("cpu"))
    for i in flat:
        t, e = divmod(i, E)
        want_r, want_d, last = written_out_n_step(rewards[:, e], terminated[:, e], done[:, e], t, n, 0.9,
                                                  bootstrap_truncation)
        assert batch["reward"][0, i].item() == pytest.approx(want_r, rel=1e-5, abs=1e-6)
        assert batch["discount"][0, i].item() == pytest.approx(want_d, rel=1e-6)
        assert batch["obs"][0, i, 0].item() == t
        assert batch["next_obs"][0, i, 0].item() == last + 0.5  # the successor of the last step summed


def test_ring_overwrites_the_oldest_and_keeps_extras_from_insertion():
    replay = Replay(2, 1, capacity=4, obs_shape=(3,), obs_dtype=np.float32, binary=True,
                    extras={"mask": ((5,), np.float32)})
    masks = []
    for t in range(6):
        obs = np.array([[[t % 2, 1, 0]], [[0, 0, 1]]], np.float32)
        mask = np.random.default_rng(t).integers(0, 2, size=(2, 1, 5)).astype(np.float32)
        masks.append(mask)
        replay.add(obs, np.full(2, t), np.full(2, float(t), np.float32), obs, np.zeros(2, bool), np.zeros(2, bool),
                   {"mask": mask})
    assert replay.size == 4
    batch = replay.sample(np.array([[0.0, 0.3, 0.6, 0.9]] * 2), 1, 0.99, False, torch.device("cpu"))
    assert batch["action"][0].tolist() == [2, 3, 4, 5]  # steps 0 and 1 were overwritten
    for j, t in enumerate([2, 3, 4, 5]):
        assert torch.equal(batch["mask"][1, j], torch.from_numpy(masks[t][1, 0]))  # the mask drawn at insertion
        assert batch["obs"][0, j].tolist() == [t % 2, 1, 0]  # bit-packed and back, exactly


def test_replay_checkpoint_round_trip():
    replay = Replay(1, 2, 8, (2,), np.float32, False)
    for t in range(5):
        replay.add(np.full((1, 2, 2), t, np.float32), np.arange(2), np.ones(2, np.float32),
                   np.zeros((1, 2, 2), np.float32), np.zeros(2, bool), np.zeros(2, bool))
    other = Replay(1, 2, 8, (2,), np.float32, False)
    other.load_state_dict(replay.state_dict())
    u = np.array([[0.1, 0.7]])
    a, b = replay.sample(u, 1, 0.9, False, torch.device("cpu")), other.sample(u, 1, 0.9, False, torch.device("cpu"))
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ValueError, match="shape"):
        Replay(1, 2, 16, (2,), np.float32, False).load_state_dict(replay.state_dict())


# ---- exploration -----------------------------------------------------------------------------


def test_ties_are_broken_uniformly():
    q = torch.tensor([[1.0, 3.0, 3.0, 0.0, 3.0]]).expand(30_000, 5)
    actions = greedy_random_ties(q, torch.rand(30_000, generator=torch.Generator().manual_seed(0)))
    counts = np.bincount(actions.numpy(), minlength=5)
    assert counts[0] == counts[3] == 0
    np.testing.assert_allclose(counts[[1, 2, 4]] / 30_000, 1 / 3, atol=0.01)
    assert greedy_random_ties(torch.tensor([0.0, 2.0, 1.0]), torch.tensor(0.999)).item() == 1


def test_minatar_epsilon_schedule():
    # 1 during the 5,000 random frames, then linearly to 0.1 over 100k frames.
    assert linear_epsilon(0, 1.0, 0.1, 100_000, delay=5_000) == 1.0
    assert linear_epsilon(55_000, 1.0, 0.1, 100_000, delay=5_000) == pytest.approx(0.55)
    assert linear_epsilon(10**6, 1.0, 0.1, 100_000, delay=5_000) == pytest.approx(0.1)
    assert linear_epsilon(123, 0.05, 0.05, 0) == 0.05


# ---- networks and optimisers -----------------------------------------------------------------


def test_binary_first_layer_equals_the_dense_matmul():
    net = StackedMLP(3, 4, 100, 20, 2, "relu")
    fan_in_init_(net, torch_generators([0, 1, 2], "t"))
    x = (torch.rand(3, 7, 100, generator=torch.Generator().manual_seed(0)) < 0.05).float()
    dense = net(x)
    dense.sum().backward()
    grad_dense = net.w1.grad.clone()
    net.w1.grad = None
    net.binary_input = True
    sparse = net(x)
    sparse.sum().backward()
    torch.testing.assert_close(sparse, dense)
    torch.testing.assert_close(net.w1.grad, grad_dense)


def test_fan_in_init_is_haikus_truncated_normal():
    net = StackedMLP(4, 5, 400, 64, 3, "relu")
    fan_in_init_(net, torch_generators(range(4), "t"))
    w = net.w1.detach().numpy()
    assert abs(w.std() - 1 / np.sqrt(400)) < 0.02 / np.sqrt(400)
    assert np.abs(w).max() <= 2 / np.sqrt(400) / 0.87962566103423978 + 1e-7
    assert float(net.b1.detach().abs().max()) == 0


def test_conv_net_members_are_independent_networks():
    net = StackedConvNet(2, 3, (10, 10, 4), 6)
    net.default_init_(torch_generators([0, 1], "t"))
    x = torch.rand(2, 5, 10, 10, 4)
    out = net(x)
    assert out.shape == (2, 3, 5, 6)
    # Seed 1, member 2 by hand with torch's own layers.
    g, C = 1 * 3 + 2, 16
    weight, bias = net.conv_w[g * C:(g + 1) * C], net.conv_b[g * C:(g + 1) * C]
    conv = torch.nn.functional.conv2d(x[1].permute(0, 3, 1, 2), weight, bias)
    h = torch.relu(torch.relu(conv).reshape(5, -1) @ net.w1[g] + net.b1[g])
    torch.testing.assert_close(out[1, 2], h @ net.w2[g] + net.b2[g])
    one = StackedConvNet(1, 1, (10, 10, 4), 6)  # one network: no group copy, a channels-last input
    assert one(x[:1]).shape == (1, 1, 5, 6)


def test_adam_and_rmsprop_match_torchs():
    torch.manual_seed(0)
    for ours, theirs in ((lambda p: Adam(p, eps=1e-8, numpy_sqrt=True), lambda p: torch.optim.Adam(p, lr=1e-2)),
                         (lambda p: CenteredRMSprop(p, eps=0.01),
                          lambda p: torch.optim.RMSprop(p, lr=1e-2, alpha=0.95, eps=0.01, centered=True))):
        a = torch.randn(5, 3, requires_grad=True)
        b = a.detach().clone().requires_grad_()
        opt_a, opt_b = ours([a]), theirs([b])
        for step in range(20):
            grad = torch.randn(5, 3) * (step % 3)  # zeros too (the numpy root's case)
            a.grad, b.grad = grad.clone(), grad.clone()
            opt_a.step(1e-2)
            opt_b.step()
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_ensemble_target_copy_shares_the_prior_and_copies_the_members():
    net, prior = StackedMLP(1, 2, 3, 4, 2, "relu"), StackedMLP(1, 2, 3, 4, 2, "relu")
    gens = torch_generators([0], "t")
    fan_in_init_(net, gens)
    fan_in_init_(prior, gens)
    online = Ensemble(net, prior, 3.0)
    target = online.target_copy()
    x = torch.rand(1, 5, 3)
    torch.testing.assert_close(online.values(x), net(x) + 3.0 * prior(x))
    with torch.no_grad():
        net.w3.add_(1.0)
    assert not torch.allclose(online.values(x), target.values(x))
    target.copy_from(online, tau=0.5)
    torch.testing.assert_close(target.net.w3, net.w3 - 0.5)
    target.copy_from(online)
    torch.testing.assert_close(target.values(x), online.values(x))
    assert target.prior is online.prior and not any(p.requires_grad for p in prior.parameters())
