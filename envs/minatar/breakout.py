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

import numpy as np

from envs.core import Task, require_positive
from envs.random import BatchRandom

# MinAtar's full action set is [n, l, u, r, d, f]; Breakout uses l (1) and r (3).
FULL_ACTION_SET = np.array([0, 1, 2, 3, 4, 5])
MINIMAL_ACTION_SET = np.array([0, 1, 3])
LEFT, RIGHT = 1, 3

# Ball directions 0..3 = up-left, up-right, down-right, down-left.
DIR_DX = np.array([-1, 1, 1, -1])
DIR_DY = np.array([-1, -1, 1, 1])
BOUNCE_X = np.array([1, 0, 3, 2])  # off a side wall
BOUNCE_Y = np.array([3, 2, 1, 0])  # off the ceiling, a brick, or the paddle where it was
BOUNCE_PADDLE_MOVED = np.array([2, 3, 0, 1])  # off the paddle where it moved to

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


def move_paddle(pos: np.ndarray, action: np.ndarray) -> np.ndarray:
    """One column left or right, stopping at the walls."""
    return np.clip(pos - (action == LEFT) + (action == RIGHT), 0, 9).astype(np.int32)


class Breakout(Task):
    gymnax_id = "Breakout-MinAtar"
    Params = Params
    State = State
    num_actions = 3
    observation_shape = (10, 10, 4)
    observation_low = 0.0
    observation_high = 1.0

    def __init__(self, gymnax_compat: str = "1.0.1", **params):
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
        pos = move_paddle(state.pos, self.action_set[action])
        # Copies: the vector env writes reset rows into a stepped state's own arrays in place.
        last_x, last_y = state.ball_x.copy(), state.ball_y.copy()

        ball_dir = state.ball_dir
        new_x = state.ball_x + DIR_DX[ball_dir]
        new_y = state.ball_y + DIR_DY[ball_dir]

        # Side walls: clamp and reflect horizontally.
        side_wall = (new_x < 0) | (new_x > 9)
        new_x = np.clip(new_x, 0, 9)
        ball_dir = np.where(side_wall, BOUNCE_X[ball_dir], ball_dir)

        # MinAtar's chain: if ceiling / elif brick / elif bottom row.
        ceiling = new_y < 0
        new_y = np.maximum(new_y, 0)
        ball_dir = np.where(ceiling, BOUNCE_Y[ball_dir], ball_dir)

        # Brick: only the first frame inside a brick cell breaks it (the `strike` debounce).
        cell = np.minimum(new_y, 9) * 10 + new_x  # Gymnax's gather clamps out-of-range rows
        bricks = state.brick_map.reshape(n, 100)
        strike_toggle = ~ceiling & (bricks[envs, cell] == 1)
        hit = strike_toggle & ~state.strike
        bricks = bricks.copy()
        bricks[envs[hit], cell[hit]] = 0
        new_y = np.where(hit, last_y, new_y)
        ball_dir = np.where(hit, BOUNCE_Y[ball_dir], ball_dir)

        # Bottom row: refill the bricks if none are left, then bounce off the paddle where it
        # was (straight back) or where it moved to (sideways), else the ball is lost.
        bottom = ~strike_toggle & (new_y == 9)
        at_bottom = envs[bottom]
        refill = at_bottom[~bricks[at_bottom].any(axis=1)]
        bricks.reshape(n, 10, 10)[refill, 1:4, :] = 1
        paddle_was_there = bottom & (state.ball_x == pos)
        ball_dir = np.where(paddle_was_there, BOUNCE_Y[ball_dir], ball_dir)
        paddle_moved_there = bottom & ~paddle_was_there & (new_x == pos)
        ball_dir = np.where(paddle_moved_there, BOUNCE_PADDLE_MOVED[ball_dir], ball_dir)
        new_y = np.where(paddle_was_there | paddle_moved_there, last_y, new_y)
        terminated = bottom & ~paddle_was_there & ~paddle_moved_there

        time = state.time + np.int32(1)
        terminal = terminated.copy()
        if self.time_limit_in_terminal:
            terminal |= time >= self.params.max_steps_in_episode
        next_state = State(
            ball_y=new_y.astype(np.int32),
            ball_x=new_x.astype(np.int32),
            ball_dir=ball_dir.astype(np.int32),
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
        flat = obs.reshape(n, 400)
        envs = np.arange(n)
        flat[envs, (90 + state.pos) * 4] = 1
        flat[envs, (state.ball_y * 10 + state.ball_x) * 4 + 1] = 1
        flat[envs, (state.last_y * 10 + state.last_x) * 4 + 2] = 1
        return obs.reshape(n, 10, 10, 4)
