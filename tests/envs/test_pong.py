"""Pong-misc: whole Gymnax trajectories through the vector env, the paddle-bounce rule (the one
that changed between Gymnax 0.0.x and 1.0.1) on scripted states with outcomes worked out by hand
from Gymnax's source, and the edge rules random play never reaches.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from envs.core import TaskVectorEnv
from envs.misc.pong import Pong
from envs.random import BatchRandom
from tests.envs.conformance import FIXTURES, group, load, load_state


def pong_state(ball, velocity, paddles=(15, 15), last=None, time=0, terminal=False):
    """A batch of one: ``ball`` [row, col], ``velocity`` [row, col], ``paddles`` (agent, AI)."""
    ball = np.array([ball], np.float32)
    return Pong.State(
        paddle_centers=np.array([paddles], np.float32),
        ball_position=ball,
        last_ball_position=ball.copy() if last is None else np.array([last], np.float32),
        ball_velocity=np.array([velocity], np.int32),
        time=np.array([time], np.int32),
        terminal=np.array([terminal]),
    )


def step_one(task, state, action=0):
    next_state, reward, terminated = task.step(state, np.array([action]), None)
    return next_state, float(reward[0]), bool(terminated[0])


# ---- whole trajectories -----------------------------------------------------------------


@pytest.mark.parametrize("name", ["Pong-misc", "Pong-misc__gymnax0", "Pong-misc__odd_court__gymnax0"])
def test_vector_env_replays_gymnax_trajectories_with_autoreset(name):
    # Pong's reset is deterministic, so a vector env reset from any seed starts where Gymnax
    # started and, fed Gymnax's actions, must follow its episodes exactly, across resets.
    arrays = load(FIXTURES / f"{name}.npz")
    meta = arrays["meta"]
    n, steps = meta["num_envs"], meta["num_steps"]
    env = TaskVectorEnv(Pong, num_envs=n, **meta["port_kwargs"])
    env.reset(seed=123)
    states = {k: v.reshape(steps, n, *v.shape[1:]) for k, v in group(arrays, "state").items()}
    actions = arrays["action"].reshape(steps, n).astype(np.int64)
    next_obs = arrays["next_obs"].reshape(steps, n, *arrays["next_obs"].shape[1:])
    done = arrays["done"].reshape(steps, n)
    for t in range(steps):
        for field, value in states.items():
            np.testing.assert_array_equal(getattr(env.state, field), value[t], err_msg=f"{field} at step {t}")
        obs, reward, terminated, truncated, info = env.step(actions[t])
        np.testing.assert_array_equal(terminated | truncated, done[t])
        if done[t].any():
            np.testing.assert_array_equal(info["final_obs"][done[t]], next_obs[t][done[t]])
    assert done.sum() > 0


def test_the_0_0_x_fixtures_need_the_0_0_x_bounce_rule_and_only_it():
    # Replaying Gymnax 0.0.8's transitions under 1.0.1's rules must go wrong exactly where the
    # two rounding modes disagree: a paddle bounce with vy + distance / 2 = +-1.5.
    arrays = load(FIXTURES / "Pong-misc__gymnax0.npz")
    task = Pong()
    state = load_state(task, group(arrays, "state"))
    next_state, _, _ = task.step(state, arrays["action"].astype(np.int64), None)
    theirs = group(arrays, "next_state")
    for field in ("paddle_centers", "ball_position", "time", "terminal"):
        np.testing.assert_array_equal(getattr(next_state, field), theirs[field])
    wrong = (next_state.ball_velocity != theirs["ball_velocity"]).any(axis=1)
    assert wrong.sum() >= 5
    np.testing.assert_array_equal(next_state.ball_velocity[wrong, 1], theirs["ball_velocity"][wrong, 1])
    # 1.0.1 rounds 1.5 -> 2 and -1.5 -> -2 where 0.0.x truncated to 1 and -1.
    ours_vy, their_vy = next_state.ball_velocity[wrong, 0], theirs["ball_velocity"][wrong, 0]
    np.testing.assert_array_equal(np.abs(ours_vy), 2)
    np.testing.assert_array_equal(their_vy, ours_vy // 2)


# ---- reset and observation --------------------------------------------------------------


def test_reset_is_the_fixed_serve():
    state = Pong().reset(BatchRandom(0, 3))
    np.testing.assert_array_equal(state.paddle_centers, [[15, 15]] * 3)
    np.testing.assert_array_equal(state.ball_position, [[15, 20]] * 3)
    np.testing.assert_array_equal(state.last_ball_position, [[15, 20]] * 3)
    np.testing.assert_array_equal(state.ball_velocity, [[0, 1]] * 3)
    assert state.ball_velocity.dtype == np.int32 and state.paddle_centers.dtype == np.float32
    assert not state.terminal.any() and (state.time == 0).all()


def test_observation_channels_paddles_ball_and_last_ball():
    task = Pong()
    obs = task.observe(pong_state(ball=(7, 30), last=(6, 29), velocity=(1, 1), paddles=(2, 27)))[0]
    assert obs.shape == (30, 40, 3) and obs.dtype == np.float32
    paddles = np.zeros((30, 40))
    paddles[0:5, 0] = 1  # agent's paddle: rows 2 +- 2 in column 0
    paddles[25:30, 39] = 1  # AI paddle: rows 27 +- 2 in column 39
    np.testing.assert_array_equal(obs[..., 0], paddles)
    assert obs[..., 1].sum() == 1 and obs[7, 30, 1] == 1
    assert obs[..., 2].sum() == 1 and obs[6, 29, 2] == 1


def test_observation_clips_a_ball_off_the_court_to_the_edge():
    obs = Pong().observe(pong_state(ball=(-4, 41), last=(-1.5, -0.5), velocity=(-3, 1)))[0]
    assert obs[0, 39, 1] == 1 and obs[0, 0, 2] == 1
    assert obs[..., 1].sum() == 1 and obs[..., 2].sum() == 1


# ---- paddle bounces: outcomes worked out from Gymnax's source ---------------------------

# (incoming vy, distance row - paddle centre, vy after the bounce in 1.0.1, in 0.0.x):
# vy' = clip(vy + distance / 2, -3, 3), rounded half to even (1.0.1) or truncated (0.0.x).
BOUNCES = [
    (0, 0, 0, 0), (0, 1, 0, 0), (0, -1, 0, 0), (0, 2, 1, 1), (0, -2, -1, -1),
    (1, 1, 2, 1), (-1, -1, -2, -1), (1, -1, 0, 0), (2, -1, 2, 1), (-2, 1, -2, -1),
    (2, 1, 2, 2), (-2, -1, -2, -2), (2, 2, 3, 3), (3, 2, 3, 3), (-3, -2, -3, -3), (1, 2, 2, 2),
]


@pytest.mark.parametrize("compat", ["1.0.1", "0.0.x"])
@pytest.mark.parametrize("vy, distance, after_1, after_0", BOUNCES)
def test_left_paddle_bounce(compat, vy, distance, after_1, after_0):
    # The ball moves from column 2 to column 1 and reflects to 2 - 1 = 1.
    row = 15 + vy
    state = pong_state(ball=(15, 2), velocity=(vy, -1), paddles=(row - distance, 15))
    next_state, reward, terminated = step_one(Pong(gymnax_compat=compat), state)
    expected = after_1 if compat == "1.0.1" else after_0
    np.testing.assert_array_equal(next_state.ball_velocity, [[expected, 1]])
    np.testing.assert_array_equal(next_state.ball_position, [[row, 1]])
    assert reward == 1.0 and not terminated


@pytest.mark.parametrize("compat", ["1.0.1", "0.0.x"])
@pytest.mark.parametrize("vy, distance, after_1, after_0", BOUNCES)
def test_right_paddle_bounce(compat, vy, distance, after_1, after_0):
    # With the AI off, action 0 keeps both paddles still; the ball reaches column 39 and
    # reflects to 2 * 38 - 39 = 37.
    row = 15 + vy
    state = pong_state(ball=(15, 38), velocity=(vy, 1), paddles=(15, row - distance))
    task = Pong(gymnax_compat=compat, use_ai_policy=False)
    next_state, reward, terminated = step_one(task, state)
    expected = after_1 if compat == "1.0.1" else after_0
    np.testing.assert_array_equal(next_state.ball_velocity, [[expected, -1]])
    np.testing.assert_array_equal(next_state.ball_position, [[row, 37]])
    assert reward == 1.0 and not terminated


def test_paddle_reach_is_inclusive_on_the_left_and_exclusive_on_the_right():
    # Gymnax tests |distance| <= 2 on the left and |distance| < 3 on the right, which differ
    # for a ball between rows (distance 2.5).
    task = Pong(use_ai_policy=False)
    for row, paddle, hits in ((15, 13, True), (15.5, 13, False)):
        next_state, _, _ = step_one(task, pong_state(ball=(row, 2), velocity=(0, -1), paddles=(paddle, 15)))
        assert (next_state.ball_velocity[0, 1] == 1) == hits
    for row, paddle, hits in ((15.5, 13, True), (16, 13, False)):
        next_state, _, _ = step_one(task, pong_state(ball=(row, 38), velocity=(0, 1), paddles=(15, paddle)))
        assert (next_state.ball_velocity[0, 1] == -1) == hits
        assert next_state.ball_position[0, 1] == (37 if hits else 39)


def test_the_ball_ends_the_episode_through_either_side_with_reward_zero():
    task = Pong(use_ai_policy=False)
    for ball, velocity in (((15, 0), (0, -1)), ((15, 39), (0, 1))):
        next_state, reward, terminated = step_one(task, pong_state(ball, velocity, paddles=(3, 3)))
        assert terminated and reward == 0.0


def test_a_terminal_flag_in_the_state_ends_the_episode():
    _, reward, terminated = step_one(Pong(), pong_state((15, 20), (0, 1), terminal=True))
    assert terminated and reward == 0.0


# ---- borders, paddles, time limit -------------------------------------------------------


def test_bottom_edge_reflects_and_top_edge_lets_the_ball_out():
    task = Pong()
    bottom, _, _ = step_one(task, pong_state(ball=(28, 20), velocity=(3, 1)))
    np.testing.assert_array_equal(bottom.ball_position, [[2 * 29 - 31, 21]])
    np.testing.assert_array_equal(bottom.ball_velocity, [[-3, 1]])
    top, _, terminated = step_one(task, pong_state(ball=(1, 20), velocity=(-3, 1)))
    np.testing.assert_array_equal(top.ball_position, [[-2, 21]])
    np.testing.assert_array_equal(top.ball_velocity, [[-3, 1]])
    assert not terminated


def test_paddles_move_one_row_and_stay_on_the_court():
    task = Pong(use_ai_policy=False)
    for paddles, action, expected in (((15, 15), 1, 14), ((15, 15), 2, 16), ((15, 15), 0, 15),
                                      ((2, 2), 1, 2), ((27, 27), 2, 27)):
        next_state, _, _ = step_one(task, pong_state((15, 20), (0, 1), paddles=paddles), action)
        np.testing.assert_array_equal(next_state.paddle_centers, [[expected, expected]])


def test_ai_paddle_chases_the_ball_and_goes_down_on_a_tie():
    task = Pong()
    for ai, ball_row, expected in ((15, 10, 14), (15, 20, 16), (15, 15, 16), (27, 29, 27), (2, 0, 2)):
        next_state, _, _ = step_one(task, pong_state((ball_row, 20), (0, 1), paddles=(15, ai)), 1)
        np.testing.assert_array_equal(next_state.paddle_centers, [[14, expected]])


def test_odd_height_centres_are_cast_to_integers_only_in_1_0_1():
    # height 15: the serve puts the paddles at row 7.5. 1.0.1 casts to int32 before moving.
    for compat, expected in (("1.0.1", 7.0), ("0.0.x", 7.5)):
        task = Pong(gymnax_compat=compat, height=15, use_ai_policy=False)
        state = task.reset(BatchRandom(0, 1))
        np.testing.assert_array_equal(state.paddle_centers, [[7.5, 7.5]])
        next_state, _, _ = step_one(task, state)
        np.testing.assert_array_equal(next_state.paddle_centers, [[expected, expected]])


@pytest.mark.parametrize("compat, reward", [("1.0.1", 1.0), ("0.0.x", 0.0)])
def test_time_limit_step_pays_one_in_1_0_1_and_zero_in_0_0_x(compat, reward):
    # 0.0.x's reward is 1 - done, and its done includes the time limit.
    task = Pong(gymnax_compat=compat, max_steps_in_episode=10)
    state = dataclasses.replace(task.reset(BatchRandom(0, 1)), time=np.array([9], np.int32))
    next_state, got, terminated = step_one(task, state)
    assert got == reward and not terminated and task.truncated(next_state).all()
    _, early, _ = step_one(task, dataclasses.replace(state, time=np.array([5], np.int32)))
    assert early == 1.0


@pytest.mark.parametrize("bad", [
    {"width": 2}, {"height": 4}, {"paddle_half_height": 0}, {"ball_x_speed": 0},
    {"paddle_y_speed": -1}, {"ball_max_y_speed": 1.5}, {"use_ai_policy": 1},
])
def test_rejects_bad_parameters_naming_them(bad):
    name = next(iter(bad))
    with pytest.raises(ValueError, match=name):
        Pong(**bad)
