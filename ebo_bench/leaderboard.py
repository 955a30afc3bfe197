"""The leaderboard: tables, statistics and figures regenerated from the results database or
from its committed export (``leaderboard/results.csv`` + ``leaderboard/cells.csv``), as Markdown
(``README.md``) and as a static web page (``index.html``).

Per task and agent: the paper's metric (the mean return of the last finished episode of each
env over an update's steps, one number per update per seed) at the last update ("final") and
averaged over every update ("mean over training", the area under the curve that the paper's
regret uses), mean ± standard error over seeds. Across tasks, each kind of score is min-max
normalised between bounds measured on that same kind of score (``normalisation_bounds``) and
aggregated as rliable defines it (``ebo_bench.statistics``): IQM and gap to the upper bound with
95% stratified-bootstrap intervals, probability of improvement of every agent over its baseline
family (``BASELINE_OF``). Figure 5 is the appendix's relative regret, with bootstrap intervals.

Regeneration is deterministic: rows sorted, fixed bootstrap seeds, no timestamps but those in
the data, PNGs written without software/date metadata.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ebo_bench import statistics as st

CURVE_FIELDS = ("agent", "env", "seed", "update", "env_steps", "paper_metric")
CELL_FIELDS = ("agent", "algo", "clip_eps", "env", "seeds", "num_seeds", "total_timesteps", "num_updates",
               "paper_updates", "budget_scale", "gymnax_compat", "env_kwargs", "device", "torch_threads",
               "package_version", "git_revision", "torch_version", "config_hash", "launcher", "hardware",
               "wall_time_s", "job_ids")
RANDOM_FIELDS = ("env", "gymnax_compat", "env_kwargs", "method", "episodes", "random_return", "random_return_se")
RANDOM_METHOD = ("uniform-random actions, 64 envs reset with seed 0, actions from numpy default_rng(0), "
                 "first 4 episodes per env")

# Best achievable expected return, where it is known analytically (undiscounted episode return).
KNOWN_BEST: dict[str, tuple[float, str]] = {
    "CartPole-v1": (500.0, "500 steps balanced, the time limit"),
    "Catch-bsuite": (1.0, "every ball caught (+1)"),
    "DeepSea-bsuite": (0.99, "treasure (+1) minus 15 right-moves at 0.01/15 each (size 15)"),
    "UmbrellaChain-bsuite": (1.0, "umbrella choice right (+1); the fair +-1 coins before it have mean 0"),
    "DiscountingChain-bsuite": (1.1, "the one chain that pays 1.1 (mapping_seed 0), reached within the limit"),
    "MNISTBandit-bsuite": (1.0, "every digit labelled correctly (+1)"),
    "FourRooms-misc": (1.0, "goal reached (+1) within the time limit"),
}
CURVE_BOUND_FIELDS = ("env", "gymnax_compat", "env_kwargs", "method", "updates", "random_mean", "random_mean_se")
CURVE_METHOD = ("uniform-random actions, 64 envs reset with seed 0, actions from numpy default_rng(0), the paper "
                "metric over the cells' updates of 128 steps")
NOT_MEASURED = "the random policy's curve was not measured: the task's data was missing where this was first generated"
BEST_AGENT = "best agent in this table"
# The baseline family of each challenger family, by the job's algo: a challenger is compared with
# every agent of its baseline's family and paired with the one of the same settings (clip range).
# A new agent family adds one line here.
BASELINE_OF: dict[str, str] = {"ecppo": "ppo", "laplace-ecppo": "ppo", "bootdqn": "dqn"}
# Figure 5 is the paper's own pair: ECPPO c=0.2 relative to PPO c=0.2 (section 6, appendix B).
FIGURE5 = ("ecppo-c0.2", "ppo-c0.2")
BOOTSTRAP_SEED = 0


class LeaderboardError(Exception):
    """No data to build a leaderboard from, or data that cannot be read; the message says why."""


# ---- loading --------------------------------------------------------------------------


def _seed_text(seeds: Sequence[int]) -> str:
    seeds = sorted(int(s) for s in seeds)
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds))


def _wall_time(elapsed: Sequence[float | None]) -> float:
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
    import sqlite3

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
            counts = store.conn.execute("SELECT status, COUNT(*) FROM jobs GROUP BY status ORDER BY status").fetchall()
            held = ", ".join(f"{n} {s}" for s, n in counts) or "no jobs at all"
            raise LeaderboardError(
                f"results database {path} holds no finished job ({held}): finish a sweep first "
                "(`ebo-bench sweep` resumes unfinished cells)")
        try:
            sweep_rows = {r[0]: (r[1], r[2], r[3]) for r in store.conn.execute(
                "SELECT job_id, launcher, hardware, budget_scale FROM sweep_cells")}
        except sqlite3.OperationalError:
            sweep_rows = {}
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
                wall += _wall_time([r["elapsed_s"] for r in store.curve(first_run)])
            for seed, (job_id, run_id) in sorted(by_seed.items()):
                for row in store.curve(run_id):
                    if row["paper_metric"] is None:  # never skipped: "final" would silently move back
                        raise LeaderboardError(
                            f"results database {path}: job {job_id} ({name} on {env}, seed {seed}) has no paper "
                            f"metric at update {int(row['update_index']) + 1}; retrain that cell")
                    curve_rows.append((name, env, seed, int(row["update_index"]) + 1, int(row["env_steps"]),
                                       float(row["paper_metric"])))
            agent_config = latest["config"]["agent"]
            paper_updates = PAPER_UPDATES.get(env, DEFAULT_UPDATES)
            launcher, machine, scale = sweep_rows.get(latest["job_id"], ("train", None, None))
            if scale is None:  # trained by `ebo-bench train`: the budget as a fraction of the paper's
                scale = 1.0 if agent_config["total_timesteps"] == paper_total_timesteps(env) \
                    else round(latest["num_updates"] / paper_updates, 6)
            cell_rows.append({
                "agent": name, "algo": latest["algo"], "clip_eps": agent_config.get("clip_eps"), "env": env,
                "seeds": _seed_text(by_seed), "num_seeds": len(by_seed),
                "total_timesteps": int(agent_config["total_timesteps"]), "num_updates": int(latest["num_updates"]),
                "paper_updates": paper_updates,
                "budget_scale": float(scale),
                "gymnax_compat": latest["config"].get("gymnax_compat"),
                "env_kwargs": json.dumps(latest["config"].get("env_kwargs", {}), sort_keys=True),
                "device": latest["settings"].get("device"), "torch_threads": latest["settings"].get("torch_threads"),
                "package_version": latest["package_version"], "git_revision": latest["git_revision"],
                "torch_version": latest["torch_version"], "config_hash": latest["config_hash"],
                "launcher": launcher, "hardware": machine or "unrecorded", "wall_time_s": round(wall, 3),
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
        cells = pd.read_csv(cells_path, dtype={c: str for c in ("agent", "algo", "env", "seeds", "gymnax_compat",
                                                                 "env_kwargs", "device", "package_version",
                                                                 "git_revision", "torch_version", "config_hash",
                                                                 "launcher", "hardware", "job_ids")},
                            keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as error:
        raise LeaderboardError(f"cannot read the export {path}: {error}") from None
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
                          "num_updates": np.int64, "paper_updates": np.int64, "budget_scale": np.float64,
                          "torch_threads": np.int64, "wall_time_s": np.float64})
    for column in ("agent", "algo", "env", "seeds", "gymnax_compat", "env_kwargs", "device", "package_version",
                   "git_revision", "torch_version", "config_hash", "launcher", "hardware", "job_ids"):
        cells[column] = cells[column].fillna("").astype(str)
    order = _task_order(cells["env"])
    curves = curves.assign(_t=curves["env"].map(order)).sort_values(["_t", "agent", "seed", "update"]) \
        .drop(columns="_t").reset_index(drop=True)
    cells = cells.assign(_t=cells["env"].map(order)).sort_values(["_t", "agent"]).drop(columns="_t") \
        .reset_index(drop=True)
    return curves, cells


def _task_order(envs: Any) -> dict[str, int]:
    from envs.registry import TASKS

    known = list(TASKS)
    names = sorted(set(envs), key=lambda e: (known.index(e) if e in known else len(known), e))
    return {e: i for i, e in enumerate(names)}


def agent_order(agents: Sequence[str]) -> list[str]:
    from ebo_bench.sweep import SUITES

    suite = list(SUITES["paper-ppo"])
    return sorted(set(agents), key=lambda a: (suite.index(a) if a in suite else len(suite), a))


# ---- the random-policy bound ----------------------------------------------------------


def random_policy_return(env: str, env_kwargs: dict[str, Any] | None = None, gymnax_compat: str = "0.0.x",
                         num_envs: int = 64, episodes_per_env: int = 4, seed: int = 0) -> tuple[float, float, int]:
    """Mean (and standard error) undiscounted return of a uniform-random policy over the first
    ``episodes_per_env`` episodes of each of ``num_envs`` envs; deterministic in ``seed``."""
    from envs.core import TaskVectorEnv
    from envs.registry import task_path

    vec = TaskVectorEnv(task_path(env), num_envs=num_envs, gymnax_compat=gymnax_compat, **(env_kwargs or {}))
    rng = np.random.default_rng(seed)
    vec.reset(seed=seed)
    n_actions = int(vec.single_action_space.n)
    running = np.zeros(num_envs, np.float64)
    finished = np.zeros(num_envs, np.int64)
    returns: list[list[float]] = [[] for _ in range(num_envs)]
    limit = (episodes_per_env + 1) * int(vec.task.max_steps_in_episode) + 10
    for _ in range(limit):
        _, reward, terminated, truncated, _ = vec.step(rng.integers(0, n_actions, num_envs))
        running += np.asarray(reward, np.float64)
        for i in np.flatnonzero(np.asarray(terminated) | np.asarray(truncated)):
            if finished[i] < episodes_per_env:
                returns[i].append(float(running[i]))
            finished[i] += 1
            running[i] = 0.0
        if (finished >= episodes_per_env).all():
            break
    values = np.array([r for env_returns in returns for r in env_returns])
    mean, error = st.mean_and_standard_error(values)
    return mean, error, int(values.size)


def random_returns(cells: Any, caches: Sequence[Path]) -> Any:
    """The random-policy return of every task in ``cells``, reusing rows measured the same way
    from ``caches`` (random_policy.csv files, the first that has a task wins)."""
    import pandas as pd

    wanted = cells[["env", "gymnax_compat", "env_kwargs"]].drop_duplicates().reset_index(drop=True)
    found = [pd.read_csv(cache, dtype={"env": str, "gymnax_compat": str, "env_kwargs": str, "method": str},
                         keep_default_na=False) for cache in caches if cache.is_file()]
    known = pd.concat(found, ignore_index=True) if found else pd.DataFrame(columns=list(RANDOM_FIELDS))
    rows = []
    for env, compat, kwargs in wanted.itertuples(index=False):
        hit = known[(known["env"] == env) & (known["gymnax_compat"] == compat) & (known["env_kwargs"] == kwargs)
                    & (known["method"] == RANDOM_METHOD)] if len(known) else known
        if len(hit):
            rows.append({k: hit.iloc[0][k] for k in RANDOM_FIELDS})
            continue
        try:
            mean, error, n = random_policy_return(env, json.loads(kwargs or "{}"), compat or "0.0.x")
        except FileNotFoundError as error:  # a task's data (MNIST) is missing: say so, no traceback
            raise LeaderboardError(f"measuring the random-policy return of {env} (a normalisation bound): "
                                   f"{error}") from None
        rows.append({"env": env, "gymnax_compat": compat, "env_kwargs": kwargs, "method": RANDOM_METHOD,
                     "episodes": n, "random_return": mean, "random_return_se": error})
    out = pd.DataFrame(rows, columns=list(RANDOM_FIELDS)).astype(
        {"episodes": np.int64, "random_return": np.float64, "random_return_se": np.float64})
    return out.assign(_t=out["env"].map(_task_order(out["env"]))).sort_values("_t").drop(columns="_t") \
        .reset_index(drop=True)




def random_policy_curve(env: str, updates: int, env_kwargs: dict[str, Any] | None = None,
                        gymnax_compat: str = "0.0.x", num_envs: int = 64, steps_per_update: int = 128,
                        seed: int = 0) -> tuple[float, float]:
    """The uniform-random policy's paper metric averaged over ``updates`` updates of
    ``num_envs x steps_per_update`` steps, as a run records it (0 until an env's first episode
    ends): the mean over envs of each env's average, and its standard error over the envs."""
    from ebo_bench.episodes import EpisodeStats
    from envs.core import TaskVectorEnv
    from envs.registry import task_path

    vec = TaskVectorEnv(task_path(env), num_envs=num_envs, gymnax_compat=gymnax_compat, **(env_kwargs or {}))
    rng = np.random.default_rng(seed)
    vec.reset(seed=seed)
    n_actions = int(vec.single_action_space.n)
    stats = EpisodeStats(num_envs, 1)  # one "seed" per env: the metric per env
    per_env = np.zeros(num_envs)
    for _ in range(updates):
        stats.start_update()
        for _ in range(steps_per_update):
            _, reward, terminated, truncated, _ = vec.step(rng.integers(0, n_actions, num_envs))
            stats.step(np.asarray(reward, np.float64), np.asarray(terminated) | np.asarray(truncated))
        per_env += stats.finish_update()["paper_metric"]
    return st.mean_and_standard_error(per_env / updates)


