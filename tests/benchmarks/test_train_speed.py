"""Training cost: PPO and ECPPO throughput on CartPole-v1 against the number of seeds trained at
once (1, 5, 20, 50; a couple of updates each), and the full runs of ``train_speed.py`` (20 seeds:
env-steps/s, paper metric, the update phase's GFLOP/s beside torch's batched matmul at its shapes).

A timed call of the throughput benchmark is one update (``collect()`` then ``learn()``), after an
untimed one; a rate is the update's env steps over all seeds over the median update time. One
torch thread (tests/conftest.py), as the runner's default.
"""

from __future__ import annotations

import pytest
import torch

from ebo_bench.agents import make_agent
from ebo_bench.presets import paper_preset
from envs.core import TaskVectorEnv
from envs.registry import task_path
from tests.benchmarks.train_speed import run_one

SEEDS = (1, 5, 20, 50)
ALGOS = ("ppo", "ecppo")
# The README's training table: (agent, task) -> updates (a rate does not depend on their number).
RUNS = {("ppo", "CartPole-v1"): 200, ("ecppo", "CartPole-v1"): 40,
        ("ppo", "Breakout-MinAtar"): 15, ("ecppo", "Breakout-MinAtar"): 15}


def paper_agent(algo: str, env: str, seeds: int):
    preset = paper_preset(env)

    def make_env(n: int) -> TaskVectorEnv:
        return TaskVectorEnv(task_path(env), num_envs=n, gymnax_compat=preset.gymnax_compat, **preset.env_kwargs)

    # The learning rate anneals over the task's full budget, as in training, however few updates run.
    return make_agent(algo, make_env, list(range(seeds)), {"total_timesteps": preset.total_timesteps})


@pytest.mark.parametrize("seeds", SEEDS)
@pytest.mark.parametrize("algo", ALGOS)
def test_training_throughput(benchmark, request, algo, seeds):
    agent = paper_agent(algo, "CartPole-v1", seeds)
    benchmark.group = f"training throughput, {algo} CartPole-v1"
    benchmark.extra_info.update(kind="training", algo=algo, env="CartPole-v1", seeds=seeds,
                                env_steps_per_call=agent.steps_per_update * seeds, threads=torch.get_num_threads())

    def update():
        agent.run_iteration()
        agent.finish_iteration()

    benchmark.pedantic(update, rounds=request.config.getoption("--train-updates"), iterations=1, warmup_rounds=1)


@pytest.mark.parametrize(("algo", "env"), list(RUNS), ids=[f"{a}-{e}" for a, e in RUNS])
def test_training_run(benchmark, request, algo, env):
    """One call: the whole run (``train_speed.run_one``, 20 seeds). Its own measurements go in
    extra_info: their rate times the updates only, not building the agent or the matmul reference."""
    updates = request.config.getoption("--train-run-updates") or RUNS[algo, env]
    benchmark.group = "training run, 20 seeds"
    rows = []
    benchmark.pedantic(lambda: rows.append(run_one(algo, env, 20, updates, profile=False)), rounds=1, iterations=1)
    row = rows[0]
    benchmark.extra_info.update(kind="training_run", **row)
