"""Env-steps/s of every port at batch 1, 64 and 1024, beside Gymnax (jit + vmap + scan) on the
same CPU in the same run, and Gymnasium's own numpy ``CartPoleVectorEnv`` at batch 64.

    python tests/benchmarks/env_speed.py [--tasks CartPole-v1 ...] [--seconds 1.0]
        [--gymnax-python .venv-gymnax/bin/python] [--json results/env_speed.json]

Gymnax is timed in-process when it imports, else in a subprocess of ``--gymnax-python`` (the
reference oracle lives in its own environment); its scan sums the observations, rewards and
flags so that XLA cannot drop the work a real consumer needs. Actions are uniform random, drawn before
timing; every env-step counts, resets included (same-step autoreset, as Gymnax).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

BATCHES = (1, 64, 1024)
TEST_KWARGS = {"MNISTBandit-bsuite": {"data_dir": str(ROOT / "tests" / "fixtures" / "mnist_tiny")}}

GYMNAX_TIMER = r'''
import json, sys, time
import jax, jax.numpy as jnp, gymnax
tasks, batches, seconds = json.loads(sys.argv[1]), json.loads(sys.argv[2]), float(sys.argv[3])
out = {}
for task in tasks:
    try:
        env, params = gymnax.make(task)
    except Exception as error:  # e.g. MNIST cannot download offline
        out[task] = {"error": f"{type(error).__name__}: {error}"[:200]}
        continue
    out[task] = {}
    for n in batches:
        steps = 256
        def run(key):
            key, sub = jax.random.split(key)
            obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(sub, n), params)
            def body(carry, _):
                key, state, total = carry
                key, k_act, k_step = jax.random.split(key, 3)
                action = jax.random.randint(k_act, (n,), 0, env.num_actions)
                out = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(k_step, n), state, action, params)
                # Consume observation, reward and flags: unused outputs would be compiled away.
                total = total + out[0].sum() + out[2].sum() + out[3].sum() + out[4].sum()
                return (key, out[1], total), None
            (_, _, total), _ = jax.lax.scan(body, (key, state, jnp.float32(0)), None, length=steps)
            return total
        run = jax.jit(run)
        run(jax.random.PRNGKey(0)).block_until_ready()
        calls, start, durations = 0, time.perf_counter(), []
        while time.perf_counter() - start < seconds:
            begin = time.perf_counter()
            run(jax.random.PRNGKey(calls + 1)).block_until_ready()
            durations.append(time.perf_counter() - begin)
            calls += 1
        out[task][str(n)] = calls * steps * n / (time.perf_counter() - start)
        # Also over the median call, the statistic of the pytest benchmarks (robust to load).
        out.setdefault("_median", {}).setdefault(task, {})[str(n)] = steps * n / sorted(durations)[len(durations) // 2]
import importlib.metadata
out["_versions"] = {"jax": jax.__version__, "gymnax": importlib.metadata.version("gymnax")}
print(json.dumps(out))
'''


def time_port(gymnax_id: str, num_envs: int, seconds: float) -> float:
    import gymnasium as gym

    import ebo_bench  # noqa: F401

    env = gym.make_vec(f"ebo_bench/{gymnax_id}", num_envs=num_envs, vectorization_mode="vector_entry_point",
                       **TEST_KWARGS.get(gymnax_id, {}))
    return steps_per_second(env, int(env.single_action_space.n), num_envs, seconds)


def steps_per_second(env, num_actions: int, num_envs: int, seconds: float) -> float:
    """Env-steps/s of ``env.step`` with uniform random actions drawn before timing."""
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, num_actions, size=(512, num_envs))
    for a in actions[:16]:
        env.step(a)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for a in actions:
            env.step(a)
        steps += len(actions)
    return steps * num_envs / (time.perf_counter() - start)


def time_gymnasium_cartpole(num_envs: int, seconds: float) -> float:
    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

    return steps_per_second(CartPoleVectorEnv(num_envs=num_envs), 2, num_envs, seconds)


def time_gymnax(tasks: list[str], seconds: float, python: str | None) -> dict:
    args = [json.dumps(tasks), json.dumps(list(BATCHES)), str(seconds)]
    try:
        import gymnax  # noqa: F401
        command = [sys.executable, "-c", GYMNAX_TIMER, *args]
    except ImportError:
        if python is None:
            return {}
        command = [python, "-c", GYMNAX_TIMER, *args]
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    result = subprocess.run(command, capture_output=True, text=True, env=env, check=False)
    if result.returncode != 0:
        print(f"gymnax timing failed:\n{result.stderr[-2000:]}", file=sys.stderr)
        return {}
    return json.loads(result.stdout.strip().splitlines()[-1])


def main() -> int:
    from envs.registry import TASKS

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="*", default=list(TASKS))
    parser.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    parser.add_argument("--gymnax-python", default=None, help="python of an environment with gymnax")
    parser.add_argument("--json", type=Path, default=None, help="also write the table here")
    args = parser.parse_args()

    print(f"ports: {len(args.tasks)} tasks x batches {BATCHES}, {args.seconds:.1f} s each", flush=True)
    ours = {}
    for task in args.tasks:
        ours[task] = {str(n): time_port(task, n, args.seconds) for n in BATCHES}
        print(f"  {task}: " + ", ".join(f"{n}: {v / 1e6:.3f}M" for n, v in ours[task].items()), flush=True)
    print("gymnax (jit + vmap + scan) ...", flush=True)
    theirs = time_gymnax(args.tasks, args.seconds, args.gymnax_python)
    gymnasium64 = time_gymnasium_cartpole(64, args.seconds)

    header = f"{'task':26}" + "".join(f"{'port@' + str(n):>12}" for n in BATCHES)
    header += "".join(f"{'gymnax@' + str(n):>13}" for n in BATCHES) + f"{'ratio@1024':>11}"
    print("\nenv-steps/s (M = millions)\n" + header + "\n" + "-" * len(header))
    for task in args.tasks:
        row = f"{task:26}" + "".join(f"{ours[task][str(n)] / 1e6:>11.3f}M" for n in BATCHES)
        ref = theirs.get(task, {})
        if "error" in ref or not ref:
            row += f"{'n/a':>13}" * 3 + f"{'n/a':>11}"
        else:
            row += "".join(f"{ref[str(n)] / 1e6:>12.3f}M" for n in BATCHES)
            row += f"{ours[task]['1024'] / ref['1024']:>10.1f}x"
        print(row)
    print(f"\nGymnasium CartPoleVectorEnv @64: {gymnasium64 / 1e6:.3f}M env-steps/s; "
          f"ebo_bench CartPole-v1 @64: {ours.get('CartPole-v1', {}).get('64', float('nan')) / 1e6:.3f}M")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"ports": ours, "gymnax": theirs, "gymnasium_cartpole_64": gymnasium64},
                                        indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
