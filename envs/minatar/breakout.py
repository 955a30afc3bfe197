"""Breakout-MinAtar (Young & Tian 2019) as Gymnax writes it.

The paddle sits on the bottom row; a ball travels along diagonals, bouncing off the side walls,
the ceiling, bricks (+1 each) and the paddle. Three rows of bricks start on rows 1-3 and are put
back when the ball reaches the bottom row with none left. The episode ends when the ball reaches
the bottom row without meeting the paddle. Channels: 0 paddle, 1 ball, 2 trail (the ball's
previous cell), 3 bricks. Minimal actions [n, l, r] are MinAtar's codes [0, 1, 3]. No sticky
actions and no difficulty ramping (as in Gymnax); the only randomness is the ball's start side.

Gymnax source: ``gymnax/environments/minatar/breakout.py`` (1.0.1; 0.0.8 has the same rules,
except that its ``terminal`` state flag also holds the time limit).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from envs.core import Task, require_positive
from envs.random import BatchRandom

# MinAtar's full action set is [n, l, u, r, d, f]; Breakout uses l (1) and r (3).
FULL_ACTION_SET = np.array([0, 1, 2, 3, 4, 5])
MINIMAL_ACTION_SET = np.array([0, 1, 3])
LEFT, RIGHT = 1, 3

# Ball directions 0..3 = up-left, up-right, down-right, down-left. MinAtar's bounce tables
# ([1, 0, 3, 2] off a side wall, [3, 2, 1, 0] off the ceiling, a brick or the paddle where it
# was, [2, 3, 0, 1] off the paddle where it moved to) each reverse the horizontal and/or the
# vertical heading, so a frame's bounces compose into one lookup:
# BOUNCE[dir, reverse_x, reverse_y], used flat as BOUNCE_FLAT[4 * dir + 2 * reverse_x + reverse_y].
DIR_DX = np.array([-1, 1, 1, -1], np.int32)
DIR_DY = np.array([-1, -1, 1, 1], np.int32)
BOUNCE = np.array([[[0, 3], [1, 2]], [[1, 2], [0, 3]], [[2, 1], [3, 0]], [[3, 0], [2, 1]]], np.int32)
BOUNCE_FLAT = BOUNCE.reshape(16)
# CLAMP[x + 1] for x in -1..10: the column the ball can occupy.
CLAMP = np.clip(np.arange(-1, 11), 0, 9).astype(np.int32)
# PADDLE_AFTER[code, pos]: the paddle's column after MinAtar action `code` (walls stop it).
PADDLE_AFTER = np.tile(np.arange(10), (6, 1)).astype(np.int32)
PADDLE_AFTER[LEFT] = np.maximum(np.arange(10) - 1, 0)
PADDLE_AFTER[RIGHT] = np.minimum(np.arange(10) + 1, 9)

_ONES = np.ones(100, np.float32)

# (y, x) of each side the ball can start from, and its direction (down, away from the wall).
START_X = np.array([0, 9])
START_DIR = np.array([2, 3])
START_Y = 3


@dataclasses.dataclass(frozen=True)
class Params:
    max_steps_in_episode: int = 1000
    # Gymnax's constructor option: False gives MinAtar's full six-action set.
    use_minimal_action_set: bool = True


@dataclasses.dataclass(frozen=True)
class State:
    ball_y: np.ndarray  # int32 (n,)
    ball_x: np.ndarray  # int32 (n,)
    ball_dir: np.ndarray  # int32 (n,)
    pos: np.ndarray  # int32 (n,), paddle column
    brick_map: np.ndarray  # float32 (n, 10, 10), 0/1
    strike: np.ndarray  # bool (n,): the ball was inside a brick cell last frame
    last_y: np.ndarray  # int32 (n,)
    last_x: np.ndarray  # int32 (n,)
    time: np.ndarray  # int32 (n,)
    terminal: np.ndarray  # bool (n,)


def initial_bricks(n: int) -> np.ndarray:
    bricks = np.zeros((n, 10, 10), np.float32)
    bricks[:, 1:4, :] = 1
    return bricks


class Breakout(Task):
    gymnax_id = "Breakout-MinAtar"
    Params = Params
    State = State
    num_actions = 3
    observation_shape = (10, 10, 4)
    observation_low = 0.0
    observation_high = 1.0
    binary_observation = True

    def __init__(self, gymnax_compat: str = "1.0.1", **params: Any):
        super().__init__(gymnax_compat, **params)
        self.action_set = MINIMAL_ACTION_SET if self.params.use_minimal_action_set else FULL_ACTION_SET
        self.num_actions = len(self.action_set)
        # Gymnax 0.0.x wrote `terminal = natural end or time limit` into the state.
        self.time_limit_in_terminal = self.gymnax_compat == "0.0.x"

    def check_params(self) -> None:
        p = self.params
        if isinstance(p.max_steps_in_episode, bool) or not isinstance(p.max_steps_in_episode, (int, np.integer)):
            raise ValueError(
                f"{self.gymnax_id}: max_steps_in_episode must be a positive integer, "
                f"got {p.max_steps_in_episode!r}"
            )
        require_positive(self.gymnax_id, "max_steps_in_episode", p.max_steps_in_episode)
        if not isinstance(p.use_minimal_action_set, (bool, np.bool_)):
            raise ValueError(
                f"{self.gymnax_id}: use_minimal_action_set must be True or False, "
                f"got {p.use_minimal_action_set!r}"
            )

    def reset(self, rng: BatchRandom) -> State:
        n = rng.num_envs
        side = rng.integers(2)  # Gymnax: jax.random.choice(key, [0, 1])
        ball_x = START_X[side].astype(np.int32)
        ball_y = np.full(n, START_Y, np.int32)
        return State(
            ball_y=ball_y,
            ball_x=ball_x,
            ball_dir=START_DIR[side].astype(np.int32),
            pos=np.full(n, 4, np.int32),
            brick_map=initial_bricks(n),
            strike=np.zeros(n, bool),
            last_y=ball_y.copy(),
            last_x=ball_x.copy(),
            time=np.zeros(n, np.int32),
            terminal=np.zeros(n, bool),
        )

    def step(self, state: State, action: np.ndarray, noise: None) -> tuple[State, np.ndarray, np.ndarray]:
        n = len(action)
        envs = np.arange(n)
        # The paddle moves first; the ball then tests against both paddle positions.
        pos = PADDLE_AFTER[self.action_set[action], state.pos]
        last_x, last_y = state.ball_x, state.ball_y
        heading_x, heading_y = DIR_DX[state.ball_dir], DIR_DY[state.ball_dir]

        # Side walls: clamp the column and reverse horizontally.
        aim_x = state.ball_x + heading_x
        new_x = CLAMP[aim_x + 1]
        side_wall = aim_x != new_x

        # MinAtar's chain: if ceiling / elif brick / elif bottom row.
        new_y = state.ball_y + heading_y
        ceiling = new_y < 0
        new_y = np.maximum(new_y, 0)

        # Brick: only the first frame inside a brick cell breaks it (the `strike` debounce).
        cell = np.minimum(new_y, 9) * 10 + new_x  # Gymnax's gather clamps out-of-range rows
        bricks = state.brick_map.reshape(n, 100)
        strike_toggle = ~ceiling & (bricks[envs, cell] == 1)
        hit = strike_toggle & ~state.strike
        bricks = bricks.copy()
        bricks[envs[hit], cell[hit]] = 0

        # Bottom row: refill the bricks if none are left, then bounce off the paddle where it
        # was (straight back) or where it moved to (sideways), else the ball is lost.
        bottom = ~strike_toggle & (new_y == 9)
        at_bottom = envs[bottom]
        refill = at_bottom[bricks[at_bottom] @ _ONES == 0]  # a matvec: faster than any(axis=1)
        bricks.reshape(n, 10, 10)[refill, 1:4, :] = 1
        paddle_was_there = bottom & (state.ball_x == pos)
        paddle_moved_there = bottom & ~paddle_was_there & (new_x == pos)
        terminated = bottom & ~paddle_was_there & ~paddle_moved_there

        # A bounce off a brick or the paddle puts the ball back on the row it came from.
        back = hit | paddle_was_there | paddle_moved_there
        new_y = np.where(back, last_y, new_y)
        reverse_x, reverse_y = side_wall ^ paddle_moved_there, ceiling | back
        ball_dir = BOUNCE_FLAT[4 * state.ball_dir + 2 * reverse_x + reverse_y]

        time = state.time + np.int32(1)
        terminal = terminated
        if self.time_limit_in_terminal:
            terminal = terminated | (time >= self.params.max_steps_in_episode)
        next_state = State(
            ball_y=new_y.astype(np.int32, copy=False),
            ball_x=new_x.astype(np.int32, copy=False),
            ball_dir=ball_dir,
            pos=pos,
            brick_map=bricks.reshape(n, 10, 10),
            strike=strike_toggle,
            last_y=last_y,
            last_x=last_x,
            time=time,
            terminal=terminal,
        )
        return next_state, hit.astype(np.float32), terminated

    def observe(self, state: State) -> np.ndarray:
        n = len(state.pos)
        obs = np.zeros((n, 100, 4), np.float32)
        obs[:, :, 3] = state.brick_map.reshape(n, 100)
        flat = obs.reshape(-1)
        first = np.arange(0, 400 * n, 400)  # each env's first element
        flat[first + (90 + state.pos) * 4] = 1
        flat[first + (state.ball_y * 10 + state.ball_x) * 4 + 1] = 1
        flat[first + (state.last_y * 10 + state.last_x) * 4 + 2] = 1
        return obs.reshape(n, 10, 10, 4)
