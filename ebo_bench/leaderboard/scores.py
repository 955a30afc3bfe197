"""Scores and regret statistics over the loaded frames (the aggregates themselves are
``ebo_bench.statistics``): per-seed scores, per-task summaries, the normalisation bounds, the
normalised score matrices and their aggregates, the probability of improvement and the
appendix's relative regret; ``compute`` runs them all for one leaderboard."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ebo_bench import statistics as st
from ebo_bench.leaderboard.bounds import CURVE_BOUND_FIELDS
from ebo_bench.leaderboard.loading import agent_order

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
BEST_AGENT = "best agent in this table"
# The baseline family of each challenger family, by the job's algo: a challenger is compared with
# every agent of its baseline's family and paired with the one of the same settings (clip range).
# A new agent family adds one line here.
BASELINE_OF: dict[str, str] = {"ecppo": "ppo", "laplace-ecppo": "ppo", "bootdqn": "dqn", "langevin-dqn": "dqn",
                               "lmcdqn": "dqn", "eve": "dqn", "bdqn": "dqn", "smc-dqn": "dqn"}
# Figure 5 is the paper's own pair: ECPPO c=0.2 relative to PPO c=0.2 (section 6, appendix B).
FIGURE5 = ("ecppo-c0.2", "ppo-c0.2")
BOOTSTRAP_SEED = 0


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


def best_agent(group: Any, column: str) -> Any:
    finite = group[np.isfinite(group[column])]
    return finite.sort_values([column, "agent"], ascending=[False, True]).iloc[0] if len(finite) else None


def clearly_above(high: float, low: float, low_se: float, high_se: float = 0.0) -> bool:
    """``high`` above ``low`` by more than 1.96 standard errors of their difference (the random
    estimate's and, where the upper bound is an agent's mean over seeds, that mean's; an analytic
    optimum has none) and by more than float rounding (an agent that equals a deterministic random
    policy is not above it)."""
    se = math.hypot(low_se, high_se) if math.isfinite(high_se) else low_se
    return bool(high - low > max(1.96 * se, 1e-9 * max(abs(high), abs(low), 1.0)))


def layout_text(num_envs: int, steps_per_env: int) -> str:
    return f"{num_envs} env{'s' if num_envs != 1 else ''} x {steps_per_env} steps"


def normalisation_bounds(summary: Any, randoms: Any, curve_bounds: Any | None = None,
                         curve_missing: dict[str, str] | None = None) -> Any:
    """Per task the bounds of both normalised scores, each pair measured on the score it normalises.

    Final: ``low_final`` = the random policy's episode return, ``high_final`` = the analytic
    optimum where known, else the best agent's final mean in this table. Mean over training:
    ``low_mean`` = the random policy's paper metric averaged over the same updates of the same
    layout (envs x steps per update) as the cell's own (it too is 0 until an env's first episode
    ends; a task whose cells have several layouts has one low bound per layout, ``mean_lows``, and
    ``low_mean`` is NaN), ``high_mean`` = the best agent's mean over training in this table.
    A bound pair is ``usable_<kind>`` only if high is above low by more than 1.96 standard errors of
    their difference, else normalised scores would be noise divided by noise."""
    import pandas as pd

    curve_bounds = curve_bounds if curve_bounds is not None else pd.DataFrame(columns=list(CURVE_BOUND_FIELDS))
    curve_missing = curve_missing or {}
    rows = []
    for env, group in summary.groupby("env", sort=False):
        random_row = randoms.loc[randoms["env"] == env].iloc[0]
        low, low_se = float(random_row["random_return"]), float(random_row["random_return_se"])
        best_final, best_mean = best_agent(group, "final_mean"), best_agent(group, "auc_mean")
        if env in KNOWN_BEST:
            high, high_se, source, kind = KNOWN_BEST[env][0], 0.0, KNOWN_BEST[env][1], "analytic optimum"
        elif best_final is not None:
            high, high_se = float(best_final["final_mean"]), float(best_final["final_se"])
            source, kind = f"{best_final['agent']}, final", BEST_AGENT
        else:
            high, high_se, source, kind = math.nan, 0.0, "every run NaN", BEST_AGENT
        row = {"env": env, "low_final": low, "low_final_se": low_se, "high_final": high, "high_final_kind": kind,
               "high_final_source": source, "usable_final": clearly_above(high, low, low_se, high_se)}
        curve = curve_bounds[curve_bounds["env"] == env]
        if len(curve) and best_mean is not None:
            lows = {(int(r.num_envs), int(r.steps_per_env), int(r.updates)): (float(r.random_mean),
                                                                                float(r.random_mean_se))
                    for r in curve.itertuples(index=False)}
            high_m, high_m_se = float(best_mean["auc_mean"]), float(best_mean["auc_se"])
            low_m, low_m_se = next(iter(lows.values())) if len(lows) == 1 else (math.nan, math.nan)
            row.update(low_mean=low_m, low_mean_se=low_m_se, mean_lows=lows, high_mean=high_m, high_mean_se=high_m_se,
                       high_mean_source=f"{best_mean['agent']}, mean over training",
                       usable_mean=all(clearly_above(high_m, m, se, high_m_se) for m, se in lows.values()),
                       mean_note="")
        else:
            row.update(low_mean=math.nan, low_mean_se=math.nan, mean_lows={}, high_mean=math.nan,
                       high_mean_se=math.nan, high_mean_source="", usable_mean=False,
                       mean_note=curve_missing.get(env) or (
                           "every run NaN" if best_mean is None else "no random-policy curve measured"))
        rows.append(row)
    return pd.DataFrame(rows)


def score_matrices(scores: Any, bounds: Any, agents: Sequence[str], envs: Sequence[str], kind: str,
                   cells: Any | None = None) -> dict:
    """Per agent a ``(runs, tasks)`` matrix of min-max normalised ``kind`` scores (``final`` or
    ``mean``) over ``envs`` with that kind's bounds (for ``mean``, the low bound of the cell's own
    layout, looked up in ``cells``, where the task has several); each task keeps its first n
    seeds, n the fewest any task of the agent has."""
    indexed = bounds.set_index("env")
    cell_index = cells.set_index(["agent", "env"]) if cells is not None else None
    out = {}
    for agent in agents:
        columns = []
        for env in envs:
            low, high = indexed.loc[env, [f"low_{kind}", f"high_{kind}"]]
            if kind == "mean" and cell_index is not None and math.isnan(float(low)):
                cell = cell_index.loc[(agent, env)]
                key = (int(cell["num_envs"]), int(cell["steps_per_env"]), int(cell["num_updates"]))
                low = indexed.loc[env, "mean_lows"][key][0]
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


def settings_of(agent: str, algo: str) -> str:
    """The settings part of a leaderboard name, the name with its algo taken off: ``-c0.2`` of
    ``ecppo-c0.2``, ``""`` of ``bootdqn``, ``+gamma=0.9`` of ``dqn+gamma=0.9``. Names are built from
    the agent's own naming settings (``ebo_bench.sweep.job_agent_name``), so two agents of
    different families with the same settings part were run with the same settings."""
    return agent[len(algo):] if agent.startswith(algo) else agent


def comparisons(cells: Any) -> list[tuple[str, str | None, list[str]]]:
    """Per challenger (an agent whose algo has a baseline in ``BASELINE_OF``): the baseline agent
    of the same settings (``settings_of``: the clip range of the PPO family, none of a value agent
    at its defaults) if the table has one, and every agent of its baseline family."""
    agents = cells.drop_duplicates("agent").set_index("agent")
    order = agent_order(list(agents.index))
    out = []
    for name in order:
        algo = agents.loc[name, "algo"]
        base_algo = BASELINE_OF.get(algo)
        if base_algo is None:
            continue
        family = [a for a in order if agents.loc[a, "algo"] == base_algo]
        same = [a for a in family if settings_of(a, base_algo) == settings_of(name, algo)]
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


def compute(curves: Any, cells: Any, randoms: Any, reps: int, curve_bounds: Any | None = None,
            curve_missing: dict[str, str] | None = None) -> dict[str, Any]:
    """Every statistic of one leaderboard, by name: the frames the Markdown, the figures and the
    web page are written from."""
    scores = per_seed_scores(curves)
    summary = task_summary(scores)
    envs = list(dict.fromkeys(cells["env"]))
    bounds = normalisation_bounds(summary, randoms, curve_bounds, curve_missing)
    bounds = bounds.set_index("env").loc[envs].reset_index()  # the task order
    agents = agent_order(cells["agent"])
    pairs = comparisons(cells)
    results: dict[str, Any] = {"summary": summary, "bounds": bounds, "scores": scores, "agents": agents,
                               "envs": envs, "cells": cells, "randoms": randoms, "nan_runs": nan_runs(curves),
                               "reps": reps, "pairs": pairs}
    finite = summary[np.isfinite(summary["final_mean"]) & np.isfinite(summary["auc_mean"])]
    has = set(zip(finite["agent"], finite["env"], strict=True))
    matrices_by_kind: dict[str, dict[str, np.ndarray]] = {}
    for kind in ("mean", "final"):
        usable = bounds[bounds[f"usable_{kind}"]]["env"].tolist()
        agg_envs = [e for e in usable if all((a, e) in has for a in agents)]
        results[f"agg_envs_{kind}"] = agg_envs
        if not agg_envs:
            continue
        matrices = score_matrices(scores, bounds, agents, agg_envs, kind, cells)
        results[f"aggregate_{kind}"], results[f"matrices_{kind}"] = aggregate_table(matrices, reps), matrices
        matrices_by_kind[kind] = matrices
        pooled = np.concatenate([m.reshape(-1) for m in matrices.values()])
        results[f"outside_{kind}"] = (float((pooled > 1).mean()), float((pooled < 0).mean()))
    improvement_pairs = [(x, y) for x, _, family in pairs for y in family]
    results["improvement"] = improvement_table(matrices_by_kind, improvement_pairs, reps) if matrices_by_kind \
        else None
    regret_pairs = [(x, ref, family) for x, ref, family in pairs if ref is not None]
    results["regret"] = regret_table(scores, regret_pairs, reps)
    return results
