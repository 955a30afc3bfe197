"""FourRooms-misc and MetaMaze-misc: the random parts against the distributions Gymnax draws
from (read from ``gymnax/environments/misc/rooms.py`` and ``meta_maze.py``), Gymnax's recorded
resets, and scripted states for the rules random rollouts rarely reach.

Facts used: Sutton, Precup & Singh's four-rooms grid has 104 cells joined by 4 hallways;
Gymnax resamples the action with probability ``fail_prob * 4 / 3`` (4/9) uniformly over the 4
actions, so the intended move happens w.p. 1 - 4/9 + 4/9 / 4 = 2/3 and each other one w.p. 1/9;
its resampled start is uniform over the open cells other than the goal. MetaMaze's 9x9 maze
has 5 open rows of 9 and 4 walled rows of 5 open cells (65); goal and respawn cell are
uniform over them, so a goal hit ends the episode w.p. 1/65.
"""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from scipy import stats

from envs.core import TaskVectorEnv
from envs.misc.four_rooms import COORDS, ENV_MAP, FourRooms
from envs.misc.four_rooms import Noise as RoomsNoise
from envs.misc.four_rooms import State as RoomsState
from envs.misc.meta_maze import MetaMaze
from envs.misc.meta_maze import Noise as MazeNoise
from envs.misc.meta_maze import State as MazeState
from envs.random import BatchRandom
from tests.envs.conformance import FIXTURES, group, load

P_MIN = 1e-4  # chi-square / binomial p-value floor (fixed seeds: deterministic)


def within_five_sigma(successes: int, trials: int, p: float) -> bool:
    return abs(successes - trials * p) <= 5 * np.sqrt(trials * p * (1 - p))


def uniform_chi_square(samples: np.ndarray, num_categories: int) -> float:
    counts = np.bincount(samples, minlength=num_categories)
    assert len(counts) == num_categories, "a sample outside the categories"
    return stats.chisquare(counts).pvalue


def cell_index(cells: np.ndarray, coords: np.ndarray) -> np.ndarray:
    """Index of each (y, x) in ``coords`` (AssertionError if one is not there)."""
    match = (cells[:, None, :] == coords[None, :, :]).all(axis=2)
    assert match.any(axis=1).all(), f"cells outside the open cells: {cells[~match.any(axis=1)][:5]}"
    return match.argmax(axis=1)


def rooms_state(pos, goal=(8, 9), time=0) -> RoomsState:
    pos = np.atleast_2d(np.asarray(pos, np.int32))
    n = len(pos)
    return RoomsState(pos=pos, goal=np.tile(np.asarray(goal, np.int32), (n, 1)), time=np.full(n, time, np.int32))


def no_slip(n: int) -> RoomsNoise:
    return RoomsNoise(slip=np.zeros(n, bool), random_action=np.zeros(n, np.int64))


# ----------------------------------------------------------------------------------------
# FourRooms-misc


def test_four_rooms_map_is_suttons_grid():
    assert ENV_MAP.shape == (13, 13) and len(COORDS) == 104
    assert not ENV_MAP[0].any() and not ENV_MAP[-1].any() and not ENV_MAP[:, 0].any() and not ENV_MAP[:, -1].any()
    for y, x in [(3, 6), (10, 6)]:  # hallways in the vertical wall: open left/right, walls above/below
        assert ENV_MAP[y, x - 1] and ENV_MAP[y, x + 1] and not ENV_MAP[y - 1, x] and not ENV_MAP[y + 1, x]
    for y, x in [(6, 2), (7, 9)]:  # hallways in the horizontal walls
        assert ENV_MAP[y - 1, x] and ENV_MAP[y + 1, x] and not ENV_MAP[y, x - 1] and not ENV_MAP[y, x + 1]


def test_four_rooms_default_reset_is_fixed_and_observed_as_int32():
    task = FourRooms()
    for seed in (0, 1):
        state = task.reset(BatchRandom(seed, 5))
        assert (state.pos == [4, 1]).all() and (state.goal == [8, 9]).all() and (state.time == 0).all()
        obs = task.observe(state)
        assert obs.dtype == np.int32 and (obs == [4, 1, 8, 9]).all()
    assert task.observation_space().contains(obs[0])


