"""Breakout-MinAtar and SpaceInvaders-MinAtar: the start-side distribution, hand-built states
for the rules random rollouts rarely reach (expected outcomes worked out from MinAtar's and
Gymnax's rules, not from the port), the Gymnax version switch, and the recorded fixtures'
coverage of late-episode states."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
from scipy import stats

from envs.random import BatchRandom
from envs.registry import make_task
from tests.envs.conformance import FIXTURES, group, load
from tests.envs.helpers import make_vec, random_actions


def one(task, **fields):
    """A single-env state: the reset state with ``fields`` replaced (scalars or arrays)."""
    state = task.reset(BatchRandom(0, 1))
    updates = {}
    for name, value in fields.items():
        template = getattr(state, name)
        updates[name] = np.asarray(value, dtype=template.dtype).reshape(template.shape)
    return dataclasses.replace(state, **updates)


def step1(task, state, action):
    next_state, reward, terminated = task.step(state, np.array([action]), None)
    return next_state, float(reward[0]), bool(terminated[0])


def grid(*cells):
    out = np.zeros((10, 10), np.float32)
    for y, x in cells:
        out[y, x] = 1
    return out


# ======================================================================================
# Breakout


@pytest.fixture(scope="module")
def breakout():
    return make_task("Breakout-MinAtar")


def test_breakout_reset_matches_gymnax_layout(breakout):
    state = breakout.reset(BatchRandom(3, 64))
    assert (state.brick_map[:, 1:4] == 1).all() and state.brick_map.sum() == 64 * 30
    assert (state.pos == 4).all() and (state.ball_y == 3).all() and (state.last_y == 3).all()
    # Two starts: (x=0, down-right) or (x=9, down-left), trail on the ball's own cell.
    left = state.ball_x == 0
    assert ((state.ball_x == 9) | left).all()
    assert (state.ball_dir[left] == 2).all() and (state.ball_dir[~left] == 3).all()
    np.testing.assert_array_equal(state.last_x, state.ball_x)
    assert not state.strike.any() and not state.terminal.any() and (state.time == 0).all()
    obs = breakout.observe(state)
    assert obs.shape == (64, 10, 10, 4) and obs.dtype == np.float32
    assert (obs[:, 9, 4, 0] == 1).all() and obs[..., 0].sum() == 64
    assert (obs[left, 3, 0, 1] == 1).all() and (obs[~left, 3, 9, 1] == 1).all()
    np.testing.assert_array_equal(obs[..., 1], obs[..., 2])
    np.testing.assert_array_equal(obs[..., 3], state.brick_map)


def test_breakout_start_side_is_a_fair_coin_across_envs_and_episodes(breakout):
    # Gymnax: jax.random.choice(key, [0, 1]) -> each side with probability 1/2, independently.
    n = 40_000
    left = breakout.reset(BatchRandom(12345, n)).ball_x == 0
    assert stats.binomtest(int(left.sum()), n, 0.5).pvalue > 1e-4
    # Successive episodes of one env (its reset draws) are independent fair coins too.
    env = make_vec("Breakout-MinAtar", 128)
    env.reset(seed=99)
    sides = [env.unwrapped.state.ball_x == 0]
    for actions in random_actions(5, 500, 128, 3):
        _, _, terminated, truncated, _ = env.step(actions)
        ended = terminated | truncated
        sides.append(np.where(ended, env.unwrapped.state.ball_x == 0, -1))
    sides = np.stack(sides)  # (steps + 1, envs), -1 where no episode started
    pairs = np.zeros((2, 2))
    count = 0
    for i in range(128):
        column = sides[:, i][sides[:, i] >= 0].astype(int)
        count += len(column)
        np.add.at(pairs, (column[:-1], column[1:]), 1)
    assert count > 5000
    assert stats.binomtest(int(sides[sides >= 0].sum()), count, 0.5).pvalue > 1e-4
    assert stats.chi2_contingency(pairs).pvalue > 1e-4


def test_breakout_start_sides_match_gymnax_recorded_resets(breakout):
    # Every episode start Gymnax recorded (time 0) against as many port resets.
    sides = []
    for name in ("Breakout-MinAtar", "Breakout-MinAtar__full_action_set", "Breakout-MinAtar__tracker"):
        _, state, _ = fixture(name)
        sides.append(state["ball_x"][state["time"] == 0] == 0)
    gymnax_left = np.concatenate(sides)
    assert len(gymnax_left) > 500
    ours = breakout.reset(BatchRandom(2024, len(gymnax_left))).ball_x == 0
    table = [[gymnax_left.sum(), (~gymnax_left).sum()], [ours.sum(), (~ours).sum()]]
    assert stats.chi2_contingency(table).pvalue > 1e-4
    assert stats.binomtest(int(gymnax_left.sum()), len(gymnax_left), 0.5).pvalue > 1e-4


def test_breakout_different_seeds_give_different_starts(breakout):
    a = breakout.reset(BatchRandom(1, 256)).ball_x
    b = breakout.reset(BatchRandom(2, 256)).ball_x
    assert not np.array_equal(a, b)


@pytest.mark.parametrize(
    "pos, action, expected_dir, terminated",
    [
        (5, 0, 1, False),  # paddle under the ball's old column: straight back (down-right -> up-right)
        (4, 2, 1, False),  # paddle moved under the old column: straight back
        (6, 0, 0, False),  # paddle under the new column: sideways (down-right -> up-left)
        (7, 1, 0, False),  # paddle moved under the new column: sideways
        (2, 0, 2, True),  # missed
    ],
)
def test_breakout_bottom_row_paddle_bounces_and_miss(breakout, pos, action, expected_dir, terminated):
    state = one(breakout, ball_y=8, ball_x=5, ball_dir=2, last_y=7, last_x=4, pos=pos)
    nxt, reward, done = step1(breakout, state, action)
    assert done == terminated and bool(nxt.terminal[0]) == terminated and reward == 0
    assert nxt.ball_x[0] == 6 and nxt.ball_dir[0] == expected_dir
    assert nxt.ball_y[0] == (9 if terminated else 8)  # a bounce puts the ball back on its row
    assert (nxt.last_y[0], nxt.last_x[0]) == (8, 5)


@pytest.mark.parametrize("pos, terminated", [(5, False), (0, True)])
def test_breakout_bricks_come_back_when_the_ball_reaches_the_bottom_with_none_left(breakout, pos, terminated):
    # MinAtar refills before the paddle test: even a lost ball sees the new bricks.
    state = one(breakout, ball_y=8, ball_x=5, ball_dir=2, pos=pos, brick_map=np.zeros((10, 10)))
    nxt, reward, done = step1(breakout, state, 0)
    assert done == terminated and reward == 0
    np.testing.assert_array_equal(nxt.brick_map[0], grid(*[(y, x) for y in (1, 2, 3) for x in range(10)]))


def test_breakout_no_refill_while_a_brick_is_left(breakout):
    state = one(breakout, ball_y=8, ball_x=5, ball_dir=2, pos=5, brick_map=grid((1, 7)))
    nxt, _, _ = step1(breakout, state, 0)
    np.testing.assert_array_equal(nxt.brick_map[0], grid((1, 7)))


def test_breakout_brick_hit_then_strike_debounce(breakout):
    # Ball inside the brick rows at (2, 2) moving up-right; bricks at (1, 3) and (3, 4).
    state = one(breakout, ball_y=2, ball_x=2, ball_dir=1, last_y=3, last_x=1, pos=0,
                brick_map=grid((1, 3), (3, 4)))
    s1, r1, _ = step1(breakout, state, 0)
    # Hit: brick gone, +1, the ball keeps its row, moves on to column 3, now heads down-right.
    assert r1 == 1 and s1.strike[0]
    np.testing.assert_array_equal(s1.brick_map[0], grid((3, 4)))
    assert (s1.ball_y[0], s1.ball_x[0], s1.ball_dir[0]) == (2, 3, 2)
    # Next frame it enters (3, 4): a brick, but the strike flag is still set -> no break.
    s2, r2, _ = step1(breakout, s1, 0)
    assert r2 == 0 and s2.strike[0]
    np.testing.assert_array_equal(s2.brick_map[0], grid((3, 4)))
    assert (s2.ball_y[0], s2.ball_x[0], s2.ball_dir[0]) == (3, 4, 2)
    # Leaving for an empty cell clears the flag.
    s3, r3, _ = step1(breakout, s2, 0)
    assert r3 == 0 and not s3.strike[0] and (s3.ball_y[0], s3.ball_x[0]) == (4, 5)


def test_breakout_corner_and_wall_brick_bounces(breakout):
    # Top-left corner going up-left: both walls reflect -> down-right, ball stays at (0, 0).
    nxt, _, _ = step1(breakout, one(breakout, ball_y=0, ball_x=0, ball_dir=0), 0)
    assert (nxt.ball_y[0], nxt.ball_x[0], nxt.ball_dir[0]) == (0, 0, 2)
    # Up-left into the side wall with a brick there: wall (-> up-right) then brick (-> down-right).
    state = one(breakout, ball_y=4, ball_x=0, ball_dir=0)
    nxt, reward, _ = step1(breakout, state, 0)
    assert reward == 1 and nxt.brick_map[0, 3, 0] == 0
    assert (nxt.ball_y[0], nxt.ball_x[0], nxt.ball_dir[0]) == (4, 0, 2)


def test_breakout_paddle_stays_inside_and_full_action_set(breakout):
    nxt, _, _ = step1(breakout, one(breakout, pos=0), 1)
    assert nxt.pos[0] == 0
    nxt, _, _ = step1(breakout, one(breakout, pos=9), 2)
    assert nxt.pos[0] == 9
    full = make_task("Breakout-MinAtar", use_minimal_action_set=False)
    assert full.num_actions == 6 and full.action_space().n == 6
    moved = [int(step1(full, one(full, pos=4), a)[0].pos[0]) for a in range(6)]
    assert moved == [4, 3, 4, 5, 4, 4]  # MinAtar codes: 1 left, 3 right, the rest stay


@pytest.mark.parametrize("compat, terminal", [("1.0.1", False), ("0.0.x", True)])
def test_breakout_time_limit(compat, terminal):
    task = make_task("Breakout-MinAtar", gymnax_compat=compat)
    state = one(task, time=999)
    nxt, _, done = step1(task, state, 0)
    assert task.truncated(nxt)[0] and not done
    assert bool(nxt.terminal[0]) == terminal  # Gymnax 0.0.x wrote the time limit into `terminal`
    assert task.flags(np.array([done]), task.truncated(nxt)) == (
        (np.array([True]), np.array([False])) if compat == "0.0.x" else (np.array([False]), np.array([True]))
    )


# ======================================================================================
# SpaceInvaders


@pytest.fixture(scope="module")
def invaders():
    return make_task("SpaceInvaders-MinAtar")


def alien_block(last_column):
    return grid(*[(y, x) for y in range(4) for x in range(2, last_column)])


@pytest.mark.parametrize("compat, last_column", [("1.0.1", 8), ("0.0.x", 9)])
def test_space_invaders_first_wave(compat, last_column):
    task = make_task("SpaceInvaders-MinAtar", gymnax_compat=compat)
    state = task.reset(BatchRandom(0, 3))
    for aliens in state.alien_map:
        np.testing.assert_array_equal(aliens, alien_block(last_column))
    assert (state.pos == 5).all() and (state.alien_dir == -1).all()
    assert (state.alien_move_timer == 12).all() and (state.enemy_move_interval == 12).all()
    assert (state.alien_shot_timer == 10).all() and (state.shot_timer == 0).all()
    assert state.ramping.all() and (state.ramp_index == 0).all()
    obs = task.observe(state)
    assert obs.shape == (3, 10, 10, 6) and obs.dtype == np.float32
    assert (obs[:, 9, 5, 0] == 1).all() and obs[..., 0].sum() == 3
    np.testing.assert_array_equal(obs[..., 1], state.alien_map)
    np.testing.assert_array_equal(obs[..., 2], state.alien_map)  # moving left
    assert not obs[..., 3:].any()


@pytest.mark.parametrize("compat", ["1.0.1", "0.0.x"])
def test_space_invaders_cleared_wave_refills_with_24_and_ramps(compat):
    task = make_task("SpaceInvaders-MinAtar", gymnax_compat=compat)
    # The last alien at (5, 5); a friendly bullet at (6, 5) moves up onto it.
    base = dict(alien_map=grid((5, 5)), f_bullet_map=grid((6, 5)), alien_move_timer=4, alien_shot_timer=4)
    nxt, reward, done = step1(task, one(task, **base), 0)
    assert reward == 1 and not done
    np.testing.assert_array_equal(nxt.alien_map[0], alien_block(8))  # 24 in both versions
    assert nxt.f_bullet_map[0].sum() == 0
    assert (nxt.enemy_move_interval[0], nxt.ramp_index[0]) == (11, 1)
    # At the floor (6) and with ramping off the wave still refills but is no faster.
    for extra in (dict(enemy_move_interval=6), dict(ramping=False)):
        nxt, _, _ = step1(task, one(task, **base, **extra), 0)
        np.testing.assert_array_equal(nxt.alien_map[0], alien_block(8))
        assert nxt.enemy_move_interval[0] == extra.get("enemy_move_interval", 12) and nxt.ramp_index[0] == 0


@pytest.mark.parametrize(
    "compat, bullet_column, terminated",
    [
        ("1.0.1", 5, False),  # the cannon leaves column 5 as the bullet lands there
        ("1.0.1", 4, True),  # ... and walks into the bullet landing on column 4
        ("0.0.x", 5, True),  # Gymnax <= 1.0.0 tested the column the cannon left
        ("0.0.x", 4, False),
    ],
)
def test_space_invaders_enemy_bullet_hit_column(compat, bullet_column, terminated):
    task = make_task("SpaceInvaders-MinAtar", gymnax_compat=compat)
    state = one(task, pos=5, e_bullet_map=grid((8, bullet_column)), alien_map=grid((0, 0)),
                alien_move_timer=4, alien_shot_timer=4)
    nxt, _, done = step1(task, state, 1)  # left
    assert nxt.pos[0] == 4 and done == terminated and bool(nxt.terminal[0]) == terminated
    np.testing.assert_array_equal(nxt.e_bullet_map[0], grid((9, bullet_column)))


@pytest.mark.parametrize("pos, expected", [(5, (2, 3)), (6, (4, 7)), (0, (2, 3)), (9, (4, 7))])
def test_space_invaders_nearest_alien_fires_from_its_lowest_alien(invaders, pos, expected):
    # Columns 3 and 7 are both 2 away from column 5: the lower column wins the tie.
    state = one(invaders, pos=pos, alien_map=grid((2, 3), (1, 7), (4, 7), (0, 3)), alien_shot_timer=0,
                alien_move_timer=4)
    nxt, _, _ = step1(invaders, state, 0)
    np.testing.assert_array_equal(nxt.e_bullet_map[0], grid(expected))
    assert nxt.alien_shot_timer[0] == 9  # reset to enemy_shot_interval, then one frame


def test_space_invaders_march_turns_and_descends_at_a_wall(invaders):
    # Moving left with an alien in column 0: turn and descend one row; the timer becomes
    # min(#aliens, enemy_move_interval), then counts one frame.
    state = one(invaders, alien_map=grid((3, 0), (3, 2), (2, 1)), alien_move_timer=0, alien_shot_timer=4)
    nxt, _, done = step1(invaders, state, 0)
    np.testing.assert_array_equal(nxt.alien_map[0], grid((4, 0), (4, 2), (3, 1)))
    assert nxt.alien_dir[0] == 1 and nxt.alien_move_timer[0] == 2 and not done
    # Otherwise one column along.
    state = one(invaders, alien_map=grid((3, 4), (3, 6)), alien_move_timer=0, alien_shot_timer=4, alien_dir=1)
    nxt, _, _ = step1(invaders, state, 0)
    np.testing.assert_array_equal(nxt.alien_map[0], grid((3, 5), (3, 7)))
    assert nxt.alien_dir[0] == 1 and nxt.alien_move_timer[0] == 1
    # Not their frame: nothing moves, the timer counts down.
    state = one(invaders, alien_map=grid((3, 4)), alien_move_timer=3, alien_shot_timer=4)
    nxt, _, _ = step1(invaders, state, 0)
    np.testing.assert_array_equal(nxt.alien_map[0], grid((3, 4)))
    assert nxt.alien_move_timer[0] == 2


@pytest.mark.parametrize(
    "aliens, timer, terminated",
    [
        (grid((9, 0)), 0, True),  # on the bottom row, meeting the wall (moving left)
        (grid((9, 5)), 4, True),  # already on the cannon's cell
        (grid((9, 6)), 0, True),  # marching onto the cannon's cell
        (grid((9, 7)), 4, False),  # on the bottom row elsewhere, not moving
        (grid((9, 8)), 0, False),  # marching along the bottom row, not onto the cannon
    ],
)
def test_space_invaders_aliens_reaching_the_cannon(invaders, aliens, timer, terminated):
    state = one(invaders, pos=5, alien_map=aliens, alien_move_timer=timer, alien_shot_timer=4)
    nxt, _, done = step1(invaders, state, 0)
    assert done == terminated and bool(nxt.terminal[0]) == terminated


def test_space_invaders_cannon_cool_down_and_kill(invaders):
    state = one(invaders, pos=3, alien_map=grid((0, 9)), alien_move_timer=50, alien_shot_timer=50)
    s1, _, _ = step1(invaders, state, 3)  # fire: the bullet starts one row up, at (8, 3)
    np.testing.assert_array_equal(s1.f_bullet_map[0], grid((8, 3)))
    assert s1.shot_timer[0] == 4  # shot_cool_down 5, minus this frame
    s2, _, _ = step1(invaders, s1, 3)  # cooling down: no second bullet
    np.testing.assert_array_equal(s2.f_bullet_map[0], grid((7, 3)))
    assert s2.shot_timer[0] == 3
    # A bullet leaving the top row disappears.
    s3, _, _ = step1(invaders, one(invaders, f_bullet_map=grid((0, 2)), alien_map=grid((5, 9)),
                                   alien_move_timer=5, alien_shot_timer=5), 0)
    assert s3.f_bullet_map[0].sum() == 0
    # Two bullets meeting two aliens: +2, all four gone.
    state = one(invaders, alien_map=grid((4, 2), (6, 7), (0, 0)), f_bullet_map=grid((5, 2), (7, 7)),
                alien_move_timer=5, alien_shot_timer=5)
    s4, reward, _ = step1(invaders, state, 0)
    assert reward == 2 and s4.f_bullet_map[0].sum() == 0
    np.testing.assert_array_equal(s4.alien_map[0], grid((0, 0)))


def test_space_invaders_observation_direction_channels(invaders):
    state = one(invaders, alien_dir=1, f_bullet_map=grid((4, 4)), e_bullet_map=grid((6, 1)))
    obs = invaders.observe(state)[0]
    assert not obs[..., 2].any()
    np.testing.assert_array_equal(obs[..., 3], state.alien_map[0])
    np.testing.assert_array_equal(obs[..., 4], grid((4, 4)))
    np.testing.assert_array_equal(obs[..., 5], grid((6, 1)))


@pytest.mark.parametrize("compat, terminal", [("1.0.1", False), ("0.0.x", True)])
def test_space_invaders_time_limit(compat, terminal):
    task = make_task("SpaceInvaders-MinAtar", gymnax_compat=compat)
    nxt, _, done = step1(task, one(task, time=999), 0)
    assert task.truncated(nxt)[0] and not done and bool(nxt.terminal[0]) == terminal


# ======================================================================================
# Both


@pytest.mark.parametrize(
    "gymnax_id, bad",
    [
        ("Breakout-MinAtar", {"max_steps_in_episode": 1.5}),
        ("Breakout-MinAtar", {"use_minimal_action_set": "yes"}),
        ("SpaceInvaders-MinAtar", {"enemy_move_interval": 0}),
        ("SpaceInvaders-MinAtar", {"enemy_shot_interval": -1}),
        ("SpaceInvaders-MinAtar", {"shot_cool_down": -1}),
        ("SpaceInvaders-MinAtar", {"shot_cool_down": 2.0}),
        ("SpaceInvaders-MinAtar", {"use_minimal_action_set": 1}),
    ],
)
def test_bad_parameters_name_the_value(gymnax_id, bad):
    (name, value), = bad.items()
    with pytest.raises(ValueError, match=f"{name}.*{value!r}"):
        make_task(gymnax_id, **bad)


@pytest.mark.parametrize("gymnax_id", ["Breakout-MinAtar", "SpaceInvaders-MinAtar"])
def test_step_leaves_its_input_state_alone_under_autoreset(gymnax_id):
    # The vector env writes reset rows into a stepped state's arrays in place where they share
    # no memory with the state it was stepped from (these kernels reuse some input arrays).
    env = make_vec(gymnax_id, 32)
    env.reset(seed=4)
    task = env.unwrapped.task
    for actions in random_actions(8, 120, 32, task.num_actions):
        before = env.unwrapped.state
        kept = copy.deepcopy(before)
        env.step(actions)
        for field in dataclasses.fields(before):
            np.testing.assert_array_equal(getattr(before, field.name), getattr(kept, field.name))


# ---- the fixtures reach the late-episode rules ----------------------------------------


def fixture(name):
    arrays = load(FIXTURES / f"{name}.npz")
    return arrays, group(arrays, "state"), group(arrays, "next_state")


def test_breakout_fixtures_cover_refills_debounce_and_truncation():
    for name in ("Breakout-MinAtar__tracker", "Breakout-MinAtar__tracker__gymnax0"):
        arrays, state, nxt = fixture(name)
        bricks, bricks_after = state["brick_map"].sum(axis=(1, 2)), nxt["brick_map"].sum(axis=(1, 2))
        assert (bricks_after > bricks).sum() >= 3, name  # refills
        assert (state["strike"] & nxt["strike"]).sum() >= 2, name  # passing through a brick
        assert (nxt["time"] == 1000).sum() >= 1 and arrays["done"][nxt["time"] == 1000].all(), name
        assert arrays["terminated"].sum() >= 50, name


def test_space_invaders_fixtures_cover_waves_ramping_and_both_first_waves():
    arrays, state, nxt = fixture("SpaceInvaders-MinAtar__gunner")
    assert (nxt["alien_map"].sum(axis=(1, 2)) > state["alien_map"].sum(axis=(1, 2))).sum() >= 20
    assert nxt["enemy_move_interval"].min() <= 8 and arrays["truncated"].any()
    assert state["alien_map"][:, 8:].any()  # aliens low on the screen
    _, state, nxt = fixture("SpaceInvaders-MinAtar__gunner__shot_cool_down2")
    floor = state["enemy_move_interval"] == 6
    assert floor.sum() > 100 and (nxt["enemy_move_interval"][floor] == 6).all()
    assert (floor & (nxt["alien_map"].sum(axis=(1, 2)) > state["alien_map"].sum(axis=(1, 2)))).any()
    for name in ("SpaceInvaders-MinAtar__gymnax0", "SpaceInvaders-MinAtar__gunner__gymnax0"):
        arrays, state, nxt = fixture(name)
        assert (state["alien_map"].sum(axis=(1, 2)) == 28).sum() > 100, name
        # Transitions where the old-column and new-column bullet tests disagree.
        envs = np.arange(len(arrays["action"]))
        old = nxt["e_bullet_map"][envs, 9, state["pos"]] > 0
        new = nxt["e_bullet_map"][envs, 9, nxt["pos"]] > 0
        assert (old != new).sum() >= 5, name
