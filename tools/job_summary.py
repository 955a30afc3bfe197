"""Summarise the jobs of a results database as Markdown: per agent and task, the iterations every
seed has done, and over the seeds (mean +- SEM) the paper metric at that common last iteration, the
greedy evaluation return there (value-based agents), and how many seeds are at or above a threshold.

    python tools/job_summary.py results/ebo_bench.db [--threshold 0.9]

Opens the database read-only (nothing is written, an older schema is read as it is). Jobs of the
same agent name, task and task parameters are pooled, so seeds trained in separate jobs count
together.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ebo_bench.results import ResultsStore  # noqa: E402
from ebo_bench.sweep import job_agent_name  # noqa: E402


def mean_sem(values: list[float]) -> str:
    values = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if len(values) == 0:
        return "n/a"
    if len(values) == 1:
        return f"{values[0]:.3g}"
    return f"{values.mean():.3g} ± {values.std(ddof=1) / math.sqrt(len(values)):.2g}"


def summary(db: str, threshold: float) -> str:
    groups: dict[tuple, list] = defaultdict(list)
    with ResultsStore(db, readonly=True) as store:
        for job in store.jobs():
            key = (job_agent_name(job), job["env"], json.dumps(job["config"].get("env_kwargs", {}), sort_keys=True),
                   job["config"].get("gymnax_compat"))
            for run_id in store.run_ids(job["job_id"]):
                curve = store.curve(run_id)
                if curve:
                    groups[key].append((job, curve))
    lines = ["| agent | task | parameters | seeds | iterations done by every seed (env steps per seed) | status | "
             f"paper metric there | greedy eval return there | seeds >= {threshold:g} |",
             "| --- | --- | --- | ---: | --- | --- | --- | --- | ---: |"]
    for (agent, env, kwargs, compat), runs in sorted(groups.items()):
        common = min(len(curve) for _, curve in runs)  # the last iteration every seed has
        finals = [curve[common - 1]["paper_metric"] for _, curve in runs]
        evals = [curve[common - 1].get("eval_return") for _, curve in runs]
        totals = sorted({job["num_updates"] for job, _ in runs})
        statuses = sorted({job["status"] for job, _ in runs})
        done_text = f"{common} of {'/'.join(map(str, totals))} ({runs[0][1][common - 1]['env_steps']:,})"
        above = sum(f >= threshold for f in finals if f is not None)
        lines.append(f"| {agent} | {env} | {kwargs}, Gymnax {compat} | {len(runs)} | {done_text} | "
                     f"{', '.join(statuses)} | {mean_sem(finals)} | {mean_sem(evals)} | {above} of {len(runs)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("db", nargs="+", help="results database(s)")
    parser.add_argument("--threshold", type=float, default=0.9, help="a seed 'solves' at a final metric >= this")
    args = parser.parse_args(argv)
    for db in args.db:
        print(summary(db, args.threshold))
    return 0


if __name__ == "__main__":
    sys.exit(main())
