"""UmbrellaChain (bsuite's credit-assignment task) as Gymnax writes it.

At reset ``need_umbrella`` and ``has_umbrella`` are independent fair coins. The first action
sets ``has_umbrella``; steps 1 .. ``chain_length - 1`` pay a fair random +-1 whatever the
action; step ``chain_length`` pays +1 if ``has_umbrella == need_umbrella`` else -1 and
terminates. Rewards are int32, as in Gymnax. The observation is
``[need_umbrella, has_umbrella, 1 - time / chain_length]`` followed by ``n_distractor`` fair
coins drawn afresh for every observation.

Gymnax keeps the distractor coins out of its state (they come from the key of the step that
observes). Here an observation is a function of the state, so with ``n_distractor > 0`` the
state is a ``DistractorState``: Gymnax's fields plus the coins of its observation.

Gymnax source: ``gymnax/environments/bsuite/umbrella_chain.py`` (1.0.1; 0.0.x has the same
rules).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from envs.core import Task
from envs.random import BatchRandom


@dataclasses.dataclass(frozen=True)
class Params:
    chain_length: int = 10
    max_steps_in_episode: int = 100
    n_distractor: int = 0  # Gymnax's constructor argument


@dataclasses.dataclass(frozen=True)
class State:
    need_umbrella: np.ndarray  # int32 (n,)
    has_umbrella: np.ndarray  # int32 (n,)
    total_regret: np.ndarray  # int32 (n,)
    time: np.ndarray  # int32 (n,)


@dataclasses.dataclass(frozen=True)
class DistractorState(State):
    distractor: np.ndarray  # bool (n, n_distractor): the coins of this state's observation


@dataclasses.dataclass(frozen=True)
class Noise:
    random_rew: np.ndarray  # int32 (n,): the +-1 coin paid before the chain's end
    distractor: np.ndarray  # bool (n, n_distractor): the next observation's coins


class UmbrellaChain(Task):
    gymnax_id = "UmbrellaChain-bsuite"
    Params = Params
    State = State
    Noise = Noise
    num_actions = 2
    observation_low = 0.0
    observation_high = 1.0
    reward_dtype = np.int32

    def __init__(self, gymnax_compat: str = "1.0.1", **params):
        super().__init__(gymnax_compat, **params)
        self.observation_shape = (3 + self.params.n_distractor,)

    def check_params(self) -> None:
        super().check_params()
        for name, least in (("chain_length", 1), ("max_steps_in_episode", 1), ("n_distractor", 0)):
            value = getattr(self.params, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
                raise ValueError(f"{self.gymnax_id}: {name} must be an integer >= {least}, got {value!r}")

    def reset(self, rng: BatchRandom) -> State:
        n = rng.num_envs
        need_has = rng.bernoulli(0.5, (2,)).astype(np.int32)
        fields = dict(
            need_umbrella=need_has[:, 0],
            has_umbrella=need_has[:, 1],
            total_regret=np.zeros(n, np.int32),
            time=np.zeros(n, np.int32),
        )
        if self.params.n_distractor:
            return DistractorState(**fields, distractor=rng.bernoulli(0.5, (self.params.n_distractor,)))
        return State(**fields)

    def sample_noise(self, rng: BatchRandom) -> Noise:
        random_rew = 2 * rng.bernoulli(0.5).astype(np.int32) - np.int32(1)
        k = self.params.n_distractor
        distractor = rng.bernoulli(0.5, (k,)) if k else np.zeros((rng.num_envs, 0), bool)
        return Noise(random_rew=random_rew, distractor=distractor)

    def step(self, state: State, action: np.ndarray, noise: Noise) -> tuple[State, np.ndarray, np.ndarray]:
        p = self.params
        time = state.time + np.int32(1)
        has_umbrella = np.where(time == 1, action.astype(np.int32), state.has_umbrella)
        chain_full = time == p.chain_length
        has_need = has_umbrella == state.need_umbrella
        # The end of the chain pays +-1 for the umbrella decision; before it, a coin.
        reward = np.where(chain_full, 2 * has_need.astype(np.int32) - np.int32(1), noise.random_rew)
        fields = dict(
            need_umbrella=state.need_umbrella,
            has_umbrella=has_umbrella,
            total_regret=state.total_regret + np.int32(2) * (chain_full & ~has_need),
            time=time,
        )
        if p.n_distractor:
            next_state = DistractorState(**fields, distractor=noise.distractor)
        else:
            next_state = State(**fields)
        return next_state, reward.astype(np.int32, copy=False), chain_full

    def observe(self, state: State) -> np.ndarray:
        n = len(state.time)
        obs = np.empty((n, 3 + self.params.n_distractor), np.float32)
        obs[:, 0] = state.need_umbrella
        obs[:, 1] = state.has_umbrella
        obs[:, 2] = np.float32(1) - state.time.astype(np.float32) / np.float32(self.params.chain_length)
        if self.params.n_distractor:
            obs[:, 3:] = state.distractor
        return obs
