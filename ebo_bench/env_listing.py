"""``ebo-bench envs``: every registered task with its spaces, step limit and Gymnax semantics."""

from __future__ import annotations

import argparse
import json

from envs.core import GYMNAX_VERSIONS
from envs.registry import TASKS, make_task


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--gymnax-compat", choices=GYMNAX_VERSIONS, default="1.0.1",
                        help="Gymnax semantics to describe (default: %(default)s)")
    parser.add_argument("--json", action="store_true", help="print JSON lines instead of a table")


def describe_all(gymnax_compat: str = "1.0.1") -> list[dict]:
    rows = []
    for gymnax_id in TASKS:
        try:
            rows.append(make_task(gymnax_id, gymnax_compat=gymnax_compat).describe())
        except (ImportError, FileNotFoundError) as error:  # e.g. MNIST files not present
            rows.append({"id": f"ebo_bench/{gymnax_id}", "error": str(error)})
    return rows


def run(args: argparse.Namespace) -> int:
    rows = describe_all(args.gymnax_compat)
    if args.json:
        for row in rows:
            print(json.dumps({k: list(v) if isinstance(v, tuple) else v for k, v in row.items()}))
        return 0
    header = f"{'id':34} {'observation':>14} {'dtype':>8} {'actions':>7} {'step limit':>10}  gymnax"
    print(header)
    print("-" * len(header))
    for row in rows:
        if "error" in row:
            print(f"{row['id']:34} unavailable: {row['error']}")
            continue
        shape = "x".join(map(str, row["observation_shape"]))
        print(f"{row['id']:34} {shape:>14} {row['observation_dtype']:>8} {row['num_actions']:>7} "
              f"{row['max_steps_in_episode']:>10}  {row['gymnax_compat']}")
    return 0
