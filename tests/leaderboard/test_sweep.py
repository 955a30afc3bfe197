"""The sweep: plans and budgets, skip of finished cells, resume of interrupted ones, failures
reported per cell, concurrent workers on one database, the Ray launcher (when Ray is installed)."""

from __future__ import annotations

import json
import sqlite3

import pytest
import torch

from ebo_bench import cli
from ebo_bench.results import ResultsStore
from ebo_bench.runner import train
from ebo_bench.sweep import (
    PAPER_TIER_TASKS,
    Cell,
    SweepAgent,
    cell_state,
    import_job,
    open_store,
    parse_agent,
    plan,
    run_detached_cell,
    run_sweep,
    scaled_total_timesteps,
)

UPDATE = 64 * 128
SEEDS = (0, 1)


def curves_of(store, job_id):
    return [[{k: v for k, v in row.items() if k not in ("elapsed_s", "run_id")} for row in store.curve(run_id)]
            for run_id in store.run_ids(job_id)]


def test_paper_suite_plan_and_budget_scale():
    cells = plan()
    assert {c.budget_scale for c in cells} == {1.0} and {c.budget_scale for c in plan(budget_scale=0.1)} == {0.1}
    assert len(cells) == 6 * 17 and {len(c.seeds) for c in cells} == {20}
    assert [c.agent.name for c in cells[::17]] == ["ppo-c0.1", "ppo-c0.2", "ppo-c0.4", "ecppo-c0.1", "ecppo-c0.2",
                                                   "laplace-ecppo-c0.2"]
    assert {c.agent.settings["clip_eps"] for c in cells} == {0.1, 0.2, 0.4}
    assert cells[0].env == "CartPole-v1" and cells[0].total_timesteps == 1_639_344  # the paper's, exactly
    assert scaled_total_timesteps("CartPole-v1", 0.1) == 20 * UPDATE
    assert scaled_total_timesteps("Breakout-MinAtar", 0.1) == 122 * UPDATE
    assert scaled_total_timesteps("Catch-bsuite", 0.02) == UPDATE
    assert scaled_total_timesteps("Acrobot-v1", 0.05) == 61 * UPDATE  # whole updates, rounded down
    with pytest.raises(ValueError, match="gives Catch-bsuite 50 x 0.01 < 1 PPO update; a scale of at least 0.02"):
        plan(envs=["Catch-bsuite"], budget_scale=0.01)
    with pytest.raises(ValueError, match="agent 'dqn-c0.2' is not <algo>-c<clip>"):
        plan(agents=["dqn-c0.2"])
    assert parse_agent("laplace-ecppo-c0.20") == SweepAgent("laplace-ecppo-c0.2", "laplace-ecppo", (("clip_eps", 0.2),))
    assert parse_agent("ecppo") == parse_agent("ecppo-c0.2")  # the PPO family's default clip
    with pytest.raises(ValueError, match="unknown task 'Pong'"):
        plan(envs=["Pong"])
    assert cli.main(["sweep", "--envs", "Catch-bsuite", "--budget-scale", "0.01", "--db", "/nonexistent/x.db"]) == 2


def test_paper_tier_tasks_are_those_of_at_most_200_paper_updates():
    # The budgets as the paper's notebook states them (short_axis), in updates of 64 x 128 steps.
    paper = {"CartPole-v1": 200, "DiscountingChain-bsuite": 200, "FourRooms-misc": 100, "Catch-bsuite": 50,
             "UmbrellaChain-bsuite": 50, "GaussianBandit-misc": 50}
    assert set(PAPER_TIER_TASKS) == set(paper)
    cells = plan(envs=PAPER_TIER_TASKS)
    assert {c.env: c.num_updates for c in cells} == paper and len(cells) == 6 * 6
    assert all(c.total_timesteps == int(1e7 * paper[c.env] / 1220) for c in cells)


