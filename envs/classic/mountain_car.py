"""MountainCar-v0 (Moore 1990) as Gymnax writes it: float32, Gymnasium's constants, -1 per step,
ends when the car reaches the flag (position >= 0.5 moving right), 200-step limit.

Gymnax source: ``gymnax/environments/classic_control/mountain_car.py`` (1.0.1; 0.0.8 has the
same dynamics).
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np

from envs.core import Task, require_positive
from envs.random import BatchRandom

f32 = np.float32


@dataclasses.dataclass(frozen=True)
class Params:
    min_position: float = -1.2
    max_position: float = 0.6
    max_speed: float = 0.07
    goal_position: float = 0.5
    goal_velocity: float = 0.0
    force: float = 0.001
    gravity: float = 0.0025
    max_steps_in_episode: int = 200


@dataclasses.dataclass(frozen=True)
class State:
    position: np.ndarray  # float32 (n,)
    velocity: np.ndarray  # float32 (n,)
    time: np.ndarray  # int32 (n,)


class MountainCar(Task):
    gymnax_id = "MountainCar-v0"
    Params = Params
    State = State
    num_actions = 3
    observation_shape = (2,)

    def __init__(self, gymnax_compat: str = "1.0.1", **params):
        super().__init__(gymnax_compat, **params)
        p = self.params
        # Actions 0, 1, 2 push left, not at all, right: (action - 1) * force.
        self._push = np.array([-1, 0, 1], np.float32) * f32(p.force)
        self._min_position, self._max_position = f32(p.min_position), f32(p.max_position)
        self._max_speed, self._gravity = f32(p.max_speed), f32(p.gravity)
        self._goal_position, self._goal_velocity = f32(p.goal_position), f32(p.goal_velocity)

    def check_params(self) -> None:
        super().check_params()
        p = self.params
        for name in ("max_speed", "force", "gravity"):
            require_positive(self.gymnax_id, name, getattr(p, name))
        for name in ("min_position", "max_position", "goal_position", "goal_velocity"):
            value = getattr(p, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"{self.gymnax_id}: {name} must be a number, got {value!r}")
        if not p.min_position < p.max_position:
            raise ValueError(
                f"{self.gymnax_id}: min_position must be below max_position, got {p.min_position!r} "
                f">= {p.max_position!r}"
            )
        if not p.min_position < -0.6 or not -0.4 < p.max_position:
            raise ValueError(
                f"{self.gymnax_id}: the start interval [-0.6, -0.4) must lie inside (min_position, "
                f"max_position), got ({p.min_position!r}, {p.max_position!r})"
            )

    def observation_space(self) -> gym.spaces.Box:
        p = self.params
        low = np.array([p.min_position, -p.max_speed], np.float32)
        high = np.array([p.max_position, p.max_speed], np.float32)
        return gym.spaces.Box(low, high, dtype=np.float32)

    def reset(self, rng: BatchRandom) -> State:
        n = rng.num_envs
        position = rng.uniform((), -0.6, -0.4).astype(np.float32)
        return State(position, np.zeros(n, np.float32), np.zeros(n, np.int32))

    def step(self, state: State, action: np.ndarray, noise: None) -> tuple[State, np.ndarray, np.ndarray]:
        velocity = state.velocity + self._push[action] - np.cos(f32(3) * state.position) * self._gravity
        velocity = np.clip(velocity, -self._max_speed, self._max_speed)
        position = np.clip(state.position + velocity, self._min_position, self._max_position)
        # The left wall is inelastic: a car that hits it stops.
        velocity = velocity * ~((position == self._min_position) & (velocity < 0))
        next_state = State(position=position, velocity=velocity, time=state.time + np.int32(1))
        reward = np.full(len(action), -1.0, np.float32)
        return next_state, reward, self.terminated(next_state)

    def terminated(self, state: State) -> np.ndarray:
        return (state.position >= self._goal_position) & (state.velocity >= self._goal_velocity)

    def observe(self, state: State) -> np.ndarray:
        # Written column by column: cheaper than np.stack at small batches (see CartPole).
        obs = np.empty((len(state.position), 2), np.float32)
        obs[:, 0], obs[:, 1] = state.position, state.velocity
        return obs
