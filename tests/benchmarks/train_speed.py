"""Training speed of PPO and ECPPO, S seeds at once, against the authors' JAX code on this CPU.

For each agent and task: env-steps/s over all seeds, wall and CPU time, the paper's metric
(final update and mean over training, over seeds), and the update phase's achieved matmul
GFLOP/s beside torch's own batched-matmul rate at exactly the update's shapes, timed in the same
process. ``--profile`` adds a torch.profiler table of two updates (where the time goes).

    python tests/benchmarks/train_speed.py                       # PPO + ECPPO, CartPole 200 + Breakout 122
    python tests/benchmarks/train_speed.py --envs CartPole-v1 --algos ecppo --updates 20 --profile

Reference, the authors' code (JAX, CPU, this machine, one seed): CartPole 200 updates PPO 32 s
(51k env-steps/s), ECPPO 84 s (20k); Breakout 122 updates PPO 58 s (17k), ECPPO 168 s (6k);
PureJaxRL PPO, 20 seeds vmapped: 48k env-steps/s in total.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import ebo_bench  # noqa: E402,F401
from ebo_bench.agents import make_agent  # noqa: E402
from ebo_bench.presets import paper_preset  # noqa: E402
from envs.core import keep_freed_memory_for_reuse  # noqa: E402

UPDATES = {"CartPole-v1": 200, "Breakout-MinAtar": 122}
# The authors' JAX code, one seed, env-steps/s on this machine; the issue's targets are multiples.
REFERENCE = {("ppo", "CartPole-v1"): 51e3, ("ecppo", "CartPole-v1"): 20e3,
             ("ppo", "Breakout-MinAtar"): 17e3, ("ecppo", "Breakout-MinAtar"): 6e3}
TARGET_FACTOR = {"CartPole-v1": 3.0, "Breakout-MinAtar": 1.3}


def matmuls_of_update(agent) -> list[tuple[str, int, int, int, int, int]]:
    """Every matmul of one ``learn()``: ``(kind, groups, m, k, n, count)`` for a batched
    ``[groups, m, k] @ [groups, k, n]``. Forward, weight-gradient and input-gradient products of
    each layer (no input gradient into the observations), plus Laplace's Fisher pass."""
    c = agent.config
    S, B, D, H = agent.num_seeds, c.minibatch_size, agent.obs_features, c.hidden_size
    steps = c.update_epochs * c.num_minibatches
    out = []

    def mlp(members: int, width_out: int, tag: str) -> None:
        M = members
        first = (S * M, B, D, H) if (M == 1 or D <= H) else (S, B, D, M * H)
        layers = [first, (S * M, B, H, H), (S * M, B, H, width_out)]
        for i, (g, m, k, n) in enumerate(layers):
            out.append((f"{tag}{i + 1} forward", g, m, k, n, steps))
            out.append((f"{tag}{i + 1} weight grad", g, k, m, n, steps))  # x^T dz: [k, m] @ [m, n]
            if i > 0:
                out.append((f"{tag}{i + 1} input grad", g, m, n, k, steps))  # dz W^T: [m, n] @ [n, k]

    mlp(1, agent.num_actions, "actor")
    mlp(agent.critic_members, 1, "critic")
    if agent.laplace is not None:  # Fisher: forward, two input grads, three squared weight grads
        for i, (k, n) in enumerate([(D, H), (H, H), (H, 1)]):
            out.append((f"fisher{i + 1} forward", S, B, k, n, steps))
            out.append((f"fisher{i + 1} squared grad", S, k, B, n, steps))
            if i > 0:
                out.append((f"fisher{i + 1} input grad", S, B, n, k, steps))
    return out


def flops(matmuls) -> float:
    return sum(2.0 * g * m * k * n * count for _, g, m, k, n, count in matmuls)


def bmm_seconds(matmuls, repeats: int = 5) -> float:
    """CPU seconds torch's batched matmul needs for every matmul of one update, timed at each
    shape (the best of ``repeats`` runs of 3 calls, output preallocated)."""
    total = 0.0
    for _, g, m, k, n, count in matmuls:
        a, b, out = torch.randn(g, m, k), torch.randn(g, k, n), torch.empty(g, m, n)
        torch.bmm(a, b, out=out)
        best = min(_cpu_time(lambda: torch.bmm(a, b, out=out)) for _ in range(repeats)) / 3  # noqa: B023
        total += best * count
    return total


def _cpu_time(fn) -> float:
    start = time.process_time()
    for _ in range(3):
        fn()
    return time.process_time() - start


