"""How much memory a training configuration needs, checked before anything is allocated.

Settings without an upper bound (``--set hidden_size=100000000``, ``--set
replay_capacity=100000000000``, a DeepSea of ``size=256`` with a huge replay) used to end in an
allocator's traceback, or in a machine swapping itself to a standstill. ``check_fits`` estimates
the memory of a job from its configuration's shared nouns and the task's shapes, and refuses one
that cannot fit in this machine's memory, in one line that says how much it needs and how much
there is.

The estimate reads only nouns that several agents share, by name, wherever a configuration has
them: ``hidden_size``, ``ensemble_size`` (members), ``num_envs`` (per seed), ``replay_capacity``
(transitions per seed, stored as ``ebo_bench.deep.replay`` lays them out, bit-packed for binary
observations), ``num_steps`` (an on-policy rollout), ``batch_size`` or ``num_minibatches`` (the
gradient step's batch), ``prior_scale``/``prior_beta`` (a second, frozen network), a target
network where ``target_period`` exists. It counts what a run certainly allocates and leaves out
what it may (a lower bound), so it refuses only configurations that cannot run here, never one
that could.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
from pathlib import Path
from typing import Any

FLOAT = 4  # float32 bytes
# Parameters, their gradients and Adam's two moments: the copies every trained network has.
TRAINED_COPIES = 4
# Hidden layers of the stacked MLPs (input -> hidden -> hidden -> output); a conv torso has one.
MLP_HIDDEN_LAYERS = 2
CONV_CHANNELS = 16  # the MinAtar torso's 3x3 convolution (ebo_bench.deep.nets.StackedConvNet)


class MemoryLimitError(ValueError):
    """A configuration needs more memory than this machine has (a ``ValueError``: reported on one
    line, as any bad setting)."""


@dataclasses.dataclass
class Estimate:
    """Bytes a job needs at least, by part (``parts``: name -> (bytes, how it was counted))."""

    parts: dict[str, tuple[float, str]]

    @property
    def total(self) -> float:
        return sum(size for size, _ in self.parts.values())

    def largest(self) -> tuple[str, float, str]:
        name = max(self.parts, key=lambda n: self.parts[n][0])
        return name, *self.parts[name]


def estimate(config: Any, num_seeds: int, obs_shape: tuple[int, ...], num_actions: int,
             binary_obs: bool = False, obs_itemsize: int = FLOAT) -> Estimate:
    """The memory a job of ``num_seeds`` seeds with ``config`` (a configuration dataclass) needs at
    least, on a task with observations of ``obs_shape`` (values of ``obs_itemsize`` bytes; binary:
    0/1, which buffers may hold in a byte or a bit) and ``num_actions`` actions."""
    S = int(num_seeds)
    get = lambda name, default=None: getattr(config, name, default)  # noqa: E731
    features = math.prod(obs_shape) if obs_shape else 1
    hidden = get("hidden_size")
    members = get("ensemble_size", 1) or 1
    envs = get("num_envs", 1) or 1
    parts: dict[str, tuple[float, str]] = {}

    if hidden is not None:
        conv = get("network") == "conv" or (get("network") == "auto" and len(obs_shape) == 3)
        if conv:
            height, width = obs_shape[0], obs_shape[1]
            first = CONV_CHANNELS * max(height - 2, 1) * max(width - 2, 1) * hidden
            weights = first + hidden * num_actions
        else:
            weights = features * hidden + (MLP_HIDDEN_LAYERS - 1) * hidden * hidden + hidden * num_actions
        copies = TRAINED_COPIES + (1 if get("target_period") is not None else 0) \
            + (1 if (get("prior_scale", 0) or get("prior_beta", 0)) else 0)
        size = float(S) * members * weights * copies * FLOAT
        parts["networks"] = (size, f"hidden_size={hidden} x {members} member(s) x {S} seed(s), "
                                   f"{weights:,} weights x {copies} copies")
        batch = get("batch_size")
        if batch is None and get("num_steps") is not None and get("num_minibatches"):
            batch = envs * get("num_steps") // get("num_minibatches")
        if batch:
            # The forward pass keeps every hidden layer's activations for the backward pass.
            size = float(S) * members * batch * hidden * MLP_HIDDEN_LAYERS * FLOAT
            parts["activations"] = (size, f"batch {batch} x hidden_size={hidden} x {members} member(s) x {S} seed(s)")

    capacity = get("replay_capacity")
    if capacity is not None:
        obs_bytes = (features + 7) // 8 if binary_obs else features * FLOAT
        # obs and next_obs, action (int64), reward (float32), terminated and done (bool).
        per_transition = 2 * obs_bytes + 8 + 4 + 1 + 1
        if members > 1 and get("mask_prob", 1.0) < 1:
            per_transition += members * FLOAT
        if get("reward_noise", 0) > 0:
            per_transition += members * FLOAT
        stored = (int(capacity) // envs) * envs
        parts["replay"] = (float(S) * stored * per_transition,
                           f"replay_capacity={capacity} x {S} seed(s) x {per_transition:,} B per transition")

    steps = get("num_steps")
    if steps is not None:
        value_bytes = 1 if binary_obs else obs_itemsize  # rollouts keep binary observations in a byte
        parts["rollout"] = (float(S) * envs * steps * features * value_bytes,
                            f"num_envs={envs} x num_steps={steps} x {S} seed(s) x {features:,} observation values")
    parts["env states"] = (float(S) * envs * features * obs_itemsize,  # the observations an env step returns
                           f"{S * envs:,} envs x {features:,} observation values")
    return Estimate(parts)


def machine_memory() -> tuple[int | None, int | None]:
    """``(total, available)`` bytes of memory this process may use: the machine's (``/proc/meminfo``)
    or its cgroup's limit where that is lower; None where it cannot be read."""
    total = available = None
    with contextlib.suppress(OSError, ValueError):
        info = {}
        for line in Path("/proc/meminfo").read_text().splitlines():
            name, _, value = line.partition(":")
            info[name] = int(value.split()[0]) * 1024
        total, available = info.get("MemTotal"), info.get("MemAvailable")
    if total is None:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    with contextlib.suppress(OSError, ValueError):
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if limit != "max":
            used = int(Path("/sys/fs/cgroup/memory.current").read_text())
            total = int(limit) if total is None else min(total, int(limit))
            available = int(limit) - used if available is None else min(available, int(limit) - used)
    return total, available


def size_text(size: float) -> str:
    for unit, scale in (("EiB", 2**60), ("PiB", 2**50), ("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20),
                        ("KiB", 2**10)):
        if size >= scale:
            return f"{size / scale:.3g} {unit}"
    return f"{size:.0f} B"


def check_fits(config: Any, num_seeds: int, obs_shape: tuple[int, ...], num_actions: int,
               binary_obs: bool = False, obs_itemsize: int = FLOAT, what: str = "this configuration") -> Estimate:
    """The estimate, or a ``MemoryLimitError`` when it exceeds the machine's memory (its total: a
    configuration is refused only if it could not run even on this machine idle)."""
    found = estimate(config, num_seeds, obs_shape, num_actions, binary_obs, obs_itemsize)
    total, available = machine_memory()
    if total is not None and found.total > total:
        name, size, how = found.largest()
        now = f", {size_text(available)} available now" if available is not None else ""
        raise MemoryLimitError(
            f"{what} needs at least {size_text(found.total)} of memory and this machine has {size_text(total)}"
            f"{now} (largest part: {name}, {size_text(size)}: {how}); lower that setting or the number of seeds")
    return found
