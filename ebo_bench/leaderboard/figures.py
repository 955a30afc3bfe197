"""The leaderboard's figures (PNG, written without software/date metadata)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ebo_bench import statistics as st
from ebo_bench.leaderboard.markdown import KIND_TITLE
from ebo_bench.leaderboard.scores import BOOTSTRAP_SEED, FIGURE5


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
