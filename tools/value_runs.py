"""The value-based agents' result cells of the README (issue 18's DeepSea and CartPole-v1 cells),
trained one after another into one results database, each resumable.

    python tools/value_runs.py --db results/value_agents.db [--only langevin-dqn,eve]

Rerunning the same command continues where it stopped: a finished cell is skipped, an
interrupted one resumed from its checkpoint (``ebo-bench train --resume``), a new one started.
Every cell is 5 seeds (0-4) x 10 iterations = 81,920 env steps per seed, Gymnax 1.0.1 rules
(DeepSea's randomized action map), one torch thread.
"""

from __future__ import annotations

import argparse
import sys
import time

SEEDS = [0, 1, 2, 3, 4]
STEPS = 10 * 8192
AGENTS = [("langevin-dqn", {}), ("lmcdqn", {}), ("eve", {}), ("bootdqn", {}), ("dqn", {}), ("bdqn", {}),
          ("smc-dqn", {})]
POINT = ("langevin-dqn", {"variant": "point"})  # 10 gradient updates per env step: its cells come last
TASKS = [("DeepSea-bsuite", {"size": 10}), ("DeepSea-bsuite", {"size": 20}), ("CartPole-v1", {})]


def cells():
    for env, env_kwargs in TASKS:
        for algo, overrides in AGENTS:
            if env == "CartPole-v1" and algo in ("bootdqn", "dqn"):
                continue  # their CartPole cells come from the value tier
            yield algo, overrides, env, env_kwargs
    for env, env_kwargs in TASKS:
        yield (*POINT, env, env_kwargs)


def main(argv: list[str] | None = None) -> int:
    from ebo_bench.results import ResultsStore
    from ebo_bench.runner import ResumeError, train

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--db", default="results/value_agents.db")
    parser.add_argument("--only", default="", help="comma-separated agents to run (default: all)")
    args = parser.parse_args(argv)
    only = set(filter(None, args.only.split(",")))
    for algo, overrides, env, env_kwargs in cells():
        if only and algo not in only:
            continue
        label = f"{algo}{''.join(f'+{k}={v}' for k, v in overrides.items())} on {env} {env_kwargs or ''}"
        common = dict(overrides=overrides, total_timesteps=STEPS, env_kwargs=env_kwargs, gymnax_compat="1.0.1",
                      threads=1, checkpoint_every=1, progress=False)
        start = time.perf_counter()
        with ResultsStore(args.db) as store:
            try:
                result = train(algo, env, SEEDS, store, resume=True, **common)
            except ResumeError as error:
                if "already finished" in str(error) or "diverged" in str(error):
                    print(f"{label}: done before ({str(error).split(':')[1].strip()[:60]})", flush=True)
                    continue
                result = train(algo, env, SEEDS, store, **common)
        print(f"{label}: {result.status}, final {result.final_metric.mean():.4f}, "
              f"{time.perf_counter() - start:.0f} s", flush=True)
        if result.status == "interrupted":
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
