"""DeepSea (Osband et al. 2020, bsuite's deep exploration task) as Gymnax writes it.

A ``size`` x ``size`` grid; the agent starts top-left and every step goes one row down and
one column left or right. Whether action 0 or 1 means "right" depends on the cell
(``action_mapping``). "Right" costs ``unscaled_move_cost / size``; going right from the last
column (only possible on the last row) pays +1. Every episode lasts exactly ``size`` steps,
and with ``max_steps_in_episode = size`` (Gymnax 1.0.1's default) both ``terminated`` and
``truncated`` are set at its end. With ``deterministic=False`` a "right" move fails with
probability ``1 / size`` and the two ends of the last row add N(0, 1) reward noise.

The fixed action map changed between Gymnax versions: 1.0.1 draws one Bernoulli(0.5) matrix
at construction from ``jax.random.key(0)`` (``randomize_actions=True``); 0.0.x uses all ones
(action 1 is always "right"). ``sample_action_map=True`` draws a fresh map at every reset.
The bsuite metrics ``total_bad_episodes`` and ``denoised_return`` run across episodes: Gymnax
1.0.1's ``DeepSea.step`` carries them over the autoreset (``on_autoreset`` here); 0.0.x
resets them with everything else.

Gymnax source: ``gymnax/environments/bsuite/deep_sea.py`` (1.0.1 and 0.0.8).
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np

from envs.core import Task
from envs.random import BatchRandom

# Gymnax 1.0.1's map for size 8 (row-major), ``jax.random.bernoulli(key(0), 0.5, (8, 8))``.
ACTION_MAPPING_SIZE_8 = np.array(
    [
        [0, 0, 1, 1, 0, 1, 1, 0],
        [0, 1, 0, 1, 0, 0, 0, 0],
        [0, 0, 0, 1, 1, 0, 0, 0],
        [0, 0, 0, 0, 1, 1, 1, 0],
        [1, 0, 1, 0, 0, 1, 1, 1],
        [1, 1, 0, 0, 0, 1, 1, 1],
        [0, 0, 0, 1, 1, 0, 0, 0],
        [1, 0, 1, 1, 1, 1, 1, 0],
    ],
    dtype=np.int32,
)

# Gymnax 0.0.x's default step limit (1.0.1's is the size).
GYMNAX0_MAX_STEPS = 2000


def _rotate_left(x: np.ndarray, r: int) -> np.ndarray:
    return (x << np.uint32(r)) | (x >> np.uint32(32 - r))


def threefry2x32(key: tuple[int, int], x0: np.ndarray, x1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Threefry-2x32 block cipher (20 rounds) as JAX computes it, on uint32 arrays."""
    k0, k1 = np.uint32(key[0]), np.uint32(key[1])
    ks = (k0, k1, k0 ^ k1 ^ np.uint32(0x1BD11BDA))
    rotations = ((13, 15, 26, 6), (17, 29, 16, 24))
    with np.errstate(over="ignore"):
        x0, x1 = x0 + ks[0], x1 + ks[1]
        for i in range(5):
            for r in rotations[i % 2]:
                x0 = x0 + x1
                x1 = _rotate_left(x1, r) ^ x0
            x0 = x0 + ks[(i + 1) % 3]
            x1 = x1 + ks[(i + 2) % 3] + np.uint32(i + 1)
    return x0, x1


def threefry_action_mapping(size: int) -> np.ndarray:
    """``jax.random.bernoulli(jax.random.key(0), 0.5, (size, size))`` as int32, bit for bit
    (JAX's partitionable Threefry, its default since JAX 0.5, which Gymnax 1.0.1 requires).

    Element ``i`` (row-major) hashes the 64-bit counter ``i`` under the key ``(0, 0)`` and XORs
    the two output words. ``bernoulli(p=0.5)`` is ``uniform < 0.5``, and JAX's float32 uniform
    takes the word's top 23 bits as the mantissa, so it is True exactly when the top bit is 0.
    """
    count = np.arange(size * size, dtype=np.uint64)
    hi = (count >> np.uint64(32)).astype(np.uint32)
    lo = (count & np.uint64(0xFFFFFFFF)).astype(np.uint32)
    bits0, bits1 = threefry2x32((0, 0), hi, lo)
    return ((bits0 ^ bits1) >> np.uint32(31) == 0).astype(np.int32).reshape(size, size)


def gymnax_action_mapping(size: int) -> np.ndarray:
    """Gymnax 1.0.1's fixed action map for ``size`` (the spec's matrix for size 8)."""
    return ACTION_MAPPING_SIZE_8.copy() if size == 8 else threefry_action_mapping(size)


