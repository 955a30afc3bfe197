"""GaussianBandit-misc: the two-armed Gaussian bandit of Lange & Sprekeler (2022), as Gymnax
writes it.

Arm 0 always pays 0. Arm 1 pays ``mu + sigma_l * N(0, 1)`` per pull, with ``mu = mean_mu +
sigma_p * N(0, 1)`` drawn once per episode (float32 throughout). The observation is
``[last_reward, one-hot last_action (2), time]``, the time mapped from ``[0, 100]`` to
``[-1, 1]`` (``normalize_time``; Gymnax uses the default limits here, not parameters). Episodes
never terminate: they are truncated after ``max_steps_in_episode`` pulls. ``time`` is float32.

Gymnax source: ``gymnax/environments/misc/gaussian_bandit.py`` (1.0.1). Gymnax 0.0.x has the
same rules (it reports the time limit as ``done``, which ``Task.flags`` handles). Gymnax's
``observation_space`` claims ``[0, 2] x [0, 1]^2 x [0, 100]``, which the rewards (negative on
average) and the normalised time leave; the space here covers what the observations take.
"""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np

from envs.core import Task
from envs.misc.bernoulli_bandit import bandit_observation, time_bounds
from envs.random import BatchRandom

# Gymnax's time_normalization is called with its defaults here.
MIN_LIM, MAX_LIM, T_MAX = -1.0, 1.0, 100


def standard_normal(rng: BatchRandom) -> np.ndarray:
    """One float32 N(0, 1) draw per env, by Box-Muller from a single 64-bit word whose two
    halves give two 24-bit uniforms (a third of the cost of ``rng.normal``). The tails reach
    5.8 sigma, about where jax's float32 normal (erfinv of a float32 uniform) stops."""
    halves = rng.bits().view(np.uint32).reshape(-1, 2) >> np.uint32(8)
    u = halves.astype(np.float32)
    u *= np.float32(2**-24)
    radius = np.sqrt(np.float32(-2) * np.log(np.float32(1) - u[:, 0]))  # 1 - u in (0, 1]: finite
    return radius * np.cos(np.float32(2 * np.pi) * u[:, 1])


@dataclasses.dataclass(frozen=True)
class Params:
    mean_mu: float = -1.0  # mean of the stochastic arm's mean
    sigma_p: float = 1.0  # standard deviation of mu between episodes
    sigma_l: float = 0.1  # standard deviation of the reward between pulls
    normalize_time: bool = True
    max_steps_in_episode: int = 100


@dataclasses.dataclass(frozen=True)
class State:
    last_action: np.ndarray  # int32 (n,)
    last_reward: np.ndarray  # float32 (n,)
    mu: np.ndarray  # float32 (n,)
    time: np.ndarray  # float32 (n,)


@dataclasses.dataclass(frozen=True)
class Noise:
    """The draw behind one pull: Gymnax's ``normal(key, ()).astype(float32)``, made every step
    (also when arm 0 is pulled)."""

    normal: np.ndarray  # float32 (n,), standard normal


class GaussianBandit(Task):
    gymnax_id = "GaussianBandit-misc"
    Params = Params
    State = State
    Noise = Noise
    num_actions = 2
    observation_shape = (4,)

    def check_params(self) -> None:
        super().check_params()
        p, name = self.params, self.gymnax_id
        for field in ("mean_mu", "sigma_p", "sigma_l"):
            value = getattr(p, field)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(value) or (field != "mean_mu" and value < 0):
                valid = "a finite number" if field == "mean_mu" else "a finite number >= 0"
                raise ValueError(f"{name}: {field} must be {valid}, got {value!r}")
        if not isinstance(p.normalize_time, (bool, np.bool_)):
            raise ValueError(f"{name}: normalize_time must be True or False, got {p.normalize_time!r}")

    def observation_space(self) -> gym.spaces.Box:
        big = np.finfo(np.float32).max
        low, high = time_bounds(self.params.normalize_time, self.params.max_steps_in_episode, MIN_LIM, MAX_LIM,
                                T_MAX)
        return gym.spaces.Box(np.array([-big, 0, 0, low], np.float32), np.array([big, 1, 1, high], np.float32),
                              dtype=np.float32)

    def reset(self, rng: BatchRandom) -> State:
        n, p = rng.num_envs, self.params
        z = standard_normal(rng)
        return State(
            last_action=np.zeros(n, np.int32),
            last_reward=np.zeros(n, np.float32),
            mu=np.float32(p.mean_mu) + z * np.float32(p.sigma_p),
            time=np.zeros(n, np.float32),
        )

    def sample_noise(self, rng: BatchRandom) -> Noise:
        return Noise(normal=standard_normal(rng))

    def step(self, state: State, action: np.ndarray, noise: Noise) -> tuple[State, np.ndarray, np.ndarray]:
        reward_arm_2 = np.asarray(noise.normal, np.float32) * np.float32(self.params.sigma_l)
        reward_arm_2 += state.mu
        reward = np.where(action == 0, np.float32(0), reward_arm_2)
        next_state = State(
            last_action=action.astype(np.int32),
            last_reward=reward,
            mu=state.mu,
            time=state.time + np.float32(1),
        )
        # A copy: the faces write autoreset rows into the returned arrays in place.
        return next_state, reward.copy(), np.zeros(len(action), bool)

    def observe(self, state: State) -> np.ndarray:
        return bandit_observation(state, self.params.normalize_time, MIN_LIM, MAX_LIM, T_MAX)
