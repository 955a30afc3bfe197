"""Refactors change no number: cells of the committed CPU-tier leaderboard, re-run with the current
code, reproduce their recorded curves exactly (the PPO family now runs on ebo_bench.deep)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import ebo_bench  # noqa: F401  (registers the ids)
from ebo_bench.agents import make_agent
from ebo_bench.presets import paper_preset
from envs.core import TaskVectorEnv
from envs.registry import task_path

RESULTS = Path(__file__).resolve().parents[2] / "leaderboard" / "results.csv"


@pytest.mark.parametrize(("name", "algo", "clip", "env", "updates"), [
    ("ppo-c0.4", "ppo", 0.4, "Catch-bsuite", 2),
    ("ecppo-c0.1", "ecppo", 0.1, "UmbrellaChain-bsuite", 2),
])
def test_committed_cpu_tier_cell_is_reproduced_exactly(name, algo, clip, env, updates):
    recorded = pd.read_csv(RESULTS)
    recorded = recorded[(recorded.agent == name) & (recorded.env == env)].sort_values(["seed", "update"])
    seeds = sorted(recorded.seed.unique())
    preset = paper_preset(env)

    def make_env(n: int) -> TaskVectorEnv:
        return TaskVectorEnv(task_path(env), num_envs=n, gymnax_compat=preset.gymnax_compat, **preset.env_kwargs)

    agent = make_agent(algo, make_env, seeds, {"clip_eps": clip, "total_timesteps": updates * 8192})
    curves = []
    for _ in range(updates):
        metrics = agent.run_iteration()
        metrics.update(agent.finish_iteration())
        curves.append(metrics["paper_metric"])
    got = np.array(curves, dtype=np.float64).T
    np.testing.assert_array_equal(got, recorded.paper_metric.to_numpy().reshape(len(seeds), updates))
