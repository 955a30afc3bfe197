"""DiscountingChain (bsuite's reward-horizon task) as Gymnax writes it.

The first action picks one of ``n_actions`` chains (the ``context``, -1 until then); chain
``c`` pays ``rewards[c]`` once, on the step where ``time == reward_timestep[c]``
(1, 3, 10, 30, 100 by default), and nothing otherwise. All chains pay 1 except chain
``mapping_seed``, which pays ``optimal_return`` (1.1), so by default the best chain is the
quickest one. The episode never terminates; it is truncated after ``max_steps_in_episode``
(100) steps. The observation is ``[context, time / max_steps_in_episode]``. Deterministic.

Gymnax source: ``gymnax/environments/bsuite/discounting_chain.py`` (1.0.1; 0.0.x has the same
rules).
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np

from envs.core import Task, require_positive
from envs.random import BatchRandom


@dataclasses.dataclass(frozen=True)
class Params:
    n_actions: int = 5  # Gymnax's constructor arguments
    mapping_seed: int = 0
    reward_timestep: tuple[int, ...] = (1, 3, 10, 30, 100)
    optimal_return: float = 1.1
    max_steps_in_episode: int = 100


@dataclasses.dataclass(frozen=True)
class State:
    rewards: np.ndarray  # float32 (n, n_actions): what each chain pays
    context: np.ndarray  # int32 (n,): the chosen chain, -1 before the first action
    time: np.ndarray  # int32 (n,)


class DiscountingChain(Task):
    gymnax_id = "DiscountingChain-bsuite"
    Params = Params
    State = State
    num_actions = 5  # the default; an instance has n_actions
    observation_shape = (2,)
    deterministic = True

    def __init__(self, gymnax_compat: str = "1.0.1", **params):
        super().__init__(gymnax_compat, **params)
        p = self.params
        self.num_actions = p.n_actions
        self._reward_timestep = np.asarray(p.reward_timestep, np.int32)
        rewards = np.ones(p.n_actions, np.float32)
        rewards[p.mapping_seed] = p.optimal_return
        self._rewards = rewards
        self._rewards.setflags(write=False)
        self._env_indices: dict[int, np.ndarray] = {}

    def check_params(self) -> None:
        super().check_params()
        p, name = self.params, self.gymnax_id
        if isinstance(p.n_actions, bool) or not isinstance(p.n_actions, (int, np.integer)) or p.n_actions < 1:
            raise ValueError(f"{name}: n_actions must be an integer >= 1, got {p.n_actions!r}")
        seed = p.mapping_seed
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < p.n_actions:
            raise ValueError(f"{name}: mapping_seed must be an integer in 0..{p.n_actions - 1}, got {seed!r}")
        steps = np.asarray(p.reward_timestep)
        if steps.ndim != 1 or len(steps) < p.n_actions or not np.issubdtype(steps.dtype, np.integer):
            # Gymnax would clamp the index of a chain without a timestep; refuse instead.
            raise ValueError(
                f"{name}: reward_timestep must be a sequence of at least n_actions={p.n_actions} "
                f"integers, got {p.reward_timestep!r}"
            )
        require_positive(name, "optimal_return", p.optimal_return)

    def observation_space(self) -> gym.spaces.Box:
        low = np.array([-1.0, 0.0], np.float32)
        high = np.array([self.params.n_actions - 1, 1.0], np.float32)
        return gym.spaces.Box(low, high, dtype=np.float32)

    def reset(self, rng: BatchRandom) -> State:
        n = rng.num_envs
        return State(
            rewards=np.broadcast_to(self._rewards, (n, self.params.n_actions)),
            context=np.full(n, -1, np.int32),
            time=np.zeros(n, np.int32),
        )

    def step(self, state: State, action: np.ndarray, noise: None) -> tuple[State, np.ndarray, np.ndarray]:
        n = len(state.time)
        index = self._env_indices.get(n)
        if index is None:
            index = self._env_indices[n] = np.arange(n)
        context = np.where(state.time == 0, action.astype(np.int32), state.context)
        time = state.time + np.int32(1)
        paid = time == self._reward_timestep[context]
        reward = np.where(paid, state.rewards[index, context], np.float32(0))
        next_state = State(rewards=state.rewards, context=context, time=time)
        return next_state, reward, np.zeros(n, bool)

    def observe(self, state: State) -> np.ndarray:
        obs = np.empty((len(state.time), 2), np.float32)
        obs[:, 0] = state.context
        obs[:, 1] = state.time.astype(np.float32) / np.float32(self.params.max_steps_in_episode)
        return obs
