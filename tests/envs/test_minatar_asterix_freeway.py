"""Asterix-MinAtar and Freeway-MinAtar: the random parts against the distributions Gymnax draws
from, and scripted states for rules that random rollouts rarely reach.

Expected values come from Gymnax's source (``gymnax/environments/minatar/{asterix,freeway}.py``,
1.0.1): spawn side ``choice([1, 0])``, gold ``choice([1, 0], p=[1/3, 2/3])``, slot search over
``permutation(arange(8))`` starting at its second element; car speeds ``randint(1, 6)`` and
directions ``choice([-1, 1])``; the ramp and movement timers.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections import Counter

import numpy as np
import pytest
from scipy import stats

from envs.core import TaskVectorEnv
from envs.minatar.asterix import Asterix, free_slot_search
from envs.minatar.freeway import Freeway
from envs.random import BatchRandom

P_MIN = 1e-4  # goodness-of-fit tests fail below this p-value (fixed seeds: deterministic)


def binomial_ok(successes: int, trials: int, p: float) -> bool:
    return stats.binomtest(successes, trials, p).pvalue > P_MIN


def chisquare_ok(counts: np.ndarray, probs: np.ndarray) -> bool:
    counts = np.asarray(counts, float)
    return stats.chisquare(counts, probs / probs.sum() * counts.sum()).pvalue > P_MIN


# ---- Asterix ----------------------------------------------------------------------------


def asterix_states(task: Asterix, n: int, **fields) -> object:
    state = task.reset(BatchRandom(0, n))
    return dataclasses.replace(state, **{k: np.broadcast_to(np.asarray(v), getattr(state, k).shape).astype(
        getattr(state, k).dtype).copy() for k, v in fields.items()})


def entity(x: int, row: int, lr: int, gold: int, occupied: int = 1) -> list[int]:
    return [x, row + 1, lr, gold, occupied]


def gymnax_slot_search(occupied: list[int], order: tuple[int, ...]) -> tuple[int, int]:
    """A line-by-line transcription of Gymnax's ``while_sample_slots`` (a while loop)."""
    perm_entities = [occupied[i] for i in order]
    val = [0, 0]
    while val[0] < 7 and val[1] == 0:
        val[0] += 1
        val[1] = int(perm_entities[val[0]] == 0)
    return order[val[0]], val[1]


PERMUTATIONS = np.array(list(itertools.permutations(range(8))), np.int32)
PATTERNS = [
    [0] * 8,
    [1, 0, 1, 1, 0, 1, 0, 0],
    [1, 1, 1, 0, 1, 1, 1, 1],  # one free row: a 1/8 chance it is skipped
    [1] * 8,
]


@pytest.mark.parametrize("occupied", PATTERNS)
def test_slot_search_matches_gymnax_while_loop_on_every_permutation(occupied):
    # The port takes the order as ranks, argsort(order) (the inverse permutation).
    slot, found = free_slot_search(np.tile(occupied, (len(PERMUTATIONS), 1)), np.argsort(PERMUTATIONS, axis=1))
    expected = np.array([gymnax_slot_search(occupied, tuple(p)) for p in PERMUTATIONS])
    np.testing.assert_array_equal(slot, expected[:, 0])
    np.testing.assert_array_equal(found, expected[:, 1].astype(bool))


def spawn_once(task: Asterix, n: int, rows: list[list[int]], seed: int):
    """Step ``n`` envs whose spawn timer has run out, with entities frozen (move_timer 3) and
    the player in the middle, away from every spawn cell."""
    ents = np.array(rows, np.int32) if rows else np.zeros((8, 5), np.int32)
    state = asterix_states(task, n, spawn_timer=0, move_timer=3, entities=ents, player_x=5, player_y=5)
    noise = task.sample_noise(BatchRandom(seed, n))
    nxt, reward, terminated = task.step(state, np.zeros(n, np.int64), noise)
    assert not terminated.any() and not reward.any()
    return state, nxt


