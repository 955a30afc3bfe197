"""Env cost per ``step`` call: every port at batch 1, 64 and 1024 beside Gymnax (jit + vmap +
scan, its own environment, same run), Gymnasium's numpy ``CartPoleVectorEnv`` at batch 64, and
three ports against batch size (1 to 4096) for the cost curve.

A timed call is one ``step`` of the vector env with same-step autoreset (as Gymnax; resets
count as steps), its uniform random actions drawn before timing. pytest-benchmark calibrates how
many calls a round takes; a rate is ``num_envs`` over the median call time.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from envs.registry import TASKS
from tests.benchmarks.env_speed import BATCHES, TEST_KWARGS

# One port per kind of observation: 4 floats, a 10x10x4 grid, a 30x40x3 image.
CURVE_TASKS = ("CartPole-v1", "Breakout-MinAtar", "Pong-misc")
CURVE_BATCHES = (1, 8, 64, 512, 4096)
CASES = [(task, n) for task in TASKS
         for n in sorted(set(BATCHES) | (set(CURVE_BATCHES) if task in CURVE_TASKS else set()))]
ACTION_ROWS = 256  # pre-drawn action rows, cycled


def make_vec(gymnax_id: str, num_envs: int):
    import gymnasium as gym

    import ebo_bench  # noqa: F401  (registers the ids)

    return gym.make_vec(f"ebo_bench/{gymnax_id}", num_envs=num_envs, vectorization_mode="vector_entry_point",
                        **TEST_KWARGS.get(gymnax_id, {}))


def stepper(env, num_actions: int, num_envs: int):
    """A call of ``env.step`` on the next pre-drawn action row, after a reset and 16 warm-up steps."""
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, num_actions, size=(ACTION_ROWS, num_envs))
    for row in actions[:16]:
        env.step(row)
    rows = itertools.cycle(actions)
    return lambda: env.step(next(rows))


@pytest.mark.parametrize(("task", "num_envs"), CASES, ids=[f"{t}-{n}" for t, n in CASES])
def test_env_step(benchmark, gymnax_rates, task, num_envs):
    env = make_vec(task, num_envs)
    benchmark.group = f"env step, batch {num_envs}"
    benchmark.extra_info.update(kind="env_step", task=task, num_envs=num_envs, env_steps_per_call=num_envs,
                                curve=task in CURVE_TASKS and num_envs in CURVE_BATCHES)
    reference = gymnax_rates.get(task, {})
    if str(num_envs) in reference:
        benchmark.extra_info["gymnax_env_steps_per_s"] = reference[str(num_envs)]
    benchmark(stepper(env, int(env.single_action_space.n), num_envs))


def test_gymnasium_cartpole_vector_env(benchmark):
    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

    benchmark.group = "env step, batch 64"
    benchmark.extra_info.update(kind="gymnasium_cartpole", task="CartPole-v1", num_envs=64, env_steps_per_call=64)
    benchmark(stepper(CartPoleVectorEnv(num_envs=64), 2, 64))