@dataclasses.dataclass(frozen=True)
class Params:
    size: int = 8  # Gymnax's constructor argument (bsuite's sweep uses 10..50; the paper 15)
    deterministic: bool = True
    sample_action_map: bool = False
    unscaled_move_cost: float = 0.01
    # None: the Gymnax version's default (1.0.1: True; 0.0.x: False, and 0.0.x ignores it).
    randomize_actions: bool | None = None
    # None: the Gymnax version's default (1.0.1: size; 0.0.x: 2000).
    max_steps_in_episode: int | None = None


@dataclasses.dataclass(frozen=True)
class State:
    row: np.ndarray  # int32 (n,)
    column: np.ndarray  # int32 (n,)
    bad_episode: np.ndarray  # bool (n,): left the diagonal (the only path to the reward)
    total_bad_episodes: np.ndarray  # int32 (n,)
    denoised_return: np.ndarray  # int32 (n,): +1 rewards so far
    optimal_return: np.ndarray  # float32 (n,)
    action_mapping: np.ndarray  # int32 (n, size, size): the action that means "right"
    time: np.ndarray  # int32 (n,)


@dataclasses.dataclass(frozen=True)
class Noise:
    """Gymnax's two draws per step (used only when ``deterministic=False``)."""

    rand_reward: np.ndarray  # float32 (n,): N(0, 1), added at the ends of the last row
    rand_trans: np.ndarray  # float32 (n,): U[0, 1); a "right" move succeeds when > 1 / size


def optimal_return(size: int, deterministic: bool, unscaled_move_cost: float) -> np.float32:
    """bsuite's optimal return as Gymnax computes it (float32)."""
    no_cost = 1.0 if deterministic else (1 - 1 / size) ** (size - 1)
    return np.float32(np.float32(no_cost) - np.float32(unscaled_move_cost))