def random_curves(cells: Any, caches: Sequence[Path], measure: bool = True) -> tuple[Any, dict[str, str]]:
    """The random policy's mean over training of every task in ``cells`` at its cells' number of
    updates, reusing rows from ``caches`` (random_policy_curve.csv files) and measuring the others
    if ``measure``; and, per task without one (its data missing where it was generated, its agents
    trained for different budgets), why."""
    import pandas as pd

    found = [pd.read_csv(cache, dtype={"env": str, "gymnax_compat": str, "env_kwargs": str, "method": str},
                         keep_default_na=False) for cache in caches if cache.is_file()]
    known = pd.concat(found, ignore_index=True) if found else pd.DataFrame(columns=list(CURVE_BOUND_FIELDS))
    rows, missing = [], {}
    for env, group in cells.groupby("env", sort=False):
        budgets = sorted(set(group["num_updates"]))
        if len(budgets) != 1:
            missing[env] = f"its agents trained for different budgets ({', '.join(map(str, budgets))} updates)"
            continue
        updates, compat, kwargs = int(budgets[0]), group["gymnax_compat"].iloc[0], group["env_kwargs"].iloc[0]
        hit = known[(known["env"] == env) & (known["gymnax_compat"] == compat) & (known["env_kwargs"] == kwargs)
                    & (known["method"] == CURVE_METHOD) & (known["updates"].astype(int) == updates)] \
            if len(known) else known
        if len(hit):
            rows.append({k: hit.iloc[0][k] for k in CURVE_BOUND_FIELDS})
            continue
        if not measure:  # it was measured when the export was written, or its data was missing there
            missing[env] = NOT_MEASURED
            continue
        try:
            mean, error = random_policy_curve(env, updates, json.loads(kwargs or "{}"), compat or "0.0.x")
        except FileNotFoundError:  # a task's data (MNIST) is missing here: say so in the tables
            missing[env] = NOT_MEASURED
            continue
        rows.append({"env": env, "gymnax_compat": compat, "env_kwargs": kwargs, "method": CURVE_METHOD,
                     "updates": updates, "random_mean": mean, "random_mean_se": error})
    out = pd.DataFrame(rows, columns=list(CURVE_BOUND_FIELDS)).astype(
        {"updates": np.int64, "random_mean": np.float64, "random_mean_se": np.float64})
    out = out.assign(_t=out["env"].map(_task_order(out["env"]))).sort_values("_t").drop(columns="_t") \
        .reset_index(drop=True)
    return out, missing


