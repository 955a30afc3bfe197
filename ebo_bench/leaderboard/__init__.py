"""The leaderboard: tables, statistics and figures regenerated from the results database or
from its committed export (``leaderboard/results.csv`` + ``leaderboard/cells.csv``), as Markdown
(``README.md``) and as a static web page (``index.html``).

Per task and agent: the paper's metric (the mean return of the last finished episode of each
env over an update's steps, one number per update per seed) at the last update ("final") and
averaged over every update ("mean over training", the area under the curve that the paper's
regret uses), mean ± standard error over seeds. Across tasks, each kind of score is min-max
normalised between bounds measured on that same kind of score (``scores.normalisation_bounds``)
and aggregated as rliable defines it (``ebo_bench.statistics``): IQM and gap to the upper bound
with 95% stratified-bootstrap intervals, mean and median as points, probability of improvement of
every agent over its baseline family (``scores.BASELINE_OF``). Figure 5 is the appendix's relative
regret, with bootstrap intervals.

One module per concern: ``loading`` (database and export), ``bounds`` (the random-policy
bounds), ``scores`` (scores and regret statistics), ``markdown``, ``page`` (the web page),
``figures``, ``diverged`` (diverged jobs) and ``generate`` (orchestration).

Regeneration is deterministic: rows sorted, fixed bootstrap seeds, no timestamps but those in
the data, PNGs written without software/date metadata.
"""

from ebo_bench.leaderboard.errors import LeaderboardError
from ebo_bench.leaderboard.generate import generate
from ebo_bench.leaderboard.loading import CELL_FIELDS, CURVE_FIELDS, load_database, load_export

__all__ = ["CELL_FIELDS", "CURVE_FIELDS", "LeaderboardError", "generate", "load_database", "load_export"]