class DeepSea(Task):
    gymnax_id = "DeepSea-bsuite"
    Params = Params
    State = State
    Noise = Noise
    num_actions = 2
    observation_low = 0.0
    observation_high = 1.0
    binary_observation = True
    deterministic = True  # default parameters; see __init__

    def __init__(self, gymnax_compat: str = "1.0.1", **params):
        super().__init__(gymnax_compat, **params)
        p = self.params
        size = p.size
        self.observation_shape = (size, size)
        # The fixed map is in every state (Gymnax's EnvState has it); sampled maps replace it.
        if self.gymnax_compat == "0.0.x" or not p.randomize_actions:
            self.action_mapping = np.ones((size, size), np.int32)
        else:
            self.action_mapping = gymnax_action_mapping(size)
        self.action_mapping.setflags(write=False)
        self.samples_action_map = p.sample_action_map and (
            self.gymnax_compat == "1.0.1" or not p.deterministic
        )
        self.deterministic = p.deterministic and not self.samples_action_map
        self._move_cost = np.float32(np.float32(p.unscaled_move_cost) / np.float32(size))
        self._optimal_return = optimal_return(size, p.deterministic, p.unscaled_move_cost)
        self._map_offsets: dict[int, np.ndarray] = {}

    def check_params(self) -> None:
        p = self.params
        if isinstance(p.size, bool) or not isinstance(p.size, (int, np.integer)) or not 1 <= p.size <= 256:
            raise ValueError(f"{self.gymnax_id}: size must be an integer in 1..256, got {p.size!r}")
        old = self.gymnax_compat == "0.0.x"
        if p.randomize_actions is None:
            self.params = dataclasses.replace(self.params, randomize_actions=not old)
        elif old and p.randomize_actions:
            raise ValueError(
                f"{self.gymnax_id}: randomize_actions=True has no effect under gymnax_compat='0.0.x' "
                "(Gymnax 0.0.x's fixed map is all ones); leave it unset or False, or use the 1.0.1 rules"
            )
        if p.max_steps_in_episode is None:
            steps = GYMNAX0_MAX_STEPS if old else p.size
            self.params = dataclasses.replace(self.params, max_steps_in_episode=steps)
        super().check_params()
        for name in ("deterministic", "sample_action_map", "randomize_actions"):
            value = getattr(self.params, name)
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{self.gymnax_id}: {name} must be True or False, got {value!r}")
        cost = p.unscaled_move_cost
        if isinstance(cost, bool) or not isinstance(cost, (int, float, np.integer, np.floating)) or not cost >= 0:
            raise ValueError(f"{self.gymnax_id}: unscaled_move_cost must be a number >= 0, got {cost!r}")

    def observation_space(self) -> gym.spaces.Box:
        return gym.spaces.Box(0.0, 1.0, self.observation_shape, dtype=np.float32)

    def reset(self, rng: BatchRandom) -> State:
        n, size = rng.num_envs, self.params.size
        if self.samples_action_map:
            action_mapping = rng.bernoulli(0.5, (size, size)).astype(np.int32)
        else:
            # A read-only view of the one fixed map: no per-reset copy.
            action_mapping = np.broadcast_to(self.action_mapping, (n, size, size))
        return State(
            row=np.zeros(n, np.int32),
            column=np.zeros(n, np.int32),
            bad_episode=np.zeros(n, bool),
            total_bad_episodes=np.zeros(n, np.int32),
            denoised_return=np.zeros(n, np.int32),
            optimal_return=np.full(n, self._optimal_return, np.float32),
            action_mapping=action_mapping,
            time=np.zeros(n, np.int32),
        )

    def sample_noise(self, rng: BatchRandom) -> Noise | None:
        if self.params.deterministic:
            return None  # Gymnax draws them but masks both out
        rand_trans = rng.uniform().astype(np.float32)
        return Noise(rand_reward=rng.normal().astype(np.float32), rand_trans=rand_trans)

    def _map_offset(self, n: int) -> np.ndarray:
        """``i * size**2`` for env ``i``: where its grid starts in a flattened batch of grids."""
        offset = self._map_offsets.get(n)
        if offset is None:
            offset = self._map_offsets[n] = np.arange(n, dtype=np.intp) * self.params.size**2
        return offset

    def step(self, state: State, action: np.ndarray, noise: Noise | None) -> tuple[State, np.ndarray, np.ndarray]:
        p = self.params
        size = p.size
        old = self.gymnax_compat == "0.0.x"
        row, column = state.row, state.column
        cell = row.astype(np.intp) * size + column
        action_mapping = state.action_mapping
        if action_mapping.strides[0] == 0:  # one map broadcast to every env (as reset makes it)
            mapped = np.take(action_mapping[0], cell)
        else:
            mapped = np.take(action_mapping, self._map_offset(len(row)) + cell)
        action_right = action == mapped
        if p.deterministic:
            right_cond = action_right
        else:
            right_cond = action_right & (noise.rand_trans > np.float32(1 / size))

        # Reward: +1 for "right" in the last column, a cost for every "right".
        at_last_column = column == size - 1
        rew_cond = at_last_column & action_right
        reward = rew_cond.astype(np.float32)
        if not p.deterministic and not old:
            # 0.0.x masks this noise with `deterministic` twice, so it never applies there.
            chain_end = (row == size - 1) & ((column == 0) | at_last_column)
            reward += noise.rand_reward * chain_end
        # 1.0.1 charges every "right" action; 0.0.x only the moves that succeed.
        charged = right_cond if old else action_right
        reward -= charged * self._move_cost

        # Transition: a successful "right" moves right, "left" moves left (both clipped), a
        # failed "right" stays; leaving the diagonal by going left spoils the episode.
        next_column = column + (right_cond & ~at_last_column) - (~action_right & (column > 0))
        bad_episode = state.bad_episode | (~action_right & (row == column))
        next_row = row + np.int32(1)
        time = state.time + np.int32(1)
        terminated = next_row == size
        # Gymnax counts a bad episode on its `is_terminal`, which in 0.0.x includes the limit.
        done = terminated | (time >= p.max_steps_in_episode) if old else terminated
        next_state = State(
            row=next_row,
            column=next_column,
            bad_episode=bad_episode,
            total_bad_episodes=state.total_bad_episodes + (done & bad_episode),
            denoised_return=state.denoised_return + rew_cond,
            optimal_return=state.optimal_return,
            action_mapping=state.action_mapping,
            time=time,
        )
        return next_state, reward, terminated

    def observe(self, state: State) -> np.ndarray:
        size = self.params.size
        n = len(state.row)
        index = self._map_offset(n) + (state.row.astype(np.intp) * size + state.column)
        # Row == size (seen only as a final observation) is all zeros: its 1 goes to a spare
        # slot past the end.
        index[state.row >= size] = n * size * size
        obs = np.zeros(n * size * size + 1, np.float32)
        obs[index] = 1.0
        return obs[:-1].reshape(n, size, size)

    def on_autoreset(self, final_state: State, reset_state: State) -> State:
        if self.gymnax_compat == "0.0.x":
            return reset_state
        return dataclasses.replace(
            reset_state,
            total_bad_episodes=final_state.total_bad_episodes,
            denoised_return=final_state.denoised_return,
        )
