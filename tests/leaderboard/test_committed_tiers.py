"""The committed tiers regenerate from their own exports byte for byte (every file: Markdown, web
page, CSVs, figures), into a fresh folder with nothing measured again."""

from __future__ import annotations

from pathlib import Path

import pytest

from ebo_bench.leaderboard import generate
from tests.leaderboard.test_regenerate import digest

ROOT = Path(__file__).resolve().parents[2]
TIERS = [ROOT / "leaderboard", ROOT / "leaderboard" / "paper-tier"]


@pytest.mark.parametrize("tier", TIERS, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_committed_tier_regenerates_byte_for_byte(tier, tmp_path):
    out = tmp_path / "tier"
    generate(from_csv=tier / "results.csv", out=out)
    committed = {name: sha for name, sha in digest(tier).items() if not name.startswith("paper-tier/")}
    assert digest(out) == committed
