"""Loading what the leaderboard is built from: the finished jobs of a results database, or the
committed export (``results.csv`` + ``cells.csv``), as two canonical frames (curves, cells)."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ebo_bench.leaderboard.errors import LeaderboardError

CURVE_FIELDS = ("agent", "env", "seed", "update", "env_steps", "paper_metric")
CELL_FIELDS = ("agent", "algo", "clip_eps", "env", "seeds", "num_seeds", "total_timesteps", "num_updates",
               "num_envs", "steps_per_env", "paper_updates", "budget_scale", "gymnax_compat", "env_kwargs", "device",
               "torch_threads", "package_version", "git_revision", "torch_version", "config_hash", "launcher",
               "hardware", "cpu_model", "torch_cpu_capability", "wall_time_s", "job_ids")
TEXT_FIELDS = ("agent", "algo", "env", "seeds", "gymnax_compat", "env_kwargs", "device", "package_version",
               "git_revision", "torch_version", "config_hash", "launcher", "hardware", "cpu_model",
               "torch_cpu_capability", "job_ids")
# Columns an export written before they existed lacks, and what they were then: every cell was a
# PPO-family agent at PPO's 64 envs x 128 steps per update, and runs did not record their CPU.
PPO_FAMILY = ("ppo", "ecppo", "laplace-ecppo")
ADDED_FIELDS = {"num_envs": 64, "steps_per_env": 128, "cpu_model": "", "torch_cpu_capability": ""}


def layout(agent_config: dict[str, Any]) -> tuple[int, int]:
    """``(envs, steps per env)`` of one update (iteration) per seed, from a run's recorded agent
    configuration: a value agent's ``num_envs`` x ``iteration_steps / num_envs``, PPO's
    ``num_envs`` x ``num_steps``; a ``KeyError`` naming what is missing otherwise."""
    if "iteration_steps" in agent_config:
        envs = int(agent_config.get("num_envs", 1))
        return envs, int(agent_config["iteration_steps"]) // envs
    if "num_steps" in agent_config:
        return int(agent_config["num_envs"]), int(agent_config["num_steps"])
    raise KeyError("neither iteration_steps nor num_envs and num_steps")


def recorded(job: dict[str, Any], key: str) -> str:
    """A provenance value the job recorded (its column, e.g. ``cpu_model`` and ``cpu_capability``,
    torch's CPU capability; or in its settings or configuration), else ``""`` (jobs trained before
    runs recorded it)."""
    for where in (job, job.get("settings") or {}, job.get("config") or {}):
        if where.get(key) not in (None, ""):
            return str(where[key])
    return ""


def seed_text(seeds: Sequence[int]) -> str:
    seeds = sorted(int(s) for s in seeds)
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds))


def wall_time(elapsed: Sequence[float | None]) -> float:
    """Training time of a job from its per-update ``elapsed_s`` (which restarts at each resume)."""
    total, last = 0.0, 0.0
    for value in elapsed:
        if value is None or (isinstance(value, float) and math.isnan(value)):
            continue
        if value < last:  # a resumed segment began
            total += last
        last = value
    return total + last


def load_database(path: str | Path) -> tuple[Any, Any]:
    """``(curves, cells)`` DataFrames of the finished jobs in the database at ``path``.

    Per agent (algo + clip range) and task the budget of the latest finished job is used, with
    every finished job of that configuration at that budget (a seed trained twice: the later job).
    """
    import pandas as pd

    from ebo_bench.presets import DEFAULT_UPDATES, PAPER_UPDATES, paper_total_timesteps
    from ebo_bench.results import ResultsStore, ResultsStoreError
    from ebo_bench.sweep import job_agent_name

    path = Path(path)
    if not path.is_file():
        raise LeaderboardError(
            f"no results database at {path}: run `ebo-bench sweep --db {path} ...` first, or regenerate from the "
            "committed export with `ebo-bench leaderboard --from leaderboard/results.csv`")
    try:
        store = ResultsStore(path, readonly=True)
    except ResultsStoreError as error:
        raise LeaderboardError(str(error)) from None
    with store:
        jobs = [j for j in store.jobs() if j["status"] == "finished"]
        if not jobs:
            held = ", ".join(f"{n} {s}" for s, n in store.status_counts().items()) or "no jobs at all"
            raise LeaderboardError(
                f"results database {path} holds no finished job ({held}): finish a sweep first "
                "(`ebo-bench sweep` resumes unfinished cells)")
        sweep_rows = {job_id: (r["launcher"], r["hardware"], r["budget_scale"])
                      for job_id, r in store.sweep_cells().items()}
        groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
        for job in jobs:
            name = job_agent_name(job)
            groups.setdefault((name, job["env"]), []).append(job)
        curve_rows, cell_rows = [], []
        for (name, env), group in sorted(groups.items()):
            latest = max(group, key=lambda j: j["job_id"])
            same = [j for j in group if j["config_hash"] == latest["config_hash"]]
            by_seed: dict[int, tuple[int, int]] = {}
            for job in sorted(same, key=lambda j: j["job_id"]):
                for seed, run_id in zip(job["seeds"], store.run_ids(job["job_id"]), strict=True):
                    by_seed[int(seed)] = (job["job_id"], run_id)
            used_jobs = sorted({job_id for job_id, _ in by_seed.values()})
            wall = 0.0
            for job_id in used_jobs:
                first_run = store.run_ids(job_id)[0]
                wall += wall_time([r["elapsed_s"] for r in store.curve(first_run)])
            for seed, (job_id, run_id) in sorted(by_seed.items()):
                for row in store.curve(run_id):
                    if row["paper_metric"] is None:  # never skipped: "final" would silently move back
                        raise LeaderboardError(
                            f"results database {path}: job {job_id} ({name} on {env}, seed {seed}) has no paper "
                            f"metric at update {int(row['update_index']) + 1}; retrain that cell")
                    curve_rows.append((name, env, seed, int(row["update_index"]) + 1, int(row["env_steps"]),
                                       float(row["paper_metric"])))
            agent_config = latest["config"]["agent"]
            try:
                num_envs, steps_per_env = layout(agent_config)
            except KeyError as error:
                raise LeaderboardError(f"results database {path}: job {latest['job_id']} ({name} on {env}) records "
                                       f"no rollout layout in its agent configuration ({error.args[0]})") from None
            paper_updates = PAPER_UPDATES.get(env, DEFAULT_UPDATES)
            launcher, machine, scale = sweep_rows.get(latest["job_id"], ("train", None, None))
            if scale is None:  # trained by `ebo-bench train`: the budget as a fraction of the paper's
                scale = 1.0 if agent_config["total_timesteps"] == paper_total_timesteps(env) \
                    else round(latest["num_updates"] / paper_updates, 6)
            cell_rows.append({
                "agent": name, "algo": latest["algo"], "clip_eps": agent_config.get("clip_eps"), "env": env,
                "seeds": seed_text(by_seed), "num_seeds": len(by_seed),
                "total_timesteps": int(agent_config["total_timesteps"]), "num_updates": int(latest["num_updates"]),
                "num_envs": num_envs, "steps_per_env": steps_per_env,
                "paper_updates": paper_updates,
                "budget_scale": float(scale),
                "gymnax_compat": latest["config"].get("gymnax_compat"),
                "env_kwargs": json.dumps(latest["config"].get("env_kwargs", {}), sort_keys=True),
                "device": latest["settings"].get("device"), "torch_threads": latest["settings"].get("torch_threads"),
                "package_version": latest["package_version"], "git_revision": latest["git_revision"],
                "torch_version": latest["torch_version"], "config_hash": latest["config_hash"],
                "launcher": launcher, "hardware": machine or "unrecorded", "cpu_model": recorded(latest, "cpu_model"),
                "torch_cpu_capability": recorded(latest, "cpu_capability"), "wall_time_s": round(wall, 3),
                "job_ids": " ".join(map(str, used_jobs)),
            })
    curves = pd.DataFrame(curve_rows, columns=list(CURVE_FIELDS))
    cells = pd.DataFrame(cell_rows, columns=list(CELL_FIELDS))
    return _canonical(curves, cells)


def load_export(path: str | Path) -> tuple[Any, Any]:
    """``(curves, cells)`` from ``results.csv`` and the ``cells.csv`` beside it."""
    import pandas as pd

    path = Path(path)
    cells_path = path.with_name("cells.csv")
    for p in (path, cells_path):
        if not p.is_file():
            raise LeaderboardError(f"no export at {p}: `ebo-bench leaderboard --db PATH` writes results.csv and "
                                   "cells.csv; give --from the results.csv of such a folder")
    try:
        curves = pd.read_csv(path, dtype={"agent": str, "env": str}, keep_default_na=True)
        cells = pd.read_csv(cells_path, dtype=dict.fromkeys(TEXT_FIELDS, str), keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as error:
        raise LeaderboardError(f"cannot read the export {path}: {error}") from None
    if "num_envs" not in cells.columns and "algo" in cells.columns:
        others = sorted(set(cells["algo"]) - set(PPO_FAMILY))
        if others:
            raise LeaderboardError(f"the export {path} has agents {others} but no layout columns (num_envs, "
                                   "steps_per_env); regenerate it from the database")
        cells = cells.assign(**{k: v for k, v in ADDED_FIELDS.items() if k not in cells.columns})
    missing = [c for c in CURVE_FIELDS if c not in curves.columns] + [c for c in CELL_FIELDS if c not in cells.columns]
    if missing:
        raise LeaderboardError(f"the export {path} lacks columns {missing}; regenerate it from the database")
    if curves.empty or cells.empty:
        raise LeaderboardError(f"the export {path} holds no results")
    metric = pd.to_numeric(curves["paper_metric"], errors="coerce")
    bad = ~np.isfinite(metric.to_numpy(dtype=np.float64))
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raw = curves["paper_metric"].iloc[row]
        raise LeaderboardError(
            f"the export {path}: paper_metric {raw if isinstance(raw, str) else str(float(raw))!r} on line {row + 2} "
            f"({curves['agent'].iloc[row]} on {curves['env'].iloc[row]}) is not a finite number; every "
            "update of a ranked run has one")
    try:
        return _canonical(curves[list(CURVE_FIELDS)], cells[list(CELL_FIELDS)])
    except (ValueError, TypeError) as error:
        raise LeaderboardError(f"the export {path} or its cells.csv has a value of the wrong type: {error}") from None


def _canonical(curves: Any, cells: Any) -> tuple[Any, Any]:
    """Sorted rows and fixed dtypes, so the database and the export give identical frames."""
    curves = curves.astype({"agent": str, "env": str, "seed": np.int64, "update": np.int64, "env_steps": np.int64,
                            "paper_metric": np.float64})
    cells = cells.astype({"clip_eps": np.float64, "num_seeds": np.int64, "total_timesteps": np.int64,
                          "num_updates": np.int64, "num_envs": np.int64, "steps_per_env": np.int64,
                          "paper_updates": np.int64, "budget_scale": np.float64,
                          "torch_threads": np.int64, "wall_time_s": np.float64})
    for column in TEXT_FIELDS:
        cells[column] = cells[column].fillna("").astype(str)
    order = task_order(cells["env"])
    curves = curves.assign(_t=curves["env"].map(order)).sort_values(["_t", "agent", "seed", "update"]) \
        .drop(columns="_t").reset_index(drop=True)
    cells = cells.assign(_t=cells["env"].map(order)).sort_values(["_t", "agent"]).drop(columns="_t") \
        .reset_index(drop=True)
    return curves, cells


def task_order(envs: Any) -> dict[str, int]:
    from envs.registry import TASKS

    known = list(TASKS)
    names = sorted(set(envs), key=lambda e: (known.index(e) if e in known else len(known), e))
    return {e: i for i, e in enumerate(names)}


def agent_order(agents: Sequence[str]) -> list[str]:
    from ebo_bench.sweep import SUITES

    suite = list(SUITES["paper-ppo"])
    return sorted(set(agents), key=lambda a: (suite.index(a) if a in suite else len(suite), a))

