"""Acrobot-v1 and MountainCar-v0: the random parts against the distributions Gymnax draws from
(read from its source), the dynamics against Gymnasium's float64 implementations (a second,
independent oracle: same equations and constants, per Gymnax's docstrings and the catalogue),
and the rules random rollouts rarely reach on scripted states. Transitions recorded from Gymnax
itself are replayed in ``test_conformance.py``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from gymnasium.envs.classic_control.acrobot import AcrobotEnv
from gymnasium.envs.classic_control.mountain_car import MountainCarEnv
from scipy import stats

from envs.classic.acrobot import Acrobot, wrap
from envs.classic.mountain_car import MountainCar
from envs.core import TaskVectorEnv
from envs.random import BatchRandom

P_MIN = 1e-4  # statistical tests fail below this p-value


def acrobot_state(theta1, theta2, dtheta1, dtheta2, time=0):
    n = len(np.atleast_1d(theta1))
    f = lambda v: np.broadcast_to(np.asarray(v, np.float32), (n,)).copy()  # noqa: E731
    return Acrobot.State(f(theta1), f(theta2), f(dtheta1), f(dtheta2), np.full(n, time, np.int32))


def zero_noise(n):
    return Acrobot.Noise(np.zeros(n, np.float32))


# ---- Acrobot: randomness ----------------------------------------------------------------


def test_acrobot_reset_is_uniform_on_plus_minus_0_1_in_each_coordinate():
    state = Acrobot().reset(BatchRandom(0, 4000))
    columns = [state.joint_angle1, state.joint_angle2, state.velocity_1, state.velocity_2]
    for column in columns:
        assert column.dtype == np.float32
        assert stats.kstest(column, stats.uniform(-0.1, 0.2).cdf).pvalue > P_MIN
    # Gymnax draws the four as one uniform vector: independent coordinates.
    correlation = np.corrcoef(np.stack(columns))
    assert np.abs(correlation[np.triu_indices(4, 1)]).max() < 5 / np.sqrt(4000)
    assert (state.time == 0).all() and state.time.dtype == np.int32


def test_acrobot_default_torque_noise_is_exactly_zero():
    # Gymnax adds uniform(-torque_noise_max, +torque_noise_max) with torque_noise_max = 0.
    noise = Acrobot().sample_noise(BatchRandom(0, 64))
    assert noise.torque_noise.dtype == np.float32 and not noise.torque_noise.any()


def test_acrobot_torque_noise_is_uniform_on_plus_minus_its_bound_and_fresh_each_step():
    task, rng = Acrobot(torque_noise_max=0.3), BatchRandom(1, 2000)
    first, second = task.sample_noise(rng).torque_noise, task.sample_noise(rng).torque_noise
    for draws in (first, second):
        assert draws.dtype == np.float32
        assert stats.kstest(draws, stats.uniform(-0.3, 0.6).cdf).pvalue > P_MIN
    assert abs(np.corrcoef(first, second)[0, 1]) < 5 / np.sqrt(2000)


def test_acrobot_torque_noise_is_added_to_the_chosen_torque():
    n = 6
    state = acrobot_state(np.linspace(-2, 2, n), np.linspace(1, -1, n), 0.5, -1.0)
    action = np.array([0, 1, 2, 0, 1, 2])
    noise = Acrobot.Noise(np.full(n, 0.25, np.float32))
    noisy, _, _ = Acrobot(torque_noise_max=0.25).step(state, action, noise)
    shifted, _, _ = Acrobot(available_torque=(-0.75, 0.25, 1.25)).step(state, action, zero_noise(n))
    for field in dataclasses.fields(noisy):
        np.testing.assert_allclose(getattr(noisy, field.name), getattr(shifted, field.name), atol=1e-6)


# ---- Acrobot: dynamics ------------------------------------------------------------------


def gymnasium_acrobot_step(state: np.ndarray, action: int) -> tuple[np.ndarray, float, bool]:
    env = AcrobotEnv()
    env.reset(seed=0)
    env.state = np.asarray(state, np.float64)
    _, reward, terminated, _, _ = env.step(action)
    return env.state, reward, terminated


def test_acrobot_matches_gymnasiums_float64_dynamics_from_random_states():
    rng = np.random.default_rng(0)
    n = 300
    raw = np.stack([
        rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi, np.pi, n),
        rng.uniform(-4 * np.pi, 4 * np.pi, n), rng.uniform(-9 * np.pi, 9 * np.pi, n),
    ]).astype(np.float32)
    action = rng.integers(0, 3, n)
    ours, reward, terminated = Acrobot().step(acrobot_state(*raw), action, zero_noise(n))
    ours_array = np.stack([ours.joint_angle1, ours.joint_angle2, ours.velocity_1, ours.velocity_2], axis=1)
    checked = 0
    for i in range(n):
        theirs, their_reward, their_terminated = gymnasium_acrobot_step(raw[:, i], int(action[i]))
        # float32 vs float64 over one RK4 step; angles compared on the circle.
        delta = ours_array[i] - theirs
        delta[:2] = (delta[:2] + np.pi) % (2 * np.pi) - np.pi
        np.testing.assert_allclose(delta, 0, atol=2e-4 * (1 + np.abs(theirs)).max())
        if abs(-np.cos(theirs[0]) - np.cos(theirs[0] + theirs[1]) - 1) > 1e-3:  # not on the edge
            assert terminated[i] == their_terminated and reward[i] == their_reward
            checked += 1
    assert checked > 0.9 * n


def test_wrap_maps_into_the_half_open_interval_minus_pi_to_pi():
    pi = np.float32(np.pi)
    x = np.array([0.0, 1.0, pi, -pi, 3.5, -3.5, 7.0, -10.0, 20.0], np.float32)
    wrapped = wrap(x, -np.pi, np.pi)
    assert wrapped.dtype == np.float32
    assert ((wrapped >= -pi) & (wrapped < pi)).all()
    inner = np.abs(np.abs(x) - pi) > 1e-3  # away from the float32 bounds +-pi
    expected = (x.astype(np.float64) + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(wrapped[inner], expected[inner], atol=1e-5)
    assert wrapped[2] == -pi  # the right bound belongs to the left end (Gymnax's x >= M)
    assert wrapped[3] == -pi and wrapped[0] == 0 and wrapped[1] == 1


def test_acrobot_velocities_are_clipped_to_4pi_and_9pi():
    state = acrobot_state([0.0, 0.0], [0.0, 0.0], [100.0, -100.0], [-200.0, 200.0])
    next_state, _, _ = Acrobot().step(state, np.array([1, 1]), zero_noise(2))
    np.testing.assert_array_equal(next_state.velocity_1, np.float32([4 * np.pi, -4 * np.pi]))
    np.testing.assert_array_equal(next_state.velocity_2, np.float32([-9 * np.pi, 9 * np.pi]))


def test_acrobot_pays_minus_one_until_the_tip_is_above_the_bar_then_zero():
    # Upright (theta1 = pi) at rest barely moves in 0.2 s: -cos(pi) - cos(pi) = 2 > 1.
    # Hanging down at rest: -cos(0) - cos(0) = -2.
    state = acrobot_state([np.pi - 1e-3, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    next_state, reward, terminated = Acrobot().step(state, np.array([1, 1]), zero_noise(2))
    np.testing.assert_array_equal(terminated, [True, False])
    np.testing.assert_array_equal(reward, np.float32([0.0, -1.0]))
    assert reward.dtype == np.float32
    np.testing.assert_array_equal(next_state.time, [1, 1])


def test_acrobot_observation_is_cos_sin_of_both_angles_then_velocities():
    task = Acrobot()
    state = acrobot_state([0.3, -2.0], [1.0, 3.0], [0.5, -7.0], [-2.0, 20.0])
    obs = task.observe(state)
    assert obs.shape == (2, 6) and obs.dtype == np.float32
    t1, t2 = state.joint_angle1, state.joint_angle2
    expected = np.stack([np.cos(t1), np.sin(t1), np.cos(t2), np.sin(t2), state.velocity_1, state.velocity_2], 1)
    np.testing.assert_allclose(obs, expected, atol=1e-6)
    space = task.observation_space()
    np.testing.assert_array_equal(space.high, np.float32([1, 1, 1, 1, 4 * np.pi, 9 * np.pi]))
    assert all(o in space for o in obs)


def test_acrobot_time_limit_is_a_truncation_in_1_0_1_and_done_in_0_0_x():
    for compat, flags in (("1.0.1", (False, True)), ("0.0.x", (True, False))):
        env = TaskVectorEnv(Acrobot, num_envs=2, gymnax_compat=compat)
        env.reset(seed=0)
        for t in range(500):
            _, reward, terminated, truncated, _ = env.step(np.array([1, 1]))  # zero torque: stays down
            if t < 499:
                assert not (terminated | truncated).any()
        assert (terminated == flags[0]).all() and (truncated == flags[1]).all()
        np.testing.assert_array_equal(reward, [-1, -1])


@pytest.mark.parametrize("bad", [
    {"dt": 0.0}, {"link_mass_2": -1.0}, {"max_vel_1": 0}, {"torque_noise_max": -0.1},
    {"available_torque": (-1.0, 1.0)}, {"available_torque": ("a", "b", "c")},
])
def test_acrobot_rejects_bad_parameters_naming_them(bad):
    name, value = next(iter(bad.items()))
    with pytest.raises(ValueError, match=name):
        Acrobot(**bad)


# ---- MountainCar ------------------------------------------------------------------------


def car_state(position, velocity, time=0):
    n = len(np.atleast_1d(position))
    f = lambda v: np.broadcast_to(np.asarray(v, np.float32), (n,)).copy()  # noqa: E731
    return MountainCar.State(f(position), f(velocity), np.full(n, time, np.int32))


def test_mountain_car_reset_is_uniform_position_in_minus_0_6_to_minus_0_4_at_rest():
    state = MountainCar().reset(BatchRandom(0, 4000))
    assert state.position.dtype == np.float32 and state.velocity.dtype == np.float32
    assert stats.kstest(state.position, stats.uniform(-0.6, 0.2).cdf).pvalue > P_MIN
    assert (state.velocity == 0).all() and (state.time == 0).all()


def test_mountain_car_matches_gymnasium_from_random_states():
    rng = np.random.default_rng(1)
    n = 400
    position = rng.uniform(-1.2, 0.6, n).astype(np.float32)
    velocity = rng.uniform(-0.07, 0.07, n).astype(np.float32)
    action = rng.integers(0, 3, n)
    ours, reward, terminated = MountainCar().step(car_state(position, velocity), action, None)
    env = MountainCarEnv()
    env.reset(seed=0)
    for i in range(n):
        env.state = np.array([position[i], velocity[i]], np.float64)
        _, their_reward, their_terminated, _, _ = env.step(int(action[i]))
        np.testing.assert_allclose([ours.position[i], ours.velocity[i]], env.state, atol=1e-6)
        assert terminated[i] == their_terminated and reward[i] == their_reward
    assert reward.dtype == np.float32


def test_mountain_car_left_wall_stops_the_car_and_the_goal_needs_forward_speed():
    task = MountainCar()
    # 0: hits the left wall moving left -> clipped to -1.2 with velocity exactly 0;
    # 1: crosses the flag moving right -> terminated; 2: past the flag but rolling back -> not.
    state = car_state([-1.19, 0.49, 0.55], [-0.05, 0.03, -0.003])
    next_state, reward, terminated = task.step(state, np.array([0, 2, 1]), None)
    assert next_state.position[0] == np.float32(-1.2) and next_state.velocity[0] == 0
    assert next_state.position[1] >= 0.5 and next_state.velocity[1] > 0
    assert next_state.position[2] >= 0.5 and next_state.velocity[2] < 0
    np.testing.assert_array_equal(terminated, [False, True, False])
    np.testing.assert_array_equal(reward, np.float32([-1, -1, -1]))


def test_mountain_car_speed_is_capped_and_goal_velocity_is_a_parameter():
    task = MountainCar(goal_velocity=0.01)
    state = car_state([-1.0, 0.49, 0.49], [0.0699, 0.005, 0.05])
    next_state, _, terminated = task.step(state, np.array([2, 1, 1]), None)
    assert next_state.velocity[0] == np.float32(0.07)
    np.testing.assert_array_equal(terminated, [False, False, True])


def test_mountain_car_time_limit_is_200_steps():
    env = TaskVectorEnv(MountainCar, num_envs=3)
    env.reset(seed=0)
    for t in range(200):
        _, reward, terminated, truncated, _ = env.step(np.ones(3, np.int64))  # idle: never reaches the flag
        assert not terminated.any() and truncated.all() == (t == 199)
        np.testing.assert_array_equal(reward, [-1, -1, -1])


@pytest.mark.parametrize("bad", [
    {"max_speed": 0.0}, {"force": -0.001}, {"gravity": 0}, {"min_position": 0.7},
    {"min_position": -0.5},
])
def test_mountain_car_rejects_bad_parameters_naming_them(bad):
    with pytest.raises(ValueError, match="position|max_speed|force|gravity"):
        MountainCar(**bad)
