"""CartPole-v1 (Barto, Sutton, Anderson 1983) as Gymnax writes it: Euler integration in
float32, Gymnasium's constants, +1 per step, 500-step limit.

Gymnax source: ``gymnax/environments/classic_control/cartpole.py`` (1.0.1).
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np

from envs.core import Task, require_positive
from envs.random import BatchRandom


@dataclasses.dataclass(frozen=True)
class Params:
    gravity: float = 9.8
    masscart: float = 1.0
    masspole: float = 0.1
    total_mass: float = 1.0 + 0.1
    length: float = 0.5
    polemass_length: float = 0.05
    force_mag: float = 10.0
    tau: float = 0.02
    theta_threshold_radians: float = 12 * 2 * np.pi / 360
    x_threshold: float = 2.4
    max_steps_in_episode: int = 500


@dataclasses.dataclass(frozen=True)
class State:
    x: np.ndarray  # float32 (n,)
    x_dot: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    time: np.ndarray  # int32 (n,)


class CartPole(Task):
    gymnax_id = "CartPole-v1"
    Params = Params
    State = State
    num_actions = 2
    observation_shape = (4,)

    def check_params(self) -> None:
        super().check_params()
        for name in ("masscart", "masspole", "total_mass", "length", "tau", "x_threshold",
                     "theta_threshold_radians"):
            require_positive(self.gymnax_id, name, getattr(self.params, name))

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        # action 0 pushes left, 1 right: force_mag * action - force_mag * (1 - action)
        self._force = np.array([-self.params.force_mag, self.params.force_mag], np.float32)

    def observation_space(self) -> gym.spaces.Box:
        p, big = self.params, np.finfo(np.float32).max
        high = np.array([p.x_threshold * 2, big, p.theta_threshold_radians * 2, big], np.float32)
        return gym.spaces.Box(-high, high, dtype=np.float32)

    def reset(self, rng: BatchRandom) -> State:
        x, x_dot, theta, theta_dot = rng.uniform((4,), -0.05, 0.05).astype(np.float32).T
        return State(x, x_dot, theta, theta_dot, np.zeros(rng.num_envs, np.int32))

    def step(self, state: State, action: np.ndarray, noise: None) -> tuple[State, np.ndarray, np.ndarray]:
        p = self.params
        f32 = np.float32
        force = self._force[action]
        costheta, sintheta = np.cos(state.theta), np.sin(state.theta)
        temp = (force + f32(p.polemass_length) * state.theta_dot**2 * sintheta) / f32(p.total_mass)
        thetaacc = (f32(p.gravity) * sintheta - costheta * temp) / (
            f32(p.length) * (f32(4.0 / 3.0) - f32(p.masspole) * costheta**2 / f32(p.total_mass))
        )
        xacc = temp - f32(p.polemass_length) * thetaacc * costheta / f32(p.total_mass)
        tau = f32(p.tau)
        next_state = State(
            x=state.x + tau * state.x_dot,
            x_dot=state.x_dot + tau * xacc,
            theta=state.theta + tau * state.theta_dot,
            theta_dot=state.theta_dot + tau * thetaacc,
            time=state.time + np.int32(1),
        )
        # Gymnax pays 1 - terminal(previous state); under autoreset that is always 1.
        reward = np.ones(len(action), np.float32)
        return next_state, reward, self.terminated(next_state)

    def terminated(self, state: State) -> np.ndarray:
        p = self.params
        return (np.abs(state.x) > p.x_threshold) | (np.abs(state.theta) > p.theta_threshold_radians)

    def observe(self, state: State) -> np.ndarray:
        # Written column by column: np.stack's generic checks cost three times as much at small
        # batches, and the vector env observes twice in a step that resets envs.
        obs = np.empty((len(state.x), 4), np.float32)
        for i, column in enumerate((state.x, state.x_dot, state.theta, state.theta_dot)):
            obs[:, i] = column
        return obs
