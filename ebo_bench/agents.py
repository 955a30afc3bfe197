"""The agents the runner can train, by name, and the interface it drives them through.

Agent modules are imported only when an agent is built, so ``ebo_bench`` stays small.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np


@dataclasses.dataclass(frozen=True)
class AgentEntry:
    """One registered agent: ``factory(make_env, seeds, overrides, device) -> Agent`` and
    ``default_config(name, task_id, config=None)``, the configuration the factory builds with no
    overrides but the budget (for an agent with variants, the default of ``config``'s variant),
    both as ``"module:function"``. The runner records every setting a run changes from that
    default, and the run's name says so."""

    factory: str
    default_config: str | None = None


AGENTS: dict[str, AgentEntry | str] = {
    "ppo": AgentEntry("algorithms.ppo:ppo", "algorithms.ppo:default_config"),
    "ecppo": AgentEntry("algorithms.ppo:ecppo", "algorithms.ppo:default_config"),
    "laplace-ecppo": AgentEntry("algorithms.ppo:laplace_ecppo", "algorithms.ppo:default_config"),
    "dqn": AgentEntry("algorithms.dqn:dqn", "algorithms.dqn:default_config"),
    "double-dqn": AgentEntry("algorithms.dqn:double_dqn", "algorithms.dqn:default_config"),
    "bootdqn": AgentEntry("algorithms.bootdqn:bootdqn", "algorithms.bootdqn:default_config"),
    "langevin-dqn": AgentEntry("algorithms.langevin_dqn:langevin_dqn", "algorithms.langevin_dqn:default_config"),
    "lmcdqn": AgentEntry("algorithms.lmcdqn:lmcdqn", "algorithms.lmcdqn:default_config"),
    "eve": AgentEntry("algorithms.eve:eve", "algorithms.eve:default_config"),
    "bdqn": AgentEntry("algorithms.bdqn:bdqn", "algorithms.bdqn:default_config"),
    "smc-dqn": AgentEntry("algorithms.smc_dqn:smc_dqn", "algorithms.smc_dqn:default_config"),
}


def _entry(name: str) -> AgentEntry:
    entry = AGENTS[name]
    return AgentEntry(entry) if isinstance(entry, str) else entry  # a bare "module:factory" (tests)


def _function(path: str) -> Callable[..., Any]:
    module, _, function = path.partition(":")
    return getattr(importlib.import_module(module), function)


def has_default_config(name: str) -> bool:
    return name in AGENTS and _entry(name).default_config is not None


class Agent(Protocol):
    """What the runner needs of an agent that trains ``len(seeds)`` seeds at once.

    One update is ``run_iteration()`` then ``finish_iteration()``; each returns per-seed metrics
    (arrays of shape ``(num_seeds,)``), merged into one row per seed of the curve table. PPO
    collects a rollout, then learns from it; an off-policy agent acts and learns for the
    iteration's steps, then evaluates and reports.
    """

    config: Any  # a dataclass: recorded as the run's configuration
    seeds: list[int]
    num_updates: int
    steps_per_update: int  # env steps per seed per update
    update_index: int  # updates completed

    def run_iteration(self) -> dict[str, np.ndarray]: ...

    def finish_iteration(self) -> dict[str, np.ndarray]: ...

    def save(self) -> bytes: ...

    def restore(self, blob: bytes) -> None: ...


def default_config(name: str, task_id: str, config: Any = None) -> Any:
    """Agent ``name``'s default configuration on ``task_id`` (that of ``config``'s variant, for an
    agent with variants)."""
    path = _entry(name).default_config
    if path is None:
        raise ValueError(f"agent {name!r} is registered without a default configuration")
    return _function(path)(name, task_id, config)


def changed_settings(name: str, task_id: str, config: Any) -> dict[str, Any]:
    """The settings of ``config`` (agent ``name`` on ``task_id``) that differ from the agent's
    default there, the budget (``total_timesteps``) aside; ``{}`` for an agent registered without
    a default configuration (it is then named by its registered name alone)."""
    if not has_default_config(name):
        return {}
    default = dataclasses.asdict(default_config(name, task_id, config))
    changed = {key: value for key, value in dataclasses.asdict(config).items()
               if key != "total_timesteps" and default.get(key) != value}
    # An agent with variants (a ``variant`` setting) is compared with its variant's defaults, and
    # the variant itself names the run when it is not the agent's default one.
    if getattr(config, "variant", None) != getattr(default_config(name, task_id), "variant", None):
        changed["variant"] = config.variant
    return changed


def make_agent(name: str, make_env: Callable[[int], Any], seeds: Sequence[int],
               overrides: dict[str, Any] | None = None, device: str = "cpu") -> Agent:
    """Build agent ``name`` (one of ``AGENTS``) over ``seeds``."""
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; valid agents are {sorted(AGENTS)}")
    return _function(_entry(name).factory)(make_env, seeds, overrides or {}, device)