@pytest.mark.parametrize("name, pos, goal", [
    ("FourRooms-misc", (4, 1), (8, 9)),
    ("FourRooms-misc__visual", (10, 2), (2, 10)),
])
def test_four_rooms_fixed_reset_matches_gymnax_recorded_resets(name, pos, goal):
    arrays = load(FIXTURES / f"{name}.npz")
    state = group(arrays, "state")
    fresh = state["time"] == 0
    assert fresh.sum() >= arrays["meta"]["num_envs"]
    assert (state["pos"][fresh] == pos).all() and (state["goal"][fresh] == goal).all()
    port = FourRooms(**arrays["meta"]["port_kwargs"]).reset(BatchRandom(0, 1))
    assert (port.pos == pos).all() and (port.goal == goal).all()


def test_four_rooms_resampled_gymnax_resets_are_open_distinct_cells():
    state = group(load(FIXTURES / "FourRooms-misc__resample.npz"), "state")
    fresh = state["time"] == 0
    cell_index(state["pos"][fresh], COORDS)
    cell_index(state["goal"][fresh], COORDS)
    assert (state["pos"][fresh] != state["goal"][fresh]).any(axis=1).all()


@pytest.mark.parametrize("fail_prob", [1 / 3, 0.3, 0.75])
def test_four_rooms_slip_rate_is_fail_prob_times_four_thirds_with_a_uniform_action(fail_prob):
    task = FourRooms(fail_prob=fail_prob)
    rng = BatchRandom(0, 2048)
    draws = [task.sample_noise(rng) for _ in range(50)]
    slip = np.concatenate([d.slip for d in draws])
    action = np.concatenate([d.random_action for d in draws])
    p = min(fail_prob * 4 / 3, 1.0)
    assert within_five_sigma(int(slip.sum()), len(slip), p) if p < 1 else slip.all()
    assert uniform_chi_square(action, 4) > P_MIN
    # The replacement action is drawn independently of the slip.
    if p < 1:
        table = np.stack([np.bincount(action[slip], minlength=4), np.bincount(action[~slip], minlength=4)])
        assert stats.chi2_contingency(table).pvalue > P_MIN


@pytest.mark.parametrize("action", [0, 1, 2, 3])
def test_four_rooms_intended_move_happens_two_thirds_of_the_time(action):
    # (2, 2) is inside the top-left room: every move succeeds, so the outcome shows the action
    # (neighbours listed in action order: up, right, down, left).
    neighbours = np.array([(1, 2), (2, 3), (3, 2), (2, 1)])
    task = FourRooms()
    n = 4096
    rng = BatchRandom(3, n)
    outcomes = []
    for _ in range(8):
        state = rooms_state(np.tile([2, 2], (n, 1)))
        nxt, reward, terminated = task.step(state, np.full(n, action), task.sample_noise(rng))
        assert not terminated.any() and (reward == 0).all()
        outcomes.append(cell_index(nxt.pos, neighbours))
    counts = np.bincount(np.concatenate(outcomes), minlength=4)
    expected = np.full(4, 1 / 9)
    expected[action] = 2 / 3
    assert stats.chisquare(counts, expected * counts.sum()).pvalue > P_MIN


def test_four_rooms_resampled_goal_is_uniform_and_start_uniform_over_the_other_cells():
    n = 104 * 150
    state = FourRooms(resample_goal_pos=True, resample_init_pos=True).reset(BatchRandom(0, n))
    goal, pos = cell_index(state.goal, COORDS), cell_index(state.pos, COORDS)
    assert (goal != pos).all()
    assert uniform_chi_square(goal, 104) > P_MIN
    assert uniform_chi_square(pos, 104) > P_MIN  # 1/104 each: (103/104) * (1/103)
    # Given the goal, the start is uniform over the 103 others: pool the rank of pos among them.
    rank = pos - (pos > goal)
    assert uniform_chi_square(rank, 103) > P_MIN


def test_four_rooms_resampled_start_with_the_fixed_goal_avoids_it():
    n = 103 * 150
    state = FourRooms(resample_init_pos=True).reset(BatchRandom(1, n))
    assert (state.goal == [8, 9]).all()
    pos = cell_index(state.pos, COORDS)
    goal = cell_index(np.array([[8, 9]]), COORDS)[0]
    assert (pos != goal).all()
    assert uniform_chi_square(pos - (pos > goal), 103) > P_MIN


