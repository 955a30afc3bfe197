"""Shared pieces of the env tests."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

import ebo_bench  # noqa: F401  (registers the ids)
from envs.registry import TASKS, env_id

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"

# Constructor arguments the tests need (a task with external data points at a tiny fixture).
TEST_KWARGS: dict[str, dict] = {
    "MNISTBandit-bsuite": {"data_dir": str(FIXTURES / "mnist_tiny")},
}

ALL_TASKS = list(TASKS)


def make(gymnax_id: str, **kwargs) -> gym.Env:
    return gym.make(env_id(gymnax_id), **{**TEST_KWARGS.get(gymnax_id, {}), **kwargs})


def make_vec(gymnax_id: str, num_envs: int, **kwargs) -> gym.vector.VectorEnv:
    return gym.make_vec(
        env_id(gymnax_id), num_envs=num_envs, vectorization_mode="vector_entry_point",
        **{**TEST_KWARGS.get(gymnax_id, {}), **kwargs},
    )


def random_actions(seed: int, steps: int, num_envs: int, num_actions: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, num_actions, size=(steps, num_envs))
