"""The leaderboard's figures, one function each (a matplotlib figure from computed results),
and ``draw_figures``, which writes them as PNG without software/date metadata. Every figure takes
its colours from ``ebo_bench.colours``: one hue per agent family, a shade and line style per setting."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ebo_bench import statistics as st
from ebo_bench.colours import agent_styles
from ebo_bench.leaderboard.markdown import KIND_TITLE
from ebo_bench.leaderboard.scores import BOOTSTRAP_SEED, FIGURE5


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import seaborn as sns

    sns.set_theme(style="whitegrid", context="paper")
    return plt


def _save(fig: Any, path: Path) -> None:
    fig.savefig(path, dpi=100, metadata={"Software": None}, pil_kwargs={"optimize": False})


def _plain(markdown: str) -> str:
    return markdown.replace("**", "").replace(" (per task in the Per task table)", "")


def styles(results: dict[str, Any]) -> dict[str, dict]:
    """The colour, line style and marker of every agent of the table (families from its cells)."""
    cells = results["cells"]
    return agent_styles(results["agents"], dict(zip(cells["agent"], cells["algo"], strict=True)))


def steps_text(x: float, _: Any = None) -> str:
    """A tick label of env steps: ``0``, ``250k``, ``1.5M``; short, so 400k-800k budgets fit."""
    if x == 0:
        return "0"
    if abs(x) >= 1e6:
        return f"{x / 1e6:g}M"
    return f"{x / 1e3:g}k" if abs(x) >= 1e3 else f"{x:g}"


def learning_curves_figure(curves: Any, results: dict[str, Any]) -> Any:
    """Figure 4: the paper metric against env steps per seed, mean ± standard error over seeds."""
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    plt = _pyplot()
    agents, envs, style = results["agents"], results["envs"], styles(results)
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
            colour = style[agent]["color"]
            ax.plot(x, s["mean"], color=colour, ls=style[agent]["linestyle"], label=agent, lw=1.3)
            ax.fill_between(x, s["mean"] - s["sem"], s["mean"] + s["sem"], color=colour, alpha=0.15, lw=0)
        ax.set_title(env, fontsize=9)
        ax.tick_params(labelsize=7)
        # At most four labels in k/M: full numbers ran together at 400k-800k steps
        ax.xaxis.set_major_locator(MaxNLocator(nbins=4, min_n_ticks=2))
        ax.xaxis.set_major_formatter(FuncFormatter(steps_text))
    for ax in list(axes.flat)[len(envs):]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(agents), 6), frameon=False)
    fig.suptitle(f"Paper metric vs env steps per seed (mean ± SE over seeds)\n{_plain(results['tier'])}", fontsize=9)
    fig.tight_layout(rect=(0, 0.05 * (1 + (len(agents) > 6)), 1, 0.95))
    return fig


def regret_figure(results: dict[str, Any]) -> Any | None:
    """Figure 5: the paper's pair only, with its CIs; a task whose ratio is undefined has no bar and
    says why (the reference is the best baseline, or its regret is negative). None without the pair."""
    import matplotlib

    plt = _pyplot()
    regret, agents, envs = results["regret"], results["agents"], results["envs"]
    data = regret[(regret["challenger"] == FIGURE5[0]) & (regret["reference"] == FIGURE5[1])]
    if not len(data):
        return None
    order = {a: i for i, a in enumerate(agents)}
    task_rank = {e: i for i, e in enumerate(envs)}
    data = data.assign(_g=data["best_baseline"].map(order), _t=data["env"].map(task_rank)) \
        .sort_values(["_g", "_t"]).reset_index(drop=True)
    groups = list(dict.fromkeys(data["best_baseline"]))
    style = styles(results)
    fig, ax = plt.subplots(figsize=(max(6.5, 0.6 * len(data) + 3.5), 4.4))
    top = 3.0  # ratios above are drawn to the top and labelled with their value
    reasons: list[str] = []
    for i, r in enumerate(data.itertuples(index=False)):
        if math.isnan(r.relative_regret):
            best = r.best_baseline == r.reference
            reasons.append("best" if best else "negative")
            why = "reference is\nbest baseline" if best else "reference\nregret < 0"
            ax.text(i, 0.05, f"undefined:\n{why}", ha="center", va="bottom", fontsize=6, color="dimgray")
            continue
        value = min(max(r.relative_regret, -top), top)
        ax.bar(i, value, color=style[r.best_baseline]["color"], width=0.7)
        if not math.isnan(r.low):
            low, high = min(max(r.low, -top), top), min(max(r.high, -top), top)
            ax.errorbar(i, value, yerr=[[max(value - low, 0)], [max(high - value, 0)]], color="black", lw=0.8,
                        capsize=2)
        if abs(r.relative_regret) > top:
            ax.text(i, value, f"{r.relative_regret:.1f}", ha="center", va="bottom" if value > 0 else "top",
                    fontsize=7)
    handles = [matplotlib.patches.Patch(color=style[g]["color"], label=g) for g in groups]
    ax.legend(handles=handles, title="best baseline", fontsize=7, title_fontsize=7, loc="upper left",
              bbox_to_anchor=(1.01, 1.0), frameon=False)  # outside the axes: it covers no bar
    ax.axhline(1.0, color="black", lw=0.8, ls="--")
    ax.set_xticks(range(len(data)), data["env"], rotation=30, ha="right", fontsize=7)
    ax.set_ylabel(f"R({FIGURE5[0]}) / R({FIGURE5[1]})")
    low_edge = min(0.0, float(np.nanmin(np.append(data["low"].to_numpy(), data["relative_regret"].to_numpy()))))
    ax.set_ylim(max(low_edge, -top) - 0.4, top + 0.3)
    ref = FIGURE5[1]
    causes = [text for key, text in (
        ("best", f"{ref} is the best baseline (the one with the highest final mean, whose area is G*): R = 0"),
        ("negative", f"{ref}'s mean over training is above G*: R < 0")) if key in reasons]
    why = (f"\n{len(reasons)} of {len(data)} undefined, as the ratio needs R({ref}) = G* - its mean over training "
           f"> 0: " + "; ".join(causes)) if reasons else ""
    ax.set_title(f"Relative regret (lower is better), 95% bootstrap CIs over seeds{why}\n"
                 f"{_plain(results['tier'])}", fontsize=7)
    fig.tight_layout()
    return fig


def aggregates_figure(results: dict[str, Any]) -> Any | None:
    """IQM and gap to the upper bound per agent and kind of score, with their 95% intervals."""
    from matplotlib.ticker import MaxNLocator

    plt = _pyplot()
    kinds = [k for k in ("mean", "final") if f"aggregate_{k}" in results]
    if not kinds:
        return None
    style = styles(results)
    n_agents = len(results[f"aggregate_{kinds[0]}"])
    fig, axes = plt.subplots(1, 2 * len(kinds), figsize=(6.5 * len(kinds), 0.45 * n_agents + 1.9), sharey=True,
                             squeeze=False)
    for col, kind in enumerate(kinds):
        table = results[f"aggregate_{kind}"]
        for j, (stat, label) in enumerate((("iqm", "IQM"), ("gap", "gap to upper bound"))):
            ax = axes[0, 2 * col + j]
            for i, r in enumerate(table.itertuples(index=False)):
                point, low, high = getattr(r, stat), getattr(r, f"{stat}_low"), getattr(r, f"{stat}_high")
                ax.plot([low, high], [i, i], color=style[r.agent]["color"], lw=6, alpha=0.6, solid_capstyle="butt")
                ax.plot([point], [i], "|", color="black", ms=12)
            ax.set_yticks(np.arange(len(table)), table["agent"])
            ax.xaxis.set_major_locator(MaxNLocator(4))
            ax.set_title(f"{label}, {KIND_TITLE[kind]}", fontsize=9)
    fig.suptitle(f"Normalised scores, 95% stratified-bootstrap CIs ({results['reps']} samples)\n"
                 f"{_plain(results['tier'])}", fontsize=8)
    fig.tight_layout()
    return fig


def profile_figure(results: dict[str, Any]) -> Any | None:
    """Performance profiles per kind of score with stratified-bootstrap bands."""
    plt = _pyplot()
    kinds = [k for k in ("mean", "final") if f"aggregate_{k}" in results]
    if not kinds:
        return None
    style = styles(results)
    fig, axes = plt.subplots(1, len(kinds), figsize=(5.5 * len(kinds), 4.2), squeeze=False)
    for ax, kind in zip(axes.flat, kinds, strict=True):
        matrices = results[f"matrices_{kind}"]
        # The whole range of the scores: runs far above 1 (or below 0) are visible, not cut off.
        highest = max(1.2, max(float(m.max()) for m in matrices.values()) + 0.05)
        lowest = min(0.0, min(float(m.min()) for m in matrices.values()) - 0.05)
        taus = np.linspace(lowest, highest, 101)
        for agent, matrix in matrices.items():
            profile, low, high = st.performance_profile(matrix, taus, reps=results["reps"], seed=BOOTSTRAP_SEED)
            ax.plot(taus, profile, color=style[agent]["color"], ls=style[agent]["linestyle"], label=agent)
            ax.fill_between(taus, low, high, color=style[agent]["color"], alpha=0.15, lw=0)
        ax.set_xlabel(f"normalised score τ ({KIND_TITLE[kind]})")
        ax.set_ylabel("fraction of runs with score > τ")
        ax.legend(fontsize=7)
        ax.set_title(f"Performance profile, {KIND_TITLE[kind]}", fontsize=9)
    fig.suptitle(f"{results['reps']}-sample stratified-bootstrap 95% bands\n{_plain(results['tier'])}", fontsize=8)
    fig.tight_layout()
    return fig


def draw_figures(curves: Any, results: dict[str, Any], out: Path) -> list[Path]:
    """Write every figure the results have into ``out``; returns their paths."""
    plt = _pyplot()
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, fig in (("learning_curves.png", learning_curves_figure(curves, results)),
                      ("regret.png", regret_figure(results)), ("aggregates.png", aggregates_figure(results)),
                      ("performance_profile.png", profile_figure(results))):
        if fig is None:
            continue
        _save(fig, out / name)
        plt.close(fig)
        written.append(out / name)
    return written
