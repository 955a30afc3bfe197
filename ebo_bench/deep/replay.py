"""A replay buffer per seed, all seeds in one set of arrays.

Layout ``[S, R, E, ...]``: each vector step writes one row of E transitions per seed (env ``e`` of
seed ``s`` always in column ``e``), so a transition's successor step is the next row, same column,
and an n-step return walks down a column. Rows form a ring of ``R = capacity // E``.

Per-transition randomness (bootstrap masks, reward noise) is drawn by the agent when the
transition is stored and kept with it (``extras``), never redrawn per minibatch. Binary
observations (MinAtar, DeepSea, Catch, Pong) are stored bit-packed: exact, and an eighth of the
memory and of the checkpoint.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ebo_bench.deep.explore import normals, uniforms


@dataclasses.dataclass(frozen=True)
class TransitionNoise:
    """Randomness drawn for each transition when it is stored, and kept with it (a replay extra
    ``name`` of shape ``[members]``): ``bernoulli`` bootstrap masks ``m_k ~ Bernoulli(p)`` or
    ``normal`` reward perturbations ``z_k ~ N(0, 1)`` (BootDQN's, the Langevin DQN's).

    An iteration's draws ``[S, T, E, members]`` come from the seeds' ``noise`` stream when it
    starts, in the order the agent lists its noises."""

    name: str
    members: int
    kind: str  # "bernoulli" | "normal"
    p: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("bernoulli", "normal"):
            raise ValueError(f"transition noise kind={self.kind!r} is not one of ['bernoulli', 'normal']")

    @property
    def spec(self) -> tuple[tuple[int, ...], Any]:
        return (self.members,), np.float32

    def draw(self, generators: Sequence[torch.Generator], steps: int, envs: int) -> np.ndarray:
        if self.kind == "bernoulli":
            return (uniforms(generators, (steps, envs, self.members)) < self.p).astype(np.float32)
        return normals(generators, (steps, envs, self.members)).astype(np.float32)


class Replay:
    """``capacity`` transitions per seed of S seeds x E envs.

    ``add(obs, action, reward, next_obs, terminated, done, extras)`` stores one vector step
    (arrays ``[S, E, ...]``; ``next_obs`` is the true successor, the final observation where an
    episode ended). ``sample(uniforms, n, gamma, bootstrap_truncation)`` draws, per seed, the
    transitions ``floor(u * size)`` of its stored ones.
    """

    def __init__(self, num_seeds: int, envs_per_seed: int, capacity: int, obs_shape: tuple[int, ...],
                 obs_dtype: Any, binary: bool, extras: dict[str, tuple[tuple[int, ...], Any]] | None = None):
        if capacity < envs_per_seed:
            raise ValueError(f"replay capacity={capacity} must hold at least one vector step of "
                             f"{envs_per_seed} envs per seed")
        S, E = num_seeds, envs_per_seed
        self.num_seeds, self.envs_per_seed = S, E
        self.rows = capacity // E
        self.obs_shape = tuple(obs_shape)
        self.features = int(np.prod(obs_shape))
        self.binary = binary
        R = self.rows
        obs_store = ((S, R, E, (self.features + 7) // 8), np.uint8) if binary else ((S, R, E, self.features),
                                                                                    np.dtype(obs_dtype))
        self.arrays: dict[str, np.ndarray] = {
            "obs": np.zeros(*obs_store),
            "next_obs": np.zeros(*obs_store),
            "action": np.zeros((S, R, E), np.int64),
            "reward": np.zeros((S, R, E), np.float32),
            "terminated": np.zeros((S, R, E), bool),
            "done": np.zeros((S, R, E), bool),
        }
        for name, (shape, dtype) in (extras or {}).items():
            self.arrays[name] = np.zeros((S, R, E, *shape), dtype)
        self.extras = tuple(extras or ())
        self.count = 0  # vector steps stored, ever

    @property
    def size(self) -> int:
        """Transitions stored per seed."""
        return min(self.count, self.rows) * self.envs_per_seed

    def _encode(self, obs: np.ndarray) -> np.ndarray:
        flat = obs.reshape(self.num_seeds, self.envs_per_seed, self.features)
        return np.packbits(flat.astype(np.uint8), axis=-1) if self.binary else flat

    def add(self, obs: np.ndarray, action: np.ndarray, reward: np.ndarray, next_obs: np.ndarray,
            terminated: np.ndarray, done: np.ndarray, extras: dict[str, np.ndarray] | None = None) -> None:
        row = self.count % self.rows
        a = self.arrays
        a["obs"][:, row] = self._encode(obs)
        a["next_obs"][:, row] = self._encode(next_obs)
        shape = (self.num_seeds, self.envs_per_seed)
        a["action"][:, row] = action.reshape(shape)
        a["reward"][:, row] = reward.reshape(shape)
        a["terminated"][:, row] = terminated.reshape(shape)
        a["done"][:, row] = done.reshape(shape)
        for name in self.extras:
            a[name][:, row] = extras[name]
        self.count += 1

    def _decode(self, stored: np.ndarray) -> np.ndarray:
        if self.binary:
            return np.unpackbits(stored, axis=-1, count=self.features)
        return stored

    def sample(self, uniforms: np.ndarray, n_step: int, gamma: float, bootstrap_truncation: bool,
               device: torch.device) -> dict[str, Tensor]:
        """A minibatch per seed from ``uniforms`` ``[S, B]`` in [0, 1).

        The target pieces of the n-step return: ``reward = sum_{i<m} gamma^i r_{t+i}`` and
        ``discount = gamma^m (1 - terminal_{t+m-1})``, ``next_obs`` the successor of step
        ``t+m-1``, where ``m <= n`` stops after the first step that ended its episode (and at the
        newest stored step). ``terminal`` is ``terminated``, or any episode end unless
        ``bootstrap_truncation`` (then a time limit bootstraps from its final observation).
        """
        S, E, R = self.num_seeds, self.envs_per_seed, self.rows
        filled = min(self.count, R)
        flat = np.minimum((uniforms * (filled * E)).astype(np.int64), filled * E - 1)  # [S, B]
        logical, column = flat // E, flat % E  # logical row 0 = the oldest stored
        oldest = (self.count - filled) % R
        base = (np.arange(S)[:, None] * R) * E + column  # flat index of (seed, row 0, column)
        a = self.arrays

        def at(name: str, logical_row: np.ndarray) -> np.ndarray:
            # One flat take: several times faster than indexing [seed, row, column] with three arrays.
            array = a[name]
            flat_rows = array.reshape(S * R * E, *array.shape[3:])
            return flat_rows.take(base + ((oldest + logical_row) % R) * E, axis=0)

        reward = at("reward", logical).astype(np.float64)
        done = at("done", logical)
        terminal = at("terminated", logical) if bootstrap_truncation else done
        last = logical.copy()
        discount = np.full(reward.shape, gamma)
        open_ = ~done  # the sum may go on past this step
        for i in range(1, n_step):
            step = logical + i
            go = open_ & (step < filled)
            if not go.any():
                break
            safe = np.where(go, step, logical)
            r_i, done_i = at("reward", safe), at("done", safe)
            term_i = at("terminated", safe) if bootstrap_truncation else done_i
            reward = np.where(go, reward + discount * r_i, reward)
            discount = np.where(go, discount * gamma, discount)
            terminal = np.where(go, term_i, terminal)
            last = np.where(go, step, last)
            open_ = go & ~done_i
        discount = np.where(terminal, 0.0, discount)

        to = lambda x, dtype=None: torch.from_numpy(np.ascontiguousarray(x)).to(device, dtype)  # noqa: E731
        batch = {
            "obs": to(self._decode(at("obs", logical)).reshape(S, -1, *self.obs_shape), torch.float32),
            "action": to(at("action", logical)),
            "reward": to(reward, torch.float32),
            "discount": to(discount, torch.float32),
            "next_obs": to(self._decode(at("next_obs", last)).reshape(S, -1, *self.obs_shape), torch.float32),
        }
        for name in self.extras:
            batch[name] = to(at(name, logical))
        return batch

    def state_dict(self) -> dict[str, Any]:
        return {"count": self.count, **self.arrays}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.count = int(state["count"])
        for name, array in self.arrays.items():
            saved = state[name]
            saved = saved.numpy() if isinstance(saved, Tensor) else np.asarray(saved)
            if saved.shape != array.shape:
                raise ValueError(f"replay checkpoint field {name!r} has shape {saved.shape}, "
                                 f"this agent's buffer {array.shape}")
            array[...] = saved
