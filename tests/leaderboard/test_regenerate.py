"""The leaderboard regenerated from a small fixture database: identical bytes run to run and
from the CSV export; clear messages for a missing or empty database."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from ebo_bench import cli
from ebo_bench.leaderboard import LeaderboardError, generate, load_database
from ebo_bench.results import ResultsStore

AGENTS = {"ppo-c0.1": ("ppo", 0.1), "ppo-c0.2": ("ppo", 0.2), "ppo-c0.4": ("ppo", 0.4),
          "ecppo-c0.1": ("ecppo", 0.1), "ecppo-c0.2": ("ecppo", 0.2)}
TASKS = {"CartPole-v1": (20.0, 200.0), "Catch-bsuite": (-0.6, 0.4)}  # start and end of the synthetic curves
SEEDS = [0, 1, 2]
UPDATES = {"CartPole-v1": 4, "Catch-bsuite": 1}  # 0.02 of the paper's 200 and 50
PPO_LAYOUT = {"num_envs": 64, "num_steps": 128}  # recorded with every run: the random bound's layout


def fixture_database(path, tasks=TASKS, updates=UPDATES, nan_run: bool = False) -> None:
    """Finished jobs with synthetic curves (no training): every agent on every task, 3 seeds;
    ``nan_run``: seed 2 of ppo-c0.4 on the first task is NaN at its last update."""
    with ResultsStore(path) as store:
        for t, (env, (start, end)) in enumerate(tasks.items()):
            for a, (name, (algo, clip)) in enumerate(AGENTS.items()):
                config = {"algo": algo, "env": env, "env_kwargs": {}, "gymnax_compat": "0.0.x",
                          "agent": {"clip_eps": clip, "total_timesteps": updates[env] * 8192, **PPO_LAYOUT}}
                job_id, run_ids = store.create_job(
                    algo, env, SEEDS, config, f"hash-{name}-{env}", {"device": "cpu", "torch_threads": 1},
                    updates[env], {"package_version": "0.1.0", "git_revision": "abc", "torch_version": "2.x"})
                for u in range(updates[env]):
                    level = start + (end - start) * (u + 1) / updates[env] * (1 + 0.1 * a)
                    noise = np.array([0.0, 1.0, -1.0]) * 0.05 * abs(end - start) * (1 + t)
                    if nan_run and t == 0 and name == "ppo-c0.4" and u == updates[env] - 1:
                        noise[2] = np.nan
                    store.record_update(job_id, run_ids, u, {
                        "paper_metric": level + noise, "env_steps": np.full(3, (u + 1) * 8192),
                        "elapsed_s": np.full(3, 0.5 * (u + 1)),
                        "episodes_finished": np.full(3, 10)})
                store.finish_job(job_id, "finished")
        # An unfinished job is left out of the leaderboard.
        job_id, run_ids = store.create_job("ppo", "CartPole-v1", [7], {"agent": {"clip_eps": 0.2}}, "other",
                                           {"device": "cpu", "torch_threads": 1}, 4, {})
        store.record_update(job_id, run_ids, 0, {"paper_metric": np.array([1e6]), "env_steps": np.array([8192])})


def digest(folder) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_regenerated_identically_from_database_and_export(tmp_path):
    db = tmp_path / "fixture.db"
    fixture_database(db)
    first, again, export = tmp_path / "first", tmp_path / "again", tmp_path / "export"
    generate(db=db, out=first, reps=100)
    generate(db=db, out=again, reps=100)
    assert digest(first) == digest(again)
    generate(from_csv=first / "results.csv", out=export, reps=100)
    assert digest(export) == digest(first)  # the committed export regenerates the same leaderboard
    assert {"README.md", "index.html", "results.csv", "cells.csv", "random_policy.csv", "random_policy_curve.csv",
            "figures/learning_curves.png", "figures/regret.png", "figures/aggregates.png",
            "figures/performance_profile.png"} <= set(digest(first))

    readme = (first / "README.md").read_text()
    assert "1e+06" not in readme and "1000000" not in readme  # the unfinished job is left out
    assert readme.count("**CPU tier**: budget scale 0.02 of the paper's budgets") >= 4  # every table: its tier
    assert "seeds 0-2 (3 per cell)" in readme
    assert "| CartPole-v1 | **ecppo-c0.2** |" in readme  # the steepest synthetic curve is the best
    assert "| CartPole-v1 | 500 " not in readme and "analytic optimum: 500 steps balanced" in readme
    # every run of ecppo-c0.2 is higher, on both kinds of score
    assert "| ecppo-c0.2 | ppo-c0.2 | 1.000 [1.000, 1.000] | 1.000 [1.000, 1.000] |" in readme
    assert "None: every run's curve is finite at every update." in readme
    curves, cells = load_database(db)
    assert len(curves) == len(AGENTS) * len(SEEDS) * sum(UPDATES.values())
    assert sorted(set(cells["budget_scale"])) == [0.02]
    csv = (first / "results.csv").read_text().splitlines()
    assert csv[0] == "agent,env,seed,update,env_steps,paper_metric" and len(csv) == len(curves) + 1


def test_missing_and_empty_database(tmp_path, capsys):
    missing = tmp_path / "none.db"
    with pytest.raises(LeaderboardError, match="no results database at .*none.db.*ebo-bench sweep"):
        generate(db=missing, out=tmp_path / "out")
    assert not missing.exists()  # not created by asking
    assert cli.main(["leaderboard", "--db", str(missing), "--out", str(tmp_path / "out")]) == 2
    assert "no results database" in capsys.readouterr().err

    empty = tmp_path / "empty.db"
    ResultsStore(empty).close()
    with pytest.raises(LeaderboardError, match="holds no finished job \\(no jobs at all\\)"):
        generate(db=empty, out=tmp_path / "out")
    with pytest.raises(LeaderboardError, match="no export at .*results.csv"):
        generate(from_csv=tmp_path / "results.csv", out=tmp_path / "out")
    (tmp_path / "not.db").write_text("hello")
    with pytest.raises(LeaderboardError, match="not an SQLite database"):
        generate(db=tmp_path / "not.db", out=tmp_path / "out")


def test_export_regenerates_elsewhere_from_its_own_random_returns(tmp_path, monkeypatch):
    """A fresh clone regenerates the committed leaderboard into any folder without measuring a
    random policy again (MNISTBandit's would need the MNIST files)."""
    import ebo_bench.leaderboard.bounds as lb

    db = tmp_path / "fixture.db"
    fixture_database(db)
    first = tmp_path / "first"
    generate(db=db, out=first, reps=50, figures=False)

    def unavailable(env, *args, **kwargs):
        raise AssertionError(f"random policy of {env} measured again")

    monkeypatch.setattr(lb, "random_policy_return", unavailable)
    monkeypatch.setattr(lb, "random_policy_curve", unavailable)
    elsewhere = tmp_path / "elsewhere"
    generate(from_csv=first / "results.csv", out=elsewhere, reps=50, figures=False)
    assert digest(elsewhere) == digest(first)


def test_missing_task_data_for_a_bound_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("EBO_BENCH_MNIST_DIR", str(tmp_path / "no-mnist"))
    import envs.bsuite.mnist_bandit as mnist

    monkeypatch.setattr(mnist, "MIRRORS", ())  # offline: nothing to download from
    db = tmp_path / "mnist.db"
    with ResultsStore(db) as store:
        config = {"algo": "ppo", "env": "MNISTBandit-bsuite", "env_kwargs": {}, "gymnax_compat": "0.0.x",
                  "agent": {"clip_eps": 0.2, "total_timesteps": 8192, **PPO_LAYOUT}}
        job_id, run_ids = store.create_job("ppo", "MNISTBandit-bsuite", [0], config, "h", {"device": "cpu",
                                           "torch_threads": 1}, 1, {"package_version": "0.1.0"})
        store.record_update(job_id, run_ids, 0, {"paper_metric": np.array([0.1]), "env_steps": np.array([8192])})
        store.finish_job(job_id, "finished")
    with pytest.raises(LeaderboardError, match="random-policy return of MNISTBandit-bsuite.*no-mnist"):
        generate(db=db, out=tmp_path / "out", reps=10, figures=False)


def test_jobs_of_one_configuration_pool_their_seeds(tmp_path):
    """A second sweep with new seeds (--seeds 5-9 after --seeds 5) adds them to the same cells;
    a seed trained twice counts once, from the later job."""
    db = tmp_path / "two.db"
    config = {"algo": "ppo", "env": "Catch-bsuite", "env_kwargs": {}, "gymnax_compat": "0.0.x",
              "agent": {"clip_eps": 0.2, "total_timesteps": 8192, **PPO_LAYOUT}}
    with ResultsStore(db) as store:
        for seeds, level in (([0, 1, 2], 0.1), ([2, 3], 0.5)):
            job_id, run_ids = store.create_job("ppo", "Catch-bsuite", seeds, config, "same-hash",
                                               {"device": "cpu", "torch_threads": 1}, 1, {"package_version": "0"})
            store.record_update(job_id, run_ids, 0, {"paper_metric": np.full(len(seeds), level),
                                                     "env_steps": np.full(len(seeds), 8192)})
            store.finish_job(job_id, "finished")
    curves, cells = load_database(db)
    assert cells["seeds"].tolist() == ["0-3"] and cells["num_seeds"].tolist() == [4]
    assert curves.sort_values("seed")["paper_metric"].tolist() == [0.1, 0.1, 0.5, 0.5]


def test_paper_tier_and_a_nan_run_in_the_tables(tmp_path):
    """Full budgets make the paper tier. A run with a missing metric in the database is an error that
    names it (the runner records divergence instead of NaN); the statistics' own NaN handling is
    tested in test_statistics_wiring."""
    db = tmp_path / "paper.db"
    tasks = {"Catch-bsuite": (-0.6, 0.4), "GaussianBandit-misc": (-50.0, -40.0)}
    fixture_database(db, tasks, {"Catch-bsuite": 50, "GaussianBandit-misc": 50}, nan_run=True)
    with pytest.raises(LeaderboardError, match=r"job \d+ \(ppo-c0.4 on Catch-bsuite, seed 2\) has no paper metric"):
        generate(db=db, out=tmp_path / "refused", reps=50, figures=False)
    db = tmp_path / "paper-clean.db"
    fixture_database(db, tasks, {"Catch-bsuite": 50, "GaussianBandit-misc": 50})
    out = tmp_path / "paper-tier"
    generate(db=db, out=out, reps=50, figures=False)
    readme = (out / "README.md").read_text()
    assert "**Paper tier**: the paper's full budgets" in readme
    page = (out / "index.html").read_text()
    assert 'data-task="Catch-bsuite" data-agent="ppo-c0.4"' in page
    again = tmp_path / "again"
    generate(from_csv=out / "results.csv", out=again, reps=50, figures=False)
    assert digest(again) == digest(out)  # the tier regenerates from its export


def test_header_names_the_runs_cpu_where_recorded(tmp_path):
    db = tmp_path / "cpu.db"
    fixture_database(db)
    out = tmp_path / "before"
    generate(db=db, out=out, reps=20, figures=False)
    assert "Runs' CPU" not in (out / "README.md").read_text()  # nothing recorded: no line
    assert "CPU:" not in (out / "index.html").read_text()
    with ResultsStore(db) as store:  # as the runner records them (the jobs' columns)
        store.conn.execute("UPDATE jobs SET cpu_model = 'AMD EPYC 7B13', cpu_capability = 'AVX2'")
        store.conn.commit()
    out = tmp_path / "after"
    generate(db=db, out=out, reps=20, figures=False)
    assert "Runs' CPU: AMD EPYC 7B13; torch CPU capability: AVX2." in (out / "README.md").read_text()
    assert "Runs&#x27; CPU: AMD EPYC 7B13; torch CPU capability: AVX2." in (out / "index.html").read_text()
    again = tmp_path / "again"
    generate(from_csv=out / "results.csv", out=again, reps=20, figures=False)
    assert digest(again) == digest(out)


def test_an_old_export_without_layout_columns(tmp_path):
    """Exports written before cells.csv had the layout: PPO-family cells were all 64 x 128; any
    other agent there cannot be placed and is refused."""
    import pandas as pd

    db = tmp_path / "fixture.db"
    fixture_database(db)
    first = tmp_path / "first"
    generate(db=db, out=first, reps=20, figures=False)
    cells = pd.read_csv(first / "cells.csv", keep_default_na=False)
    cells.drop(columns=["num_envs", "steps_per_env", "cpu_model", "torch_cpu_capability"]).to_csv(
        first / "cells.csv", index=False)
    generate(from_csv=first / "results.csv", out=tmp_path / "old", reps=20, figures=False)
    assert (tmp_path / "old" / "README.md").read_text() == (first / "README.md").read_text()
    cells.assign(algo="bootdqn").drop(columns=["num_envs", "steps_per_env"]).to_csv(first / "cells.csv", index=False)
    with pytest.raises(LeaderboardError, match=r"agents \['bootdqn'\] but no layout columns"):
        generate(from_csv=first / "results.csv", out=tmp_path / "refused", reps=20, figures=False)
