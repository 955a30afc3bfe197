"""Diverged jobs: read from the database or the export's ``diverged.csv``; shown, never ranked."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from ebo_bench.leaderboard.errors import LeaderboardError
from ebo_bench.leaderboard.loading import seed_text

# The runner's reason starts "seed 9 diverged at update 0: ..." with the 0-based update; the table
# has its own seed and (1-based, as every update the leaderboard shows) update columns.
_WHERE = re.compile(r"^seeds? [0-9, ]+ diverged at update [0-9]+: ")


def what_diverged(reason: str) -> str:
    """The reason without its "seed ... diverged at update N: " prefix: which value of which seed."""
    return _WHERE.sub("", reason)


DIVERGED_FIELDS = ("agent", "env", "seeds", "job_id", "diverged_update", "reason")


def diverged_jobs(path: str | Path) -> Any:
    """One row per diverged job of the database at ``path`` (``DIVERGED_FIELDS``)."""
    import pandas as pd

    from ebo_bench.results import ResultsStore
    from ebo_bench.sweep import job_agent_name

    with ResultsStore(path, readonly=True) as store:
        rows = [(job_agent_name(j), j["env"], seed_text(j["seeds"]), int(j["job_id"]),
                 int(j["diverged_update"]) + 1, what_diverged(j.get("diverged_reason") or ""))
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