def test_spawn_side_is_even_and_gold_one_third_into_a_uniform_empty_row():
    task, n = Asterix(), 40_000
    _, nxt = spawn_once(task, n, [], seed=1)
    e = nxt.entities
    assert (e[..., 4].sum(axis=1) == 1).all(), "one entity per spawn"
    row = e[..., 4].argmax(axis=1)
    new = e[np.arange(n), row]
    np.testing.assert_array_equal(new[:, 1], row + 1)
    # lr = 1 enters at column 0 moving right, lr = 0 at column 9 moving left.
    np.testing.assert_array_equal(new[:, 0], (1 - new[:, 2]) * 9)
    assert binomial_ok(int(new[:, 2].sum()), n, 0.5)
    assert binomial_ok(int(new[:, 3].sum()), n, 1 / 3)
    assert chisquare_ok(np.bincount(row, minlength=8), np.ones(8))
    # Side and gold are independent.
    joint = np.bincount(2 * new[:, 2] + new[:, 3], minlength=4)
    assert chisquare_ok(joint, np.array([2 / 3, 1 / 3, 2 / 3, 1 / 3]) / 2)


@pytest.mark.parametrize("occupied", PATTERNS[1:])
def test_spawn_row_follows_gymnax_search_over_uniform_permutations(occupied):
    """The outcome (row written, whether it counts as occupied) has the distribution of
    Gymnax's search over a uniform permutation, enumerated exactly here."""
    exact = Counter(gymnax_slot_search(occupied, tuple(p)) for p in PERMUTATIONS)
    outcomes = sorted(exact)
    task, n = Asterix(), 40_000
    rows = [entity(3, r, 1, 0, occ) if occ else [0] * 5 for r, occ in enumerate(occupied)]
    before, nxt = spawn_once(task, n, rows, seed=2)
    changed = (nxt.entities != before.entities).any(axis=2)
    assert (changed.sum(axis=1) == 1).all()
    slot = changed.argmax(axis=1)
    found = nxt.entities[np.arange(n), slot, 4]
    counts = Counter(zip(slot.tolist(), found.tolist(), strict=True))
    assert set(counts) <= set(outcomes)
    assert chisquare_ok(np.array([counts[o] for o in outcomes]), np.array([exact[o] for o in outcomes], float))


def test_spawn_into_full_rows_deletes_a_live_entity_as_gymnax_does():
    # Spec check (hand-built Gymnax state): 8 rows full -> 7 after the spawn, for every key.
    task, n = Asterix(), 2000
    rows = [entity(3, r, 1, 0) for r in range(8)]
    _, nxt = spawn_once(task, n, rows, seed=3)
    assert (nxt.entities[..., 4].sum(axis=1) == 7).all()
    # 7 full and one free: the free row is used unless it comes first in the order (1/8).
    rows[5] = [0] * 5
    _, nxt = spawn_once(task, n, rows, seed=4)
    count = nxt.entities[..., 4].sum(axis=1)
    assert set(np.unique(count)) == {6, 8}
    assert binomial_ok(int((count == 6).sum()), n, 1 / 8)


