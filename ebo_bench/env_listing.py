"""``ebo-bench envs``: every registered task with its spaces, step limit and Gymnax semantics."""

from __future__ import annotations

import argparse
import importlib
import json

import numpy as np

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
        except FileNotFoundError as error:  # e.g. the MNIST files are not there: describe the class
            module, _, name = TASKS[gymnax_id].partition(":")
            cls = getattr(importlib.import_module(module), name)
            rows.append({
                "id": f"ebo_bench/{gymnax_id}",
                "observation_shape": cls.observation_shape,
                "observation_dtype": np.dtype(cls.observation_dtype).name,
                "num_actions": cls.num_actions,
                "max_steps_in_episode": int(cls.Params().max_steps_in_episode),
                "gymnax_compat": gymnax_compat,
                "note": str(error).split(";")[0],
            })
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
    notes = []
    for row in rows:
        shape = "x".join(map(str, row["observation_shape"]))
        mark = ""
        if "note" in row:
            notes.append(row["note"])
            mark = f"  (see note {len(notes)})"
        print(f"{row['id']:34} {shape:>14} {row['observation_dtype']:>8} {row['num_actions']:>7} "
              f"{row['max_steps_in_episode']:>10}  {row['gymnax_compat']}{mark}")
    for number, note in enumerate(notes, 1):
        print(f"\nnote {number}: {note}")
    return 0
