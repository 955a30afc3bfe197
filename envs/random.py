"""Counter-based random numbers for batched environments.

Every sub-environment ``i`` of a batch owns a key derived from ``(seed, i)`` and a counter
that advances only when *that* sub-environment draws. A draw is a pure hash of
``(key, counter, position)``, so env ``i``'s stream never depends on the batch size, on the
other envs, or on when they terminate: env 3 of a batch of 1024 replays exactly what env 3
of a batch of 4 (or a single ``gymnasium.Env`` seeded with the same seed, for env 0) sees.
All of it is vectorised over the batch; there is no Python loop over envs.

The hash is SplitMix64's output function (Steele, Lea, Flood 2014), applied to
``key + golden * (counter * 2**16 + position)``, which is how SplitMix64 itself walks its
state; its statistical quality is ample for environment noise.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_MAX_PER_DRAW = 1 << 16
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_ONE = np.uint64(1)
# A draw hashes key + golden * (counter * span + position), computed as
# counter * (golden * span) + golden * position + key: the same value modulo 2**64, in fewer
# array operations. Products of Python ints, reduced, so that numpy scalars never overflow.
_GOLDEN_SPAN = np.uint64((0x9E3779B97F4A7C15 * _MAX_PER_DRAW) % (1 << 64))


def mix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser on a uint64 array (wrapping arithmetic)."""
    return _mix_in_place(np.array(x, dtype=np.uint64))


def _mix_in_place(x: np.ndarray) -> np.ndarray:
    x ^= x >> _S30
    x *= _M1
    x ^= x >> _S27
    x *= _M2
    x ^= x >> _S31
    return x


def env_keys(seed: int, num_envs: int) -> np.ndarray:
    """The per-env keys of a batch: key_i = mix(mix(seed) + golden * (i + 1))."""
    # No modulo: seeds 2**64 apart would share a stream.
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 1 << 64:
        raise ValueError(f"seed must be an integer in [0, 2**64), got {seed!r}")
    base = mix64(np.array([int(seed)], dtype=np.uint64))
    index = np.arange(1, num_envs + 1, dtype=np.uint64)
    return mix64(base + _GOLDEN * index)


@functools.lru_cache(maxsize=64)
def _positions(count: int) -> np.ndarray:
    """golden * position for the positions 0..count-1 of one draw (read-only, shared)."""
    positions = np.arange(count, dtype=np.uint64) * _GOLDEN
    positions.flags.writeable = False
    return positions


class BatchRandom:
    """Random draws for a batch of envs, or for a subset of one (see :meth:`subset`).

    Each method returns an array with a leading axis over the envs it covers and advances
    those envs' counters by one.
    """

    def __init__(self, seed: int | Sequence[int], num_envs: int):
        """``seed``: one int (env ``i`` gets key ``(seed, i)``) or one int per env (env ``i``
        gets the key that a single env seeded with ``seed[i]`` has)."""
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if isinstance(seed, (int, np.integer)):
            self._keys = env_keys(seed, num_envs)
        else:
            seeds = list(seed)
            if len(seeds) != num_envs:
                raise ValueError(f"got {len(seeds)} seeds for {num_envs} envs; give one int or one per env")
            self._keys = np.concatenate([env_keys(s, 1) for s in seeds])
        self._counters = np.zeros(num_envs, dtype=np.uint64)
        self._index: np.ndarray | None = None

    @property
    def num_envs(self) -> int:
        return len(self._keys) if self._index is None else len(self._index)

    def get_state(self) -> dict[str, np.ndarray]:
        """The keys and counters of every env, as arrays (copies): the whole stream position."""
        if self._index is not None:
            raise ValueError("get_state() of a subset view; take the state of the batch it views")
        return {"keys": self._keys.copy(), "counters": self._counters.copy()}

    @classmethod
    def from_state(cls, state: dict[str, Any], num_envs: int) -> BatchRandom:
        """The generator ``get_state`` described, checked to cover ``num_envs`` envs."""
        if not isinstance(state, dict) or set(state) != {"keys", "counters"}:
            got = sorted(state) if isinstance(state, dict) else type(state).__name__
            raise ValueError(f"random state must be a dict with 'keys' and 'counters', got {got}")
        arrays = {}
        for name in ("keys", "counters"):
            array = state[name]
            if not isinstance(array, np.ndarray) or array.dtype != np.uint64 or array.shape != (num_envs,):
                raise ValueError(f"random state {name!r} must be a uint64 array of shape ({num_envs},), got "
                                 f"{getattr(array, 'dtype', type(array).__name__)} {getattr(array, 'shape', '')}")
            arrays[name] = array.copy()
        random = cls.__new__(cls)
        random._keys, random._counters, random._index = arrays["keys"], arrays["counters"], None
        return random

    def subset(self, index: np.ndarray) -> BatchRandom:
        """A view on the envs ``index`` that shares (and advances) their counters."""
        view = BatchRandom.__new__(BatchRandom)
        view._keys, view._counters = self._keys, self._counters
        index = np.asarray(index)
        if index.dtype == np.bool_:
            index = np.flatnonzero(index)
        view._index = index if self._index is None else self._index[index]
        return view

    def bits(self, size: tuple[int, ...] = ()) -> np.ndarray:
        """Uniform uint64 words of shape ``(num_envs, *size)``."""
        count = math.prod(size)
        if count > _MAX_PER_DRAW:
            raise ValueError(f"at most {_MAX_PER_DRAW} numbers per env per draw, asked for {count}")
        if self._index is None:
            keys, x = self._keys, self._counters * _GOLDEN_SPAN
            self._counters += _ONE
        else:
            keys, x = self._keys[self._index], self._counters[self._index]
            self._counters[self._index] = x + _ONE
            x *= _GOLDEN_SPAN
        if count == 1:
            x += keys
        else:
            x = x[:, None] + _positions(count)
            x += keys[:, None]
        return _mix_in_place(x).reshape((len(keys), *size))

    def uniform(self, size: tuple[int, ...] = (), low: float = 0.0, high: float = 1.0) -> np.ndarray:
        """Float64 uniform on [low, high), shape ``(num_envs, *size)``."""
        # The product converts the 53-bit integers to float64 exactly, as astype would, in one call.
        u = (self.bits(size) >> _S11) * ((high - low) / (1 << 53))
        if low != 0.0:
            u += low
        return u

    def normal(self, size: tuple[int, ...] = (), loc: float = 0.0, scale: float = 1.0) -> np.ndarray:
        """Float64 normal draws by Box-Muller, shape ``(num_envs, *size)``."""
        u = self.uniform((2, *size))
        radius = np.sqrt(-2.0 * np.log1p(-u[:, 0]))  # 1 - u in (0, 1]: log is finite
        return loc + scale * radius * np.cos(2.0 * np.pi * u[:, 1])

    def integers(self, high: int, size: tuple[int, ...] = ()) -> np.ndarray:
        """Int64 uniform on {0, ..., high - 1}, shape ``(num_envs, *size)``."""
        if high < 1:
            raise ValueError(f"high must be >= 1, got {high}")
        return np.floor(self.uniform(size) * high).astype(np.int64)

    def bernoulli(self, p: float | np.ndarray, size: tuple[int, ...] = ()) -> np.ndarray:
        """Boolean draws, True with probability ``p``, shape ``(num_envs, *size)``."""
        return self.uniform(size) < p
