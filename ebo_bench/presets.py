"""The paper's protocol per task (``shared/specs/paper_protocol.md``), the default of every run.

* Budget: ``int(1e7 * k / 1220)`` env steps per seed, i.e. k PPO updates of 64 x 128 steps, with
  k = 200 CartPole, 200 DiscountingChain, 400 Pong, 100 FourRooms, 50 UmbrellaChain,
  GaussianBandit and Catch, 1220 for the rest (the notebook's ``short_axis``).
* DeepSea at size 15; every other task at Gymnax's default parameters.
* Gymnax 0.0.x semantics (the notebook's Gymnax): ``done`` = natural end or time limit, and PPO
  ends the return and the GAE trace at every ``done``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

PAPER_UPDATES: dict[str, int] = {
    "CartPole-v1": 200,
    "DiscountingChain-bsuite": 200,
    "Pong-misc": 400,
    "FourRooms-misc": 100,
    "UmbrellaChain-bsuite": 50,
    "GaussianBandit-misc": 50,
    "Catch-bsuite": 50,
}
STEPS_PER_UPDATE = 64 * 128  # env steps per seed of one PPO update (64 envs x 128 steps): the paper's x-axis unit
DEFAULT_UPDATES = 1220  # = 1e7 // STEPS_PER_UPDATE
PAPER_ENV_KWARGS: dict[str, dict[str, Any]] = {"DeepSea-bsuite": {"size": 15}}
PAPER_GYMNAX = "0.0.x"


@dataclasses.dataclass(frozen=True)
class TaskPreset:
    env: str  # Gymnax id
    total_timesteps: int  # per seed
    env_kwargs: dict[str, Any]
    gymnax_compat: str


def gymnax_id(name: str) -> str:
    """``"CartPole-v1"`` from ``"CartPole-v1"`` or ``"ebo_bench/CartPole-v1"``; unknown names are a
    ``ValueError`` listing the tasks."""
    from envs.registry import NAMESPACE, TASKS

    task = name.removeprefix(f"{NAMESPACE}/")
    if task not in TASKS:
        raise ValueError(f"unknown task {name!r}; valid tasks are {sorted(TASKS)}")
    return task


def paper_total_timesteps(env: str) -> int:
    """The notebook's ``TOTAL_TIMESTEPS`` for ``env``: ``int(1e7 * k / 1220)``."""
    updates = PAPER_UPDATES.get(gymnax_id(env), DEFAULT_UPDATES)
    return int(1e7 * updates / DEFAULT_UPDATES) if updates != DEFAULT_UPDATES else 10_000_000


def paper_preset(env: str) -> TaskPreset:
    task = gymnax_id(env)
    return TaskPreset(task, paper_total_timesteps(task), dict(PAPER_ENV_KWARGS.get(task, {})), PAPER_GYMNAX)
