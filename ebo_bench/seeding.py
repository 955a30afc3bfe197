"""Per-seed random streams for agents that train S seeds at once.

Seed ``s`` owns its env seeds and its torch generators; both are derived from ``s`` (and a
stream name) only, so seed ``s`` sees the same environments and draws the same numbers whether it
is trained alone or beside other seeds.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np
import torch

# Env j of seed s is reset with seed s * ENV_SEED_STRIDE + j: disjoint for j < 2**20 envs per seed.
ENV_SEED_STRIDE = 2**20
# The largest training seed: its env seeds stay below 2**63 (an SQLite integer, a distinct env stream).
MAX_SEED = 2**43 - 1


def check_seeds(seeds: Sequence[int]) -> list[int]:
    """The seeds as a list of distinct ints in [0, MAX_SEED], or a ``ValueError``."""
    out = []
    for seed in seeds:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= MAX_SEED:
            raise ValueError(f"seeds must be integers in [0, {MAX_SEED}] (2**43 - 1), got {seed!r}")
        out.append(int(seed))
    if not out:
        raise ValueError("give at least one seed")
    if len(set(out)) != len(out):
        raise ValueError(f"seeds must be distinct, got {out}")
    return out


def env_seeds(seeds: Sequence[int], envs_per_seed: int) -> list[int]:
    """One reset seed per env, seed by seed: ``[s * 2**20 + j for s in seeds for j < envs_per_seed]``."""
    if not 1 <= envs_per_seed <= ENV_SEED_STRIDE:
        raise ValueError(f"envs_per_seed must be in [1, {ENV_SEED_STRIDE}], got {envs_per_seed}")
    return [s * ENV_SEED_STRIDE + j for s in check_seeds(seeds) for j in range(envs_per_seed)]


def stream_seed(seed: int, stream: str) -> int:
    """A 63-bit seed for the random stream named ``stream`` of training seed ``seed``."""
    sequence = np.random.SeedSequence([int(seed), zlib.crc32(stream.encode())])
    return int(sequence.generate_state(1, np.uint64)[0] >> np.uint64(1))


def torch_generators(seeds: Sequence[int], stream: str) -> list[torch.Generator]:
    """One CPU ``torch.Generator`` per seed for ``stream`` (draws are moved to the device after,
    so a run draws the same numbers on every device)."""
    return [torch.Generator().manual_seed(stream_seed(s, stream)) for s in check_seeds(seeds)]