# ---- statistics -----------------------------------------------------------------------


def nan_runs(curves: Any) -> Any:
    """The runs (agent, task, seed) with a NaN anywhere in their curve: how many updates, the first."""
    import pandas as pd

    bad = curves[curves["paper_metric"].isna()]
    rows = [{"agent": a, "env": e, "seed": int(s), "nan_updates": len(g), "first_nan_update": int(g["update"].min())}
            for (a, e, s), g in bad.groupby(["agent", "env", "seed"], sort=True)]
    return pd.DataFrame(rows, columns=["agent", "env", "seed", "nan_updates", "first_nan_update"])


def per_seed_scores(curves: Any) -> Any:
    """One row per agent, task and seed: ``final`` (last update) and ``mean`` (over updates).
    A run with a NaN anywhere scores NaN on both: its numbers are reported, never averaged around."""
    ordered = curves.sort_values(["agent", "env", "seed", "update"])
    grouped = ordered.groupby(["agent", "env", "seed"], sort=True)["paper_metric"]
    out = grouped.agg(final="last", mean="mean").reset_index()  # pandas skips NaN here ...
    bad = grouped.apply(lambda s: bool(s.isna().any())).to_numpy()
    out.loc[bad, ["final", "mean"]] = np.nan  # ... so a run with one is undone whole
    return out


def task_summary(scores: Any) -> Any:
    """Mean ± standard error over seeds per agent and task, of ``final`` and ``mean`` (NaN when a
    run is NaN); ``nan_seeds`` counts those runs."""
    import pandas as pd

    rows = []
    for (agent, env), group in scores.groupby(["agent", "env"], sort=True):
        final = st.mean_and_standard_error(group["final"].to_numpy())
        mean = st.mean_and_standard_error(group["mean"].to_numpy())
        rows.append({"agent": agent, "env": env, "n": len(group), "nan_seeds": int(group["final"].isna().sum()),
                     "final_mean": final[0], "final_se": final[1], "auc_mean": mean[0], "auc_se": mean[1]})
    return pd.DataFrame(rows)


def _best_agent(group: Any, column: str) -> Any:
    finite = group[np.isfinite(group[column])]
    return finite.sort_values([column, "agent"], ascending=[False, True]).iloc[0] if len(finite) else None


def clearly_above(high: float, low: float, low_se: float) -> bool:
    """``high`` above ``low`` by more than 1.96 standard errors of ``low`` and by more than float
    rounding (an agent that equals a deterministic random policy is not above it)."""
    return bool(high - low > max(1.96 * low_se, 1e-9 * max(abs(high), abs(low), 1.0)))


def normalisation_bounds(summary: Any, randoms: Any, curve_bounds: Any | None = None,
                         curve_missing: dict[str, str] | None = None) -> Any:
    """Per task the bounds of both normalised scores, each pair measured on the score it normalises.

    Final: ``low_final`` = the random policy's episode return, ``high_final`` = the analytic
    optimum where known, else the best agent's final mean in this table. Mean over training:
    ``low_mean`` = the random policy's paper metric averaged over the same updates (it too is 0 until
    an env's first episode ends), ``high_mean`` = the best agent's mean over training in this table.
    A bound pair is ``usable_<kind>`` only if high is above low by more than 1.96 standard errors of
    the random-policy estimate, else normalised scores would be noise divided by noise."""
    import pandas as pd

    curve_bounds = curve_bounds if curve_bounds is not None else pd.DataFrame(columns=list(CURVE_BOUND_FIELDS))
    curve_missing = curve_missing or {}
    rows = []
    for env, group in summary.groupby("env", sort=False):
        random_row = randoms.loc[randoms["env"] == env].iloc[0]
        low, low_se = float(random_row["random_return"]), float(random_row["random_return_se"])
        best_final, best_mean = _best_agent(group, "final_mean"), _best_agent(group, "auc_mean")
        if env in KNOWN_BEST:
            high, source, kind = KNOWN_BEST[env][0], KNOWN_BEST[env][1], "analytic optimum"
        elif best_final is not None:
            high, source, kind = float(best_final["final_mean"]), f"{best_final['agent']}, final", BEST_AGENT
        else:
            high, source, kind = math.nan, "every run NaN", BEST_AGENT
        row = {"env": env, "low_final": low, "low_final_se": low_se, "high_final": high, "high_final_kind": kind,
               "high_final_source": source, "usable_final": clearly_above(high, low, low_se)}
        curve = curve_bounds[curve_bounds["env"] == env]
        if len(curve) and best_mean is not None:
            low_m, low_m_se = float(curve["random_mean"].iloc[0]), float(curve["random_mean_se"].iloc[0])
            high_m = float(best_mean["auc_mean"])
            row.update(low_mean=low_m, low_mean_se=low_m_se, high_mean=high_m,
                       high_mean_source=f"{best_mean['agent']}, mean over training",
                       usable_mean=clearly_above(high_m, low_m, low_m_se), mean_note="")
        else:
            row.update(low_mean=math.nan, low_mean_se=math.nan, high_mean=math.nan, high_mean_source="",
                       usable_mean=False, mean_note=curve_missing.get(env) or (
                           "every run NaN" if best_mean is None else "no random-policy curve measured"))
        rows.append(row)
    return pd.DataFrame(rows)


