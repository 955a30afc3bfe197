"""Catch (bsuite) as Gymnax writes it: a ball falls from a random column of the top row of a
``rows`` x ``columns`` board, one row per step; the paddle on the bottom row moves left, stays
or moves right (actions 0, 1, 2). When the ball reaches the bottom row (after ``rows - 1``
steps) the episode terminates with +1 if the paddle is under it, else -1; all other rewards
are 0. The observation is a float32 board with a 1 at the ball and at the paddle (Gymnax's
observation space claims int32; its observations are float32).

Gymnax also samples a fresh initial state on every step and uses it instead of the step when
``prev_done`` is set; under autoreset ``prev_done`` is never set at the start of a step, but
the rule is kept (``Noise.ball_x``).

Gymnax source: ``gymnax/environments/bsuite/catch.py`` (1.0.1; 0.0.x has the same rules).
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np

from envs.core import Task
from envs.random import BatchRandom


@dataclasses.dataclass(frozen=True)
class Params:
    rows: int = 10  # Gymnax's constructor arguments
    columns: int = 5
    max_steps_in_episode: int = 1000


@dataclasses.dataclass(frozen=True)
class State:
    ball_x: np.ndarray  # int32 (n,)
    ball_y: np.ndarray  # int32 (n,)
    paddle_x: np.ndarray  # int32 (n,)
    paddle_y: np.ndarray  # int32 (n,)
    prev_done: np.ndarray  # bool (n,): the ball reached the paddle's row
    time: np.ndarray  # int32 (n,)


@dataclasses.dataclass(frozen=True)
class Noise:
    ball_x: np.ndarray  # int32 (n,): the initial ball column Gymnax samples on every step


class Catch(Task):
    gymnax_id = "Catch-bsuite"
    Params = Params
    State = State
    Noise = Noise
    num_actions = 3
    observation_low = 0.0
    observation_high = 1.0
    binary_observation = True

    def __init__(self, gymnax_compat: str = "1.0.1", **params):
        super().__init__(gymnax_compat, **params)
        self.observation_shape = (self.params.rows, self.params.columns)
        self._board_offsets: dict[int, np.ndarray] = {}

    def check_params(self) -> None:
        super().check_params()
        for name, least in (("rows", 2), ("columns", 1)):
            value = getattr(self.params, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
                raise ValueError(f"{self.gymnax_id}: {name} must be an integer >= {least}, got {value!r}")

    def observation_space(self) -> gym.spaces.Box:
        return gym.spaces.Box(0.0, 1.0, self.observation_shape, dtype=np.float32)

    def reset(self, rng: BatchRandom) -> State:
        n, p = rng.num_envs, self.params
        return State(
            ball_x=rng.integers(p.columns).astype(np.int32),
            ball_y=np.zeros(n, np.int32),
            paddle_x=np.full(n, p.columns // 2, np.int32),
            paddle_y=np.full(n, p.rows - 1, np.int32),
            prev_done=np.zeros(n, bool),
            time=np.zeros(n, np.int32),
        )

    def sample_noise(self, rng: BatchRandom) -> Noise:
        return Noise(ball_x=rng.integers(self.params.columns).astype(np.int32))

    def step(self, state: State, action: np.ndarray, noise: Noise) -> tuple[State, np.ndarray, np.ndarray]:
        p = self.params
        dx = action.astype(np.int32) - np.int32(1)  # [-1, 0, 1] = left, stay, right
        paddle_x = np.minimum(np.maximum(state.paddle_x + dx, 0), np.int32(p.columns - 1))
        ball_x, ball_y, paddle_y = state.ball_x, state.ball_y + np.int32(1), state.paddle_y
        if state.prev_done.any():
            # Gymnax's legacy restart: the freshly sampled initial state replaces the step.
            restart = state.prev_done
            paddle_x = np.where(restart, np.int32(p.columns // 2), paddle_x)
            ball_y = np.where(restart, np.int32(0), ball_y)
            ball_x = np.where(restart, noise.ball_x, ball_x)
            paddle_y = np.where(restart, np.int32(p.rows - 1), paddle_y)
        prev_done = ball_y == paddle_y
        caught = paddle_x == ball_x
        reward = (prev_done * (2 * caught.astype(np.int32) - 1)).astype(np.float32)
        next_state = State(
            ball_x=ball_x,
            ball_y=ball_y,
            paddle_x=paddle_x,
            paddle_y=paddle_y,
            prev_done=prev_done,
            time=state.time + np.int32(1),
        )
        return next_state, reward, ball_y == p.rows - 1

    def observe(self, state: State) -> np.ndarray:
        rows, columns = self.params.rows, self.params.columns
        n = len(state.ball_x)
        offset = self._board_offsets.get(n)  # where env i's board starts in the flat batch
        if offset is None:
            offset = self._board_offsets[n] = np.arange(n, dtype=np.intp) * (rows * columns)
        obs = np.zeros(n * rows * columns, np.float32)
        obs[offset + (state.ball_y * columns + state.ball_x)] = 1.0
        obs[offset + (state.paddle_y * columns + state.paddle_x)] = 1.0
        return obs.reshape(n, rows, columns)
