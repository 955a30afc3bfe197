"""Checkpoint cost of an off-policy agent: 20 seeds of the MinAtar DQN (Breakout) with a full
100k-transition replay buffer each, saved and restored through ``ebo_bench.checkpoint``.

    python -m pytest tests/benchmarks/test_value_checkpoint.py --benchmark-only -s

The buffer is filled with random bits (its size and the codec's work do not depend on the
values), so the benchmark needs no 2M env steps. Prints the checkpoint's size.
"""

from __future__ import annotations

import time

import numpy as np

from ebo_bench.agents import make_agent
from ebo_bench.results import ResultsStore
from envs.core import TaskVectorEnv
from envs.registry import task_path

SEEDS = 20


def full_minatar_agent():
    def make_env(n: int) -> TaskVectorEnv:
        return TaskVectorEnv(task_path("Breakout-MinAtar"), num_envs=n, gymnax_compat="0.0.x")

    agent = make_agent("dqn", make_env, list(range(SEEDS)), {"total_timesteps": 5_000_000})
    rng = np.random.default_rng(0)
    for array in agent.replay.arrays.values():
        array[...] = rng.integers(0, 2 if array.dtype == bool else 255, size=array.shape).astype(array.dtype)
    agent.replay.count = agent.replay.rows
    return agent


def test_checkpoint_save_and_restore_with_a_full_replay(benchmark, tmp_path):
    agent = full_minatar_agent()
    assert agent.replay.size == agent.config.replay_capacity == 100_000
    blobs = []
    benchmark.group = "value-agent checkpoint, 20 seeds x 100k MinAtar transitions"
    benchmark.pedantic(lambda: blobs.append(agent.save()), rounds=3, iterations=1)
    blob = blobs[-1]
    benchmark.extra_info.update(checkpoint_bytes=len(blob), seeds=SEEDS, transitions_per_seed=100_000)
    start = time.perf_counter()
    agent.restore(blob)
    restore_s = time.perf_counter() - start
    with ResultsStore(tmp_path / "db") as store:  # and into the results database, as the runner writes it
        job_id, _ = store.create_job("dqn", "Breakout-MinAtar", list(range(SEEDS)), {}, "x",
                                     {"torch_threads": 1, "device": "cpu"}, 1, {})
        start = time.perf_counter()
        store.save_checkpoint(job_id, 1, blob)
        store_s = time.perf_counter() - start
    benchmark.extra_info.update(restore_s=restore_s, database_write_s=store_s)
    print(f"\ncheckpoint {len(blob) / 2**20:.1f} MiB; save median {benchmark.stats.stats.median:.2f} s; "
          f"restore {restore_s:.2f} s; database write {store_s:.2f} s")