def score_matrices(scores: Any, bounds: Any, agents: Sequence[str], envs: Sequence[str], kind: str) -> dict:
    """Per agent a ``(runs, tasks)`` matrix of min-max normalised ``kind`` scores (``final`` or
    ``mean``) over ``envs`` with that kind's bounds; each task keeps its first n seeds, n the fewest
    any task of the agent has."""
    indexed = bounds.set_index("env")
    out = {}
    for agent in agents:
        columns = []
        for env in envs:
            low, high = indexed.loc[env, [f"low_{kind}", f"high_{kind}"]]
            values = scores[(scores["agent"] == agent) & (scores["env"] == env)].sort_values("seed")[kind].to_numpy()
            columns.append(st.min_max_normalise(values, float(low), float(high)))
        n = min(len(c) for c in columns)
        out[agent] = np.stack([c[:n] for c in columns], axis=1)
    return out


def aggregate_table(matrices: dict[str, np.ndarray], reps: int) -> Any:
    import pandas as pd

    rows = []
    for agent, matrix in matrices.items():
        iqm = st.stratified_bootstrap_ci(matrix, st.interquartile_mean, reps=reps, seed=BOOTSTRAP_SEED)
        gap = st.stratified_bootstrap_ci(matrix, st.optimality_gap, reps=reps, seed=BOOTSTRAP_SEED)
        rows.append({"agent": agent, "runs": matrix.shape[0], "tasks": matrix.shape[1], "iqm": iqm[0],
                     "iqm_low": iqm[1], "iqm_high": iqm[2], "gap": gap[0], "gap_low": gap[1], "gap_high": gap[2],
                     "mean": st.mean_score(matrix), "median": st.median_score(matrix)})
    return pd.DataFrame(rows)


