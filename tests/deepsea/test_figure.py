"""The DeepSea ladder figure renders at a readable size, one colour per agent family, and none of
its tick labels overlap."""

from __future__ import annotations

import numpy as np

from ebo_bench.deepsea.analysis import SIZES, scores_table, solutions_table
from ebo_bench.deepsea.figure import ladder_figure
from tests.figure_checks import overlapping_ticks, png_size


def ladder() -> dict:
    """bootdqn solving every size at 10 N episodes, dqn none, three seeds each."""
    runs = {}
    for size in SIZES:
        for seed in range(3):
            k = int(0.9 * 10 * size) - 1  # bad until then: solved at the logged episode after 10 N
            runs[("bootdqn", size, seed)] = np.minimum(np.arange(1, 2001), k)
            runs[("dqn", size, seed)] = np.arange(1, 10_001)
    return runs


def test_ladder_figure_is_readable(tmp_path):
    solutions = solutions_table(ladder())
    scores = scores_table(solutions, reps=100)
    assert scores.set_index("agent")["score"].to_dict() == {"bootdqn": 1.0, "dqn": 0.0}
    fig = ladder_figure(solutions, scores, "test ladder")
    path = tmp_path / "deepsea.png"
    fig.savefig(path, dpi=100)
    width, height = png_size(path)
    assert 900 <= width <= 1400 and 350 <= height <= 600
    assert overlapping_ticks(fig) == []
    colours = {line.get_label(): line.get_color() for line in fig.axes[0].lines}
    assert colours["bootdqn"] != colours["dqn"]


def test_overlap_check_can_fail():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(2, 2))
    ax.set_xticks(range(10), [f"{x * 100000}" for x in range(10)])
    assert overlapping_ticks(fig)  # the labels that ran together on the leaderboard's curves
    plt.close(fig)
