"""Acrobot-v1 (Sutton 1996; Sutton & Barto 1998's "book" dynamics) as Gymnax writes it: one
RK4 step of ``dt`` = 0.2 in float32, angles wrapped to [-pi, pi), velocities clipped, reward -1
per step and 0 on the step that swings the tip above the bar, 500-step limit.

Gymnax source: ``gymnax/environments/classic_control/acrobot.py`` (1.0.1; 0.0.8 has the same
dynamics). Gymnax draws ``uniform(-torque_noise_max, +torque_noise_max)`` every step and adds it
to the torque; with the default ``torque_noise_max = 0`` the draw is exactly 0. Here that draw
is the step's ``Noise``.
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
    available_torque: tuple[float, float, float] = (-1.0, 0.0, +1.0)
    dt: float = 0.2
    link_length_1: float = 1.0
    link_length_2: float = 1.0
    link_mass_1: float = 1.0
    link_mass_2: float = 1.0
    link_com_pos_1: float = 0.5
    link_com_pos_2: float = 0.5
    link_moi: float = 1.0
    max_vel_1: float = 4 * np.pi
    max_vel_2: float = 9 * np.pi
    torque_noise_max: float = 0.0
    max_steps_in_episode: int = 500


@dataclasses.dataclass(frozen=True)
class State:
    joint_angle1: np.ndarray  # float32 (n,)
    joint_angle2: np.ndarray
    velocity_1: np.ndarray
    velocity_2: np.ndarray
    time: np.ndarray  # int32 (n,)


@dataclasses.dataclass(frozen=True)
class Noise:
    torque_noise: np.ndarray  # float32 (n,): Gymnax's uniform(-max, max) draw, added to the torque


def wrap(x: np.ndarray, m: float, big_m: float) -> np.ndarray:
    """``x`` shifted by whole periods into [m, big_m) (Gymnax's ``wrap``, float32)."""
    m, big_m, diff = f32(m), f32(big_m), f32(big_m - m)
    outside = np.flatnonzero((x < m) | (x >= big_m))
    if len(outside) == 0:  # the usual case: nothing to wrap
        return x
    x, y = x.copy(), x[outside]
    how_often_up = np.ceil((m - y) / diff) * (y < m)
    how_often_down = np.floor((y - big_m) / diff + f32(1)) * (y >= big_m)
    x[outside] = y + (how_often_up - how_often_down) * diff
    return x


class Acrobot(Task):
    gymnax_id = "Acrobot-v1"
    Params = Params
    State = State
    Noise = Noise
    num_actions = 3
    observation_shape = (6,)

    def __init__(self, gymnax_compat: str = "1.0.1", **params):
        super().__init__(gymnax_compat, **params)
        p = self.params
        self._torque = np.asarray(p.available_torque, np.float32)
        # dsdt's constant coefficients, each folded in Python double precision as Gymnax's
        # Python-float parameters fold them before they meet a float32 array.
        m1, m2, l1 = p.link_mass_1, p.link_mass_2, p.link_length_1
        lc1, lc2, i1, i2, g = p.link_com_pos_1, p.link_com_pos_2, p.link_moi, p.link_moi, 9.8
        self._d1_const = f32(m1 * lc1**2)
        self._d1_inner = f32(l1**2 + lc2**2)
        self._d1_cos = f32(2 * l1 * lc2)
        self._m2 = f32(m2)
        self._i1, self._i2 = f32(i1), f32(i2)
        self._d2_inner = f32(lc2**2)
        self._d2_cos = f32(l1 * lc2)
        self._phi2 = f32(m2 * lc2 * g)
        self._phi1_v2 = f32(-m2 * l1 * lc2)
        self._phi1_v12 = f32(2 * m2 * l1 * lc2)
        self._phi1_g = f32((m1 * lc1 + m2 * l1) * g)
        self._dd2_v1 = f32(m2 * l1 * lc2)
        self._dd2_den = f32(m2 * lc2**2 + i2)
        self._half_pi = f32(np.pi / 2.0)
        self._dt, self._dt2, self._dt6 = f32(p.dt), f32(p.dt / 2.0), f32(p.dt / 6.0)
        self._max_vel_1, self._max_vel_2 = f32(p.max_vel_1), f32(p.max_vel_2)

    def check_params(self) -> None:
        super().check_params()
        p = self.params
        for name in ("dt", "link_length_1", "link_length_2", "link_mass_1", "link_mass_2",
                     "link_com_pos_1", "link_com_pos_2", "link_moi", "max_vel_1", "max_vel_2"):
            require_positive(self.gymnax_id, name, getattr(p, name))
        noise = p.torque_noise_max
        if isinstance(noise, bool) or not isinstance(noise, (int, float, np.integer, np.floating)) or not noise >= 0:
            raise ValueError(f"{self.gymnax_id}: torque_noise_max must be a number >= 0, got {p.torque_noise_max!r}")
        torque = np.asarray(p.available_torque)
        if torque.shape != (self.num_actions,) or not np.issubdtype(torque.dtype, np.number):
            raise ValueError(
                f"{self.gymnax_id}: available_torque must be {self.num_actions} numbers (one per action), "
                f"got {p.available_torque!r}"
            )

    def observation_space(self) -> gym.spaces.Box:
        p = self.params
        high = np.array([1.0, 1.0, 1.0, 1.0, p.max_vel_1, p.max_vel_2], np.float32)
        return gym.spaces.Box(-high, high, dtype=np.float32)

    def reset(self, rng: BatchRandom) -> State:
        theta1, theta2, dtheta1, dtheta2 = rng.uniform((4,), -0.1, 0.1).astype(np.float32).T
        return State(theta1, theta2, dtheta1, dtheta2, np.zeros(rng.num_envs, np.int32))

    def sample_noise(self, rng: BatchRandom) -> Noise:
        bound = self.params.torque_noise_max
        if bound == 0:  # uniform(-0, 0) is exactly 0: no need to draw
            return Noise(np.zeros(rng.num_envs, np.float32))
        return Noise(rng.uniform((), -bound, bound).astype(np.float32))

    def dsdt(self, y: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """Time derivative of ``y`` = [theta1, theta2, dtheta1, dtheta2] (shape (4, n)) under
        ``torque`` at the second joint: Gymnax's ``dsdt`` term by term."""
        theta1, theta2, dtheta1, dtheta2 = y
        m2 = self._m2
        cos2, sin2 = np.cos(theta2), np.sin(theta2)
        d1 = self._d1_const + m2 * (self._d1_inner + self._d1_cos * cos2) + self._i1 + self._i2
        d2 = m2 * (self._d2_inner + self._d2_cos * cos2) + self._i2
        phi2 = self._phi2 * np.cos(theta1 + theta2 - self._half_pi)
        phi1 = (
            self._phi1_v2 * dtheta2**2 * sin2
            - self._phi1_v12 * dtheta2 * dtheta1 * sin2
            + self._phi1_g * np.cos(theta1 - self._half_pi)
            + phi2
        )
        ddtheta2 = (torque + d2 / d1 * phi1 - self._dd2_v1 * dtheta1**2 * sin2 - phi2) / (
            self._dd2_den - d2**2 / d1
        )
        ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
        out = np.empty_like(y)
        out[:2] = y[2:]
        out[2], out[3] = ddtheta1, ddtheta2
        return out

    def rk4(self, y0: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """One Runge-Kutta-4 step of length ``dt`` (Gymnax, like Gymnasium, takes a single step)."""
        k1 = self.dsdt(y0, torque)
        k2 = self.dsdt(y0 + self._dt2 * k1, torque)
        k3 = self.dsdt(y0 + self._dt2 * k2, torque)
        k4 = self.dsdt(y0 + self._dt * k3, torque)
        return y0 + self._dt6 * (k1 + f32(2) * k2 + f32(2) * k3 + k4)

    def step(self, state: State, action: np.ndarray, noise: Noise) -> tuple[State, np.ndarray, np.ndarray]:
        torque = self._torque[action] + noise.torque_noise
        y0 = np.empty((4, len(action)), np.float32)
        y0[0], y0[1], y0[2], y0[3] = state.joint_angle1, state.joint_angle2, state.velocity_1, state.velocity_2
        ns = self.rk4(y0, torque)
        next_state = State(
            joint_angle1=wrap(ns[0], -np.pi, np.pi),
            joint_angle2=wrap(ns[1], -np.pi, np.pi),
            velocity_1=np.minimum(np.maximum(ns[2], -self._max_vel_1), self._max_vel_1),
            velocity_2=np.minimum(np.maximum(ns[3], -self._max_vel_2), self._max_vel_2),
            time=state.time + np.int32(1),
        )
        terminated = self.terminated(next_state)
        reward = terminated.astype(np.float32) - f32(1)
        return next_state, reward, terminated

    def terminated(self, state: State) -> np.ndarray:
        """The tip is more than one link length above the pivot."""
        return -np.cos(state.joint_angle1) - np.cos(state.joint_angle2 + state.joint_angle1) > f32(1.0)

    def observe(self, state: State) -> np.ndarray:
        obs = np.empty((len(state.time), 6), np.float32)
        obs[:, 0], obs[:, 1] = np.cos(state.joint_angle1), np.sin(state.joint_angle1)
        obs[:, 2], obs[:, 3] = np.cos(state.joint_angle2), np.sin(state.joint_angle2)
        obs[:, 4], obs[:, 5] = state.velocity_1, state.velocity_2
        return obs
