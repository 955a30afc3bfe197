"""The leaderboard's web page opened in headless Chromium (skipped where none is installed): the
tables render, sorting and filtering work, no figure is missing."""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import pytest

from ebo_bench.leaderboard import generate

from .test_regenerate import fixture_database

BROWSER = next((b for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None)
# In CI (CI=true, as CI services and .ci/run set it) a missing browser fails these tests: a skip
# there would let the page go untested while CI says it passed.
IN_CI = os.environ.get("CI", "").strip().lower() == "true"
pytestmark = pytest.mark.skipif(BROWSER is None and not IN_CI,
                                reason="no Chromium installed (Debian: apt-get install chromium)")


@pytest.fixture(autouse=True)
def browser_in_ci() -> None:
    if BROWSER is None:
        pytest.fail("CI=true and no Chromium installed: the leaderboard page tests must run in CI "
                    "(Debian: apt-get install chromium; .ci/run installs it)")


def rendered(page, query: str = "") -> str:
    """The DOM after the page's scripts ran and its images loaded."""
    result = subprocess.run([BROWSER, "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=5000",
                             "--dump-dom", page.resolve().as_uri() + query],
                            capture_output=True, text=True, timeout=120, check=True)
    return result.stdout


def per_task_rows(dom: str) -> list[tuple[str, str, float, bool]]:
    """(task, agent, final, shown) of each row of the per-task table, in the rendered order."""
    table = re.search(r'<table id="per-task".*?</table>', dom, re.S).group(0)
    rows = []
    for attrs, cells in re.findall(r"<tr( [^>]*)>(.*?)</tr>", table, re.S):
        task, agent = re.search(r'data-task="([^"]*)" data-agent="([^"]*)"', attrs).groups()
        values = re.findall(r'<td data-value="([^"]*)"', cells)
        rows.append((task, agent, float(values[2] or "nan"), "hidden" not in attrs))
    return rows


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    folder = tmp_path_factory.mktemp("html")
    fixture_database(folder / "fixture.db")
    generate(db=folder / "fixture.db", out=folder / "out", reps=20)
    return folder / "out" / "index.html"


def test_tables_render_and_no_figure_is_missing(page):
    dom = rendered(page)
    rows = per_task_rows(dom)
    assert len(rows) == 10 and all(shown for *_, shown in rows)  # 5 agents x 2 tasks
    assert [r[0] for r in rows[:5]] == ["CartPole-v1"] * 5  # the task order until sorted
    assert 'id="aggregate-mean"' in dom and 'id="improvement"' in dom and 'id="regret"' in dom
    assert 'data-images-broken="0"' in dom and 'data-images-loaded="4"' in dom
    assert "Budgets per task" in dom and "CartPole-v1 4" in dom


def test_sorting_and_filtering(page):
    rows = per_task_rows(rendered(page, "?sort=final&dir=desc"))
    finals = [r[2] for r in rows]
    assert finals == sorted(finals, reverse=True) and finals != [r[2] for r in per_task_rows(rendered(page))]
    rows = per_task_rows(rendered(page, "?sort=final&dir=asc"))
    assert [r[2] for r in rows] == sorted(finals)
    dom = rendered(page, "?task=Catch-bsuite&agent=ecppo-c0.2")
    shown = [r for r in per_task_rows(dom) if r[3]]
    assert [(t, a) for t, a, *_ in shown] == [("Catch-bsuite", "ecppo-c0.2")]
    # The aggregates are over tasks: a task filter keeps them, the agent filter picks its row.
    aggregate = re.search(r'<table id="aggregate-final".*?</table>', dom, re.S).group(0)
    assert len(re.findall(r"<tr data-agent=\"ecppo-c0.2\">", aggregate)) == 1
    assert aggregate.count(" hidden") == 4  # the other four agents


def test_a_missing_figure_is_seen(page):
    broken = page.parent / "figures" / "regret.png"
    kept = broken.read_bytes()
    broken.unlink()
    try:
        assert 'data-images-broken="1"' in rendered(page)  # the check above can fail
    finally:
        broken.write_bytes(kept)
