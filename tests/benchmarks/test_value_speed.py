"""Value-based training speed: total env-steps/s over 20 seeds of ``dqn`` and ``bootdqn`` (K = 10)
on CartPole-v1 at their default training frequency (one gradient update per env step, bsuite's),
and Stable-Baselines3's DQN (one seed) with the same network, batch, buffer and training
frequency in the same run, when SB3 is installed; ``bdqn`` and ``smc-dqn`` beside ``bootdqn`` at 5
and 20 seeds (``us_per_env_step`` in the extra info).

    python -m pytest tests/benchmarks/test_value_speed.py --benchmark-only -s

A timed call is ``VECTOR_STEPS`` env steps per seed with learning on (after an untimed call that
fills the replay past ``learning_starts``), evaluation off: the training loop only. The ratio is
printed at the end, ours over SB3's env-steps/s. One torch thread (tests/conftest.py).
"""

from __future__ import annotations

import time

import pytest
import torch

from ebo_bench.agents import make_agent
from envs.core import TaskVectorEnv
from envs.registry import task_path

SEEDS = 20
VECTOR_STEPS = 1024
RATES: dict[str, float] = {}


def cartpole(n: int) -> TaskVectorEnv:
    return TaskVectorEnv(task_path("CartPole-v1"), num_envs=n, gymnax_compat="0.0.x")


@pytest.mark.parametrize("algo", ["dqn", "bootdqn"])
def test_value_agent_throughput(benchmark, request, algo):
    settings = {"total_timesteps": 10**6, "iteration_steps": VECTOR_STEPS, "eval_episodes": 0}
    if algo == "bootdqn":
        settings["ensemble_size"] = 10
    agent = make_agent(algo, cartpole, list(range(SEEDS)), settings)
    agent.run_iteration()  # untimed: the replay fills past learning_starts
    benchmark.group = "value-based training, CartPole-v1"
    benchmark.extra_info.update(kind="value_training", algo=algo, env="CartPole-v1", seeds=SEEDS,
                                env_steps_per_call=VECTOR_STEPS * SEEDS, threads=torch.get_num_threads())
    cpu = []

    def iteration():
        start = time.process_time()
        agent.run_iteration()
        agent.finish_iteration()
        cpu.append(time.process_time() - start)

    benchmark.pedantic(iteration, rounds=3, iterations=1)
    RATES[algo] = VECTOR_STEPS * SEEDS / benchmark.stats.stats.median
    benchmark.extra_info["cpu_env_steps_per_s"] = VECTOR_STEPS * SEEDS / sorted(cpu)[len(cpu) // 2]


@pytest.mark.parametrize("seeds", [5, 20])
@pytest.mark.parametrize("algo", ["bootdqn", "bdqn", "smc-dqn"])
def test_bayesian_value_agent_cost(benchmark, algo, seeds):
    """Cost per env step of the last-layer (``bdqn``) and particle (``smc-dqn``) agents beside
    ``bootdqn`` (K = 10 each) at 5 and 20 seeds, at their own defaults (bdqn: one update per step on
    a [64, 64] torso, a BLR refit every 10 syncs of 500 updates; smc-dqn: bootdqn's network with a
    reweight every 10 updates and a sync every 100), the replay filled first."""
    settings = {"total_timesteps": 10**6, "iteration_steps": VECTOR_STEPS, "eval_episodes": 0}
    if algo == "bootdqn":
        settings["ensemble_size"] = 10
    agent = make_agent(algo, cartpole, list(range(seeds)), settings)
    agent.run_iteration()  # untimed: past learning_starts (and bdqn's first refit)
    benchmark.group = f"value-based training, CartPole-v1, {seeds} seeds"
    benchmark.extra_info.update(kind="value_training", algo=algo, env="CartPole-v1", seeds=seeds,
                                env_steps_per_call=VECTOR_STEPS * seeds, threads=torch.get_num_threads())

    def iteration():
        agent.run_iteration()
        agent.finish_iteration()

    benchmark.pedantic(iteration, rounds=3, iterations=1)
    if benchmark.stats is not None:  # None under --benchmark-disable (a check that it runs)
        benchmark.extra_info["us_per_env_step"] = benchmark.stats.stats.median / (VECTOR_STEPS * seeds) * 1e6


def test_stable_baselines3_dqn_one_seed(benchmark):
    sb3 = pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    import ebo_bench  # noqa: F401  (registers the ids)

    env = gym.make("ebo_bench/CartPole-v1")
    # bsuite's DQN as our dqn runs it: MLP [64, 64], Adam 1e-3, batch 32, buffer 10k, 100 steps before
    # learning, one update per env step, target copy every 4 steps, epsilon 0.05, squared loss.
    model = sb3.DQN("MlpPolicy", env, learning_rate=1e-3, buffer_size=10_000, learning_starts=100, batch_size=32,
                    train_freq=1, gradient_steps=1, target_update_interval=4, exploration_initial_eps=0.05,
                    exploration_final_eps=0.05, policy_kwargs={"net_arch": [64, 64]}, device="cpu", seed=0)
    model.learn(200)  # untimed: past learning_starts
    benchmark.group = "value-based training, CartPole-v1"
    benchmark.extra_info.update(kind="value_training", algo="sb3-dqn", env="CartPole-v1", seeds=1,
                                env_steps_per_call=VECTOR_STEPS, sb3_version=sb3.__version__)
    benchmark.pedantic(lambda: model.learn(VECTOR_STEPS, reset_num_timesteps=False), rounds=3, iterations=1)
    RATES["sb3-dqn"] = VECTOR_STEPS / benchmark.stats.stats.median
    for algo in ("dqn", "bootdqn"):
        if algo in RATES:
            print(f"\n{algo} ({SEEDS} seeds) {RATES[algo]:,.0f} env-steps/s vs SB3 DQN (1 seed) "
                  f"{RATES['sb3-dqn']:,.0f}: {RATES[algo] / RATES['sb3-dqn']:.1f}x")
