"""SpaceInvaders-MinAtar (Young & Tian 2019) as Gymnax writes it.

The cannon moves along the bottom row and fires bullets upward (one per ``shot_cool_down``
frames). A wave of aliens marches sideways, one column every ``alien_move_timer`` frames (the
fewer aliens, the faster), and down one row and back when it meets a wall; every
``enemy_shot_interval`` frames the alien nearest the cannon fires. +1 per alien shot. A cleared
wave is replaced by a new one, one frame faster to move (``enemy_move_interval`` down to 6:
MinAtar's difficulty ramping, kept in the state as in Gymnax). The episode ends when an enemy
bullet or an alien reaches the cannon, or an alien on the bottom row meets a wall. Channels:
0 cannon, 1 alien, 2 alien moving left, 3 alien moving right, 4 friendly bullet, 5 enemy bullet.
Minimal actions [n, l, r, f] are MinAtar's codes [0, 1, 3, 5]. No randomness at all.

Gymnax source: ``gymnax/environments/minatar/space_invaders.py`` (1.0.1). ``gymnax_compat="0.0.x"``
keeps two rules of Gymnax 0.0.6-1.0.0: a first wave of 28 aliens (columns 2-8; later waves have
24, columns 2-7) and the enemy-bullet hit tested at the cannon's column *before* it moved; its
``terminal`` state flag also holds the time limit.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from envs.core import Task
from envs.random import BatchRandom

FULL_ACTION_SET = np.array([0, 1, 2, 3, 4, 5])
MINIMAL_ACTION_SET = np.array([0, 1, 3, 5])
LEFT, RIGHT, FIRE = 1, 3, 5

COLUMNS = np.arange(10)
ROWS = np.arange(10)
# CANNON_AFTER[code, pos]: the cannon's column after MinAtar action `code` (walls stop it).
CANNON_AFTER = np.tile(COLUMNS, (6, 1)).astype(np.int32)
CANNON_AFTER[LEFT] = np.maximum(COLUMNS - 1, 0)
CANNON_AFTER[RIGHT] = np.minimum(COLUMNS + 1, 9)
# SHOOTER_RANK[pos, column]: Gymnax's search order for the shooting alien, nearest column to
# the cannon first, ties to the lower column (a stable argsort of |column - pos|).
SHOOTER_RANK = np.abs(COLUMNS[None] - COLUMNS[:, None]) * 10 + COLUMNS[None]
_ONES = np.ones(100, np.float32)
# Ramping makes waves faster only while `enemy_move_interval > 6` (MinAtar).
FASTEST_MOVE_INTERVAL = 6


@dataclasses.dataclass(frozen=True)
class Params:
    shot_cool_down: int = 5
    enemy_move_interval: int = 12
    enemy_shot_interval: int = 10
    max_steps_in_episode: int = 1000
    # Gymnax's constructor option: False gives MinAtar's full six-action set.
    use_minimal_action_set: bool = True


@dataclasses.dataclass(frozen=True)
class State:
    pos: np.ndarray  # int32 (n,), cannon column
    f_bullet_map: np.ndarray  # float32 (n, 10, 10), 0/1
    e_bullet_map: np.ndarray  # float32 (n, 10, 10), 0/1
    alien_map: np.ndarray  # float32 (n, 10, 10), 0/1
    alien_dir: np.ndarray  # int32 (n,), -1 left / +1 right
    enemy_move_interval: np.ndarray  # int32 (n,), ramps down per cleared wave
    alien_move_timer: np.ndarray  # int32 (n,)
    alien_shot_timer: np.ndarray  # int32 (n,)
    ramp_index: np.ndarray  # int32 (n,), waves that made the next one faster
    shot_timer: np.ndarray  # int32 (n,), cannon cool-down
    ramping: np.ndarray  # bool (n,), always True (Gymnax keeps it in the state)
    time: np.ndarray  # int32 (n,)
    terminal: np.ndarray  # bool (n,)


def wave(n: int, last_column: int) -> np.ndarray:
    """A wave of aliens on rows 0-3, columns 2..last_column - 1."""
    aliens = np.zeros((n, 10, 10), np.float32)
    aliens[:, 0:4, 2:last_column] = 1
    return aliens


def count(maps: np.ndarray) -> np.ndarray:
    """Occupied cells per env of 0/1 maps (m, 10, 10), as float32. A matrix-vector product:
    several times faster than a row sum over 100-cell rows, and exact for integer counts."""
    return maps.reshape(len(maps), 100) @ _ONES


def move_bullets(f_bullet_map: np.ndarray, e_bullet_map: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Friendly bullets one row up, enemy bullets one row down; those leaving the screen go
    (Gymnax: a roll with the wrapped row zeroed). One contiguous shift of the whole batch by
    a row: the rows it carries across envs are the ones zeroed."""
    f_moved = np.empty_like(f_bullet_map)
    f_moved.reshape(-1)[:-10] = f_bullet_map.reshape(-1)[10:]
    f_moved[:, 9] = 0
    e_moved = np.empty_like(e_bullet_map)
    e_moved.reshape(-1)[10:] = e_bullet_map.reshape(-1)[:-10]
    e_moved[:, 0] = 0
    return f_moved, e_moved


