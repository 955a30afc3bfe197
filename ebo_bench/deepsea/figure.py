"""The DeepSea ladder figure: episodes to solve against size per agent (log y) with the 2^N
curve of a dithering agent for reference, and each agent's score with its bootstrap interval."""

from __future__ import annotations

from typing import Any

import numpy as np

from ebo_bench.colours import agent_styles
from ebo_bench.deepsea.analysis import NUM_EPISODES


def ladder_figure(solutions: Any, scores: Any, title: str = "") -> Any:
    """A matplotlib figure from ``solutions_table`` and ``scores_table`` frames: left, per agent
    and size each seed's solve episode (filled: solved, x: not solved by its last logged episode,
    drawn there), the median over seeds joined by a line; right, the scores with 95% intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import LogLocator

    agents = sorted(set(solutions["agent"]))
    styles = agent_styles(agents)
    fig, (ax, bar) = plt.subplots(1, 2, figsize=(10.5, 4.2), gridspec_kw={"width_ratios": [2.3, 1]})
    sizes = sorted(set(solutions["size"]))
    offsets = np.linspace(-0.3, 0.3, len(agents)) if len(agents) > 1 else [0.0]
    for offset, agent in zip(offsets, agents, strict=True):
        style, runs = styles[agent], solutions[solutions["agent"] == agent]
        medians = runs.groupby("size")["episode"].median()
        ax.plot(medians.index + offset, medians.to_numpy(), color=style["color"], ls=style["linestyle"], lw=1.2,
                label=agent)
        solved, unsolved = runs[runs["solved"]], runs[~runs["solved"]]
        ax.scatter(solved["size"] + offset, solved["episode"], color=style["color"], marker=style["marker"], s=14,
                   zorder=3)
        ax.scatter(unsolved["size"] + offset, unsolved["episode"], color=style["color"], marker="x", s=18, zorder=3)
    n = np.arange(min(sizes) - 1, max(sizes) + 2)
    reference = n[2.0 ** n <= 4 * NUM_EPISODES]
    ax.plot(reference, 2.0 ** reference, color="black", ls="--", lw=1, alpha=0.6, label="2^N (dithering)")
    ax.axhline(NUM_EPISODES, color="dimgray", lw=0.8, ls=":", label=f"budget ({NUM_EPISODES:,} episodes)")
    ax.set_yscale("log")
    ax.set_ylim(0.8, 4 * NUM_EPISODES)
    ax.yaxis.set_major_locator(LogLocator(base=10, numticks=6))
    step = 2 if len(sizes) <= 12 else 4
    ax.set_xticks(range(min(sizes), max(sizes) + 1, step))
    ax.set_xlabel("DeepSea size N")
    ax.set_ylabel("episodes until < 90% bad (log)")
    # below the axes: inside, it would cover the points of some size
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=min(4, len(agents) + 2),
              frameon=False)
    ax.set_title("Solve episode per seed (x: not solved, at its last logged episode)", fontsize=8)

    order = list(scores.sort_values("agent")["agent"])
    for i, r in enumerate(scores.set_index("agent").loc[order].itertuples()):
        style = styles[r.Index]
        bar.plot([r.low, r.high], [i, i], color=style["color"], lw=6, alpha=0.5, solid_capstyle="butt")
        bar.plot([r.score], [i], marker=style["marker"], color=style["color"], mec="black", ms=7)
    bar.set_yticks(range(len(order)), order, fontsize=8)
    bar.set_ylim(len(order) - 0.5, -0.5)
    bar.set_xlim(-0.05, 1.05)
    bar.set_xlabel("score (sizes solved before 2^N + 100)")
    bar.set_title("Score, 95% bootstrap interval over seeds", fontsize=8)
    fig.suptitle(title or "bsuite DeepSea", fontsize=9)
    fig.tight_layout()
    return fig
