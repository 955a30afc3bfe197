"""The bandits (BernoulliBandit-misc, GaussianBandit-misc, MNISTBandit-bsuite): their arm and
reset distributions against the laws Gymnax draws from (``misc/bernoulli_bandit.py``,
``misc/gaussian_bandit.py``, ``bsuite/mnist.py``), scripted rules the random rollouts of the
conformance fixtures rarely reach, and MNISTBandit's IDX loader, data folder, download and
pixel quirk (its reset images against Gymnax's own, recorded)."""

from __future__ import annotations

import dataclasses
import gzip
import hashlib
import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from scipy import stats

import envs.bsuite.mnist_bandit as mnist_module
from envs.bsuite.mnist_bandit import FILES, MNISTBandit, MNISTDataNotFoundError, read_idx
from envs.misc.bernoulli_bandit import BernoulliBandit
from envs.misc.gaussian_bandit import GaussianBandit
from envs.random import BatchRandom
from tests.envs.helpers import FIXTURES, make

TINY = FIXTURES / "mnist_tiny"
RESETS = FIXTURES / "mnist_resets"
P_MIN = 1e-4  # statistical tests: fixed seeds, so deterministic; fail only far out in the tail
f32 = np.float32


def play(task, seed: int, num_envs: int, steps: int, actions=None):
    """Step ``num_envs`` envs from reset with uniform (or given) actions; returns the states
    before each step, the actions and the rewards, stacked (steps, envs)."""
    rng = BatchRandom(seed, num_envs)
    state = task.reset(rng)
    if actions is None:
        actions = np.random.default_rng(seed).integers(0, task.num_actions, (steps, num_envs))
    before, rewards = [], []
    for a in actions:
        before.append(state)
        state, reward, _ = task.step(state, a, task.sample_noise(rng))
        rewards.append(reward)
    return before, actions, np.stack(rewards)


# --------------------------------------------------------------------------------------
# BernoulliBandit-misc.


@pytest.mark.parametrize("reward_prob", [0.1, 0.3])
def test_bernoulli_reset_draws_p1_from_the_two_values_equiprobably(reward_prob):
    task = BernoulliBandit(reward_prob=reward_prob)
    state = task.reset(BatchRandom(0, 20000))
    low, high = f32(reward_prob), f32(1 - reward_prob)
    p1 = state.reward_probs[:, 0]
    assert set(np.unique(p1)) == {low, high}
    np.testing.assert_array_equal(state.reward_probs[:, 1], f32(1) - p1)
    np.testing.assert_array_equal(state.exp_reward_best, np.where(p1 > 0.5, p1, f32(1) - p1))
    assert stats.binomtest(int((p1 == low).sum()), len(p1), 0.5).pvalue > P_MIN
    assert state.reward_probs.dtype == np.float32 and state.time.dtype == np.float32
    assert state.last_action.dtype == np.int32 and state.last_reward.dtype == np.int32


def test_bernoulli_arms_pay_one_with_their_probability_independently_over_pulls():
    task = BernoulliBandit()
    before, actions, rewards = play(task, seed=1, num_envs=2000, steps=40)
    probs = np.stack([np.take_along_axis(s.reward_probs, a[:, None], 1)[:, 0]
                      for s, a in zip(before, actions, strict=True)])
    assert rewards.dtype == np.int32 and set(np.unique(rewards)) <= {0, 1}
    for p in (f32(0.1), f32(0.9)):
        pulled = probs == p
        assert stats.binomtest(int(rewards[pulled].sum()), int(pulled.sum()), float(p)).pvalue > P_MIN
    # Successive pulls of one env are independent given the arm: lag-1 correlation of the
    # standardised rewards is ~N(0, 1/count).
    z = (rewards - probs) / np.sqrt(probs * (1 - probs))
    lag = (z[1:] * z[:-1]).ravel()
    assert abs(lag.mean()) < 5 / np.sqrt(len(lag))


