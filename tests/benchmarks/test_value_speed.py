"""Value-based training speed: total env-steps/s of every value-based agent at its defaults
(``bootdqn`` with K = 10; ``langevin-dqn`` in both variants; the point variant takes 10 gradient
updates per env step) on CartPole-v1 over 1, 5 and 20 seeds, and Stable-Baselines3's DQN (one
seed) with the same network, batch, buffer and training frequency in the same run, when SB3 is
installed; ``bdqn`` and ``smc-dqn`` (K = 10) beside them (``us_per_env_step`` in the extra info).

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
AGENTS = [("dqn", {}), ("bootdqn", {"ensemble_size": 10}), ("langevin-dqn", {}),
          ("langevin-dqn", {"variant": "point"}), ("lmcdqn", {}), ("eve", {}), ("bdqn", {}), ("smc-dqn", {})]
RATES: dict[str, float] = {}


def cartpole(n: int) -> TaskVectorEnv:
    return TaskVectorEnv(task_path("CartPole-v1"), num_envs=n, gymnax_compat="0.0.x")


@pytest.mark.parametrize("seeds", [1, 5, SEEDS])
@pytest.mark.parametrize(("algo", "overrides"), AGENTS, ids=["dqn", "bootdqn", "langevin-dqn", "langevin-dqn-point",
                                                             "lmcdqn", "eve", "bdqn", "smc-dqn"])
def test_value_agent_throughput(benchmark, request, algo, overrides, seeds):
    settings = {"total_timesteps": 10**6, "iteration_steps": VECTOR_STEPS, "eval_episodes": 0, **overrides}
    agent = make_agent(algo, cartpole, list(range(seeds)), settings)
    agent.run_iteration()  # untimed: the replay fills past learning_starts
    if agent.config.learning_starts > VECTOR_STEPS:  # eve's burn-in: past it before timing
        for _ in range(agent.config.learning_starts // VECTOR_STEPS):
            agent.run_iteration()
    name = algo + "".join(f"+{k}={v}" for k, v in overrides.items() if k != "ensemble_size")
    benchmark.group = f"value-based training, CartPole-v1, {seeds} seed(s)"
    benchmark.extra_info.update(kind="value_training", algo=name, env="CartPole-v1", seeds=seeds,
                                env_steps_per_call=VECTOR_STEPS * seeds, threads=torch.get_num_threads())
    cpu = []

    def iteration():
        start = time.process_time()
        agent.run_iteration()
        agent.finish_iteration()
        cpu.append(time.process_time() - start)

    benchmark.pedantic(iteration, rounds=3, iterations=1)
    if benchmark.stats is not None and seeds == SEEDS and not overrides.get("variant"):
        RATES[algo] = VECTOR_STEPS * seeds / benchmark.stats.stats.median
    benchmark.extra_info["cpu_env_steps_per_s"] = VECTOR_STEPS * seeds / sorted(cpu)[len(cpu) // 2]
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
