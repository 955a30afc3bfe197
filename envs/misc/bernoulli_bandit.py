"""BernoulliBandit-misc: the two-armed Bernoulli bandit of Wang et al. (2017), "Learning to
reinforcement learn", as Gymnax writes it.

Each episode draws ``p1`` from ``{reward_prob, 1 - reward_prob}`` with equal probability; arm 0
pays 1 with probability ``p1`` and arm 1 with probability ``1 - p1`` (reward int32). The
observation is ``[last_reward, one-hot last_action (2), time]`` with the time mapped linearly
from ``[0, t_max]`` to ``[min_lim, max_lim]`` (``normalize_time``); the first observation is
``[0, 1, 0, -1]`` because ``last_action`` starts at 0. Episodes never terminate: they are
truncated after ``max_steps_in_episode`` pulls. ``time`` is float32, as in Gymnax.

Gymnax source: ``gymnax/environments/misc/bernoulli_bandit.py`` (1.0.1). Gymnax 0.0.x has the
same rules (it reports the time limit as ``done``, which ``Task.flags`` handles).
"""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np

from envs.core import Task, require_positive, require_probability
from envs.random import BatchRandom


@dataclasses.dataclass(frozen=True)
class Params:
    reward_prob: float = 0.1
    normalize_time: bool = True
    max_steps_in_episode: float = 100.0
    min_lim: float = -1.0
    max_lim: float = 1.0
    t_max: int = 100


@dataclasses.dataclass(frozen=True)
class State:
    last_action: np.ndarray  # int32 (n,)
    last_reward: np.ndarray  # int32 (n,)
    exp_reward_best: np.ndarray  # float32 (n,)
    reward_probs: np.ndarray  # float32 (n, 2): [p1, 1 - p1]
    time: np.ndarray  # float32 (n,)


@dataclasses.dataclass(frozen=True)
class Noise:
    """The draw behind one pull: Gymnax's ``bernoulli(key, p)`` is ``uniform(key) < p``."""

    uniform: np.ndarray  # float (n,), uniform on [0, 1)


def normalized_time(time: np.ndarray, min_lim: float, max_lim: float, t_max: float) -> np.ndarray:
    """Gymnax's ``time_normalization``: ``(max_lim - min_lim) * t / t_max + min_lim`` in float32,
    evaluated in the same order so the result is bit-identical."""
    f32 = np.float32
    return f32(max_lim - min_lim) * time / f32(t_max) + f32(min_lim)


class BernoulliBandit(Task):
    gymnax_id = "BernoulliBandit-misc"
    Params = Params
    State = State
    Noise = Noise
    num_actions = 2
    observation_shape = (4,)
    reward_dtype = np.int32

    def __init__(self, gymnax_compat: str = "1.0.1", **params):
        super().__init__(gymnax_compat, **params)
        p = self.params
        # Gymnax builds jnp.array([reward_prob, 1 - reward_prob]): 1 - p in Python, then float32.
        self._p1_choices = np.array([p.reward_prob, 1 - p.reward_prob], np.float32)

    def check_params(self) -> None:
        super().check_params()
        p, name = self.params, self.gymnax_id
        require_probability(name, "reward_prob", p.reward_prob)
        require_positive(name, "t_max", p.t_max)
        if not isinstance(p.normalize_time, (bool, np.bool_)):
            raise ValueError(f"{name}: normalize_time must be True or False, got {p.normalize_time!r}")
        for field in ("min_lim", "max_lim"):
            value = getattr(p, field)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(value):
                raise ValueError(f"{name}: {field} must be a finite number, got {value!r}")
        if not p.min_lim < p.max_lim:
            raise ValueError(f"{name}: min_lim must be below max_lim, got min_lim={p.min_lim!r}, "
                             f"max_lim={p.max_lim!r}")

    def observation_space(self) -> gym.spaces.Box:
        low, high = time_bounds(self.params.normalize_time, self.params.max_steps_in_episode,
                                self.params.min_lim, self.params.max_lim, self.params.t_max)
        return gym.spaces.Box(np.array([0, 0, 0, low], np.float32), np.array([1, 1, 1, high], np.float32),
                              dtype=np.float32)

    def reset(self, rng: BatchRandom) -> State:
        n = rng.num_envs
        p1 = self._p1_choices[rng.integers(2)]  # jax.random.choice: uniform over the two values
        one = np.float32(1)
        return State(
            last_action=np.zeros(n, np.int32),
            last_reward=np.zeros(n, np.int32),
            exp_reward_best=np.where(p1 > 0.5, p1, one - p1),
            reward_probs=np.stack([p1, one - p1], axis=1),
            time=np.zeros(n, np.float32),
        )

    def sample_noise(self, rng: BatchRandom) -> Noise:
        return Noise(uniform=rng.uniform())

    def step(self, state: State, action: np.ndarray, noise: Noise) -> tuple[State, np.ndarray, np.ndarray]:
        prob = np.where(action == 0, state.reward_probs[:, 0], state.reward_probs[:, 1])
        reward = (noise.uniform < prob).astype(np.int32)
        next_state = State(
            last_action=action.astype(np.int32),
            last_reward=reward,
            exp_reward_best=state.exp_reward_best,
            reward_probs=state.reward_probs,
            time=state.time + np.float32(1),
        )
        # A copy: the faces write autoreset rows into the returned arrays in place.
        return next_state, reward.copy(), np.zeros(len(action), bool)

    def observe(self, state: State) -> np.ndarray:
        return bandit_observation(state, self.params.normalize_time, self.params.min_lim, self.params.max_lim,
                                  self.params.t_max)


def bandit_observation(state, normalize_time: bool, min_lim: float, max_lim: float, t_max: float) -> np.ndarray:
    """``hstack([last_reward, one_hot(last_action, 2), time])`` over a batch, in float32."""
    obs = np.empty((len(state.time), 4), np.float32)
    obs[:, 0] = state.last_reward
    obs[:, 1] = state.last_action == 0
    obs[:, 2] = state.last_action == 1
    obs[:, 3] = normalized_time(state.time, min_lim, max_lim, t_max) if normalize_time else state.time
    return obs


def time_bounds(normalize_time: bool, max_steps: float, min_lim: float, max_lim: float,
                t_max: float) -> tuple[np.float32, np.float32]:
    """The range of the time entry: ``time`` runs over ``0, 1, ..., ceil(max_steps)``."""
    ends = np.array([0, math.ceil(max_steps)], np.float32)
    low, high = normalized_time(ends, min_lim, max_lim, t_max) if normalize_time else ends
    return low, high