def test_bernoulli_pays_when_the_draw_is_strictly_below_the_arm_probability():
    task = BernoulliBandit()
    state = task.reset(BatchRandom(0, 4))
    state = dataclasses.replace(state, reward_probs=np.array([[0.1, 0.9]] * 4, np.float32))
    p = f32(0.1)
    u = np.array([np.nextafter(p, f32(0)), p, np.nextafter(p, f32(0)), f32(0.95)], np.float32)
    nxt, reward, terminated = task.step(state, np.array([0, 0, 1, 1]), task.Noise(u))
    np.testing.assert_array_equal(reward, [1, 0, 1, 0])
    np.testing.assert_array_equal(nxt.last_reward, reward)
    np.testing.assert_array_equal(nxt.last_action, [0, 0, 1, 1])
    assert not terminated.any() and reward is not nxt.last_reward


def test_bernoulli_observation_layout_and_time_normalisation():
    task = BernoulliBandit()
    state = task.reset(BatchRandom(0, 3))
    np.testing.assert_array_equal(task.observe(state), [[0, 1, 0, -1]] * 3)
    scripted = dataclasses.replace(state, last_action=np.array([1, 0, 1], np.int32),
                                   last_reward=np.array([1, 0, 0], np.int32),
                                   time=np.array([50, 25, 100], np.float32))
    np.testing.assert_array_equal(task.observe(scripted), [[1, 0, 1, 0], [0, 1, 0, -0.5], [0, 0, 1, 1]])
    limits = BernoulliBandit(min_lim=0.0, max_lim=3.0, t_max=60, max_steps_in_episode=60.0)
    np.testing.assert_allclose(limits.observe(scripted)[:, 3], [2.5, 1.25, 5.0], rtol=1e-6)
    raw = BernoulliBandit(normalize_time=False)
    np.testing.assert_array_equal(raw.observe(scripted)[:, 3], [50, 25, 100])
    assert raw.observation_space().high[3] == 100 and limits.observation_space().high[3] == 3