def run_one(algo: str, env: str, seeds: int, updates: int, profile: bool) -> dict:
    preset = paper_preset(env)
    from envs.core import TaskVectorEnv
    from envs.registry import task_path

    make_env = lambda n: TaskVectorEnv(task_path(env), num_envs=n, gymnax_compat=preset.gymnax_compat,  # noqa: E731
                                       **preset.env_kwargs)
    # The paper's schedule: the learning rate anneals over the task's full budget even when the
    # benchmark stops early.
    agent = make_agent(algo, make_env, list(range(seeds)), {"total_timesteps": preset.total_timesteps})
    updates = min(updates, agent.num_updates)
    metric = np.zeros((updates, seeds))
    collect_s = learn_s = learn_cpu_s = 0.0
    usage = resource.getrusage(resource.RUSAGE_SELF)
    cpu, wall = time.process_time(), time.perf_counter()
    for u in range(updates):
        t0 = time.perf_counter()
        metric[u] = agent.run_iteration()["paper_metric"]
        t1, c1 = time.perf_counter(), time.process_time()
        agent.finish_iteration()
        learn_s += time.perf_counter() - t1
        learn_cpu_s += time.process_time() - c1
        collect_s += t1 - t0
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    after = resource.getrusage(resource.RUSAGE_SELF)
    matmuls = matmuls_of_update(agent)
    update_flops = flops(matmuls)
    reference_s = bmm_seconds(matmuls)
    steps = updates * agent.steps_per_update * seeds
    row = {
        "algo": algo, "env": env, "seeds": seeds, "updates": updates,
        "env_steps_per_s": steps / wall, "wall_s": wall, "cpu_s": cpu,
        "system_s": after.ru_stime - usage.ru_stime, "collect_s": collect_s, "learn_s": learn_s,
        "learn_cpu_s": learn_cpu_s, "env_steps_per_cpu_s": steps / cpu,
        "final_metric": float(metric[-1].mean()), "final_metric_min": float(metric[-1].min()),
        "mean_metric": float(metric.mean()),
        "update_gflop": update_flops / 1e9, "update_gflops_achieved": update_flops * updates / learn_s / 1e9,
        # On CPU time: under a shared machine's load, wall time includes waiting for a core.
        "update_gflops_per_cpu_s": update_flops * updates / learn_cpu_s / 1e9,
        "bmm_gflops_same_shapes": update_flops / reference_s / 1e9,
        "load_average": os.getloadavg()[0], "threads": torch.get_num_threads(),
    }
    row["fraction_of_bmm"] = row["update_gflops_achieved"] / row["bmm_gflops_same_shapes"]
    row["fraction_of_bmm_cpu"] = row["update_gflops_per_cpu_s"] / row["bmm_gflops_same_shapes"]
    reference = REFERENCE.get((algo, env))
    if reference:
        row["vs_authors_one_seed"] = row["env_steps_per_s"] / reference
        row["target_factor"] = TARGET_FACTOR[env]
    if profile:
        row["profile"] = profile_updates(agent)
    return row


def profile_updates(agent, updates: int = 2) -> str:
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        for _ in range(updates):
            with torch.profiler.record_function("collect"):
                agent.run_iteration()
            with torch.profiler.record_function("learn"):
                agent.finish_iteration()
    return prof.key_averages(group_by_input_shape=True).table(
        sort_by="self_cpu_time_total", row_limit=20, max_name_column_width=32, max_shapes_column_width=60)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["ppo", "ecppo"])
    parser.add_argument("--envs", nargs="+", default=list(UPDATES))
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--updates", type=int, default=None, help="updates per run (default: 200 / 122)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--profile", action="store_true")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    keep_freed_memory_for_reuse()
    rows = []
    for env in args.envs:
        for algo in args.algos:
            try:
                paper_preset(env)
                from envs.registry import make_task

                make_task(env)
            except (ValueError, ImportError) as error:
                print(f"skipping {env}: {error}", file=sys.stderr)
                break
            row = run_one(algo, env, args.seeds, args.updates or UPDATES.get(env, 10), args.profile)
            rows.append(row)
            print_row(row)
            if args.json:
                args.json.write_text(json.dumps(rows, indent=1))
    print()
    print("env-steps/s over all seeds on wall time (and on CPU time); update GFLOP/s on wall (CPU) time against "
          "torch.bmm at the update's shapes")
    print(f"{'agent':6} {'task':17} {'seeds':>5} {'upd':>4} {'env-steps/s':>11} {'(cpu)':>9} {'x authors':>9} "
          f"{'wall s':>7} {'cpu s':>7} {'final':>7} {'mean':>7} {'GFLOP/s':>7} {'(cpu)':>6} {'bmm':>6} "
          f"{'frac':>5} {'(cpu)':>5} {'load':>5}")
    for r in rows:
        print(f"{r['algo']:6} {r['env']:17} {r['seeds']:5d} {r['updates']:4d} {r['env_steps_per_s']:11,.0f} "
              f"{r['env_steps_per_cpu_s']:9,.0f} {r.get('vs_authors_one_seed', float('nan')):9.2f} "
              f"{r['wall_s']:7.1f} {r['cpu_s']:7.1f} {r['final_metric']:7.1f} {r['mean_metric']:7.1f} "
              f"{r['update_gflops_achieved']:7.1f} {r['update_gflops_per_cpu_s']:6.1f} "
              f"{r['bmm_gflops_same_shapes']:6.1f} {r['fraction_of_bmm']:5.0%} {r['fraction_of_bmm_cpu']:5.0%} "
              f"{r['load_average']:5.1f}")
    return 0


def print_row(row: dict) -> None:
    shown = {k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items() if k != "profile"}
    print(json.dumps(shown), flush=True)
    if "profile" in row:
        print(row["profile"], flush=True)


if __name__ == "__main__":
    sys.exit(main())