def _settings_equal(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def comparisons(cells: Any) -> list[tuple[str, str | None, list[str]]]:
    """Per challenger (an agent whose algo has a baseline in ``BASELINE_OF``): the baseline agent
    of the same settings (clip range) if the table has one, and every agent of its baseline family."""
    agents = cells.drop_duplicates("agent").set_index("agent")
    order = agent_order(list(agents.index))
    out = []
    for name in order:
        base_algo = BASELINE_OF.get(agents.loc[name, "algo"])
        if base_algo is None:
            continue
        family = [a for a in order if agents.loc[a, "algo"] == base_algo]
        clip = float(agents.loc[name, "clip_eps"])
        same = [a for a in family if _settings_equal(float(agents.loc[a, "clip_eps"]), clip)]
        out.append((name, same[0] if same else None, family))
    return out


def improvement_table(matrices: dict[str, dict[str, np.ndarray]], pairs: Sequence[tuple[str, str]],
                      reps: int) -> Any:
    """P(X > Y) on each kind of score (``matrices[kind][agent]``) for the ``pairs`` both of whose
    agents have that kind's matrix."""
    import pandas as pd

    rows = []
    for x, y in pairs:
        row: dict[str, Any] = {"x": x, "y": y}
        for kind, by_agent in matrices.items():
            if x in by_agent and y in by_agent:
                p = st.probability_of_improvement_ci(by_agent[x], by_agent[y], reps=reps, seed=BOOTSTRAP_SEED)
            else:
                p = (math.nan, math.nan, math.nan)
            row.update({f"p_{kind}": p[0], f"low_{kind}": p[1], f"high_{kind}": p[2]})
        rows.append(row)
    columns = ["x", "y"] + [f"{s}_{k}" for k in matrices for s in ("p", "low", "high")]
    return pd.DataFrame(rows, columns=columns)


def relative_regret(final: np.ndarray, auc: np.ndarray, challenger: int, reference: int,
                    baselines: Sequence[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The appendix's regret: the best baseline is the one with the highest final performance;
    G* = its area under the curve (mean over training); R_agent = G* - G_agent; the relative regret
    is R_challenger / R_reference, undefined (NaN) unless R_reference > 0.

    ``final`` and ``auc`` hold mean scores with agents on the last axis (any leading axes, e.g.
    bootstrap samples); returns ``(best baseline index, R_challenger, R_reference, ratio)``."""
    final, auc = np.asarray(final, np.float64), np.asarray(auc, np.float64)
    baselines = np.asarray(baselines)
    best = baselines[np.argmax(final[..., baselines], axis=-1)]  # ties: the first in the given order
    g_star = np.take_along_axis(auc, best[..., None], axis=-1)[..., 0]
    r_challenger, r_reference = g_star - auc[..., challenger], g_star - auc[..., reference]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(r_reference > 0, r_challenger / np.where(r_reference > 0, r_reference, 1.0), np.nan)
    return best, r_challenger, r_reference, ratio


def regret_table(scores: Any, pairs: Sequence[tuple[str, str, Sequence[str]]], reps: int,
                 confidence: float = 0.95) -> Any:
    """Per task and (challenger, reference, baseline family): the appendix's relative regret with a
    percentile interval from ``reps`` bootstrap samples over seeds (each agent's seeds resampled
    independently, the best baseline chosen again in every sample). The interval is given only if
    the ratio is defined in all but at most (1 - confidence) / 2 of the samples."""
    import pandas as pd

    rows = []
    tail = (1 - confidence) / 2
    for env in dict.fromkeys(scores["env"]):
        task = scores[scores["env"] == env]
        for challenger, reference, family in pairs:
            agents = list(dict.fromkeys([challenger, reference, *family]))
            per_agent = {a: task[task["agent"] == a].sort_values("seed") for a in agents}
            if any(len(v) == 0 or v[["final", "mean"]].isna().any().any() for v in per_agent.values()):
                continue  # an agent missing, or a NaN run: reported elsewhere, no ratio around it
            index = {a: i for i, a in enumerate(agents)}
            final = np.array([per_agent[a]["final"].mean() for a in agents])
            auc = np.array([per_agent[a]["mean"].mean() for a in agents])
            fam = [index[a] for a in family]
            best, r_c, r_r, ratio = relative_regret(final, auc, index[challenger], index[reference], fam)
            rng = np.random.default_rng(BOOTSTRAP_SEED)
            boot_final, boot_auc = np.empty((reps, len(agents))), np.empty((reps, len(agents)))
            for i, a in enumerate(agents):
                f, m = per_agent[a]["final"].to_numpy(), per_agent[a]["mean"].to_numpy()
                draw = rng.integers(0, len(f), size=(reps, len(f)))
                boot_final[:, i], boot_auc[:, i] = f[draw].mean(axis=1), m[draw].mean(axis=1)
            samples = relative_regret(boot_final, boot_auc, index[challenger], index[reference], fam)[3]
            undefined = float(np.isnan(samples).mean())
            low = high = math.nan
            if undefined <= tail:
                low, high = np.percentile(samples[~np.isnan(samples)], [100 * tail, 100 * (1 - tail)])
            rows.append({"env": env, "challenger": challenger, "reference": reference, "best_baseline": agents[best],
                         "g_star": float(auc[best]), "regret_challenger": float(r_c), "regret_reference": float(r_r),
                         "relative_regret": float(ratio), "low": float(low), "high": float(high),
                         "undefined_share": undefined})
    return pd.DataFrame(rows, columns=["env", "challenger", "reference", "best_baseline", "g_star",
                                       "regret_challenger", "regret_reference", "relative_regret", "low", "high",
                                       "undefined_share"])


# ---- writing --------------------------------------------------------------------------


def _fmt(x: float, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if math.isinf(x):
        return "inf"
    text = f"{x:.{digits}g}"
    return "0" if text == "-0" else text


def _pm(mean: float, se: float) -> str:
    return f"{_fmt(mean)} ± {_fmt(se, 2)}"


def _ci(point: float, low: float, high: float) -> str:
    if math.isnan(point):
        return "n/a"
    return f"{point:.3f} [{low:.3f}, {high:.3f}]"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def tier_name(cells: Any) -> str:
    """``paper tier`` (every cell at the paper's full budget), else ``GPU tier`` or ``CPU tier``
    (reduced budgets) by the device that trained it."""
    if sorted(set(cells["budget_scale"])) == [1.0]:
        return "paper tier"
    return "GPU tier" if any(d.startswith("cuda") for d in cells["device"]) else "CPU tier"


def tier_line(cells: Any) -> str:
    scales = sorted(set(cells["budget_scale"]))
    devices = sorted(set(cells["device"]))
    seeds = sorted(set(cells["seeds"]))
    scale = (f"budget scale {_fmt(scales[0])} of the paper's budgets" if len(scales) == 1 and scales[0] != 1
             else "the paper's full budgets" if scales == [1.0] else
             "mixed budget scales " + ", ".join(_fmt(s) for s in scales))
    seed_text = f"seeds {seeds[0]}" if len(seeds) == 1 else "seeds " + " / ".join(seeds)
    counts = sorted(set(cells["num_seeds"]))
    per_cell = f"{counts[0]} per cell" if len(counts) == 1 else f"{counts[0]}-{counts[-1]} per cell"
    name = tier_name(cells)
    return (f"**{name[0].upper() + name[1:]}**: {scale} (per task in the Per task table), {seed_text} "
            f"({per_cell}), Gymnax {', '.join(sorted(set(cells['gymnax_compat'])))} semantics, "
            f"device {', '.join(devices)}")


KIND_TITLE = {"mean": "mean over training", "final": "final"}


def _bound_sentence() -> str:
    return ("Final scores are normalised between the random policy's episode return and the task's upper bound "
            "(the analytic optimum where known, else the best agent's final mean in this table); mean-over-training "
            "scores between the random policy's paper metric averaged over the same updates (simulated with the "
            "same 64 envs x 128 steps per update, so it too is 0 until an env's first episode ends) and the best "
            "agent's mean over training in this table: each score and its bounds are the same quantity, so the "
            "random policy scores 0 and the best agent of a task 1 whatever the metric's zeros before the first "
            "finished episode. A task whose upper bound is not above the random policy's by more than 1.96 "
            "standard errors of the random estimate is left out of that kind's aggregates.")


def build_readme(curves: Any, cells: Any, randoms: Any, reps: int, figures: bool,
                 curve_bounds: Any | None = None,
                 curve_missing: dict[str, str] | None = None) -> tuple[str, dict[str, Any]]:
    """The leaderboard's Markdown and the frames the figures and the web page are drawn from."""
    scores = per_seed_scores(curves)
    summary = task_summary(scores)
    envs = list(dict.fromkeys(cells["env"]))
    bounds = normalisation_bounds(summary, randoms, curve_bounds, curve_missing)
    bounds = bounds.set_index("env").loc[envs].reset_index()  # the task order
    agents = agent_order(cells["agent"])
    tier = tier_line(cells)
    cell_index = cells.set_index(["agent", "env"])
    bad_runs = nan_runs(curves)
    pairs = comparisons(cells)
    frames: dict[str, Any] = {"summary": summary, "bounds": bounds, "scores": scores, "agents": agents,
                              "envs": envs, "tier": tier, "cells": cells, "nan_runs": bad_runs, "reps": reps}
    lines = ["# ebo-bench leaderboard", "",
             "Generated by `ebo-bench leaderboard` from the results database or from `results.csv` + `cells.csv` "
             "(this folder); do not edit by hand; `index.html` is the same leaderboard as a web page. The commands "
             "that produced it are in the top-level README, \"Reproduce the leaderboard\".", "",
             tier + ".", "",
             "Metric: the paper's, the mean over an update's 64 envs x 128 steps of the return of each env's last "
             "finished episode (PureJaxRL's LogWrapper; 0 before an env's first episode ends), one number per "
             "update per seed. *Final* = at the last update, *mean over training* = averaged over all updates (the "
             "area under the learning curve, the paper's regret metric). Values are mean ± standard error over "
             "seeds; a run with a NaN anywhere in its curve makes its cell n/a (listed under Runs with a NaN), it is "
             "never averaged around.", ""]

    # per task
    lines += ["## Per task", "", tier + ".", "",
              "**Bold** marks the best agent of a task by mean over training; ★ the best final score. Seeds: the "
              "cell's seeds (with how many are NaN runs); budget: updates x env steps per update, per seed; wall s: "
              "the cell's training wall time in seconds, all its seeds at once.", ""]
    rows = []
    for env in envs:
        part = summary[summary["env"] == env].set_index("agent")
        present = [a for a in agents if a in part.index]
        best_auc = _best_agent(part.reset_index(), "auc_mean")
        best_final = _best_agent(part.reset_index(), "final_mean")
        for agent in present:
            cell = cell_index.loc[(agent, env)]
            mark = best_auc is not None and agent == best_auc["agent"]
            name = f"**{agent}**" if mark else agent
            star = " ★" if best_final is not None and agent == best_final["agent"] else ""
            final = _pm(part.loc[agent, "final_mean"], part.loc[agent, "final_se"]) + star
            auc = _pm(part.loc[agent, "auc_mean"], part.loc[agent, "auc_se"])
            nan_seeds = int(part.loc[agent, "nan_seeds"])
            rows.append([env, name, final, f"**{auc}**" if mark else auc,
                         cell["seeds"] + (f" ({nan_seeds} NaN)" if nan_seeds else ""),
                         f"{cell['num_updates']} x 8192 = {cell['total_timesteps']:,}",
                         f"{cell['wall_time_s']:.0f}"])
    lines += [_table(["task", "agent", "final", "mean over training", "seeds", "budget (updates x steps/seed)",
                      "wall s"], rows), ""]

    lines += ["## Runs with a NaN", ""]
    if len(bad_runs):
        lines += ["These runs have a NaN in their curve; their cells are n/a and left out of every aggregate and "
                  "ratio.", "",
                  _table(["agent", "task", "seed", "NaN updates", "first NaN at update"],
                         [[r.agent, r.env, r.seed, r.nan_updates, r.first_nan_update]
                          for r in bad_runs.itertuples(index=False)]), ""]
    else:
        lines += ["None: every run's curve is finite at every update.", ""]

    # bounds
    lines += ["## Normalisation bounds", "", _bound_sentence() + f" Random policy: {RANDOM_METHOD} for the episode "
              f"return; {CURVE_METHOD} for the mean over training (mean ± standard error over the 64 envs).", ""]
    brow = []
    for r in bounds.itertuples(index=False):
        rr = randoms.set_index("env").loc[r.env]
        brow.append([r.env, _pm(r.low_final, r.low_final_se), int(rr["episodes"]), _fmt(r.high_final),
                     f"{r.high_final_kind}: {r.high_final_source}" + ("" if r.usable_final else
                                                                     " - not clearly above random: left out"),
                     _pm(r.low_mean, r.low_mean_se) if not math.isnan(r.low_mean) else "n/a",
                     (_fmt(r.high_mean) + f" ({BEST_AGENT}: {r.high_mean_source})"
                      + ("" if r.usable_mean else " - not clearly above random: left out"))
                     if not math.isnan(r.high_mean) else f"n/a: {r.mean_note}"])
    lines += [_table(["task", "random return", "episodes", "final upper bound", "its source",
                      "random mean over training", "mean-over-training upper bound"], brow), ""]

    # aggregates
    finite = summary[np.isfinite(summary["final_mean"]) & np.isfinite(summary["auc_mean"])]
    has = set(zip(finite["agent"], finite["env"], strict=True))
    lines += ["## Aggregates over tasks", "", tier + ".", "",
              "As rliable defines them, over normalised scores: IQM = 25%-trimmed mean of all run x task scores; "
              "gap to the upper bound = 1 - mean(min(score, 1)) (rliable's optimality gap; lower is better; the "
              "upper bound is the analytic optimum only where the bounds table says so, elsewhere the best agent in "
              "this table); mean and median over tasks of the per-task mean; 95% percentile intervals from "
              f"{reps} stratified-bootstrap samples (runs resampled within each task, seed {BOOTSTRAP_SEED}). "
              "Runs per task = the fewest seeds any task of the agent has. A task enters a kind's aggregates if its "
              "bounds of that kind are usable and every agent has a cell without NaN runs on it.", ""]
    matrices_by_kind: dict[str, dict[str, np.ndarray]] = {}
    for kind in ("mean", "final"):
        usable = bounds[bounds[f"usable_{kind}"]]["env"].tolist()
        agg_envs = [e for e in usable if all((a, e) in has for a in agents)]
        left = [e for e in envs if e not in agg_envs]
        frames[f"agg_envs_{kind}"] = agg_envs
        lines += [f"### Normalised score, {KIND_TITLE[kind]}", ""]
        if not agg_envs:
            lines += ["No task with usable bounds on which every agent has a cell without NaN runs.", ""]
            continue
        matrices = score_matrices(scores, bounds, agents, agg_envs, kind)
        table = aggregate_table(matrices, reps)
        frames[f"aggregate_{kind}"], frames[f"matrices_{kind}"] = table, matrices
        matrices_by_kind[kind] = matrices
        arow = [[r.agent, r.runs, _ci(r.iqm, r.iqm_low, r.iqm_high), _ci(r.gap, r.gap_low, r.gap_high),
                 f"{r.mean:.3f}", f"{r.median:.3f}"] for r in table.itertuples(index=False)]
        lines += [f"Over {len(agg_envs)} tasks ({', '.join(agg_envs)})"
                  + (f"; left out: {', '.join(left)}" if left else "") + ".", "",
                  _table(["agent", "runs", "IQM [95% CI]", "gap to upper bound [95% CI]", "mean", "median"], arow),
                  ""]

    improvement_pairs = [(x, y) for x, _, family in pairs for y in family]
    algo_of = dict(zip(cells["agent"], cells["algo"], strict=True))
    families = {f"{algo_of[x]} vs {BASELINE_OF[algo_of[x]]}" for x, _, _ in pairs} or {"none"}
    poi = improvement_table(matrices_by_kind, improvement_pairs, reps) if matrices_by_kind else None
    frames["improvement"] = poi
    lines += ["### Probability of improvement", "", tier + ".", "",
              "P(X > Y): for a random task, the probability that a random run of X scores above a random run of Y "
              "(Mann-Whitney U / (n_x n_y), ties one half, averaged over the tasks of that kind's aggregates); 95% "
              f"intervals from independent stratified bootstraps of X and Y ({reps} samples). Every agent with a "
              "baseline family in this table (" + ", ".join(sorted(families)) + ") against every agent of "
              "that family, on normalised mean-over-training and final scores.", ""]
    if poi is not None and len(poi):
        lines += [_table(["X", "Y"] + [f"P(X > Y), {KIND_TITLE[k]} [95% CI]" for k in matrices_by_kind],
                         [[r["x"], r["y"]] + [_ci(r[f"p_{k}"], r[f"low_{k}"], r[f"high_{k}"]) for k in matrices_by_kind]
                          for _, r in poi.iterrows()]), ""]
    else:
        lines += ["No agent with a baseline family and aggregates to compare.", ""]

    regret_pairs = [(x, ref, family) for x, ref, family in pairs if ref is not None]
    regret = regret_table(scores, regret_pairs, reps)
    frames["regret"] = regret
    lines += ["## Relative regret (Figure 5)", "", tier + ".", "",
              "As the paper's appendix defines it: per task the best baseline is the baseline agent with the highest "
              "final mean; G* = its mean over training; regret R = G* - an agent's mean over training; relative "
              "regret = R(challenger) / R(the baseline of the same clip range), lower is better (< 1: the challenger "
              "is closer to the best baseline). It is undefined when the reference's regret is not positive (it is "
              "the best baseline, R = 0, or its area exceeds the best baseline's). Tasks are grouped by the best "
              f"baseline. 95% percentile intervals from {reps} bootstrap samples over seeds (each agent's seeds "
              f"resampled, the best baseline chosen again in each, seed {BOOTSTRAP_SEED}), given only where the ratio "
              "is defined in at least 97.5% of the samples (the column says in how many it is not). Figure 5 is "
              f"{FIGURE5[0]} against {FIGURE5[1]}, the paper's pair.", ""]
    if len(regret):
        rrows = []
        rank = {a: i for i, a in enumerate(agents)}
        for r in sorted(regret.itertuples(index=False),
                        key=lambda r: (rank[r.challenger], rank[r.best_baseline], envs.index(r.env))):
            if math.isnan(r.relative_regret):
                why = "it is the best baseline" if r.best_baseline == r.reference else "its regret is negative"
                shown = f"undefined ({r.reference}: {why})"
            else:
                shown = f"{r.relative_regret:.3f}"
            interval = f"[{r.low:.3f}, {r.high:.3f}]" if not math.isnan(r.low) else "none"
            rrows.append([r.challenger, r.reference, r.env, r.best_baseline, _fmt(r.g_star), _fmt(r.regret_challenger),
                          _fmt(r.regret_reference), shown, interval, f"{100 * r.undefined_share:.1f}%"])
        lines += [_table(["challenger", "reference", "task", "best baseline", "G*", "R challenger", "R reference",
                          "relative regret", "95% CI", "undefined in"], rrows), ""]
    else:
        lines += ["No challenger with a same-settings baseline and its family on a task without NaN runs.", ""]

    if figures:
        lines += ["## Figures", "", tier + ".", "",
                  "![Learning curves, mean ± standard error over seeds (Figure 4)](figures/learning_curves.png)", ""]
        if len(regret[(regret["challenger"] == FIGURE5[0]) & (regret["reference"] == FIGURE5[1])]):
            lines += [f"![Relative regret of {FIGURE5[0]} to {FIGURE5[1]} with 95% CIs (Figure 5)](figures/regret.png)",
                      ""]
        if matrices_by_kind:
            lines += ["![IQM and gap to the upper bound with 95% CIs](figures/aggregates.png)", "",
                      f"![Performance profiles, normalised scores, {reps}-sample stratified-bootstrap bands]"
                      "(figures/performance_profile.png)", ""]

    # provenance
    versions = sorted(set(cells["package_version"]))
    revisions = sorted(set(cells["git_revision"]))
    machines = sorted(set(cells["hardware"]))
    torch_versions = ", ".join(sorted(set(cells["torch_version"])))
    threads = ", ".join(sorted(set(map(str, cells["torch_threads"]))))
    lines += ["## Provenance", "",
              f"ebo-bench {', '.join(versions)}; git {', '.join(r or 'unknown' for r in revisions)}; torch "
              f"{torch_versions}; {threads} torch thread(s) per cell; launchers "
              f"{', '.join(sorted(set(cells['launcher'])))}.", ""]
    for machine in machines:
        lines += [f"- hardware: `{machine}`"]
    total = float(cells["wall_time_s"].sum())
    lines += ["", f"Training wall time, all cells together: {total / 3600:.2f} h ({len(cells)} cells; per cell in "
              "`cells.csv`, with budgets, configuration hashes and job ids). Every curve is in `results.csv` (long "
              "format: agent, env, seed, update, env_steps, paper_metric).", ""]
    return "\n".join(lines), frames



def _save(fig: Any, path: Path) -> None:
    fig.savefig(path, dpi=100, metadata={"Software": None}, pil_kwargs={"optimize": False})


def _plain(markdown: str) -> str:
    return markdown.replace("**", "").replace(" (per task in the Per task table)", "")


def draw_figures(curves: Any, frames: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import seaborn as sns

    sns.set_theme(style="whitegrid", context="paper")
    agents, envs, written = frames["agents"], frames["envs"], []
    palette = dict(zip(agents, sns.color_palette("colorblind", len(agents)), strict=True))
    out.mkdir(parents=True, exist_ok=True)
    tier = _plain(frames["tier"])

    # Figure 4: learning curves
    cols = min(5, len(envs))
    rows = math.ceil(len(envs) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.5 * rows + 0.6), squeeze=False)
    stats = curves.groupby(["env", "agent", "env_steps"], sort=True)["paper_metric"].agg(["mean", "sem", "count"])
    stats["sem"] = stats["sem"].fillna(0.0)
    for ax, env in zip(axes.flat, envs, strict=False):
        for agent in agents:
            if (env, agent) not in stats.index.droplevel(2):
                continue
            s = stats.loc[(env, agent)]
            x = s.index.to_numpy()
            ax.plot(x, s["mean"], color=palette[agent], label=agent, lw=1.2)
            ax.fill_between(x, s["mean"] - s["sem"], s["mean"] + s["sem"], color=palette[agent], alpha=0.2, lw=0)
        ax.set_title(env, fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(envs):]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(agents), frameon=False)
    fig.suptitle(f"Paper metric vs env steps per seed (mean ± SE over seeds)\n{tier}", fontsize=9)
    fig.tight_layout(rect=(0, 0.05, 1, 0.95))
    path = out / "learning_curves.png"
    _save(fig, path)
    plt.close(fig)
    written.append(path)

    # Figure 5: the paper's pair only, with its CIs; undefined ratios drawn as no bar and labelled
    regret = frames["regret"]
    data = regret[(regret["challenger"] == FIGURE5[0]) & (regret["reference"] == FIGURE5[1])]
    if len(data):
        order = {a: i for i, a in enumerate(agents)}
        task_rank = {e: i for i, e in enumerate(envs)}
        data = data.assign(_g=data["best_baseline"].map(order), _t=data["env"].map(task_rank)) \
            .sort_values(["_g", "_t"]).reset_index(drop=True)
        groups = list(dict.fromkeys(data["best_baseline"]))
        colours = dict(zip(groups, sns.color_palette("Set2", len(groups)), strict=True))
        fig, ax = plt.subplots(figsize=(max(6.5, 0.5 * len(data) + 3.5), 4.0))
        top = 3.0  # ratios above are drawn to the top and labelled with their value
        for i, r in enumerate(data.itertuples(index=False)):
            if math.isnan(r.relative_regret):
                ax.text(i, 0.05, "undefined", rotation=90, ha="center", va="bottom", fontsize=7, color="dimgray")
                continue
            value = min(max(r.relative_regret, -top), top)
            ax.bar(i, value, color=colours[r.best_baseline], width=0.7)
            if not math.isnan(r.low):
                low, high = min(max(r.low, -top), top), min(max(r.high, -top), top)
                ax.errorbar(i, value, yerr=[[max(value - low, 0)], [max(high - value, 0)]], color="black", lw=0.8,
                            capsize=2)
            if abs(r.relative_regret) > top:
                ax.text(i, value, f"{r.relative_regret:.1f}", ha="center", va="bottom" if value > 0 else "top",
                        fontsize=7)
        handles = [matplotlib.patches.Patch(color=colours[g], label=g) for g in groups]
        ax.legend(handles=handles, title="best baseline", fontsize=7, title_fontsize=7, loc="upper left",
                  bbox_to_anchor=(1.01, 1.0), frameon=False)  # outside the axes: it covers no bar
        ax.axhline(1.0, color="black", lw=0.8, ls="--")
        ax.set_xticks(range(len(data)), data["env"], rotation=60, ha="right", fontsize=7)
        ax.set_ylabel(f"R({FIGURE5[0]}) / R({FIGURE5[1]})")
        low_edge = min(0.0, float(np.nanmin(np.append(data["low"].to_numpy(), data["relative_regret"].to_numpy()))))
        ax.set_ylim(max(low_edge, -top) - 0.4, top + 0.3)
        ax.set_title(f"Relative regret (lower is better), 95% bootstrap CIs over seeds\n{tier}", fontsize=8)
        fig.tight_layout()
        path = out / "regret.png"
        _save(fig, path)
        plt.close(fig)
        written.append(path)

    kinds = [k for k in ("mean", "final") if f"aggregate_{k}" in frames]
    if kinds:
        n_agents = len(frames[f"aggregate_{kinds[0]}"])
        fig, axes = plt.subplots(1, 2 * len(kinds), figsize=(6.5 * len(kinds), 0.45 * n_agents + 1.9), sharey=True,
                                 squeeze=False)
        for col, kind in enumerate(kinds):
            table = frames[f"aggregate_{kind}"]
            for j, (stat, label) in enumerate((("iqm", "IQM"), ("gap", "gap to upper bound"))):
                ax = axes[0, 2 * col + j]
                for i, r in enumerate(table.itertuples(index=False)):
                    point, low, high = getattr(r, stat), getattr(r, f"{stat}_low"), getattr(r, f"{stat}_high")
                    ax.plot([low, high], [i, i], color=palette[r.agent], lw=6, alpha=0.5, solid_capstyle="butt")
                    ax.plot([point], [i], "|", color="black", ms=12)
                ax.set_yticks(np.arange(len(table)), table["agent"])
                ax.set_title(f"{label}, {KIND_TITLE[kind]}", fontsize=9)
        fig.suptitle(f"Normalised scores, 95% stratified-bootstrap CIs ({frames['reps']} samples)\n{tier}",
                     fontsize=8)
        fig.tight_layout()
        path = out / "aggregates.png"
        _save(fig, path)
        plt.close(fig)
        written.append(path)

        fig, axes = plt.subplots(1, len(kinds), figsize=(5.5 * len(kinds), 4.2), squeeze=False)
        for ax, kind in zip(axes.flat, kinds, strict=True):
            matrices = frames[f"matrices_{kind}"]
            # The whole range of the scores: runs far above 1 (or below 0) are visible, not cut off.
            highest = max(1.2, max(float(m.max()) for m in matrices.values()) + 0.05)
            lowest = min(0.0, min(float(m.min()) for m in matrices.values()) - 0.05)
            taus = np.linspace(lowest, highest, 101)
            for agent, matrix in matrices.items():
                profile, low, high = st.performance_profile(matrix, taus, reps=frames["reps"], seed=BOOTSTRAP_SEED)
                ax.plot(taus, profile, color=palette[agent], label=agent)
                ax.fill_between(taus, low, high, color=palette[agent], alpha=0.15, lw=0)
            ax.set_xlabel(f"normalised score τ ({KIND_TITLE[kind]})")
            ax.set_ylabel("fraction of runs with score > τ")
            ax.legend(fontsize=7)
            ax.set_title(f"Performance profile, {KIND_TITLE[kind]}", fontsize=9)
        fig.suptitle(f"{frames['reps']}-sample stratified-bootstrap 95% bands\n{tier}", fontsize=8)
        fig.tight_layout()
        path = out / "performance_profile.png"
        _save(fig, path)
        plt.close(fig)
        written.append(path)
    return written


def _csv(frame: Any) -> str:
    buffer = io.StringIO()
    frame.to_csv(buffer, index=False, lineterminator="\n")
    return buffer.getvalue()


# ---- diverged jobs: shown, never ranked -------------------------------------------------

DIVERGED_FIELDS = ("agent", "env", "seeds", "job_id", "diverged_update", "reason")


def diverged_jobs(path: str | Path) -> Any:
    """One row per diverged job of the database at ``path`` (``DIVERGED_FIELDS``)."""
    import pandas as pd

    from ebo_bench.results import ResultsStore
    from ebo_bench.sweep import job_agent_name

    with ResultsStore(path, readonly=True) as store:
        rows = [(job_agent_name(j), j["env"], _seed_text(j["seeds"]), int(j["job_id"]),
                 int(j["diverged_update"]) + 1, j.get("diverged_reason") or "")
                for j in store.jobs() if j["status"] == "diverged"]
    return pd.DataFrame(rows, columns=list(DIVERGED_FIELDS))


def load_diverged(path: Path) -> Any:
    """The ``diverged.csv`` of an export (none: an export written before it existed)."""
    import pandas as pd

    if not path.is_file():
        return pd.DataFrame([], columns=list(DIVERGED_FIELDS))
    try:
        frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as error:
        raise LeaderboardError(f"cannot read {path}: {error}") from None
    if list(frame.columns) != list(DIVERGED_FIELDS):
        raise LeaderboardError(f"{path} has columns {list(frame.columns)}, not {list(DIVERGED_FIELDS)}")
    return frame


def diverged_section(diverged: Any) -> str:
    """Markdown for the jobs that diverged (none: nothing)."""
    if diverged.empty:
        return ""
    lines = ["", "## Diverged runs (not ranked)", "",
             "A loss or the paper's metric stopped being finite; these jobs are in no table or aggregate above.", "",
             "| agent | task | seeds | job | diverged at update | why |", "| --- | --- | --- | --- | --- | --- |"]
    for row in diverged.itertuples(index=False):
        lines.append(f"| {row.agent} | {row.env} | {row.seeds} | {row.job_id} | {row.diverged_update} | "
                     f"{str(row.reason).replace('|', '/')} |")
    return "\n".join(lines) + "\n"


def generate(db: str | Path | None = None, from_csv: str | Path | None = None, out: str | Path = "leaderboard",
             figures: bool = True, reps: int = 2000, default_db: str | Path = "results/ebo_bench.db") -> list[Path]:
    """Regenerate ``out``: README.md, index.html, results.csv, cells.csv, random_policy.csv,
    random_policy_curve.csv and figures/. Returns the files written."""
    from ebo_bench.leaderboard_html import html_page

    out = Path(out)
    if reps < 1:
        raise LeaderboardError(f"--reps must be >= 1, got {reps}")
    if out.exists() and not out.is_dir():
        raise LeaderboardError(f"--out {out} is a file; give a folder (it is created if missing)")
    if from_csv is not None:
        curves, cells = load_export(from_csv)
        diverged = load_diverged(Path(from_csv).with_name("diverged.csv"))
    else:
        curves, cells = load_database(db if db is not None else default_db)
        diverged = diverged_jobs(db if db is not None else default_db)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise LeaderboardError(f"cannot create --out {out}: {error.strerror or error}") from None
    # An export carries its measured random-policy bounds: regenerating from it needs no env.
    here = [Path(from_csv).parent] if from_csv is not None else []
    randoms = random_returns(cells, [d / "random_policy.csv" for d in here] + [out / "random_policy.csv"])
    # From an export that carries its curve bounds nothing is measured: the same page anywhere,
    # whatever task data (MNIST) this machine has.
    curve_caches = [d / "random_policy_curve.csv" for d in here]
    measure = not any(c.is_file() for c in curve_caches)
    curve_bounds, curve_missing = random_curves(cells, curve_caches + [out / "random_policy_curve.csv"], measure)
    readme, frames = build_readme(curves, cells, randoms, reps, figures, curve_bounds, curve_missing)
    readme += diverged_section(diverged)
    written = []
    figure_paths = draw_figures(curves, frames, out / "figures") if figures else []
    page = html_page(frames, [p.relative_to(out).as_posix() for p in figure_paths])
    files = [("results.csv", _csv(curves)), ("cells.csv", _csv(cells)), ("random_policy.csv", _csv(randoms)),
             ("random_policy_curve.csv", _csv(curve_bounds)), ("README.md", readme), ("index.html", page)]
    if not diverged.empty:
        files.insert(4, ("diverged.csv", _csv(diverged)))
    elif (out / "diverged.csv").is_file():  # from an earlier database: no longer true
        (out / "diverged.csv").unlink()
    for name, text in files:
        path = out / name
        if not path.is_file() or path.read_text() != text:  # leave identical files untouched
            path.write_text(text)
        written.append(path)
    return written + figure_paths