@pytest.mark.parametrize("task_class", [BernoulliBandit, GaussianBandit])
def test_bandit_episodes_are_truncated_after_max_steps_and_never_terminate(task_class):
    env = make(task_class.gymnax_id)
    env.reset(seed=0)
    for t in range(1, 101):
        obs, _, terminated, truncated, _ = env.step(t % 2)
        assert not terminated and truncated == (t == 100)
        assert obs in env.observation_space
    assert obs[3] == 1.0  # the final observation's time: 2 * 100 / 100 - 1
    old = make(task_class.gymnax_id, gymnax_compat="0.0.x", max_steps_in_episode=5)
    old.reset(seed=0)
    flags = [old.step(0)[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(True, False)]


@pytest.mark.parametrize("bad, match", [
    ({"reward_prob": 1.5}, "reward_prob"), ({"t_max": 0}, "t_max"), ({"min_lim": 1.0}, "min_lim"),
    ({"normalize_time": "yes"}, "normalize_time"), ({"max_lim": float("nan")}, "max_lim"),
])
def test_bernoulli_rejects_bad_parameters(bad, match):
    with pytest.raises(ValueError, match=match):
        BernoulliBandit(**bad)


# --------------------------------------------------------------------------------------
# GaussianBandit-misc.


@pytest.mark.parametrize("mean_mu, sigma_p", [(-1.0, 1.0), (0.5, 2.0)])
def test_gaussian_reset_draws_mu_from_its_normal_prior(mean_mu, sigma_p):
    state = GaussianBandit(mean_mu=mean_mu, sigma_p=sigma_p).reset(BatchRandom(3, 20000))
    assert state.mu.dtype == np.float32 and state.last_reward.dtype == np.float32
    assert stats.kstest(state.mu, "norm", args=(mean_mu, sigma_p)).pvalue > P_MIN
    np.testing.assert_array_equal(state.last_reward, 0)


def test_gaussian_arm_one_pays_mu_plus_normal_noise_and_arm_zero_pays_zero():
    task = GaussianBandit(sigma_l=0.3)
    before, actions, rewards = play(task, seed=4, num_envs=1000, steps=30)
    mu = np.stack([s.mu for s in before])
    assert rewards.dtype == np.float32
    np.testing.assert_array_equal(rewards[actions == 0], 0)
    z = (rewards[actions == 1].astype(np.float64) - mu[actions == 1]) / 0.3
    assert stats.kstest(z, "norm").pvalue > P_MIN
    # Pull noise is fresh every step: lag-1 correlation of successive arm-1 pulls of an env.
    both = (actions[1:] == 1) & (actions[:-1] == 1)
    zz = (rewards - mu) / 0.3
    lag = (zz[1:] * zz[:-1])[both]
    assert abs(lag.mean()) < 5 / np.sqrt(len(lag))


def test_gaussian_step_uses_the_injected_draw_and_gymnax_time_limits():
    task = GaussianBandit(max_steps_in_episode=200)
    state = dataclasses.replace(task.reset(BatchRandom(0, 3)), mu=np.array([-1, 0.5, 2], np.float32),
                                time=np.array([0, 99, 199], np.float32))
    nxt, reward, _ = task.step(state, np.array([1, 1, 0]), task.Noise(np.array([2.0, -1.0, 5.0], np.float32)))
    np.testing.assert_allclose(reward, [-0.8, 0.4, 0.0], rtol=1e-6)
    assert reward[2] == 0 and reward.dtype == np.float32
    obs = task.observe(nxt)
    np.testing.assert_allclose(obs, [[-0.8, 0, 1, -0.98], [0.4, 0, 1, 1.0], [0, 1, 0, 3.0]], rtol=1e-6)
    # The time is normalised with Gymnax's fixed t_max = 100, so it passes 1 when T > 100.
    assert task.observation_space().high[3] == 3.0 and all(o in task.observation_space() for o in obs)


@pytest.mark.parametrize("bad", [{"sigma_l": -0.1}, {"sigma_p": float("inf")}, {"mean_mu": "low"}])
def test_gaussian_rejects_bad_parameters(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        GaussianBandit(**bad)


# --------------------------------------------------------------------------------------
# MNISTBandit-bsuite: data.


def tiny(**kwargs) -> MNISTBandit:
    return MNISTBandit(data_dir=TINY, **kwargs)


def test_tiny_fixture_is_a_valid_idx_set_with_high_bytes():
    images = read_idx(TINY / "train-images-idx3-ubyte.gz")
    labels = read_idx(TINY / "train-labels-idx1-ubyte.gz")
    assert images.shape == (64, 28, 28) and labels.shape == (64,) and images.dtype == np.uint8
    assert (images >= 128).any() and {0, 127, 128, 255} <= set(np.unique(images))
    assert set(np.unique(labels)) == set(range(10))


def test_idx_reader_reads_raw_and_gzip_files_alike_and_rejects_broken_ones(tmp_path):
    for name in FILES:
        (tmp_path / name).write_bytes(gzip.decompress((TINY / f"{name}.gz").read_bytes()))
        np.testing.assert_array_equal(read_idx(tmp_path / name), read_idx(TINY / f"{name}.gz"))
    raw = MNISTBandit(data_dir=tmp_path, download=False)
    np.testing.assert_array_equal(raw.images, tiny().images)
    broken = tmp_path / "broken"
    broken.write_bytes(b"\x00\x00\x0d\x01" + (4).to_bytes(4, "big") + b"abcd")
    with pytest.raises(ValueError, match="not an unsigned-byte IDX"):
        read_idx(broken)
    broken.write_bytes(b"\x00\x00\x08\x01" + (5).to_bytes(4, "big") + b"abcd")
    with pytest.raises(ValueError, match="5 bytes"):
        read_idx(broken)


def test_missing_files_raise_a_file_not_found_error_naming_folder_and_files(tmp_path):
    (tmp_path / "train-labels-idx1-ubyte.gz").write_bytes((TINY / "train-labels-idx1-ubyte.gz").read_bytes())
    with pytest.raises(MNISTDataNotFoundError) as caught:
        MNISTBandit(data_dir=tmp_path, download=False)
    assert isinstance(caught.value, FileNotFoundError)
    message = str(caught.value)
    assert str(tmp_path) in message and all(name in message for name in FILES)
    assert "missing: train-images-idx3-ubyte, t10k-images-idx3-ubyte, t10k-labels-idx1-ubyte" in message


def test_data_folder_comes_from_the_argument_then_the_environment_then_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("EBO_BENCH_MNIST_DIR", str(TINY))
    assert MNISTBandit().data_dir == TINY
    with pytest.raises(MNISTDataNotFoundError, match=str(tmp_path)):
        MNISTBandit(data_dir=tmp_path, download=False)
    monkeypatch.delenv("EBO_BENCH_MNIST_DIR")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    with pytest.raises(MNISTDataNotFoundError, match=str(tmp_path / "home" / ".cache" / "ebo_bench" / "mnist")):
        MNISTBandit(download=False)


def test_gymnasium_make_passes_data_dir_through():
    env = gym.make("ebo_bench/MNISTBandit-bsuite", data_dir=str(TINY))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (28, 28) and env.unwrapped.task.data_dir == TINY


def make_mirror(path: Path) -> dict[str, str]:
    path.mkdir()
    digests = {}
    for name in FILES:
        data = (TINY / f"{name}.gz").read_bytes()
        (path / f"{name}.gz").write_bytes(data)
        digests[f"{name}.gz"] = hashlib.sha256(data).hexdigest()
    return digests


def test_missing_files_are_downloaded_from_the_first_mirror_that_serves_them(tmp_path, monkeypatch):
    digests = make_mirror(tmp_path / "mirror")
    monkeypatch.setattr(mnist_module, "SHA256", digests)
    monkeypatch.setattr(mnist_module, "MIRRORS", ((tmp_path / "absent").as_uri() + "/",
                                                  (tmp_path / "mirror").as_uri() + "/"))
    task = MNISTBandit(data_dir=tmp_path / "data")
    assert sorted(os.listdir(tmp_path / "data")) == sorted(f"{name}.gz" for name in FILES)
    np.testing.assert_array_equal(task.images, tiny().images)


def test_a_download_with_the_wrong_checksum_is_refused_and_removed(tmp_path, monkeypatch):
    digests = make_mirror(tmp_path / "mirror")
    digests["train-images-idx3-ubyte.gz"] = "0" * 64
    monkeypatch.setattr(mnist_module, "SHA256", digests)
    monkeypatch.setattr(mnist_module, "MIRRORS", ((tmp_path / "mirror").as_uri() + "/",))
    with pytest.raises(MNISTDataNotFoundError, match="SHA-256 mismatch") as caught:
        MNISTBandit(data_dir=tmp_path / "data")
    assert str(tmp_path / "data") in str(caught.value)
    assert not (tmp_path / "data").exists()  # nothing kept, not even the folder it made
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "keep").write_text("a file of the user's")
    with pytest.raises(MNISTDataNotFoundError, match="SHA-256 mismatch"):
        MNISTBandit(data_dir=tmp_path / "data")
    assert os.listdir(tmp_path / "data") == ["keep"]


def test_published_checksums_cover_the_four_files():
    assert set(mnist_module.SHA256) == {f"{name}.gz" for name in FILES}
    assert all(len(h) == 64 and int(h, 16) >= 0 for h in mnist_module.SHA256.values())


# --------------------------------------------------------------------------------------
# MNISTBandit-bsuite: rules.


def test_reset_observations_are_gymnax_images_with_the_int8_wrap():
    recorded = np.load(RESETS / "mnist_tiny.npz")
    task = tiny()
    state = task.State(correct_label=recorded["correct_label"], regret=np.zeros(64, np.float32),
                       time=np.zeros(64, np.int32), image_index=recorded["image_index"].astype(np.int32))
    assert len(state.image_index) == 64  # Gymnax's resets hit every image of the fixture
    np.testing.assert_array_equal(task.observe(state), recorded["obs"])
    np.testing.assert_array_equal(task.labels[state.image_index], recorded["correct_label"])
    byte = task.images[state.image_index].astype(np.float64)
    assert (recorded["obs"][byte >= 128] < 0).all()
    np.testing.assert_allclose(recorded["obs"], np.where(byte >= 128, byte - 256, byte) / 255, atol=1e-7)


def fashion_mnist_dir() -> Path | None:
    for candidate in (os.environ.get("EBO_BENCH_FASHION_MNIST_DIR"), "/usr/share/datasets/fashion-mnist"):
        if candidate and (Path(candidate) / "train-images-idx3-ubyte.gz").is_file():
            return Path(candidate)
    return None


@pytest.mark.skipif(fashion_mnist_dir() is None, reason="Fashion-MNIST not present (apt dataset-fashion-mnist, or "
                    "$EBO_BENCH_FASHION_MNIST_DIR)")
def test_full_size_idx_files_load_as_gymnax_loads_them():
    recorded = np.load(RESETS / "fashion_mnist.npz")
    task = MNISTBandit(data_dir=fashion_mnist_dir(), download=False)
    index = recorded["image_index"].astype(np.int32)
    n = len(index)
    state = task.State(recorded["correct_label"], np.zeros(n, np.float32), np.zeros(n, np.int32), index)
    assert task.num_data == 60000
    np.testing.assert_array_equal(task.observe(state), recorded["obs"])
    np.testing.assert_array_equal(task.labels[index], recorded["correct_label"])


def test_reset_draws_images_uniformly_from_the_first_fraction():
    counts = np.bincount(tiny().reset(BatchRandom(5, 64 * 300)).image_index, minlength=64)
    assert stats.chisquare(counts).pvalue > P_MIN
    half = tiny(fraction=0.5)
    index = half.reset(BatchRandom(6, 32 * 300)).image_index
    assert half.num_data == 32 and index.max() < 32
    assert stats.chisquare(np.bincount(index, minlength=32)).pvalue > P_MIN


def test_step_pays_plus_one_for_the_label_and_ends_the_episode_with_blank_successor():
    task = tiny(optimal_return=1)
    state = task.reset(BatchRandom(0, 6))
    state = dataclasses.replace(state, regret=np.array([0, 0, 2, 2, 5, 5], np.float32))
    label = state.correct_label.astype(np.int64)
    action = np.where(np.arange(6) % 2 == 0, label, (label + 1) % 10)
    nxt, reward, terminated = task.step(state, action, None)
    np.testing.assert_array_equal(reward, [1, -1, 1, -1, 1, -1])
    np.testing.assert_array_equal(nxt.regret, [0, 2, 2, 4, 5, 7])
    assert reward.dtype == np.float32 and nxt.correct_label.dtype == np.uint8 and nxt.time.dtype == np.int32
    assert terminated.all() and task.truncated(nxt).all()
    np.testing.assert_array_equal(task.observe(nxt), np.zeros((6, 28, 28), np.float32))
    mixed = dataclasses.replace(nxt, time=np.array([0, 1, 0, 1, 0, 1], np.int32))
    obs = task.observe(mixed)
    np.testing.assert_array_equal(obs[0::2], task.observe(state)[0::2])
    assert not obs[1::2].any()


def test_single_env_episode_is_one_terminated_and_truncated_step():
    env = make("MNISTBandit-bsuite")
    obs, _ = env.reset(seed=0)
    final, reward, terminated, truncated, _ = env.step(0)
    assert terminated and truncated and not final.any() and reward in (-1.0, 1.0)
    old = make("MNISTBandit-bsuite", gymnax_compat="0.0.x")
    old.reset(seed=0)
    assert old.step(0)[2:4] == (True, False)


@pytest.mark.parametrize("quirk", [True, False])
def test_pixels_stay_in_the_observation_space_with_and_without_the_quirk(quirk):
    task = tiny(gymnax_int8_quirk=quirk)
    state = task.State(task.labels, np.zeros(64, np.float32), np.zeros(64, np.int32), np.arange(64, dtype=np.int32))
    obs = task.observe(state)
    space = task.observation_space()
    assert all(o in space for o in obs)
    byte = task.images.astype(np.float64)
    expected = np.where(byte >= 128, byte - 256, byte) / 255 if quirk else byte / 255
    np.testing.assert_allclose(obs, expected, atol=1e-7)
    # The bounds are tight: the fixture has bytes 127, 128 (quirk ends) and 0, 255.
    assert (space.low.min(), space.high.max()) == (obs.min(), obs.max())
    np.testing.assert_allclose([obs.min(), obs.max()], [-128 / 255, 127 / 255] if quirk else [0, 1], atol=1e-7)


@pytest.mark.parametrize("bad, match", [
    ({"fraction": 0.0}, "fraction"), ({"fraction": 1.5}, "fraction"), ({"optimal_return": "one"}, "optimal_return"),
    ({"data_dir": 5}, "data_dir"), ({"gymnax_int8_quirk": "on"}, "gymnax_int8_quirk"), ({"fraction": 0.01}, "1/64"),
])
def test_mnist_rejects_bad_parameters(bad, match):
    with pytest.raises(ValueError, match=match):
        MNISTBandit(**{"data_dir": TINY, **bad})