def test_skip_resume_failure_and_concurrent_workers(tmp_path, capsys):
    db = tmp_path / "sweep.db"
    interrupted = Cell(parse_agent("ppo-c0.2"), "CartPole-v1", SEEDS, 3 * UPDATE)
    fresh = Cell(parse_agent("ppo-c0.4"), "CartPole-v1", SEEDS, 2 * UPDATE)
    broken = Cell(SweepAgent("ppo-broken", "ppo", (("clip_eps", -1.0),)), "CartPole-v1", SEEDS, UPDATE)

    def stop_after_second_update(update, metrics):
        if update == 1:
            raise KeyboardInterrupt  # as a second Ctrl-C: the job stops, its checkpoint (1 update) is kept

    with ResultsStore(db) as store:
        partial = train("ppo", "CartPole-v1", list(SEEDS), store, overrides={"clip_eps": 0.2},
                        total_timesteps=3 * UPDATE, checkpoint_every=1, progress=False,
                        on_update=stop_after_second_update)
        assert partial.status == "interrupted" and store.checkpoint(partial.job_id)[0] == 1
        assert [cell_state(store, c) for c in (interrupted, fresh, broken)] == ["partial", "new", "new"]

    report = run_sweep([broken, interrupted, fresh], db, workers=2, progress_every_s=0)
    assert (report.finished, report.skipped, len(report.failed)) == (2, 0, 1), report
    assert report.failed[0][0] == "ppo-broken on CartPole-v1" and "clip_eps must be > 0" in report.failed[0][1]
    shown = capsys.readouterr().out
    assert "3 cells, 0 already finished" in shown and "1 to resume" in shown, shown
    assert "cells done" in shown and "ETA" in shown, shown

    with open_store(db) as store:
        job = store.job(partial.job_id)
        assert job["status"] == "finished" and job["updates_done"] == 3  # resumed the same job, not a new one
        assert [cell_state(store, c) for c in (interrupted, fresh)] == ["finished", "finished"]
        assert store.conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        resumed = curves_of(store, partial.job_id)
        recorded = store.conn.execute("SELECT agent, launcher, budget_scale, hardware FROM sweep_cells "
                                      "ORDER BY agent").fetchall()
        assert [tuple(r)[:3] for r in recorded] == [("ppo-c0.2", "local", 0.015), ("ppo-c0.4", "local", 0.01)]
        assert all('"cores"' in r[3] for r in recorded)
        assert {json.loads(r[3])["cpu_capability"] for r in recorded} == {torch.backends.cpu.get_cpu_capability()}
    with ResultsStore(tmp_path / "straight.db") as other:  # an uninterrupted run records the same curve
        straight = train("ppo", "CartPole-v1", list(SEEDS), other, overrides={"clip_eps": 0.2},
                         total_timesteps=3 * UPDATE, progress=False)
        assert curves_of(other, straight.job_id) == resumed

    again = run_sweep([interrupted, fresh], db, workers=2, out=None)  # everything is skipped, no worker starts
    assert (again.skipped, again.finished, again.failed) == (2, 0, [])


def test_detached_cell_rows_copied_by_the_driver(tmp_path):
    """The Ray path without Ray: a cell trained into a scratch database, its rows written by the driver."""
    cell = Cell(parse_agent("ppo-c0.2"), "CartPole-v1", (3,), UPDATE)
    outcome = run_detached_cell(0, cell, None, 1, "cpu")
    assert outcome.status == "finished", outcome.error
    with open_store(tmp_path / "main.db") as store:
        first = import_job(store, outcome.job_rows, keep_ids=False)
        second = import_job(store, outcome.job_rows, keep_ids=False)
        assert first != second and curves_of(store, first) == curves_of(store, second)
        assert store.job(first)["status"] == "finished" and cell_state(store, cell) == "finished"
        assert len(store.curve(store.run_ids(first)[0])) == 1


def test_ray_launcher(tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        cell = Cell(parse_agent("ppo-c0.2"), "CartPole-v1", SEEDS, UPDATE)
        report = run_sweep([cell], tmp_path / "ray.db", launcher="ray", out=None)
        assert report.finished == 1 and not report.failed
        with open_store(tmp_path / "ray.db") as store:
            assert cell_state(store, cell) == "finished"
            assert store.conn.execute("SELECT launcher FROM sweep_cells").fetchone()[0] == "ray"
    finally:
        ray.shutdown()


def test_concurrent_writers_share_the_database(tmp_path):
    """Several processes appending curve rows at once: SQLite WAL and the busy timeout queue them."""
    import multiprocessing

    from tests.leaderboard.writers import write_rows

    db = tmp_path / "busy.db"
    ResultsStore(db).close()
    context = multiprocessing.get_context("spawn")
    with context.Pool(3) as pool:
        job_ids = pool.starmap(write_rows, [(str(db), w, 150) for w in range(3)])
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT COUNT(*) FROM curves").fetchone()[0] == 3 * 2 * 150
        assert conn.execute("SELECT COUNT(*) FROM jobs WHERE status = 'finished'").fetchone()[0] == 3
        assert sorted(job_ids) == [1, 2, 3]


def test_a_cells_updates_count_its_agents_own_steps_per_update():
    ppo = Cell(parse_agent("ppo-c0.2"), "CartPole-v1", (0,), 10 * UPDATE)
    assert ppo.num_updates == 10  # 64 envs x 128 steps
    assert Cell(SweepAgent("ppo-c0.2", "ppo", (("clip_eps", 0.2), ("num_steps", 256))), "CartPole-v1", (0,),
                10 * UPDATE).num_updates == 5
    assert Cell(parse_agent("bootdqn"), "CartPole-v1", (0,), 10 * UPDATE).num_updates == 10  # 8192 per iteration
    small = SweepAgent("bootdqn", "bootdqn", (("iteration_steps", 1024),))
    assert Cell(small, "CartPole-v1", (0,), 10 * UPDATE).num_updates == 80