def test_four_rooms_walls_block_and_hallways_pass():
    task = FourRooms()
    cases = [  # (pos, action, expected)
        ((1, 1), 0, (1, 1)), ((1, 1), 3, (1, 1)), ((1, 5), 1, (1, 5)),
        ((3, 5), 1, (3, 6)), ((3, 6), 1, (3, 7)), ((3, 6), 0, (3, 6)),
        ((5, 2), 2, (6, 2)), ((6, 2), 2, (7, 2)), ((6, 2), 3, (6, 2)),
        ((7, 9), 2, (8, 9)), ((6, 9), 2, (7, 9)), ((8, 8), 0, (8, 8)),
    ]
    state = rooms_state([c[0] for c in cases], goal=(11, 11))
    nxt, reward, terminated = task.step(state, np.array([c[1] for c in cases]), no_slip(len(cases)))
    np.testing.assert_array_equal(nxt.pos, [c[2] for c in cases])
    assert not terminated.any() and (nxt.time == 1).all()


def test_four_rooms_goal_pays_one_and_terminates_and_a_slip_replaces_the_action():
    task = FourRooms()
    state = rooms_state([(8, 8), (7, 9), (8, 10), (8, 8)])
    noise = RoomsNoise(slip=np.array([False, False, True, True]), random_action=np.array([0, 0, 3, 2]))
    nxt, reward, terminated = task.step(state, np.array([1, 2, 0, 1]), noise)
    np.testing.assert_array_equal(nxt.pos, [(8, 9), (8, 9), (8, 9), (9, 8)])
    assert reward.dtype == np.float32
    np.testing.assert_array_equal(reward, [1, 1, 1, 0])
    np.testing.assert_array_equal(terminated, [True, True, True, False])


def test_four_rooms_truncates_at_500_steps():
    env = TaskVectorEnv(FourRooms(fail_prob=0.0), num_envs=2)
    env.reset(seed=0)
    for t in range(1, 501):
        obs, reward, terminated, truncated, info = env.step(np.zeros(2, np.int64))  # up, into the wall
        assert not terminated.any() and (reward == 0).all()
        assert truncated.all() == (t == 500) and truncated.any() == (t == 500)
    np.testing.assert_array_equal(info["final_obs"], [[1, 1, 8, 9]] * 2)
    np.testing.assert_array_equal(obs, [[4, 1, 8, 9]] * 2)


def test_four_rooms_without_slips_or_resampling_ignores_the_seed():
    assert FourRooms(fail_prob=0.0).deterministic
    assert not FourRooms().deterministic and not FourRooms(fail_prob=0.0, resample_goal_pos=True).deterministic
    actions = np.random.default_rng(0).integers(0, 4, (300, 8))
    runs = []
    for seed in (0, 1):
        env = TaskVectorEnv(FourRooms(fail_prob=0.0), num_envs=8)
        runs.append([env.reset(seed=seed)[0]] + [env.step(a)[0] for a in actions])
    np.testing.assert_array_equal(np.stack(runs[0]), np.stack(runs[1]))


def test_four_rooms_gymnax0_reports_the_time_limit_as_terminated():
    task = FourRooms(gymnax_compat="0.0.x")
    state = rooms_state([(1, 1), (8, 8)], time=499)
    nxt, reward, terminated = task.step(state, np.array([0, 1]), no_slip(2))
    terminated, truncated = task.flags(terminated, task.truncated(nxt))
    np.testing.assert_array_equal(terminated, [True, True])
    assert not truncated.any() and reward.dtype == np.float32


def test_four_rooms_visual_obs_has_walls_and_the_transposed_agent():
    task = FourRooms(use_visual_obs=True)
    obs = task.observe(rooms_state([(4, 1), (2, 10)]))
    assert obs.shape == (2, 13, 13, 2) and obs.dtype == np.float32
    np.testing.assert_array_equal(obs[0, :, :, 0], ~ENV_MAP)
    for i, (y, x) in enumerate([(4, 1), (2, 10)]):
        assert obs[i, :, :, 1].sum() == 1 and obs[i, x, y, 1] == 1  # Gymnax draws [pos_x, pos_y]
    assert obs[0] in task.observation_space()


