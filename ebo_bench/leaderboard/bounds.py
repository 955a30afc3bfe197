"""The random-policy bounds: the uniform-random policy's episode return (the low bound of final
scores) and its paper metric averaged over a cell's updates (the low bound of mean-over-training
scores), measured once and cached in ``random_policy.csv`` / ``random_policy_curve.csv``."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ebo_bench import statistics as st
from ebo_bench.leaderboard.errors import LeaderboardError
from ebo_bench.leaderboard.loading import task_order

RANDOM_FIELDS = ("env", "gymnax_compat", "env_kwargs", "method", "episodes", "random_return", "random_return_se")
RANDOM_METHOD = ("uniform-random actions, 64 envs reset with seed 0, actions from numpy default_rng(0), "
                 "first 4 episodes per env")

CURVE_BOUND_FIELDS = ("env", "gymnax_compat", "env_kwargs", "method", "updates", "num_envs", "steps_per_env",
                      "random_mean", "random_mean_se")
PPO_LAYOUT = (64, 128)  # the paper's PPO rollout per seed and update: 64 envs x 128 steps


def curve_method(num_envs: int, steps_per_env: int) -> str:
    """How the random policy's curve is measured, for a cell layout of ``num_envs`` envs x
    ``steps_per_env`` steps per update (per seed)."""
    return (f"uniform-random actions, {num_envs} envs reset with seed 0, actions from numpy default_rng(0), the paper "
            f"metric over the cells' updates of {steps_per_env} steps")


CURVE_METHOD = curve_method(*PPO_LAYOUT)
NOT_MEASURED = "the random policy's curve was not measured: the task's data was missing where this was first generated"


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
    return out.assign(_t=out["env"].map(task_order(out["env"]))).sort_values("_t").drop(columns="_t") \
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


def _read_curve_caches(caches: Sequence[Path]) -> Any:
    import pandas as pd

    found = []
    for cache in caches:
        if not cache.is_file():
            continue
        frame = pd.read_csv(cache, dtype={"env": str, "gymnax_compat": str, "env_kwargs": str, "method": str},
                            keep_default_na=False)
        if "num_envs" not in frame.columns:  # written before the layout had columns: only PPO's was measured
            frame = frame[frame["method"] == CURVE_METHOD].assign(num_envs=PPO_LAYOUT[0], steps_per_env=PPO_LAYOUT[1])
        found.append(frame)
    return pd.concat(found, ignore_index=True) if found else pd.DataFrame(columns=list(CURVE_BOUND_FIELDS))


def random_curves(cells: Any, caches: Sequence[Path], measure: bool = True) -> tuple[Any, dict[str, str]]:
    """The random policy's mean over training of every task in ``cells``, one row per layout of its
    cells (envs x steps per update, and updates: each cell's metric is averaged as its own run's
    is), reusing rows from ``caches`` (random_policy_curve.csv files) and measuring the others if
    ``measure``; and, per task without one (its data missing where it was generated, its agents
    trained for different env-step budgets), why."""
    import pandas as pd

    known = _read_curve_caches(caches)
    rows, missing = [], {}
    for env, group in cells.groupby("env", sort=False):
        budgets = sorted(set(group["total_timesteps"]))
        if len(budgets) != 1:
            steps = ", ".join(f"{b:,}" for b in budgets)
            missing[env] = f"its agents trained for different budgets ({steps} env steps)"
            continue
        compat, kwargs = group["gymnax_compat"].iloc[0], group["env_kwargs"].iloc[0]
        task_rows = []
        layouts = sorted(set(zip(group["num_updates"], group["num_envs"], group["steps_per_env"], strict=True)))
        for updates, num_envs, steps in ((int(u), int(n), int(t)) for u, n, t in layouts):
            method = curve_method(num_envs, steps)
            hit = known[(known["env"] == env) & (known["gymnax_compat"] == compat) & (known["env_kwargs"] == kwargs)
                        & (known["method"] == method) & (known["updates"].astype(int) == updates)] \
                if len(known) else known
            if len(hit):
                task_rows.append({k: hit.iloc[0][k] for k in CURVE_BOUND_FIELDS})
                continue
            if not measure:  # it was measured when the export was written, or its data was missing there
                missing[env] = NOT_MEASURED
                break
            try:
                mean, error = random_policy_curve(env, updates, json.loads(kwargs or "{}"), compat or "0.0.x",
                                                  num_envs=num_envs, steps_per_update=steps)
            except FileNotFoundError:  # a task's data (MNIST) is missing here: say so in the tables
                missing[env] = NOT_MEASURED
                break
            task_rows.append({"env": env, "gymnax_compat": compat, "env_kwargs": kwargs, "method": method,
                              "updates": updates, "num_envs": num_envs, "steps_per_env": steps, "random_mean": mean,
                              "random_mean_se": error})
        if env not in missing:
            rows += task_rows
    out = pd.DataFrame(rows, columns=list(CURVE_BOUND_FIELDS)).astype(
        {"updates": np.int64, "num_envs": np.int64, "steps_per_env": np.int64, "random_mean": np.float64,
         "random_mean_se": np.float64})
    out = out.assign(_t=out["env"].map(task_order(out["env"]))).sort_values("_t", kind="stable").drop(columns="_t") \
        .reset_index(drop=True)
    return out, missing
