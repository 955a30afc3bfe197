"""The agents the runner can train, by name, and the interface it drives them through.

Agent modules are imported only when an agent is built, so ``ebo_bench`` stays small.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

# name -> "module:factory"; factory(make_env, seeds, overrides, device) -> Agent
AGENTS: dict[str, str] = {
    "ppo": "algorithms.ppo:ppo",
    "ecppo": "algorithms.ppo:ecppo",
    "laplace-ecppo": "algorithms.ppo:laplace_ecppo",
    "dqn": "algorithms.dqn:dqn",
    "double-dqn": "algorithms.dqn:double_dqn",
    "bootdqn": "algorithms.bootdqn:bootdqn",
}


# name -> "module:function"; function(task_id) -> the agent's default configuration on that task
# (what the factory builds with no overrides but the budget): the runner records every setting a
# run changes from it, and the run's name says so.
DEFAULT_CONFIGS: dict[str, str] = {
    "ppo": "algorithms.ppo:default_config",
    "ecppo": "algorithms.ppo:default_config",
    "laplace-ecppo": "algorithms.ppo:default_config",
    "dqn": "algorithms.dqn:default_config",
    "double-dqn": "algorithms.dqn:default_config",
    "bootdqn": "algorithms.bootdqn:default_config",
}


class Agent(Protocol):
    """What the runner needs of an agent that trains ``len(seeds)`` seeds at once.

    One update is ``collect()`` then ``learn()``; each returns per-seed metrics (arrays of shape
    ``(num_seeds,)``), merged into one row per seed of the curve table. An off-policy agent
    collects some steps into its replay buffer and learns from it in the same two calls.
    """

    config: Any  # a dataclass: recorded as the run's configuration
    seeds: list[int]
    num_updates: int
    steps_per_update: int  # env steps per seed per update
    update_index: int  # updates completed

    def collect(self) -> dict[str, np.ndarray]: ...

    def learn(self) -> dict[str, np.ndarray]: ...

    def save(self) -> bytes: ...

    def restore(self, blob: bytes) -> None: ...


def default_config(name: str, task_id: str) -> Any:
    """Agent ``name``'s default configuration on ``task_id`` (a ``DEFAULT_CONFIGS`` entry)."""
    module, _, function = DEFAULT_CONFIGS[name].partition(":")
    return getattr(importlib.import_module(module), function)(name, task_id)


def changed_settings(name: str, task_id: str, config: Any) -> dict[str, Any]:
    """The settings of ``config`` (agent ``name`` on ``task_id``) that differ from the agent's
    default there, the budget (``total_timesteps``) aside; ``{}`` for an agent registered without
    a ``DEFAULT_CONFIGS`` entry (it is then named by its registered name alone)."""
    import dataclasses

    if name not in DEFAULT_CONFIGS:
        return {}
    default = dataclasses.asdict(default_config(name, task_id))
    return {key: value for key, value in dataclasses.asdict(config).items()
            if key != "total_timesteps" and default.get(key) != value}


def make_agent(name: str, make_env: Callable[[int], Any], seeds: Sequence[int],
               overrides: dict[str, Any] | None = None, device: str = "cpu") -> Agent:
    """Build agent ``name`` (one of ``AGENTS``) over ``seeds``."""
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; valid agents are {sorted(AGENTS)}")
    module, _, factory = AGENTS[name].partition(":")
    return getattr(importlib.import_module(module), factory)(make_env, seeds, overrides or {}, device)