@pytest.mark.parametrize("kwargs, match", [
    ({"fail_prob": 0.8}, r"fail_prob .*\[0, 0.75\].*0.8"),
    ({"fail_prob": -0.1}, "fail_prob"),
    ({"fail_prob": "high"}, "fail_prob"),
    ({"pos_fixed": (0, 0)}, r"pos_fixed .*open cell.*\(0, 0\)"),
    ({"goal_fixed": (6, 0, 1)}, "goal_fixed"),
    ({"goal_fixed": (20, 1)}, "goal_fixed"),
    ({"resample_goal_pos": 1}, "resample_goal_pos must be True or False"),
    ({"max_steps_in_episode": -5}, "max_steps_in_episode"),
])
def test_four_rooms_rejects_bad_params(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FourRooms(**kwargs)


# ----------------------------------------------------------------------------------------
# MetaMaze-misc


def maze_state(pos, goal, last_action=0, last_reward=0.0, time=0.0) -> MazeState:
    pos = np.atleast_2d(np.asarray(pos, np.int32))
    n = len(pos)
    return MazeState(
        last_action=np.full(n, last_action, np.int32),
        last_reward=np.full(n, last_reward, np.float32),
        pos=pos,
        goal=np.tile(np.asarray(goal, np.int32), (n, 1)),
        time=np.full(n, time, np.float32),
    )


def test_meta_maze_layout_is_the_backpropamine_maze():
    task = MetaMaze()
    grid = task.env_map
    assert grid.shape == (11, 11) and len(task.coords) == 5 * 9 + 4 * 5
    assert not grid[0].any() and not grid[-1].any() and not grid[:, 0].any() and not grid[:, -1].any()
    assert grid[1::2, 1:-1].all()  # interior rows 0, 2, ..., 8: open
    assert (grid[2:-1:2, 1:-1] == np.tile([True, False], 5)[:9]).all()  # rows 1, 3, 5, 7: every other cell
    assert tuple(task.center_position) == (5, 5) and grid[5, 5]


def test_meta_maze_reset_and_first_observation():
    task = MetaMaze()
    state = task.reset(BatchRandom(0, 3))
    assert (state.pos == [5, 5]).all() and (state.last_action == 0).all() and (state.last_reward == 0).all()
    assert state.time.dtype == np.float32 and (state.time == 0).all()
    obs = task.observe(state)
    patch = [1, 0, 1, 0, 0, 0, 1, 0, 1]  # walled rows above and below the centre
    np.testing.assert_array_equal(obs, [patch + [1, 0, 0, 0] + [0, 0]] * 3)
    assert obs.dtype == np.float32


@pytest.mark.parametrize("name", ["MetaMaze-misc", "MetaMaze-misc__maze7_rf5", "MetaMaze-misc__maze9_rf5",
                                  "MetaMaze-misc__gymnax0"])
def test_meta_maze_reset_matches_gymnax_recorded_resets(name):
    arrays = load(FIXTURES / f"{name}.npz")
    state = group(arrays, "state")
    fresh = state["time"] == 0
    assert fresh.sum() >= arrays["meta"]["num_envs"]
    task = MetaMaze(**arrays["meta"]["port_kwargs"])
    # Includes Gymnax's off-centre start for rf_size 5 (inside a wall for maze 9).
    assert (state["pos"][fresh] == task.center_position).all()
    assert (state["last_action"][fresh] == 0).all() and (state["last_reward"][fresh] == 0).all()
    cell_index(state["goal"][fresh], task.coords)
    assert (task.reset(BatchRandom(0, 1)).pos == task.center_position).all()


def test_meta_maze_goal_is_uniform_over_the_open_cells():
    task = MetaMaze()
    goal = task.reset(BatchRandom(0, 65 * 200)).goal
    assert uniform_chi_square(cell_index(goal, task.coords), 65) > P_MIN


def test_meta_maze_respawn_index_is_uniform():
    task = MetaMaze()
    rng = BatchRandom(1, 1024)
    index = np.concatenate([task.sample_noise(rng).respawn_index for _ in range(20)])
    assert uniform_chi_square(index, 65) > P_MIN


def test_meta_maze_goal_hit_pays_and_respawns_uniformly_ending_only_on_the_goal():
    task = MetaMaze()
    n = 65 * 300
    state = maze_state(np.tile([5, 4], (n, 1)), goal=(5, 5))
    nxt, reward, terminated = task.step(state, np.full(n, 1), task.sample_noise(BatchRandom(2, n)))
    assert (reward == 10).all() and (nxt.last_reward == 10).all() and (nxt.last_action == 1).all()
    landed = cell_index(nxt.pos, task.coords)
    assert uniform_chi_square(landed, 65) > P_MIN
    np.testing.assert_array_equal(terminated, (nxt.pos == [5, 5]).all(axis=1))
    assert within_five_sigma(int(terminated.sum()), n, 1 / 65)


def test_meta_maze_scripted_moves_rewards_and_respawn():
    task = MetaMaze(punishment=-0.5)
    state = maze_state([(1, 1), (1, 1), (5, 4), (5, 4), (2, 1)], goal=(5, 5), time=7.0)
    # Row-major open cells: rows 1-4 hold 9 + 5 + 9 + 5 = 28, so (5, 5) is number 28 + 4.
    assert tuple(task.coords[32]) == (5, 5) and tuple(task.coords[64]) == (9, 9)
    noise = MazeNoise(respawn_index=np.array([0, 0, 64, 32, 0]))
    nxt, reward, terminated = task.step(state, np.array([0, 1, 1, 1, 1]), noise)
    # up into the outer wall; right in the open; onto the goal twice (respawn at the last cell,
    # and at the goal itself); right from (2, 1) into an inner wall.
    np.testing.assert_array_equal(nxt.pos, [(1, 1), (1, 2), (9, 9), (5, 5), (2, 1)])
    np.testing.assert_array_equal(reward, np.array([-0.5, 0, 10, 10, -0.5], np.float32))
    np.testing.assert_array_equal(terminated, [False, False, False, True, False])
    assert (nxt.time == 8).all() and nxt.time.dtype == np.float32


def test_meta_maze_observation_is_patch_last_action_last_reward_and_raw_time():
    task = MetaMaze()
    obs = task.observe(maze_state([(1, 1)], goal=(5, 5), last_action=2, last_reward=10.0, time=137.0))
    np.testing.assert_array_equal(obs[0], [1, 1, 1, 1, 0, 0, 1, 0, 1] + [0, 0, 1, 0] + [10, 137])
    space = task.observation_space()
    assert obs[0] in space and space.high[-2] == 10 and space.high[-1] == 200


def test_meta_maze_normalised_time_is_two_t_over_100_minus_one():
    task = MetaMaze(normalize_time=True)
    obs = task.observe(maze_state(np.tile([5, 5], (4, 1)), goal=(1, 1), time=np.array([0, 25, 50, 200])))
    np.testing.assert_allclose(obs[:, -1], [-1.0, -0.5, 0.0, 3.0], atol=1e-6)
    assert obs[-1] in task.observation_space()


def test_meta_maze_goal_hits_do_not_end_the_episode_before_the_limit():
    env = TaskVectorEnv(MetaMaze(), num_envs=64, autoreset_mode=AutoresetMode.SAME_STEP)
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    hits = 0
    ended = np.zeros(64, bool)
    for t in range(1, 201):
        obs, reward, terminated, truncated, info = env.step(rng.integers(0, 4, 64))
        hits += int((reward == 10).sum())
        assert (reward[terminated] == 10).all()  # a natural end is always a goal hit
        assert not truncated.any() if t < 200 else (truncated == ~ended).all()
        ended |= terminated
    assert hits > ended.sum() > 0


@pytest.mark.parametrize("kwargs, match", [
    ({"maze_size": 8}, r"maze_size must be an odd integer >= 1, got 8"),
    ({"rf_size": 1}, "rf_size"),
    ({"rf_size": 4}, "rf_size"),
    ({"reward": float("nan")}, "reward must be a finite number"),
    ({"punishment": "a lot"}, "punishment"),
    ({"normalize_time": "yes"}, "normalize_time"),
    ({"max_steps_in_episode": 0}, "max_steps_in_episode"),
])
def test_meta_maze_rejects_bad_params(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MetaMaze(**kwargs)
