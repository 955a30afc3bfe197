"""Pong-misc as Gymnax writes it (after BlackHC's batch_pong_poc): a 30 x 40 court, the agent's
paddle in column 0, an "AI" paddle in column 39 that chases the ball, +1 per step until the
ball leaves through the left or right edge (0 on that step), 1000-step limit. No randomness.

Gymnax source: ``gymnax/environments/misc/pong.py`` (1.0.1). One step, in Gymnax's order:

1. move the paddles (action 0 none, 1 up = row - 1, 2 down = row + 1; clipped so the whole
   paddle stays on the court); the AI paddle moves one ``paddle_y_speed`` towards the ball,
   never stands still, and moves down on a tie;
2. move the ball by its velocity ``[row, column]``;
3. reflect it at the bottom edge (row >= height). The top-edge reflection is commented out in
   Gymnax, so a ball can leave through the top and keep flying until it crosses a side;
4. reflect it on a paddle it reaches: the column velocity flips and the row velocity becomes
   ``vy + distance / paddle_half_height`` clipped to ``ball_max_y_speed``, made an integer.

``gymnax_compat="0.0.x"`` restores the rules of Gymnax 0.0.8 that differ: the new ``vy`` is
truncated toward zero (1.0.1 rounds half to even, so ``1 + 1/2`` gives 1 instead of 2); paddle
centres are not cast to integers before they move (this only shows with an odd ``height``,
whose centres start at a half row); and the reward is 0 on the time-limit step too (0.0.x's
``done`` includes the limit).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from envs.core import Task
from envs.random import BatchRandom

f32 = np.float32


@dataclasses.dataclass(frozen=True)
class Params:
    ball_max_y_speed: int = 3
    paddle_y_speed: int = 1
    ball_x_speed: int = 1
    use_ai_policy: bool = True
    max_steps_in_episode: int = 1000
    # Gymnax's constructor options (``Pong(width, height, paddle_half_height)``).
    width: int = 40
    height: int = 30
    paddle_half_height: int = 2


@dataclasses.dataclass(frozen=True)
class State:
    paddle_centers: np.ndarray  # float32 (n, 2): rows of the agent's and the AI's paddle
    ball_position: np.ndarray  # float32 (n, 2): [row, column]
    last_ball_position: np.ndarray  # float32 (n, 2)
    ball_velocity: np.ndarray  # int32 (n, 2): [row, column] per step
    time: np.ndarray  # int32 (n,)
    terminal: np.ndarray  # bool (n,): never set by the dynamics, but a True one ends the episode


def _require_int(task_id: str, name: str, value: object, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{task_id}: {name} must be an integer >= {low}, got {value!r}")


class Pong(Task):
    gymnax_id = "Pong-misc"
    Params = Params
    State = State
    num_actions = 3
    observation_shape = (30, 40, 3)  # (height, width, 3); set per instance from Params
    observation_low = 0.0
    observation_high = 1.0
    binary_observation = True
    deterministic = True

    def __init__(self, gymnax_compat: str = "1.0.1", **params):
        super().__init__(gymnax_compat, **params)
        p = self.params
        self.observation_shape = (p.height, p.width, 3)
        # Paddle direction per action: none, up (row - 1), down (row + 1).
        self._paddle_step = np.array([0, -1, 1], np.float32) * f32(p.paddle_y_speed)
        self._lowest, self._highest = f32(p.paddle_half_height), f32(p.height - p.paddle_half_height - 1)
        self._round = np.trunc if gymnax_compat == "0.0.x" else np.rint
        self._paddle_rows = np.arange(-p.paddle_half_height, p.paddle_half_height + 1)
        self._paddle_columns = np.array([0, p.width - 1])

    def check_params(self) -> None:
        super().check_params()
        p = self.params
        _require_int(self.gymnax_id, "ball_max_y_speed", p.ball_max_y_speed, 0)
        _require_int(self.gymnax_id, "paddle_y_speed", p.paddle_y_speed, 0)
        _require_int(self.gymnax_id, "ball_x_speed", p.ball_x_speed, 1)
        _require_int(self.gymnax_id, "paddle_half_height", p.paddle_half_height, 1)
        # From 3 columns on, a ball can only reach one paddle per step (the port relies on it).
        _require_int(self.gymnax_id, "width", p.width, 3)
        _require_int(self.gymnax_id, "height", p.height, 2 * p.paddle_half_height + 1)
        if not isinstance(p.use_ai_policy, (bool, np.bool_)):
            raise ValueError(f"{self.gymnax_id}: use_ai_policy must be a bool, got {p.use_ai_policy!r}")

    def reset(self, rng: BatchRandom) -> State:
        p, n = self.params, rng.num_envs
        centers = np.full((n, 2), p.height / 2, np.float32)
        ball = np.tile(np.array([p.height / 2, p.width / 2], np.float32), (n, 1))
        velocity = np.tile(np.array([0, p.ball_x_speed], np.int32), (n, 1))
        return State(centers, ball, ball.copy(), velocity, np.zeros(n, np.int32), np.zeros(n, bool))

    def move_paddles(self, state: State, action: np.ndarray) -> np.ndarray:
        p = self.params
        centers = state.paddle_centers
        step = self._paddle_step[action]
        moves = np.empty_like(centers)
        moves[:, 0] = step
        if p.use_ai_policy:
            row, speed = state.ball_position[:, 0], f32(p.paddle_y_speed)
            ai = centers[:, 1]
            down = np.abs(row - np.clip(ai + speed, self._lowest, self._highest))
            up = np.abs(row - np.clip(ai - speed, self._lowest, self._highest))
            moves[:, 1] = np.where(up < down, -speed, speed)
        else:  # both paddles follow the agent
            moves[:, 1] = step
        if self.gymnax_compat == "1.0.1":  # 1.0.1 casts the centres to int32 before moving them
            centers = np.trunc(centers)
        return np.clip(centers + moves, self._lowest, self._highest)

    def step(self, state: State, action: np.ndarray, noise: None) -> tuple[State, np.ndarray, np.ndarray]:
        p = self.params
        paddle_centers = self.move_paddles(state, action)

        position = state.ball_position + state.ball_velocity.astype(np.float32)
        velocity = state.ball_velocity.copy()
        row, col = position[:, 0], position[:, 1]  # views: updated in place below
        bottom = row >= p.height
        if bottom.any():
            row[bottom] = f32(2 * (p.height - 1)) - row[bottom]
            velocity[bottom, 0] *= -1

        # Paddle contact (the left test is inclusive, the right one is not, as in Gymnax).
        distance = row[:, None] - paddle_centers
        hit_left = (f32(2) - col >= 1) & (np.abs(distance[:, 0]) <= p.paddle_half_height)
        hit_right = (f32(2 * (p.width - 2)) - col < p.width - 2) & (np.abs(distance[:, 1]) < p.paddle_half_height + 1)
        hit = hit_left | hit_right
        if hit.any():
            d = np.where(hit_left, distance[:, 0], distance[:, 1])[hit]
            vy = velocity[hit, 0].astype(np.float32) + d / f32(p.paddle_half_height)
            velocity[hit, 0] = self._round(np.clip(vy, -p.ball_max_y_speed, p.ball_max_y_speed))
            velocity[hit, 1] *= -1
            mirror = np.where(hit_left, f32(2), f32(2 * (p.width - 2)))[hit]
            col[hit] = mirror - col[hit]

        next_state = State(
            paddle_centers=paddle_centers,
            ball_position=position,
            # A copy: the vector env may write autoreset rows into any field the step returns
            # that is not the same field of ``state``.
            last_ball_position=state.ball_position.copy(),
            ball_velocity=velocity,
            time=state.time + np.int32(1),
            terminal=state.terminal,
        )
        terminated = (col < 0) | (col >= p.width) | state.terminal
        ended = terminated
        if self.gymnax_compat == "0.0.x":
            ended = terminated | self.truncated(next_state)
        reward = f32(1) - ended.astype(np.float32)
        return next_state, reward, terminated

    def observe(self, state: State) -> np.ndarray:
        """Channel 0 the two paddles, 1 the ball, 2 the ball one step earlier (cells clipped
        to the court)."""
        p = self.params
        n, height, width = len(state.time), p.height, p.width
        obs = np.zeros((n, height, width, 3), np.float32)
        flat = obs.reshape(-1)
        base = np.arange(n) * (height * width * 3)
        for channel, position in ((1, state.ball_position), (2, state.last_ball_position)):
            cell = np.floor(position).astype(np.int64)
            h = np.clip(cell[:, 0], 0, height - 1)
            w = np.clip(cell[:, 1], 0, width - 1)
            flat[base + (h * width + w) * 3 + channel] = 1
        rows = np.floor(state.paddle_centers).astype(np.int64)[:, :, None] + self._paddle_rows
        rows = np.clip(rows, 0, height - 1)
        flat[(base[:, None, None] + (rows * width + self._paddle_columns[:, None]) * 3).reshape(-1)] = 1
        return obs
