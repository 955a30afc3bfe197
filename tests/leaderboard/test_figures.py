"""Every leaderboard figure, drawn from the committed paper tier's export (budgets of 400k-1.6M
steps, six agents of three families): a readable PNG size, no overlapping tick labels, one hue
per family, and the regret figure saying why a bar is undefined."""

from __future__ import annotations

import colorsys
from pathlib import Path

import pytest

from ebo_bench.leaderboard import figures, markdown, scores
from ebo_bench.leaderboard.bounds import random_curves, random_returns
from ebo_bench.leaderboard.loading import load_export
from tests.figure_checks import overlapping_ticks, png_size

TIER = Path(__file__).resolve().parents[2] / "leaderboard" / "paper-tier"


@pytest.fixture(scope="module")
def drawn():
    curves, cells = load_export(TIER / "results.csv")
    randoms = random_returns(cells, [TIER / "random_policy.csv"])
    bounds, missing = random_curves(cells, [TIER / "random_policy_curve.csv"], measure=False)
    results = scores.compute(curves, cells, randoms, 50, bounds, missing)
    results["tier"] = markdown.tier_line(cells)
    return curves, results


@pytest.mark.parametrize(("name", "width", "height"), [
    ("learning_curves", (1200, 2000), (400, 900)), ("regret", (600, 1200), (350, 600)),
    ("aggregates", (1000, 3000), (250, 800)), ("performance_profile", (800, 1400), (350, 500))])
def test_figure_is_readable(drawn, tmp_path, name, width, height):
    curves, results = drawn
    draw = {"learning_curves": lambda: figures.learning_curves_figure(curves, results),
            "regret": lambda: figures.regret_figure(results), "aggregates": lambda: figures.aggregates_figure(results),
            "performance_profile": lambda: figures.profile_figure(results)}
    fig = draw[name]()
    path = tmp_path / f"{name}.png"
    figures._save(fig, path)
    w, h = png_size(path)
    assert width[0] <= w <= width[1] and height[0] <= h <= height[1], (w, h)
    assert overlapping_ticks(fig) == []


def test_step_ticks_are_short():
    assert [figures.steps_text(x) for x in (0, 250_000, 500_000, 1_500_000, 800)] == ["0", "250k", "500k", "1.5M",
                                                                                        "800"]


def test_one_hue_per_family_and_the_same_colours_everywhere(drawn):
    curves, results = drawn
    style = figures.styles(results)
    hue = {a: round(colorsys.rgb_to_hls(*style[a]["color"])[0], 3) for a in style}
    assert hue["ppo-c0.1"] == hue["ppo-c0.2"] == hue["ppo-c0.4"] != hue["ecppo-c0.2"]
    assert hue["ecppo-c0.1"] == hue["ecppo-c0.2"] != hue["laplace-ecppo-c0.2"]
    assert len({style[a]["color"] for a in style}) == 6  # the settings are shades of their family's hue
    fig = figures.learning_curves_figure(curves, results)
    lines = {line.get_label(): line.get_color() for ax in fig.axes for line in ax.lines}
    assert all(tuple(lines[a]) == tuple(style[a]["color"]) for a in style)


def test_regret_figure_says_why_bars_are_undefined(drawn):
    _, results = drawn
    fig = figures.regret_figure(results)
    title = fig.axes[0].get_title()
    # ppo-c0.1 is the best baseline on 4 of the 6 tasks and ppo-c0.2's area exceeds its area there
    assert "4 of 6 undefined" in title and "ppo-c0.2's mean over training is above G*: R < 0" in title
    assert sum("undefined" in t.get_text() for t in fig.axes[0].texts) == 4
    assert len(fig.axes[0].patches) == 2  # the two defined ratios are drawn
