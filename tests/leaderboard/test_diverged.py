"""Diverged jobs are shown in their own table and never ranked; a missing metric is an error."""

from __future__ import annotations

import numpy as np
import pytest

from ebo_bench.leaderboard import LeaderboardError, generate
from ebo_bench.results import ResultsStore
from ebo_bench.runner import DivergedError
from tests.leaderboard.test_regenerate import digest, fixture_database


def add_diverged_job(path) -> None:
    """ppo-c0.2 on CartPole, seed 9: a huge return at its first update, then its loss went NaN."""
    with ResultsStore(path) as store:
        config = {"algo": "ppo", "env": "CartPole-v1", "env_kwargs": {}, "gymnax_compat": "0.0.x",
                  "agent": {"clip_eps": 0.2, "total_timesteps": 4 * 8192, "learning_rate": 1e8,
                            "num_envs": 64, "num_steps": 128}}
        job_id, run_ids = store.create_job("ppo", "CartPole-v1", [9], config, "diverging",
                                           {"device": "cpu", "torch_threads": 1}, 4, {})
        store.record_update(job_id, run_ids, 0, {"paper_metric": np.array([123456.0]), "env_steps": np.array([8192])})
        # as the runner records it: the 0-based update in the reason
        store.finish_job(job_id, "diverged", 1, str(DivergedError(9, 1, "policy_loss is nan (seed 9)")))


def test_diverged_jobs_are_shown_not_ranked_and_survive_the_export(tmp_path):
    db = tmp_path / "fixture.db"
    fixture_database(db)
    add_diverged_job(db)
    first, export = tmp_path / "first", tmp_path / "export"
    generate(db=db, out=first, reps=50, figures=False)
    readme = (first / "README.md").read_text()
    ranked, _, shown = readme.partition("## Diverged runs (not ranked)")
    # one update number, 1-based like every update the leaderboard shows: the reason's 0-based one is gone
    assert "| ppo-c0.2 | CartPole-v1 | 9 | 12 | 2 | policy_loss is nan (seed 9) |" in shown
    assert "diverged at update 1" not in shown
    assert "123456" not in ranked and "1.235e+05" not in ranked
    generate(from_csv=first / "results.csv", out=export, reps=50, figures=False)
    assert digest(export) == digest(first)


def test_a_missing_metric_is_an_error_not_skipped(tmp_path):
    db = tmp_path / "fixture.db"
    fixture_database(db)
    with ResultsStore(db) as store:
        store.conn.execute("UPDATE curves SET paper_metric = NULL WHERE update_index = 3 AND run_id = "
                           "(SELECT MIN(run_id) FROM runs WHERE env = 'CartPole-v1')")
        store.conn.commit()
    with pytest.raises(LeaderboardError, match=r"job 1 \(ppo-c0.1 on CartPole-v1, seed 0\) has no paper metric at "
                                               "update 4; retrain that cell"):
        generate(db=db, out=tmp_path / "out", reps=50, figures=False)
    assert not (tmp_path / "out").exists()
