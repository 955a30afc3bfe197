"""What to record from Gymnax, one ``Recipe`` per fixture file.

Each module of this package (one per task family, owned by whoever ports that family)
defines ``RECIPES: list[Recipe]``; ``tools/record_gymnax_fixtures.py`` runs them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any


@dataclasses.dataclass
class Recipe:
    name: str  # fixture file stem, e.g. "CartPole-v1" or "DeepSea-bsuite__size15"
    gymnax_id: str
    num_envs: int = 64
    num_steps: int = 100
    seed: int = 0
    gymnax_make_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    params: dict[str, Any] = dataclasses.field(default_factory=dict)  # EnvParams.replace(**params)
    port_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)  # our Task(**port_kwargs)
    atol: float = 0.0  # tolerance for float fields; 0 = exact
    # policy(key, t, obs, state, params) -> int32 actions of shape (num_envs,); None = uniform
    policy: Callable | None = None
    # comparable(state, action, next_state, info, params) -> bool (num_envs,): transitions whose
    # outcome is a deterministic function of (state, action[, noise]); None = all of them.
    comparable: Callable | None = None
    # noise(key_step, state, action, params) -> dict of arrays (num_envs, ...): Gymnax's own
    # draws for this step, in the port's Noise layout, so the test can inject them.
    noise: Callable | None = None
    # Only record with this Gymnax major line ("1.0" or "0.0"); None = either.
    gymnax_line: str | None = None
