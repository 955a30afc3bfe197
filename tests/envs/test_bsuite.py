"""The bsuite tasks: Catch, DeepSea, UmbrellaChain, DiscountingChain.

Whole trajectories are held against Gymnax's own ``env.step`` (with its autoreset and, for
DeepSea, its metric carry-over) recorded in ``tests/fixtures/bsuite/``; the random parts are
held against the distributions Gymnax draws from (read from its source); rules that random
rollouts rarely reach are checked on scripted states.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from scipy import stats

from envs.bsuite.catch import Catch
from envs.bsuite.deep_sea import (
    ACTION_MAPPING_SIZE_8,
    DeepSea,
    gymnax_action_mapping,
    threefry_action_mapping,
)
from envs.bsuite.discounting_chain import DiscountingChain
from envs.bsuite.umbrella_chain import DistractorState, UmbrellaChain
from envs.core import TaskEnv, TaskVectorEnv
from envs.random import BatchRandom

ORACLE = Path(__file__).resolve().parent.parent / "fixtures" / "bsuite"
P_MIN = 1e-4  # statistical tests fail below this p-value


def load(name: str) -> dict[str, np.ndarray]:
    with np.load(ORACLE / f"{name}.npz") as data:
        return {key: data[key] for key in data.files}


def rollout_states(env: TaskVectorEnv, actions: np.ndarray):
    """Observations, rewards, flags, final observations and kernel states of a vector rollout."""
    obs, _ = env.reset(seed=0)
    out = {"obs": [obs], "state": [env.state], "reward": [], "terminated": [], "truncated": [], "info": []}
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        for key, value in (("obs", obs), ("state", env.state), ("reward", reward),
                           ("terminated", terminated), ("truncated", truncated), ("info", info)):
            out[key].append(value)
    return out


def assert_replays_gymnax_episodes(task, oracle: dict[str, np.ndarray], obs_atol: float = 0.0) -> None:
    """Feed Gymnax's actions to a SAME_STEP vector env and compare every output and state.

    ``obs_atol``: one float32 ulp where Gymnax's vmapped program multiplies by a reciprocal
    that the port divides by (see ``tools/gymnax_recipes/bsuite.py``)."""
    actions = oracle["action"].astype(np.int64)
    env = TaskVectorEnv(task, num_envs=actions.shape[1])
    out = rollout_states(env, actions)
    old = "done" in oracle
    np.testing.assert_allclose(np.stack(out["obs"]), oracle["obs"], rtol=0, atol=obs_atol)
    np.testing.assert_array_equal(np.stack(out["reward"]), oracle["reward"])
    assert np.stack(out["reward"]).dtype == oracle["reward"].dtype
    if old:  # 0.0.x reports done as terminated
        np.testing.assert_array_equal(np.stack(out["terminated"]), oracle["done"])
        assert not np.stack(out["truncated"]).any()
    else:
        np.testing.assert_array_equal(np.stack(out["terminated"]), oracle["terminated"])
        np.testing.assert_array_equal(np.stack(out["truncated"]), oracle["truncated"])
        for t, info in enumerate(out["info"]):
            done = oracle["terminated"][t] | oracle["truncated"][t]
            if done.any():
                np.testing.assert_allclose(info["final_obs"][done], oracle["final_obs"][t][done], rtol=0, atol=obs_atol)
    for f in dataclasses.fields(out["state"][0]):
        ours = np.stack([getattr(s, f.name) for s in out["state"]])
        np.testing.assert_array_equal(ours, oracle[f"state.{f.name}"], err_msg=f"state.{f.name}")


# ======================================================================================
# DeepSea


def test_threefry_reproduces_gymnax_fixed_maps_for_every_recorded_size():
    maps = load("deep_sea_action_maps")
    assert bool(maps["meta.jax_threefry_partitionable"])
    sizes = sorted(int(k.removeprefix("size")) for k in maps if k.startswith("size"))
    assert 8 in sizes and 15 in sizes and len(sizes) > 40
    for size in sizes:
        np.testing.assert_array_equal(threefry_action_mapping(size), maps[f"size{size}"], err_msg=f"size {size}")
        np.testing.assert_array_equal(gymnax_action_mapping(size), maps[f"size{size}"])
    # The spec's hard-coded matrix is the same Threefry output.
    np.testing.assert_array_equal(threefry_action_mapping(8), ACTION_MAPPING_SIZE_8)


@pytest.mark.parametrize("size", [8, 15, 23])
def test_reset_map_is_the_fixed_1_0_1_map_and_all_ones_under_0_0_x(size):
    maps = load("deep_sea_action_maps")
    rng = BatchRandom(0, 4)
    new = DeepSea(size=size).reset(rng)
    np.testing.assert_array_equal(new.action_mapping, np.broadcast_to(maps[f"size{size}"], (4, size, size)))
    assert new.action_mapping.dtype == np.int32
    for task in (DeepSea(size=size, gymnax_compat="0.0.x"), DeepSea(size=size, randomize_actions=False),
                 DeepSea(size=size, gymnax_compat="0.0.x", deterministic=False)):
        assert (task.reset(rng).action_mapping == 1).all()


def test_default_params_follow_the_gymnax_version():
    new, old = DeepSea(), DeepSea(gymnax_compat="0.0.x")
    assert new.params.max_steps_in_episode == 8 and new.params.randomize_actions is True
    assert old.params.max_steps_in_episode == 2000 and old.params.randomize_actions is False
    assert DeepSea(size=15).params.max_steps_in_episode == 15
    assert DeepSea(size=15).observation_shape == (15, 15)
    assert DeepSea(size=15, max_steps_in_episode=4).params.max_steps_in_episode == 4


@pytest.mark.parametrize("stem", ["deep_sea_episodes", "deep_sea_size15_episodes",
                                  "deep_sea_episodes__gymnax0", "deep_sea_size15_episodes__gymnax0"])
def test_deep_sea_replays_gymnax_env_step_including_metric_carry(stem):
    oracle = load(stem)
    size = oracle["obs"].shape[-1]
    compat = "0.0.x" if stem.endswith("gymnax0") else "1.0.1"
    assert_replays_gymnax_episodes(DeepSea(size=size, gymnax_compat=compat), oracle)
    # The oracle really exercises what it is meant to: metrics that run across episodes (1.0.1).
    total = oracle["state.total_bad_episodes"]
    assert (total.max() > 1) == (compat == "1.0.1")
    assert (oracle["reward"] > 0.5).any()


def run_episode(env: TaskVectorEnv, policy) -> dict:
    """One DeepSea episode of a vector env; policy(state) -> actions."""
    rewards, flags = [], []
    for _ in range(env.task.params.size):
        state = env.state
        obs, reward, terminated, truncated, info = env.step(policy(state))
        rewards.append(reward)
        flags.append((terminated, truncated))
    return {"rewards": np.stack(rewards), "flags": flags, "info": info}


def right_actions(state):
    n = len(state.row)
    return state.action_mapping[np.arange(n), state.row, state.column].astype(np.int64)


@pytest.mark.parametrize("size", [8, 15])
def test_always_right_is_optimal_and_both_flags_end_every_episode(size):
    env = TaskVectorEnv(DeepSea, num_envs=3, size=size)
    env.reset(seed=0)
    out = run_episode(env, right_actions)
    cost = np.float32(np.float32(0.01) / np.float32(size))
    assert out["rewards"].dtype == np.float32
    np.testing.assert_array_equal(out["rewards"][:-1], np.full((size - 1, 3), -cost, np.float32))
    np.testing.assert_array_equal(out["rewards"][-1], np.full(3, np.float32(1) - cost))
    for terminated, truncated in out["flags"][:-1]:
        assert not terminated.any() and not truncated.any()
    assert out["flags"][-1][0].all() and out["flags"][-1][1].all()
    assert (out["info"]["final_obs"] == 0).all()  # row == size observes as all zeros
    # The optimal return is what bsuite records for the deterministic task.
    assert out["rewards"].sum(0)[0] == pytest.approx(float(env.state.optimal_return[0]), abs=1e-6)

    old = TaskVectorEnv(DeepSea, num_envs=3, size=size, gymnax_compat="0.0.x")
    old.reset(seed=0)
    out = run_episode(old, lambda s: np.ones(3, np.int64))  # 0.0.x: action 1 is always right
    assert (out["rewards"][-1] == np.float32(1) - cost).all()
    assert out["flags"][-1][0].all() and not out["flags"][-1][1].any()


def scripted(task: DeepSea, n: int, **fields) -> object:
    state = task.reset(BatchRandom(0, n))
    return dataclasses.replace(state, **{k: np.asarray(v, getattr(state, k).dtype) for k, v in fields.items()})


def test_left_moves_clip_and_leaving_the_diagonal_spoils_the_episode():
    task = DeepSea(gymnax_compat="0.0.x")  # all-ones map: action 0 is left
    state = scripted(task, 4, row=[0, 3, 3, 2], column=[0, 3, 1, 2], bad_episode=[False, False, False, True])
    nxt, reward, terminated = task.step(state, np.array([0, 0, 0, 1]), None)
    np.testing.assert_array_equal(nxt.column, [0, 2, 0, 3])
    np.testing.assert_array_equal(nxt.row, [1, 4, 4, 3])
    np.testing.assert_array_equal(nxt.bad_episode, [True, True, False, True])
    np.testing.assert_array_equal(reward, np.float32([0, 0, 0, -0.00125]))
    assert not terminated.any()


def test_stochastic_right_fails_with_probability_one_over_size_and_costs_by_version():
    size, n = 10, 40000
    for compat in ("1.0.1", "0.0.x"):
        task = DeepSea(size=size, deterministic=False, gymnax_compat=compat, randomize_actions=False)
        state = scripted(task, n, row=np.full(n, 2), column=np.full(n, 4))
        noise = task.sample_noise(BatchRandom(1, n))
        nxt, reward, _ = task.step(state, np.ones(n, np.int64), noise)  # all-ones map: "right"
        failed = nxt.column == 4
        assert set(np.unique(nxt.column)) == {4, 5}
        assert stats.binomtest(int(failed.sum()), n, 1 / size).pvalue > P_MIN
        np.testing.assert_array_equal(failed, noise.rand_trans <= np.float32(1 / size))
        cost = np.float32(np.float32(0.01) / np.float32(size))
        # 1.0.1 charges every "right" action; 0.0.x only the moves that succeed.
        expected = np.where(failed & (compat == "0.0.x"), np.float32(0), -cost)
        np.testing.assert_array_equal(reward, expected)


def test_stochastic_reward_noise_is_standard_normal_at_the_chain_ends_only_in_1_0_1():
    size, n = 8, 30000
    # Chain ends: last row at column 0 or size - 1; a middle cell gets no noise.
    rows, cols = np.full(n, size - 1), np.tile([0, size - 1, 3], n // 3 + 1)[:n]
    for compat in ("1.0.1", "0.0.x"):
        task = DeepSea(size=size, deterministic=False, gymnax_compat=compat, randomize_actions=False)
        state = scripted(task, n, row=rows, column=cols)
        noise = task.sample_noise(BatchRandom(2, n))
        _, reward, terminated = task.step(state, np.zeros(n, np.int64), noise)  # action 0: left
        assert terminated.all()
        end = cols != 3
        if compat == "0.0.x":  # masked twice by `deterministic` in 0.0.x: never applies
            assert (reward == 0).all()
            continue
        assert (reward[~end] == 0).all()
        np.testing.assert_allclose(reward[end], noise.rand_reward[end], rtol=0, atol=0)
        assert stats.kstest(reward[end], "norm").pvalue > P_MIN
    # The noise draws themselves: N(0, 1) and U[0, 1), float32 as Gymnax's.
    noise = DeepSea(deterministic=False).sample_noise(BatchRandom(3, n))
    assert noise.rand_reward.dtype == np.float32 and noise.rand_trans.dtype == np.float32
    assert stats.kstest(noise.rand_reward, "norm").pvalue > P_MIN
    assert stats.kstest(noise.rand_trans, "uniform").pvalue > P_MIN
    assert DeepSea().sample_noise(BatchRandom(3, 4)) is None  # deterministic: nothing to draw


def test_sampled_maps_are_fair_coins_drawn_afresh_per_reset():
    size, n = 6, 4000
    task = DeepSea(size=size, sample_action_map=True)
    assert not task.deterministic
    rng = BatchRandom(4, n)
    a, b = task.reset(rng).action_mapping, task.reset(rng).action_mapping
    assert a.dtype == np.int32 and set(np.unique(a)) == {0, 1}
    assert stats.binomtest(int(a.sum()), a.size, 0.5).pvalue > P_MIN
    # Independent across resets and cells: the two draws agree half the time.
    assert stats.binomtest(int((a == b).sum()), a.size, 0.5).pvalue > P_MIN
    assert stats.binomtest(int((a[:, 0, 0] == a[:, 1, 1]).sum()), n, 0.5).pvalue > P_MIN
    # 0.0.x samples a map only when the task is stochastic.
    assert (DeepSea(sample_action_map=True, gymnax_compat="0.0.x").reset(rng).action_mapping == 1).all()
    old = DeepSea(sample_action_map=True, deterministic=False, gymnax_compat="0.0.x").reset(rng).action_mapping
    assert stats.binomtest(int(old.sum()), old.size, 0.5).pvalue > P_MIN


def test_stochastic_optimal_return_matches_gymnax_reset():
    from tests.envs.conformance import FIXTURES
    from tests.envs.conformance import load as load_fixture

    for stem in ("DeepSea-bsuite__stochastic", "DeepSea-bsuite__stochastic_sampled_map"):
        fixture = load_fixture(FIXTURES / f"{stem}.npz")
        task = DeepSea(**fixture["meta"]["port_kwargs"])
        ours = task.reset(BatchRandom(0, 1)).optimal_return[0]
        np.testing.assert_array_equal(np.unique(fixture["state.optimal_return"]), [ours])
    assert DeepSea().reset(BatchRandom(0, 1)).optimal_return[0] == np.float32(1) - np.float32(0.01)


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP])
def test_metrics_run_across_episodes_in_1_0_1_and_restart_in_0_0_x(mode):
    for compat, carried in (("1.0.1", True), ("0.0.x", False)):
        env = TaskVectorEnv(DeepSea, num_envs=2, autoreset_mode=mode, gymnax_compat=compat)
        env.reset(seed=0)
        # Env 0 goes left at once (a bad episode); env 1 follows the optimal path (+1).
        for episode in range(2):
            for _ in range(8):
                state = env.state
                actions = right_actions(state)
                actions[0] = 1 - actions[0]
                env.step(actions)
            if mode == AutoresetMode.NEXT_STEP:
                env.step(np.zeros(2, np.int64))  # the reset step
            state = env.state
            assert (state.row == 0).all() and (state.time == 0).all() and not state.bad_episode.any()
            expected = episode + 1 if carried else 0
            np.testing.assert_array_equal(state.total_bad_episodes, [expected, 0])
            np.testing.assert_array_equal(state.denoised_return, [0, expected])


def test_deep_sea_bad_params_raise_value_errors_naming_them():
    for size in (0, -3, 1.5, True, 300):
        with pytest.raises(ValueError, match=f"size must be an integer in 1..256, got {size!r}"):
            DeepSea(size=size)
    with pytest.raises(ValueError, match="randomize_actions=True has no effect under gymnax_compat='0.0.x'"):
        DeepSea(gymnax_compat="0.0.x", randomize_actions=True)
    with pytest.raises(ValueError, match="deterministic must be True or False, got 1"):
        DeepSea(deterministic=1)
    with pytest.raises(ValueError, match="unscaled_move_cost must be a number >= 0, got -0.1"):
        DeepSea(unscaled_move_cost=-0.1)
    with pytest.raises(ValueError, match="max_steps_in_episode"):
        DeepSea(max_steps_in_episode=0)


def test_gymnasium_make_passes_size_through():
    env = gym.make("ebo_bench/DeepSea-bsuite", size=15)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (15, 15) and obs.dtype == np.float32 and obs[0, 0] == 1 and obs.sum() == 1
    assert env.observation_space.shape == (15, 15)


# ======================================================================================
# Catch


def test_catch_reset_ball_column_is_uniform_and_the_rest_fixed():
    n = 20000
    state = Catch().reset(BatchRandom(5, n))
    counts = np.bincount(state.ball_x, minlength=5)
    assert len(counts) == 5 and stats.chisquare(counts).pvalue > P_MIN
    assert (state.ball_y == 0).all() and (state.paddle_x == 2).all() and (state.paddle_y == 9).all()
    assert not state.prev_done.any() and (state.time == 0).all()
    assert all(getattr(state, f.name).dtype == (bool if f.name == "prev_done" else np.int32)
               for f in dataclasses.fields(state))
    noise = Catch(columns=7).sample_noise(BatchRandom(6, n))
    counts = np.bincount(noise.ball_x, minlength=7)
    assert len(counts) == 7 and stats.chisquare(counts).pvalue > P_MIN


def test_catch_episodes_last_nine_steps_and_pay_plus_or_minus_one_at_the_end():
    n, steps = 64, 60
    env = TaskVectorEnv(Catch, num_envs=n)
    env.reset(seed=1)
    actions = np.random.default_rng(0).integers(0, 3, (steps, n))
    out = rollout_states(env, actions)
    rewards, terminated = np.stack(out["reward"]), np.stack(out["terminated"])
    assert (terminated[8::9]).all() and terminated.sum() == n * (steps // 9)
    assert (rewards[~terminated] == 0).all() and set(np.unique(rewards[terminated])) == {-1.0, 1.0}
    # The reward says whether the paddle was under the ball in the final observation.
    for t in range(8, steps, 9):
        final = out["info"][t]["final_obs"]
        caught = final[:, 9].sum(axis=1) == 1  # one lit cell on the bottom row
        np.testing.assert_array_equal(rewards[t], np.where(caught, 1.0, -1.0))


def test_catch_paddle_moves_and_clips_at_the_walls():
    task = Catch()
    state = dataclasses.replace(task.reset(BatchRandom(0, 4)), paddle_x=np.int32([0, 4, 2, 2]))
    nxt, _, _ = task.step(state, np.array([0, 2, 0, 2]), task.sample_noise(BatchRandom(0, 4)))
    np.testing.assert_array_equal(nxt.paddle_x, [0, 4, 1, 3])
    obs = task.observe(nxt)
    assert obs.shape == (4, 10, 5) and obs.dtype == np.float32
    np.testing.assert_array_equal(obs.sum(axis=(1, 2)), [2, 2, 2, 2])
    np.testing.assert_array_equal(obs[np.arange(4), 9, nxt.paddle_x], [1, 1, 1, 1])


def test_catch_after_prev_done_the_step_is_replaced_by_the_sampled_initial_state():
    task = Catch()
    state = dataclasses.replace(
        task.reset(BatchRandom(0, 3)), ball_x=np.int32([1, 4, 0]), ball_y=np.int32([9, 9, 3]),
        paddle_x=np.int32([1, 0, 4]), prev_done=np.array([True, True, False]), time=np.int32([9, 9, 3]),
    )
    noise = task.Noise(ball_x=np.int32([3, 0, 2]))
    nxt, reward, terminated = task.step(state, np.array([2, 0, 0]), noise)
    np.testing.assert_array_equal(nxt.ball_x, [3, 0, 0])
    np.testing.assert_array_equal(nxt.ball_y, [0, 0, 4])
    np.testing.assert_array_equal(nxt.paddle_x, [2, 2, 3])  # restarted paddles ignore the action
    np.testing.assert_array_equal(nxt.time, [10, 10, 4])
    assert not nxt.prev_done.any() and not terminated.any() and (reward == 0).all()


def test_catch_sizes_and_bad_params():
    task = Catch(rows=6, columns=7)
    assert task.observation_shape == (6, 7) and task.observation_space().shape == (6, 7)
    with pytest.raises(ValueError, match="rows must be an integer >= 2, got 1"):
        Catch(rows=1)
    with pytest.raises(ValueError, match="columns must be an integer >= 1, got 0"):
        Catch(columns=0)


# ======================================================================================
# UmbrellaChain


def test_umbrella_reset_need_and_has_are_independent_fair_coins():
    n = 20000
    state = UmbrellaChain().reset(BatchRandom(7, n))
    counts = np.bincount(2 * state.need_umbrella + state.has_umbrella, minlength=4)
    assert len(counts) == 4 and stats.chisquare(counts).pvalue > P_MIN
    assert state.need_umbrella.dtype == np.int32 and (state.total_regret == 0).all()


def test_umbrella_chain_pays_coins_then_the_umbrella_verdict():
    n, length = 4000, 10
    env = TaskVectorEnv(UmbrellaChain, num_envs=n)
    actions = np.random.default_rng(1).integers(0, 2, (length, n))
    out = rollout_states(env, actions)
    start = out["state"][0]
    rewards, terminated = np.stack(out["reward"]), np.stack(out["terminated"])
    assert rewards.dtype == np.int32
    assert terminated[-1].all() and not terminated[:-1].any()
    # The first action decides the umbrella; the last step pays +1 iff it matches the need.
    verdict = np.where(actions[0] == start.need_umbrella, 1, -1)
    np.testing.assert_array_equal(rewards[-1], verdict)
    final = out["info"][-1]["final_obs"]
    np.testing.assert_array_equal(final[:, 1], actions[0])
    np.testing.assert_array_equal(final[:, 2], 0)
    # Steps 1..9: fair +-1 coins, independent of the actions.
    coins = rewards[:-1]
    assert set(np.unique(coins)) == {-1, 1}
    assert stats.binomtest(int((coins == 1).sum()), coins.size, 0.5).pvalue > P_MIN
    table = [[((coins == 1) & (actions[1:] == a)).sum(), ((coins == -1) & (actions[1:] == a)).sum()] for a in (0, 1)]
    assert stats.chi2_contingency(table).pvalue > P_MIN
    # Observation before the end: 1 - t / 10, correctly rounded.
    for t in range(length - 1):
        expected = np.float32(1) - np.float32(t + 1) / np.float32(length)
        assert (out["obs"][t + 1][:, 2] == expected).all()


def test_umbrella_total_regret_counts_two_per_wrong_verdict():
    task = UmbrellaChain()
    state = dataclasses.replace(
        task.reset(BatchRandom(0, 3)), need_umbrella=np.int32([1, 0, 1]), has_umbrella=np.int32([1, 1, 0]),
        total_regret=np.int32([4, 4, 4]), time=np.int32([9, 9, 5]),
    )
    noise = task.Noise(random_rew=np.int32([1, 1, -1]), distractor=np.zeros((3, 0), bool))
    nxt, reward, terminated = task.step(state, np.array([0, 0, 1]), noise)
    np.testing.assert_array_equal(reward, [1, -1, -1])
    np.testing.assert_array_equal(nxt.total_regret, [4, 6, 4])
    np.testing.assert_array_equal(terminated, [True, True, False])
    np.testing.assert_array_equal(nxt.has_umbrella, [1, 1, 0])  # only the first action sets it


def test_umbrella_distractors_are_fresh_fair_coins_in_every_observation():
    n, k = 2000, 3
    env = TaskVectorEnv(UmbrellaChain, num_envs=n, n_distractor=k)
    obs, _ = env.reset(seed=9)
    assert obs.shape == (n, 3 + k) and isinstance(env.state, DistractorState)
    seen = [obs[:, 3:]]
    for _ in range(12):  # across an autoreset
        obs, *_ = env.step(np.zeros(n, np.int64))
        seen.append(obs[:, 3:])
    seen = np.stack(seen)
    assert set(np.unique(seen)) == {0.0, 1.0}
    assert stats.binomtest(int(seen.sum()), seen.size, 0.5).pvalue > P_MIN
    changed = seen[1:] != seen[:-1]
    assert stats.binomtest(int(changed.sum()), changed.size, 0.5).pvalue > P_MIN
    single = TaskEnv(UmbrellaChain, n_distractor=k)
    from gymnasium.utils.env_checker import check_env

    check_env(single, skip_render_check=True)


def test_umbrella_bad_params():
    with pytest.raises(ValueError, match="chain_length must be an integer >= 1, got 0"):
        UmbrellaChain(chain_length=0)
    with pytest.raises(ValueError, match="n_distractor must be an integer >= 0, got -1"):
        UmbrellaChain(n_distractor=-1)


# ======================================================================================
# DiscountingChain


@pytest.mark.parametrize("stem", ["discounting_chain_episodes", "discounting_chain_episodes__gymnax0"])
def test_discounting_chain_replays_gymnax_env_step(stem):
    oracle = load(stem)
    compat = "0.0.x" if stem.endswith("gymnax0") else "1.0.1"
    assert_replays_gymnax_episodes(DiscountingChain(gymnax_compat=compat), oracle, obs_atol=1e-7)
    # The port's time feature is the correctly rounded quotient.
    obs = TaskVectorEnv(DiscountingChain, num_envs=1)
    obs.reset(seed=0)
    times = [obs.step(np.zeros(1, np.int64))[0][0, 1] for _ in range(99)]
    np.testing.assert_array_equal(times, np.arange(1, 100, dtype=np.float32) / np.float32(100))


@pytest.mark.parametrize("mapping_seed", [0, 3])
def test_each_chain_pays_once_at_its_timestep(mapping_seed):
    env = TaskVectorEnv(DiscountingChain, num_envs=5, mapping_seed=mapping_seed)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, np.tile(np.float32([-1, 0]), (5, 1)))
    actions = np.tile(np.arange(5), (100, 1))
    actions[1:] = np.random.default_rng(0).integers(0, 5, (99, 5))  # later actions do not matter
    out = rollout_states(env, actions)
    rewards = np.stack(out["reward"])
    assert rewards.dtype == np.float32
    for chain, when in enumerate((1, 3, 10, 30, 100)):
        paid = np.flatnonzero(rewards[:, chain])
        np.testing.assert_array_equal(paid, [when - 1])
        assert rewards[when - 1, chain] == np.float32(1.1 if chain == mapping_seed else 1.0)
        assert (np.stack(out["obs"])[1:-1, chain, 0] == chain).all()
    assert np.stack(out["truncated"])[-1].all() and not np.stack(out["terminated"]).any()
    np.testing.assert_array_equal(out["obs"][-1][:, 0], -1)  # the next episode's first observation


def test_discounting_chain_n_actions_and_bad_params():
    task = DiscountingChain(n_actions=3)
    assert task.num_actions == 3 and task.action_space().n == 3
    np.testing.assert_array_equal(task.observation_space().high, [2, 1])
    with pytest.raises(ValueError, match="mapping_seed must be an integer in 0..4, got 5"):
        DiscountingChain(mapping_seed=5)
    with pytest.raises(ValueError, match="reward_timestep must be a sequence of at least n_actions=6"):
        DiscountingChain(n_actions=6)
    with pytest.raises(ValueError, match="n_actions must be an integer >= 1, got 0"):
        DiscountingChain(n_actions=0)
