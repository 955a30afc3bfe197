"""The Gymnasium faces of every task: check_env, spaces and dtypes, the three autoreset
modes, seeding and per-env streams, and errors on bad input."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

from envs.registry import make_task
from tests.envs.helpers import ALL_TASKS, TEST_KWARGS, make, make_vec, random_actions

STEPS = 300


def task_of(gymnax_id):
    return make_task(gymnax_id, **TEST_KWARGS.get(gymnax_id, {}))


@pytest.mark.parametrize("gymnax_id", ALL_TASKS)
def test_check_env_passes(gymnax_id):
    env = make(gymnax_id)
    if env.unwrapped.task.max_steps_in_episode == 1:
        # Gymnasium's checker asserts that the first step does not truncate; a one-step task
        # (MNISTBandit: terminated and truncated every step, as in Gymnax) gets room for two.
        env = make(gymnax_id, max_steps_in_episode=2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings are defects too
        check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("gymnax_id", ALL_TASKS)
def test_random_rollout_stays_in_spaces_with_gymnax_dtypes(gymnax_id):
    env = make_vec(gymnax_id, 16)
    task = env.unwrapped.task
    obs, _ = env.reset(seed=3)
    assert obs in env.observation_space
    for actions in random_actions(0, STEPS, 16, task.num_actions):
        obs, reward, terminated, truncated, info = env.step(actions)
        assert obs.shape == (16, *task.observation_shape) and obs.dtype == task.observation_dtype
        assert obs in env.observation_space, f"observation outside {env.single_observation_space}"
        if task.binary_observation:  # the promise agents rely on to store observations in a byte
            assert np.isin(obs, (0, 1)).all()
        assert reward.shape == (16,) and reward.dtype == task.reward_dtype
        assert terminated.dtype == np.bool_ and truncated.dtype == np.bool_
        if "final_obs" in info:
            assert info["final_obs"][info["_final_obs"]] in env.single_observation_space or all(
                o in env.single_observation_space for o in info["final_obs"][info["_final_obs"]]
            )


def rollout(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    out = {"obs": [obs], "reward": [], "terminated": [], "truncated": [], "final_obs": [], "_final_obs": []}
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out["obs"].append(obs)
        out["reward"].append(reward)
        out["terminated"].append(terminated)
        out["truncated"].append(truncated)
        mask = info.get("_final_obs", np.zeros(len(a), bool))
        final = np.zeros_like(obs)  # rows outside the mask are unspecified: keep only the valid ones
        final[mask] = info["final_obs"][mask] if mask.any() else 0
        out["final_obs"].append(final)
        out["_final_obs"].append(mask)
    return {k: np.stack(v) for k, v in out.items()}


@pytest.mark.parametrize("gymnax_id", ALL_TASKS)
def test_same_step_and_next_step_autoreset_agree_on_the_first_episode(gymnax_id):
    n = 8
    same = make_vec(gymnax_id, n)
    nxt = make_vec(gymnax_id, n, autoreset_mode=AutoresetMode.NEXT_STEP)
    assert same.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert nxt.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    actions = random_actions(1, STEPS, n, same.unwrapped.task.num_actions)
    a, b = rollout(same, actions, 7), rollout(nxt, actions, 7)
    done_a = a["terminated"] | a["truncated"]
    np.testing.assert_array_equal(a["_final_obs"], done_a)
    for i in range(n):
        ends = np.flatnonzero(done_a[:, i])
        if len(ends) == 0:
            np.testing.assert_array_equal(a["obs"][:, i], b["obs"][:, i])
            continue
        t = ends[0]  # step t + 1 of the rollout (obs index t + 1) ended the first episode
        np.testing.assert_array_equal(a["obs"][: t + 1, i], b["obs"][: t + 1, i])
        np.testing.assert_array_equal(a["final_obs"][t, i], b["obs"][t + 1, i])
        np.testing.assert_array_equal(a["reward"][: t + 1, i], b["reward"][: t + 1, i])
        assert b["terminated"][t, i] == a["terminated"][t, i] and b["truncated"][t, i] == a["truncated"][t, i]
        # NEXT_STEP: the following step is the reset step: first obs, reward 0, no flags.
        if t + 1 < len(actions):
            np.testing.assert_array_equal(b["obs"][t + 2, i], a["obs"][t + 1, i])
            assert b["reward"][t + 1, i] == 0
            assert not b["terminated"][t + 1, i] and not b["truncated"][t + 1, i]
    # Every reset state starts its clock at zero.
    assert (np.asarray(same.unwrapped.state.time)[done_a[-1]] == 0).all()


@pytest.mark.parametrize("gymnax_id", ALL_TASKS)
def test_disabled_autoreset_needs_an_explicit_masked_reset(gymnax_id):
    env = make_vec(gymnax_id, 4, autoreset_mode=AutoresetMode.DISABLED)
    env.reset(seed=0)
    task = env.unwrapped.task
    rng = np.random.default_rng(0)
    for _ in range(task.max_steps_in_episode + 1):
        _, _, terminated, truncated, _ = env.step(rng.integers(0, task.num_actions, 4))
        done = terminated | truncated
        if done.any():
            break
    assert done.any(), "no episode ended within the step limit"
    with pytest.raises(ValueError, match="reset_mask"):
        env.step(np.zeros(4, np.int64))
    obs, _ = env.reset(options={"reset_mask": done})
    assert obs.shape[0] == 4
    env.step(np.zeros(4, np.int64))


@pytest.mark.parametrize("gymnax_id", ALL_TASKS)
def test_same_seed_same_trajectory_and_streams_independent_of_batch_size(gymnax_id):
    task = task_of(gymnax_id)
    actions = random_actions(2, STEPS, 16, task.num_actions)
    a = rollout(make_vec(gymnax_id, 16), actions, seed=11)
    b = rollout(make_vec(gymnax_id, 16), actions, seed=11)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    small = rollout(make_vec(gymnax_id, 4), actions[:, :4], seed=11)
    for key in ("obs", "reward", "terminated", "truncated"):
        np.testing.assert_array_equal(small[key], a[key][:, :4])
    other = rollout(make_vec(gymnax_id, 16), actions, seed=12)
    differs = any(not np.array_equal(a[k], other[k]) for k in ("obs", "reward"))
    assert differs != task.deterministic, (
        "different seeds gave the same trajectory" if not differs else "a deterministic task depends on the seed"
    )


@pytest.mark.parametrize("gymnax_id", ALL_TASKS)
def test_single_env_follows_env_zero_of_a_batch(gymnax_id):
    single = make(gymnax_id).unwrapped
    vec = make_vec(gymnax_id, 3)
    actions = random_actions(4, STEPS, 3, single.task.num_actions)
    obs, _ = single.reset(seed=5)
    vobs, _ = vec.reset(seed=5)
    np.testing.assert_array_equal(obs, vobs[0])
    for a in actions:
        obs, reward, terminated, truncated, _ = single.step(int(a[0]))
        vobs, vreward, vterm, vtrunc, info = vec.step(a)
        if terminated or truncated:
            np.testing.assert_array_equal(obs, info["final_obs"][0])
            break
        np.testing.assert_array_equal(obs, vobs[0])
        assert reward == vreward[0] and type(reward) is float


@pytest.mark.parametrize("gymnax_id", ALL_TASKS)
def test_bad_input_raises_value_errors_that_name_the_value(gymnax_id):
    env = make_vec(gymnax_id, 4)
    env.reset(seed=0)
    n = env.unwrapped.task.num_actions
    with pytest.raises(ValueError, match=f"action {n} .*0..{n - 1}"):
        env.step(np.array([0, n, 0, 0]))
    with pytest.raises(ValueError, match="action -1"):
        env.step(np.array([0, -1, 0, 0]))
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        env.step(np.zeros(3, np.int64))
    with pytest.raises(ValueError, match="integers"):
        env.step(np.zeros(4, np.float32))
    single = make(gymnax_id)
    single.reset(seed=0)
    with pytest.raises(ValueError, match=f"action {n}"):
        single.step(n)
    with pytest.raises(ValueError, match="no_such_parameter"):
        make(gymnax_id, no_such_parameter=1)
    with pytest.raises(ValueError, match="gymnax_compat"):
        make(gymnax_id, gymnax_compat="2.0")
    with pytest.raises(ValueError, match="num_envs"):
        make_vec(gymnax_id, 0)
    with pytest.raises(ValueError, match="max_steps_in_episode"):
        make(gymnax_id, max_steps_in_episode=0)


def test_every_registered_id_makes_both_faces():
    for gymnax_id in ALL_TASKS:
        assert isinstance(make(gymnax_id).unwrapped, gym.Env)
        assert isinstance(make_vec(gymnax_id, 2), gym.vector.VectorEnv)


def test_a_list_of_seeds_gives_each_env_the_stream_of_a_single_env_with_that_seed():
    vec = make_vec("CartPole-v1", 3)
    obs, _ = vec.reset(seed=[5, 9, 5])
    single = make("CartPole-v1")
    np.testing.assert_array_equal(obs[1], single.reset(seed=9)[0])
    np.testing.assert_array_equal(obs[0], obs[2])
    with pytest.raises(ValueError, match="3 envs"):
        vec.reset(seed=[1, 2])
