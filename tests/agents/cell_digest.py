"""Train a few updates of committed leaderboard cells and print, as JSON, each cell's curve (paper
metric per seed per update) and a digest of the agent's whole state afterwards (parameters,
optimiser moments, generators, env states), with the numerics in force.

``tests/agents/test_committed_cells.py`` runs it in a child process with
``EBO_BENCH_REPRODUCIBLE=1`` (torch and numpy pick their kernels when they load, so the mode
cannot be switched on inside the test process). To re-record the reproducible reference after a
change that is meant to change the numbers:

    EBO_BENCH_REPRODUCIBLE=1 python tests/agents/cell_digest.py --record
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))  # run as a script from anywhere

import ebo_bench  # noqa: E402,F401  (first: applies the reproducible mode's settings, registers the ids)

REFERENCE = Path(__file__).resolve().parent / "reproducible_cells.json"
RESULTS = ROOT / "leaderboard" / "results.csv"
# (leaderboard name, algo, clip, task, updates): one PPO and one ECPPO cell of the CPU tier.
CELLS = (("ppo-c0.4", "ppo", 0.4, "Catch-bsuite", 2), ("ecppo-c0.1", "ecppo", 0.1, "UmbrellaChain-bsuite", 2))


def cell_seeds(name: str, env: str) -> list[int]:
    import pandas as pd

    recorded = pd.read_csv(RESULTS)
    return sorted(int(s) for s in recorded[(recorded.agent == name) & (recorded.env == env)].seed.unique())


def run_cell(algo: str, clip: float, env: str, updates: int, seeds: list[int],
             overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """``{"curve": [[metric per update] per seed], "state_sha256": ...}`` of ``updates`` updates."""
    import numpy as np
    import torch

    from ebo_bench.agents import make_agent
    from ebo_bench.presets import paper_preset
    from envs.core import TaskVectorEnv
    from envs.registry import task_path

    torch.set_num_threads(1)
    preset = paper_preset(env)

    def make_env(n: int) -> TaskVectorEnv:
        return TaskVectorEnv(task_path(env), num_envs=n, gymnax_compat=preset.gymnax_compat, **preset.env_kwargs)

    agent = make_agent(algo, make_env, seeds, {"clip_eps": clip, "total_timesteps": updates * 8192,
                                               **(overrides or {})})
    curves = []
    for _ in range(updates):
        metrics = agent.run_iteration()
        metrics.update(agent.finish_iteration())
        curves.append(np.asarray(metrics["paper_metric"], dtype=np.float64))
    return {"curve": np.array(curves).T.tolist(), "state_sha256": state_digest(agent.save())}


def state_digest(blob: bytes) -> str:
    """SHA-256 over every leaf of the unpacked checkpoint (path, dtype, shape, bytes), not over the
    archive's bytes, whose layout is torch's business."""
    import numpy as np
    import torch

    from ebo_bench.checkpoint import unpack

    digest = hashlib.sha256()

    def walk(node: Any, path: str) -> None:
        if isinstance(node, dict):
            for key in sorted(node, key=str):
                walk(node[key], f"{path}/{key}")
        elif isinstance(node, (list, tuple)):
            for i, item in enumerate(node):
                walk(item, f"{path}/{i}")
        elif isinstance(node, (torch.Tensor, np.ndarray, np.generic)):
            array = node.numpy() if isinstance(node, torch.Tensor) else np.asarray(node)
            digest.update(f"{path}:{array.dtype}:{array.shape}".encode())
            digest.update(np.ascontiguousarray(array).tobytes())
        else:
            digest.update(f"{path}={node!r}".encode())

    walk(unpack(blob), "")
    return digest.hexdigest()


def main(argv: list[str] | None = None) -> int:
    from ebo_bench import numerics

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", default="all", help="comma-separated leaderboard names, or all")
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                        help="an agent setting to change (the guard's own test of its teeth)")
    parser.add_argument("--record", action="store_true", help=f"write the result to {REFERENCE.name}")
    args = parser.parse_args(argv)
    from ebo_bench.settings import parse_assignments

    overrides = parse_assignments(args.settings)
    wanted = None if args.cells == "all" else set(args.cells.split(","))
    import torch

    out: dict[str, Any] = {"platform": numerics.platform(), "torch_version": torch.__version__, "cells": {}}
    for name, algo, clip, env, updates in CELLS:
        if wanted is None or name in wanted:
            out["cells"][f"{name} {env}"] = run_cell(algo, clip, env, updates, cell_seeds(name, env), overrides)
    if args.record:
        if out["platform"]["numerics"]["mode"] != "reproducible" or overrides:
            print("--record writes the reproducible reference: run it with EBO_BENCH_REPRODUCIBLE=1 and no --set",
                  file=sys.stderr)
            return 2
        REFERENCE.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
    print(json.dumps(out, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
