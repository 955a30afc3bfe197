"""The leaderboard: tables, statistics and figures regenerated from the results database or
from its committed export (``leaderboard/results.csv`` + ``leaderboard/cells.csv``).

Per task and agent: the paper's metric (the mean return of the last finished episode of each
env over an update's steps, one number per update per seed) at the last update ("final") and
averaged over every update ("mean over training", the area under the curve that the paper's
regret uses), mean ± standard error over seeds. Across tasks, scores are min-max normalised per
task between a uniform-random policy's return (measured here, ``random_policy_return``) and the
best known return (analytic where known, else the best agent mean in the table, flagged), and
aggregated as rliable defines it (``ebo_bench.statistics``): IQM and optimality gap with 95%
stratified-bootstrap intervals, probability of improvement of ECPPO over PPO.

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
BASELINE = "ppo-c0.2"
CHALLENGER = "ecppo-c0.2"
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


# ---- statistics -----------------------------------------------------------------------


def per_seed_scores(curves: Any) -> Any:
    """One row per agent, task and seed: ``final`` (last update) and ``mean`` (over updates)."""
    grouped = curves.sort_values("update").groupby(["agent", "env", "seed"], sort=True)["paper_metric"]
    return grouped.agg(final="last", mean="mean").reset_index()


def task_summary(scores: Any) -> Any:
    """Mean ± standard error over seeds per agent and task, of ``final`` and ``mean``."""
    import pandas as pd

    rows = []
    for (agent, env), group in scores.groupby(["agent", "env"], sort=True):
        final = st.mean_and_standard_error(group["final"].to_numpy())
        mean = st.mean_and_standard_error(group["mean"].to_numpy())
        rows.append({"agent": agent, "env": env, "n": len(group), "final_mean": final[0], "final_se": final[1],
                     "auc_mean": mean[0], "auc_se": mean[1]})
    return pd.DataFrame(rows)


def normalisation_bounds(summary: Any, randoms: Any) -> Any:
    """Per task: ``low`` = random-policy return, ``high`` = best known return (analytic, else
    the best agent's final mean in the table), with its source. A task is ``usable`` for the
    aggregates only if ``high`` is clearly above ``low``: by more than 1.96 standard errors of the
    random-policy estimate, else its normalised scores would be noise divided by noise.

    The best-agent bound uses final scores only: the paper's metric is 0 until an env's first
    episode ends, so on tasks with negative returns (MountainCar, Acrobot) the mean over training
    is lifted by those zeros and is not a return any policy achieves."""
    import pandas as pd

    rows = []
    for env, group in summary.groupby("env", sort=False):
        random_row = randoms.loc[randoms["env"] == env].iloc[0]
        low, low_se = float(random_row["random_return"]), float(random_row["random_return_se"])
        if env in KNOWN_BEST:
            high, source = KNOWN_BEST[env]
            kind = "analytic"
        else:
            best = group.sort_values(["final_mean", "agent"], ascending=[False, True]).iloc[0]
            high, source, kind = float(best["final_mean"]), f"{best['agent']}, final", "best agent"
        rows.append({"env": env, "low": low, "high": high, "high_kind": kind, "high_source": source,
                     "usable": bool(high - low > 1.96 * low_se)})
    return pd.DataFrame(rows)


def score_matrices(scores: Any, bounds: Any, agents: Sequence[str], envs: Sequence[str], kind: str) -> dict:
    """Per agent a ``(runs, tasks)`` matrix of min-max normalised ``kind`` scores (``final`` or
    ``mean``) over ``envs``; each task keeps its first n seeds, n the fewest any task of the agent has."""
    out = {}
    for agent in agents:
        columns = []
        for env in envs:
            low, high = bounds.set_index("env").loc[env, ["low", "high"]]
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


def improvement_table(matrices: dict[str, np.ndarray], reps: int) -> Any:
    """P(ECPPO > PPO) for every ECPPO agent against every PPO agent."""
    import pandas as pd

    rows = []
    challengers = [a for a in matrices if "ecppo" in a]
    baselines = [a for a in matrices if a.startswith("ppo")]
    for x in challengers:
        for y in baselines:
            p = st.probability_of_improvement_ci(matrices[x], matrices[y], reps=reps, seed=BOOTSTRAP_SEED)
            rows.append({"x": x, "y": y, "p": p[0], "low": p[1], "high": p[2]})
    return pd.DataFrame(rows, columns=["x", "y", "p", "low", "high"])


def regret_table(summary: Any, bounds: Any) -> Any:
    """Figure 5's numbers per task: regret = best known return - mean over training, for ECPPO
    c=0.2 and PPO c=0.2, their ratio, and which PPO clip range was best (the grouping)."""
    import pandas as pd

    rows = []
    auc = summary.set_index(["agent", "env"])["auc_mean"]
    for env in bounds["env"]:
        if (CHALLENGER, env) not in auc.index or (BASELINE, env) not in auc.index:
            continue
        high = float(bounds.set_index("env").loc[env, "high"])
        baselines = {a: float(auc[(a, env)]) for a in ("ppo-c0.1", "ppo-c0.2", "ppo-c0.4") if (a, env) in auc.index}
        best_clip = max(sorted(baselines), key=lambda a: baselines[a])
        challenger, baseline = high - float(auc[(CHALLENGER, env)]), high - float(auc[(BASELINE, env)])
        ratio = challenger / baseline if baseline > 0 else (math.inf if challenger > 0 else 1.0)
        rows.append({"env": env, "best_baseline": best_clip, "regret_ecppo": challenger, "regret_ppo": baseline,
                     "relative_regret": ratio})
    return pd.DataFrame(rows, columns=["env", "best_baseline", "regret_ecppo", "regret_ppo", "relative_regret"])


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
    return f"{point:.3f} [{low:.3f}, {high:.3f}]"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def tier_line(cells: Any) -> str:
    scales = sorted(set(cells["budget_scale"]))
    devices = sorted(set(cells["device"]))
    seeds = sorted(set(cells["seeds"]))
    scale = (f"budget scale {_fmt(scales[0])} of the paper's budgets" if len(scales) == 1 and scales[0] != 1
             else "the paper's budgets" if scales == [1.0] else
             "mixed budget scales " + ", ".join(_fmt(s) for s in scales))
    tier = "GPU tier" if any(d.startswith("cuda") for d in devices) else "CPU tier"
    seed_text = f"seeds {seeds[0]}" if len(seeds) == 1 else "seeds " + " / ".join(seeds)
    counts = sorted(set(cells["num_seeds"]))
    per_cell = f"{counts[0]} per cell" if len(counts) == 1 else f"{counts[0]}-{counts[-1]} per cell"
    return (f"**{tier}**: {scale} (per-task budgets below), {seed_text} ({per_cell}), "
            f"Gymnax {', '.join(sorted(set(cells['gymnax_compat'])))} semantics, device {', '.join(devices)}")


def build_readme(curves: Any, cells: Any, randoms: Any, reps: int, figures: bool) -> tuple[str, dict[str, Any]]:
    """The leaderboard's Markdown and the frames the figures are drawn from."""
    scores = per_seed_scores(curves)
    summary = task_summary(scores)
    envs = list(dict.fromkeys(cells["env"]))
    bounds = normalisation_bounds(summary, randoms)
    bounds = bounds.set_index("env").loc[envs].reset_index()  # the task order
    agents = agent_order(cells["agent"])
    tier = tier_line(cells)
    cell_index = cells.set_index(["agent", "env"])
    lines = ["# ebo-bench leaderboard", "",
             "Generated by `ebo-bench leaderboard` from the results database or from `results.csv` + `cells.csv` "
             "(this folder); do not edit by hand. The commands that produced it are in the top-level README, "
             "\"Reproduce the leaderboard\".", "",
             tier + ".", "",
             "Metric: the paper's, the mean over an update's 64 envs x 128 steps of the return of each env's last "
             "finished episode (PureJaxRL's LogWrapper), one number per update per seed. *Final* = at the last update, "
             "*mean* = averaged over all updates (area under the learning curve, the paper's regret metric). "
             "Values are mean ± standard error over seeds.", ""]

    # per task
    lines += ["## Per task", "", tier + ".", "",
              "**Bold** marks the best agent of a task by mean over training; ★ the best final score.", ""]
    rows = []
    for env in envs:
        part = summary[summary["env"] == env].set_index("agent")
        present = [a for a in agents if a in part.index]
        best_auc = max(present, key=lambda a: (part.loc[a, "auc_mean"], -present.index(a)))
        best_final = max(present, key=lambda a: (part.loc[a, "final_mean"], -present.index(a)))
        for agent in present:
            cell = cell_index.loc[(agent, env)]
            mark = agent == best_auc
            name = f"**{agent}**" if mark else agent
            final = _pm(part.loc[agent, "final_mean"], part.loc[agent, "final_se"]) + (" ★" if agent == best_final
                                                                                        else "")
            auc = _pm(part.loc[agent, "auc_mean"], part.loc[agent, "auc_se"])
            rows.append([env, name, final, f"**{auc}**" if mark else auc, cell["seeds"],
                         f"{cell['num_updates']} x 8192 = {cell['total_timesteps']:,}",
                         f"{cell['wall_time_s']:.0f}"])
    lines += [_table(["task", "agent", "final", "mean over training", "seeds", "budget (updates x steps/seed)",
                      "wall s"], rows), ""]

    # bounds
    usable = bounds[bounds["usable"]]
    dropped = bounds[~bounds["usable"]]
    lines += ["## Normalisation bounds", "",
              "Scores are min-max normalised per task, (score - random) / (best known - random). "
              f"Random-policy return: {RANDOM_METHOD}, the tasks' paper parameters and Gymnax semantics (mean ± "
              "standard error over those episodes). Best known return: analytic where known, else the best agent's "
              "final mean in this table, flagged *best agent* - a moving bound, only as good as the agents (final "
              "only: the metric is 0 until an env's first episode ends, which lifts the mean over training on "
              "tasks with negative returns). A task whose best known return is not above the random-policy return "
              "by more than 1.96 of its standard errors is left out of the aggregates.", ""]
    brow = []
    for r in bounds.itertuples(index=False):
        rr = randoms.set_index("env").loc[r.env]
        brow.append([r.env, _pm(r.low, float(rr["random_return_se"])), int(rr["episodes"]), _fmt(r.high),
                     f"{r.high_kind}: {r.high_source}" + ("" if r.usable else " - not clearly above random: left out")])
    lines += [_table(["task", "random-policy return", "episodes", "best known return", "source"], brow), ""]
    if len(dropped):
        lines += [f"Left out of the aggregates (best known not clearly above random): {', '.join(dropped['env'])}.", ""]

    frames: dict[str, Any] = {"summary": summary, "bounds": bounds, "scores": scores, "agents": agents,
                              "envs": envs, "tier": tier}
    # aggregates
    agg_envs = [e for e in usable["env"] if all((a, e) in cell_index.index for a in agents)]
    complete = agents
    missing = [e for e in usable["env"] if e not in agg_envs]
    if agg_envs:
        lines += ["## Aggregates over tasks", "", tier + ".", "",
                  f"Over the {len(agg_envs)} tasks that every agent has, with usable bounds ({', '.join(agg_envs)})"
                  + (f"; left out, not every agent has them: {', '.join(missing)}" if missing else "")
                  + ". As rliable defines them: IQM = 25%-trimmed mean of all "
                  "run x task normalised scores; optimality gap = 1 - mean(min(score, 1)) (lower is better); "
                  f"95% percentile intervals from {reps} stratified-bootstrap samples (runs resampled within each "
                  f"task, seed {BOOTSTRAP_SEED}). Runs per task = the fewest seeds any task of the agent has.", ""]
        for kind, title in (("mean", "mean over training"), ("final", "final")):
            matrices = score_matrices(scores, bounds, complete, agg_envs, kind)
            table = aggregate_table(matrices, reps)
            frames[f"aggregate_{kind}"] = table
            frames[f"matrices_{kind}"] = matrices
            arow = [[r.agent, r.runs, _ci(r.iqm, r.iqm_low, r.iqm_high), _ci(r.gap, r.gap_low, r.gap_high),
                     f"{r.mean:.3f}", f"{r.median:.3f}"] for r in table.itertuples(index=False)]
            lines += [f"### Normalised score, {title}", "",
                      _table(["agent", "runs", "IQM [95% CI]", "optimality gap [95% CI]", "mean", "median"], arow), ""]
        lines += ["### Probability of improvement", "", tier + ".", "",
                  "P(X > Y): for a random task, the probability that a random run of X scores above a random run of "
                  "Y (Mann-Whitney U / (n_x n_y), ties one half, averaged over tasks); 95% intervals from independent "
                  f"stratified bootstraps of X and Y ({reps} samples). Normalised mean-over-training scores.", ""]
        poi = improvement_table(frames["matrices_mean"], reps)
        frames["improvement"] = poi
        lines += [_table(["X", "Y", "P(X > Y) [95% CI]"],
                         [[r.x, r.y, _ci(r.p, r.low, r.high)] for r in poi.itertuples(index=False)])
                  if len(poi) else "No ECPPO and PPO agents with every task.", ""]
    else:
        lines += ["## Aggregates over tasks", "", "No task with usable bounds that every agent has.", ""]

    regret = regret_table(summary, bounds[bounds["usable"]])
    frames["regret"] = regret
    if len(regret):
        lines += ["## Regret of ECPPO c=0.2 relative to PPO c=0.2 (Figure 5)", "", tier + ".", "",
                  "Regret = best known return - mean over training; relative regret = regret(ecppo-c0.2) / "
                  "regret(ppo-c0.2), lower is better (< 1: ECPPO better). Grouped by the PPO clip range with the best "
                  "mean over training (c=0.1 best: more clipping helps the baseline; c=0.4: less). Where PPO's regret "
                  "is not positive the ratio is undefined and shown as 1 if ECPPO's is not positive either, else inf; "
                  "a negative regret means the mean over training lies above the best known final return (on tasks "
                  "with negative returns, the metric's zeros before an env's first finished episode lift the mean).",
                  ""]
        lines += [_table(["task", "best PPO clip", "regret ecppo-c0.2", "regret ppo-c0.2", "relative"],
                         [[r.env, r.best_baseline, _fmt(r.regret_ecppo), _fmt(r.regret_ppo), _fmt(r.relative_regret, 3)]
                          for r in regret.sort_values(["best_baseline", "env"]).itertuples(index=False)]), ""]
    if figures:
        lines += ["## Figures", "", tier + ".", "",
                  "![Learning curves, mean ± standard error over seeds (Figure 4)](figures/learning_curves.png)", ""]
        if len(regret):
            lines += ["![Relative regret of ECPPO c=0.2 (Figure 5)](figures/regret.png)", ""]
        if "aggregate_mean" in frames:
            lines += ["![IQM and optimality gap with 95% CIs](figures/aggregates.png)", "",
                      "![Performance profiles, normalised mean over training](figures/performance_profile.png)", ""]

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


def draw_figures(curves: Any, frames: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import seaborn as sns

    sns.set_theme(style="whitegrid", context="paper")
    agents, envs, written = frames["agents"], frames["envs"], []
    palette = dict(zip(agents, sns.color_palette("colorblind", len(agents)), strict=True))
    out.mkdir(parents=True, exist_ok=True)

    # Figure 4: learning curves
    cols = min(5, len(envs))
    rows = math.ceil(len(envs) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.5 * rows), squeeze=False)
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
    fig.suptitle(f"Paper metric vs env steps per seed (mean ± SE over seeds); {_plain(frames['tier'])}", fontsize=9)
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    path = out / "learning_curves.png"
    _save(fig, path)
    plt.close(fig)
    written.append(path)

    regret = frames["regret"]
    if len(regret):
        data = regret.sort_values(["best_baseline", "env"]).reset_index(drop=True)
        shown = data["relative_regret"].clip(upper=3.0).replace(np.inf, 3.0)
        fig, ax = plt.subplots(figsize=(max(6, 0.45 * len(data) + 2), 3.8))
        group_palette = dict(zip(["ppo-c0.1", "ppo-c0.2", "ppo-c0.4"], sns.color_palette("Set2", 3), strict=True))
        sns.barplot(x=data["env"], y=shown, hue=data["best_baseline"], palette=group_palette, dodge=False, ax=ax)
        ax.axhline(1.0, color="black", lw=0.8, ls="--")
        for i, value in enumerate(data["relative_regret"]):
            if value > 3.0:
                ax.text(i, 3.0, "inf" if math.isinf(value) else f"{value:.1f}", ha="center", va="bottom", fontsize=7)
        ax.set_xlabel("")
        ax.set_ylabel("regret(ECPPO c=0.2) / regret(PPO c=0.2)")
        ax.tick_params(axis="x", rotation=60, labelsize=7)
        ax.legend(title="best PPO clip", fontsize=7, title_fontsize=7)
        ax.set_title(f"Relative regret, lower is better; {_plain(frames['tier'])}", fontsize=8)
        fig.tight_layout()
        path = out / "regret.png"
        _save(fig, path)
        plt.close(fig)
        written.append(path)

    if "aggregate_mean" in frames:
        fig, axes = plt.subplots(1, 4, figsize=(13, 0.45 * len(frames["aggregate_mean"]) + 1.6), sharey=True)
        for col, (kind, title) in enumerate((("mean", "mean over training"), ("final", "final"))):
            table = frames[f"aggregate_{kind}"]
            for j, (stat, label) in enumerate((("iqm", "IQM"), ("gap", "optimality gap"))):
                ax = axes[2 * col + j]
                y = np.arange(len(table))
                for i, r in enumerate(table.itertuples(index=False)):
                    point, low, high = getattr(r, stat), getattr(r, f"{stat}_low"), getattr(r, f"{stat}_high")
                    ax.plot([low, high], [i, i], color=palette[r.agent], lw=6, alpha=0.5, solid_capstyle="butt")
                    ax.plot([point], [i], "|", color="black", ms=12)
                ax.set_yticks(y, table["agent"])
                ax.set_title(f"{label}, {title}", fontsize=9)
        fig.suptitle(f"Normalised scores, 95% stratified-bootstrap CIs; {_plain(frames['tier'])}", fontsize=8)
        fig.tight_layout()
        path = out / "aggregates.png"
        _save(fig, path)
        plt.close(fig)
        written.append(path)

        taus = np.linspace(0.0, 1.2, 61)
        fig, ax = plt.subplots(figsize=(5.5, 3.8))
        for agent, matrix in frames["matrices_mean"].items():
            profile, low, high = st.performance_profile(matrix, taus, reps=200, seed=BOOTSTRAP_SEED)
            ax.plot(taus, profile, color=palette[agent], label=agent)
            ax.fill_between(taus, low, high, color=palette[agent], alpha=0.15, lw=0)
        ax.set_xlabel("normalised score τ (mean over training)")
        ax.set_ylabel("fraction of runs with score > τ")
        ax.legend(fontsize=7)
        ax.set_title(f"Performance profiles; {_plain(frames['tier'])}", fontsize=7)
        fig.tight_layout()
        path = out / "performance_profile.png"
        _save(fig, path)
        plt.close(fig)
        written.append(path)
    return written


def _plain(markdown: str) -> str:
    return markdown.replace("**", "").replace(" (per-task budgets below)", "")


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
    """Regenerate ``out``: README.md, results.csv, cells.csv, random_policy.csv and figures/.
    Returns the files written."""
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
    # An export carries its measured random-policy returns: regenerating from it needs no env.
    caches = ([Path(from_csv).with_name("random_policy.csv")] if from_csv is not None else []) + [
        out / "random_policy.csv"]
    randoms = random_returns(cells, caches)
    readme, frames = build_readme(curves, cells, randoms, reps, figures)
    readme += diverged_section(diverged)
    written = []
    files = [("results.csv", _csv(curves)), ("cells.csv", _csv(cells)), ("random_policy.csv", _csv(randoms)),
             ("README.md", readme)]
    if not diverged.empty:
        files.insert(3, ("diverged.csv", _csv(diverged)))
    elif (out / "diverged.csv").is_file():  # from an earlier database: no longer true
        (out / "diverged.csv").unlink()
    for name, text in files:
        path = out / name
        if not path.is_file() or path.read_text() != text:  # leave identical files untouched
            path.write_text(text)
        written.append(path)
    if figures:
        written += draw_figures(curves, frames, out / "figures")
    return written