def test_ramping_schedule_every_ramp_interval_plus_two_frames():
    """Empty screen (entities cleared before every frame): spawn_speed drops by 1 at frames
    102, 204, ... down to 1, move_speed on every other ramp (ramp_index odd) down to 1, and
    ramping stops once both are 1 (ramp 9 at frame 918)."""
    task = Asterix()
    state = task.reset(BatchRandom(0, 1))
    spawn_speed, move_speed = [], []
    for _ in range(1000):
        state = dataclasses.replace(state, entities=np.zeros_like(state.entities))
        state, _, _ = task.step(state, np.zeros(1, np.int64), task.sample_noise(BatchRandom(0, 1)))
        spawn_speed.append(int(state.spawn_speed[0]))
        move_speed.append(int(state.move_speed[0]))
    frames = np.arange(1, 1001)
    ramps = np.minimum(frames // 102, 9)
    np.testing.assert_array_equal(spawn_speed, 10 - ramps)
    np.testing.assert_array_equal(move_speed, 5 - (ramps // 2))
    assert int(state.ramp_index[0]) == 9


def test_ramping_lowers_move_speed_to_zero_and_entities_freeze():
    """Gymnax lowers move_speed whenever it is non-zero (MinAtar: > 1): from 2 it reaches 0
    at the 4th ramp while spawn_speed is still > 1, and then nothing moves again."""
    task = Asterix(ramp_interval=4, init_move_interval=2)
    state = task.reset(BatchRandom(0, 1))
    for _ in range(4 * 6):
        state = dataclasses.replace(state, entities=np.zeros_like(state.entities))
        state, _, _ = task.step(state, np.zeros(1, np.int64), task.sample_noise(BatchRandom(0, 1)))
    assert int(state.move_speed[0]) == 0 and int(state.ramp_index[0]) == 4
    ents = np.zeros((1, 8, 5), np.int32)
    ents[0, 2] = entity(4, 2, 1, 0)
    state = dataclasses.replace(state, entities=ents, spawn_timer=np.full(1, 999, np.int32),
                                player_y=np.full(1, 1, np.int32))
    for frames in (5, 30):  # a move already counting down may still happen once
        for _ in range(frames):
            state, _, _ = task.step(state, np.zeros(1, np.int64), task.sample_noise(BatchRandom(0, 1)))
        if frames == 5:
            x = int(state.entities[0, 2, 0])
    assert state.entities[0, 2, 0] == x and state.entities[0, 2, 4] == 1 and state.move_timer[0] < 0


def test_no_ramping_keeps_speeds_and_ramp_timer():
    task = Asterix(ramping=False)
    state = task.reset(BatchRandom(0, 1))
    for _ in range(500):
        state = dataclasses.replace(state, entities=np.zeros_like(state.entities))
        state, _, _ = task.step(state, np.zeros(1, np.int64), task.sample_noise(BatchRandom(0, 1)))
    assert (int(state.spawn_speed[0]), int(state.move_speed[0])) == (10, 5)
    assert (int(state.ramp_timer[0]), int(state.ramp_index[0])) == (100, 0)


def test_gold_pays_and_enemy_ends_before_and_after_moving():
    task = Asterix()
    no_spawn = {"spawn_timer": 7, "player_x": 5, "player_y": 3}
    cases = [
        # (entity, move_timer, action, reward, terminated, entity left)
        (entity(5, 2, 1, 1), 3, 0, 1.0, False, False),  # gold on the player's cell
        (entity(4, 2, 1, 1), 0, 0, 1.0, False, False),  # gold moves onto the player
        (entity(4, 2, 1, 1), 3, 0, 0.0, False, True),  # gold does not move this frame
        (entity(6, 2, 0, 0), 0, 0, 0.0, True, True),  # enemy moves onto the player
        (entity(4, 2, 1, 0), 3, 1, 0.0, True, True),  # player steps left onto an enemy
        (entity(4, 2, 1, 0), 3, 3, 0.0, False, True),  # player steps right, away from it
        (entity(6, 2, 1, 0), 0, 0, 0.0, False, True),  # enemy moves away from the player
        (entity(5, 1, 1, 0), 3, 2, 0.0, True, True),  # player walks up into an enemy
        (entity(5, 3, 1, 0), 3, 4, 0.0, True, True),  # ... or down into one
    ]
    for ent, move_timer, action, reward, terminated, left in cases:
        ents = np.zeros((1, 8, 5), np.int32)
        row = ent[1] - 1
        ents[0, row] = ent
        state = asterix_states(task, 1, entities=ents, move_timer=move_timer, **no_spawn)
        nxt, r, term = task.step(state, np.array([action]), task.sample_noise(BatchRandom(0, 1)))
        assert (r[0], bool(term[0]), bool(nxt.entities[0, row, 4])) == (reward, terminated, left), (ent, action)
        assert bool(nxt.terminal[0]) == terminated


def test_asterix_observation_channels_and_trails():
    task = Asterix()
    ents = np.zeros((1, 8, 5), np.int32)
    ents[0, 0] = entity(0, 0, 1, 0)  # enemy at the left edge moving right: trail off-screen
    ents[0, 1] = entity(9, 1, 0, 1)  # gold at the right edge moving left: trail off-screen
    ents[0, 2] = entity(4, 2, 1, 1)  # gold moving right: trail at column 3
    ents[0, 3] = entity(4, 3, 0, 0)  # enemy moving left: trail at column 5
    ents[0, 4] = entity(7, 4, 1, 1, occupied=0)  # unoccupied: not drawn
    state = asterix_states(task, 1, entities=ents, player_x=2, player_y=8)
    obs = task.observe(state)[0]
    assert obs.shape == (10, 10, 4) and obs.dtype == np.float32
    expected = np.zeros((10, 10, 4), np.float32)
    expected[8, 2, 0] = 1
    expected[1, 0, 1] = 1
    expected[2, 9, 3] = 1
    expected[3, 4, 3] = expected[3, 3, 2] = 1
    expected[4, 4, 1] = expected[4, 5, 2] = 1
    np.testing.assert_array_equal(obs, expected)


def test_asterix_truncates_at_1000_and_0_0_x_reports_it_as_done():
    for compat in ("1.0.1", "0.0.x"):
        task = Asterix(gymnax_compat=compat)
        state = asterix_states(task, 1, time=999, spawn_timer=5)
        nxt, _, term = task.step(state, np.zeros(1, np.int64), task.sample_noise(BatchRandom(0, 1)))
        flags = task.flags(term, task.truncated(nxt))
        assert (bool(flags[0][0]), bool(flags[1][0])) == ((False, True) if compat == "1.0.1" else (True, False))


def test_asterix_parameters_are_validated():
    for bad in ({"init_spawn_speed": 0}, {"init_move_interval": -1}, {"ramp_interval": -1},
                {"ramp_interval": 2.5}, {"ramping": 1}, {"use_minimal_action_set": "yes"}):
        name = next(iter(bad))
        with pytest.raises(ValueError, match=name):
            Asterix(**bad)
    assert Asterix(use_minimal_action_set=False).num_actions == 6


# ---- Freeway ----------------------------------------------------------------------------


def freeway_states(task: Freeway, n: int, **fields) -> object:
    state = task.reset(BatchRandom(0, n))
    return dataclasses.replace(state, **{k: np.broadcast_to(np.asarray(v), getattr(state, k).shape).astype(
        getattr(state, k).dtype).copy() for k, v in fields.items()})


def test_car_speed_and_direction_draws_are_uniform_and_independent():
    task, n = Freeway(), 20_000
    noise = task.sample_noise(BatchRandom(5, n))
    speeds, directions = noise.speeds, noise.directions
    assert set(np.unique(speeds)) == {1, 2, 3, 4, 5} and set(np.unique(directions)) == {-1, 1}
    for car in range(8):
        assert chisquare_ok(np.bincount(speeds[:, car], minlength=6)[1:], np.ones(5))
        assert binomial_ok(int((directions[:, car] == 1).sum()), n, 0.5)
    # Pairs of cars and speed x direction: uniform on the product (independence).
    pair = (speeds[:, 0] - 1) * 5 + (speeds[:, 1] - 1)
    assert chisquare_ok(np.bincount(pair, minlength=25), np.ones(25))
    joint = (speeds[:, 3] - 1) * 2 + (directions[:, 3] > 0)
    assert chisquare_ok(np.bincount(joint, minlength=10), np.ones(10))
    assert chisquare_ok(np.bincount(((directions[:, :4] > 0) * [1, 2, 4, 8]).sum(1), minlength=16), np.ones(16))


def test_reset_places_cars_at_column_0_with_uniform_speeds():
    task, n = Freeway(), 20_000
    state = task.reset(BatchRandom(6, n))
    cars = state.cars
    assert (cars[..., 0] == 0).all() and (cars[..., 1] == np.arange(1, 9)).all()
    np.testing.assert_array_equal(cars[..., 2], np.abs(cars[..., 3]))
    assert chisquare_ok(np.bincount(np.abs(cars[..., 3]).ravel(), minlength=6)[1:], np.ones(5))
    assert binomial_ok(int((cars[..., 3] > 0).sum()), cars[..., 3].size, 0.5)
    assert (state.pos == 9).all() and (state.move_timer == 3).all() and (state.time == 0).all()


def test_crossing_pays_and_redraws_every_car_from_the_distribution():
    task, n = Freeway(), 20_000
    cars = np.zeros((8, 4), np.int32)
    cars[:, 1] = np.arange(1, 9)
    cars[:, 0] = 7  # nowhere near column 4
    cars[:, 2] = 3
    cars[:, 3] = -3
    state = freeway_states(task, n, pos=1, move_timer=0, cars=cars)
    noise = task.sample_noise(BatchRandom(7, n))
    nxt, reward, terminated = task.step(state, np.ones(n, np.int64), noise)  # up
    assert (reward == 1).all() and not terminated.any() and (nxt.pos == 9).all()
    assert (nxt.move_timer == 2).all()
    # Redrawn on the crossing frame, then stepped: the countdown restarts at |speed| and runs.
    speed = nxt.cars[..., 3]
    np.testing.assert_array_equal(speed, noise.speeds * noise.directions)
    np.testing.assert_array_equal(nxt.cars[..., 2], np.abs(speed) - 1)
    assert (nxt.cars[..., 0] == 7).all()
    assert chisquare_ok(np.bincount(np.abs(speed).ravel(), minlength=6)[1:], np.ones(5))
    assert binomial_ok(int((speed > 0).sum()), speed.size, 0.5)
    # Without a crossing the draws are ignored.
    state = freeway_states(task, n, pos=5, move_timer=0, cars=cars)
    nxt, reward, _ = task.step(state, np.ones(n, np.int64), noise)
    assert not reward.any() and (nxt.cars[..., 3] == -3).all()


def test_always_up_on_an_empty_road_crosses_on_frame_28_then_every_27():
    # First move on frame 4 (reset timer 3), then one row every 3 frames: 9 rows by frame 28;
    # after a crossing the timer is already running, so the next 9 rows take 27 frames.
    task = Freeway()
    cars = np.zeros((8, 4), np.int32)
    cars[:, 1] = np.arange(1, 9)
    cars[:, 2] = 10_000  # parked at column 0
    cars[:, 3] = 5
    state = freeway_states(task, 1, cars=cars)
    rewards = []
    for _ in range(84):
        state, r, _ = task.step(state, np.ones(1, np.int64), task.sample_noise(BatchRandom(0, 1)))
        rewards.append(r[0])
        state = dataclasses.replace(state, cars=cars.copy()[None])
    assert np.flatnonzero(rewards).tolist() == [27, 54, 81]


def test_cars_move_every_speed_frames_wrap_and_send_the_chicken_back():
    task = Freeway()
    cars = np.zeros((1, 8, 4), np.int32)
    cars[0, :, 1] = np.arange(1, 9)
    cars[0, :, 0] = [9, 0, 3, 5, 0, 0, 0, 0]
    cars[0, :, 2] = [0, 0, 0, 0, 9, 9, 9, 9]
    cars[0, :, 3] = [1, -2, 1, -1, 5, 5, 5, 5]
    state = freeway_states(task, 1, cars=cars, pos=3, move_timer=2)
    nxt, _, _ = task.step(state, np.zeros(1, np.int64), task.sample_noise(BatchRandom(0, 1)))
    np.testing.assert_array_equal(nxt.cars[0, :4, 0], [0, 9, 4, 4])  # wraps, and two cars reach column 4
    np.testing.assert_array_equal(nxt.cars[0, :, 2], [1, 2, 1, 1, 8, 8, 8, 8])
    assert nxt.pos[0] == 9  # the car in lane 3 (row 3) drove into the chicken
    state = freeway_states(task, 1, cars=cars, pos=2, move_timer=2)
    nxt, _, _ = task.step(state, np.zeros(1, np.int64), task.sample_noise(BatchRandom(0, 1)))
    assert nxt.pos[0] == 2  # lane 2's car is at column 0 -> 9: no hit
    # A car standing on the chicken's cell (not moving this frame) also sends it back.
    cars[0, 5, 0] = 4
    state = freeway_states(task, 1, cars=cars, pos=6, move_timer=2)
    nxt, _, _ = task.step(state, np.zeros(1, np.int64), task.sample_noise(BatchRandom(0, 1)))
    assert nxt.pos[0] == 9


def test_freeway_observation_channels_and_wrapped_trails():
    task = Freeway()
    cars = np.zeros((1, 8, 4), np.int32)
    cars[0, :, 1] = np.arange(1, 9)
    cars[0, :, 0] = [0, 9, 4, 2, 3, 4, 5, 6]
    cars[0, :, 3] = [1, -1, 2, -3, 4, -5, 5, 1]
    cars[0, :, 2] = np.abs(cars[0, :, 3])
    state = freeway_states(task, 1, cars=cars, pos=7)
    obs = task.observe(state)[0]
    assert obs.shape == (10, 10, 7) and obs.dtype == np.float32
    expected = np.zeros((10, 10, 7), np.float32)
    expected[7, 4, 0] = 1
    for car, (x, s) in enumerate(zip(cars[0, :, 0], cars[0, :, 3], strict=True)):
        expected[car + 1, x, 1] = 1
        expected[car + 1, (x - 1) % 10 if s > 0 else (x + 1) % 10, 1 + abs(s)] = 1
    np.testing.assert_array_equal(obs, expected)
    assert expected[1, 9, 2] == 1 and expected[2, 0, 2] == 1  # the two wrapped trails


def test_freeway_never_terminates_and_truncates_at_2500():
    env = TaskVectorEnv(Freeway(), 3)
    env.reset(seed=0)
    ups = np.ones(3, np.int64)
    for t in range(1, 2501):
        _, reward, terminated, truncated, _ = env.step(ups)
        assert not terminated.any()
        assert truncated.all() == (t == 2500), t
    assert (env.state.time == 0).all()


def test_freeway_0_0_x_reports_the_time_limit_as_done_and_in_terminal():
    for compat, flags in (("1.0.1", (False, True)), ("0.0.x", (True, False))):
        task = Freeway(gymnax_compat=compat)
        state = freeway_states(task, 1, time=2499)
        nxt, _, term = task.step(state, np.zeros(1, np.int64), task.sample_noise(BatchRandom(0, 1)))
        got = task.flags(term, task.truncated(nxt))
        assert (bool(got[0][0]), bool(got[1][0])) == flags
        # Gymnax 0.0.x stores its is_terminal (the time limit) in the state; 1.0.1 stores False.
        assert bool(nxt.terminal[0]) == (compat == "0.0.x")


def test_freeway_parameters_are_validated():
    for bad in ({"player_speed": -1}, {"player_speed": 1.5}, {"use_minimal_action_set": 0}):
        name = next(iter(bad))
        with pytest.raises(ValueError, match=name):
            Freeway(**bad)
    assert Freeway(use_minimal_action_set=False).num_actions == 6