def _roll_permutation(shift: int, axis: int) -> np.ndarray:
    cells = np.arange(100).reshape(10, 10)
    return np.roll(cells, shift, axis=axis).ravel()


# Where each cell of a 10x10 map comes from after a march step: one column left, one column
# right, one row down. Gymnax rolls the map, so what leaves one edge enters at the other.
MARCH_LEFT, MARCH_RIGHT, MARCH_DOWN = 0, 1, 2
MARCH_SOURCE = np.stack([_roll_permutation(-1, 1), _roll_permutation(1, 1), _roll_permutation(1, 0)])


def march(aliens: np.ndarray, alien_dir: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One alien move of the envs given: sideways, or down a row and turned round when an
    alien meets the wall it heads for. Returns the aliens, their direction and whether a wall
    was met."""
    wall = ((aliens[:, :, 0].any(axis=1) & (alien_dir < 0))
            | (aliens[:, :, 9].any(axis=1) & (alien_dir > 0)))
    alien_dir = np.where(wall, -alien_dir, alien_dir).astype(np.int32)
    move = np.where(wall, MARCH_DOWN, np.where(alien_dir > 0, MARCH_RIGHT, MARCH_LEFT))
    source = MARCH_SOURCE[move] + (np.arange(len(move)) * 100)[:, None]
    return aliens.reshape(-1)[source].reshape(aliens.shape), alien_dir, wall


def nearest_alien(aliens: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The shooter of each env given: in the occupied column nearest the cannon (ties: the lower
    column), its lowest alien. Returns (exists, row, column)."""
    occupied = aliens.max(axis=1) > 0  # (m, 10) columns
    column = np.where(occupied, SHOOTER_RANK[pos], 1000).argmin(axis=1)
    envs = np.arange(len(pos))
    row = (aliens[envs, :, column] * ROWS).max(axis=1).astype(np.int64)
    return occupied[envs, column], row, column


class SpaceInvaders(Task):
    gymnax_id = "SpaceInvaders-MinAtar"
    Params = Params
    State = State
    num_actions = 4
    observation_shape = (10, 10, 6)
    observation_low = 0.0
    observation_high = 1.0
    binary_observation = True
    deterministic = True

    def __init__(self, gymnax_compat: str = "1.0.1", **params: Any):
        super().__init__(gymnax_compat, **params)
        self.action_set = MINIMAL_ACTION_SET if self.params.use_minimal_action_set else FULL_ACTION_SET
        self.num_actions = len(self.action_set)
        old = self.gymnax_compat == "0.0.x"
        # Gymnax <= 1.0.0: first wave on columns 2-8 (28 aliens); every refill uses 2-7.
        self.first_wave = wave(1, 9 if old else 8)
        self.bullet_hit_at_old_column = old
        self.time_limit_in_terminal = old

    def check_params(self) -> None:
        p = self.params
        for name, least in (("max_steps_in_episode", 1), ("shot_cool_down", 0),
                            ("enemy_move_interval", 1), ("enemy_shot_interval", 1)):
            value = getattr(p, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
                raise ValueError(f"{self.gymnax_id}: {name} must be an integer >= {least}, got {value!r}")
        if not isinstance(p.use_minimal_action_set, (bool, np.bool_)):
            raise ValueError(
                f"{self.gymnax_id}: use_minimal_action_set must be True or False, "
                f"got {p.use_minimal_action_set!r}"
            )

    def reset(self, rng: BatchRandom) -> State:
        n, p = rng.num_envs, self.params

        def full(value, dtype=np.int32):
            return np.full(n, value, dtype)

        return State(
            pos=full(5),
            f_bullet_map=np.zeros((n, 10, 10), np.float32),
            e_bullet_map=np.zeros((n, 10, 10), np.float32),
            alien_map=np.repeat(self.first_wave, n, axis=0),
            alien_dir=full(-1),
            enemy_move_interval=full(p.enemy_move_interval),
            alien_move_timer=full(p.enemy_move_interval),
            alien_shot_timer=full(p.enemy_shot_interval),
            ramp_index=full(0),
            shot_timer=full(0),
            ramping=full(True, bool),
            time=full(0),
            terminal=full(False, bool),
        )

    def step(self, state: State, action: np.ndarray, noise: None) -> tuple[State, np.ndarray, np.ndarray]:
        p = self.params
        n = len(action)
        envs = np.arange(n)
        action = self.action_set[action]

        # Cannon: fire from where it stands (if cooled down), then move.
        fire = (action == FIRE) & (state.shot_timer == 0)
        shot_timer = np.where(fire, np.int32(p.shot_cool_down), state.shot_timer)
        pos = CANNON_AFTER[action, state.pos]

        # Bullets move; the new friendly bullet is already one row up. An enemy bullet on the
        # bottom row hits the cannon.
        f_bullets, e_bullets = move_bullets(state.f_bullet_map, state.e_bullet_map)
        f_bullets[envs[fire], 8, state.pos[fire]] = 1
        hit_column = state.pos if self.bullet_hit_at_old_column else pos
        terminal = state.terminal | (e_bullets[envs, 9, hit_column] != 0)

        # Aliens: an alien on the cannon's cell ends the game, before and after they move.
        terminal |= state.alien_map[envs, 9, pos] != 0
        moves = np.flatnonzero(state.alien_move_timer == 0)
        marching = state.alien_map[moves]
        alien_move_timer = state.alien_move_timer.copy()
        alien_move_timer[moves] = np.minimum(count(marching).astype(np.int32), state.enemy_move_interval[moves])
        alien_dir = state.alien_dir.copy()
        marched, alien_dir[moves], wall = march(marching, alien_dir[moves])
        aliens = state.alien_map.copy()
        aliens[moves] = marched
        # Meeting a wall with an alien on the bottom row ends the game too.
        bottom_at_wall = wall & (marching[:, 9].max(axis=1) > 0)
        terminal[moves] |= bottom_at_wall | (marched[np.arange(len(moves)), 9, pos[moves]] != 0)

        # Every enemy_shot_interval frames the alien nearest the cannon fires (from its cell).
        shooting = state.alien_shot_timer == 0
        shots = np.flatnonzero(shooting)
        alien_shot_timer = np.where(shooting, np.int32(p.enemy_shot_interval), state.alien_shot_timer)
        exists, row, column = nearest_alien(aliens[shots], pos[shots])
        e_bullets[shots[exists], row[exists], column[exists]] = 1

        # A friendly bullet on an alien's cell destroys both.
        kills = aliens * f_bullets
        reward = count(kills)
        aliens -= kills
        f_bullets -= kills

        # Timers, and a new (faster) wave where this one was cleared.
        shot_timer -= shot_timer > 0
        alien_move_timer -= 1
        alien_shot_timer -= 1
        cleared = count(aliens) == 0
        ramp = cleared & (state.enemy_move_interval > FASTEST_MOVE_INTERVAL) & state.ramping
        aliens[cleared, 0:4, 2:8] = 1

        time = state.time + np.int32(1)
        terminated = terminal
        if self.time_limit_in_terminal:
            terminal = terminal | (time >= p.max_steps_in_episode)
        next_state = State(
            pos=pos,
            f_bullet_map=f_bullets,
            e_bullet_map=e_bullets,
            alien_map=aliens,
            alien_dir=alien_dir,
            enemy_move_interval=state.enemy_move_interval - ramp,
            alien_move_timer=alien_move_timer,
            alien_shot_timer=alien_shot_timer,
            ramp_index=state.ramp_index + ramp,
            shot_timer=shot_timer,
            ramping=state.ramping,
            time=time,
            terminal=terminal,
        )
        return next_state, reward, terminated

    def observe(self, state: State) -> np.ndarray:
        n = len(state.pos)
        obs = np.zeros((n, 100, 6), np.float32)
        aliens = state.alien_map.reshape(n, 100)
        obs[:, :, 1] = aliens
        moving_left = (state.alien_dir < 0)[:, None]
        np.copyto(obs[:, :, 2], aliens, where=moving_left)
        np.copyto(obs[:, :, 3], aliens, where=~moving_left)
        obs[:, :, 4] = state.f_bullet_map.reshape(n, 100)
        obs[:, :, 5] = state.e_bullet_map.reshape(n, 100)
        obs.reshape(-1)[np.arange(0, 600 * n, 600) + (90 + state.pos) * 6] = 1
        return obs.reshape(n, 10, 10, 6)
