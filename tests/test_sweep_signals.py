"""A sweep stopped from outside: its workers die with it (SIGTERM, SIGKILL), and Ctrl-C
checkpoints the running cell and starts no other (issue 14, items 2 and 3)."""

from __future__ import annotations

import contextlib
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# CartPole at 0.05 of its paper budget: 10 updates, stopped after the first; Acrobot never starts.
SWEEP = ["sweep", "--algos", "ppo-c0.2", "--envs", "CartPole-v1,Acrobot-v1", "--seeds", "1",
         "--budget-scale", "0.05", "--workers", "1"]

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


def descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (from /proc, so zombies awaiting a reaper do not count)."""
    parents: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        state, ppid = stat.rsplit(")", 1)[1].split()[:2]
        if state != "Z":
            parents.setdefault(int(ppid), []).append(int(entry.name))
    found, frontier = set(), [pid]
    while frontier:
        children = parents.get(frontier.pop(), [])
        found.update(children)
        frontier.extend(children)
    return found


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def jobs(db: Path) -> list[tuple]:
    if not db.exists():
        return []
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)
    try:
        return conn.execute("SELECT env, status, updates_done FROM jobs ORDER BY job_id").fetchall()
    except sqlite3.OperationalError:
        return []
    finally:
        conn.close()


def start_sweep(tmp_path: Path, sigint=signal.SIG_DFL) -> tuple[subprocess.Popen, Path]:
    """The sweep in a child whose SIGINT starts as ``sigint`` (SIG_DFL: a terminal's job, whatever
    this test process inherited; SIG_IGN: what bash gives a ``nohup ... &`` job)."""
    db = tmp_path / "sweep.db"
    log = open(tmp_path / "sweep.log", "w")
    process = subprocess.Popen([sys.executable, "-m", "ebo_bench", *SWEEP, "--db", str(db)], cwd=ROOT,
                               stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"},
                               preexec_fn=lambda: signal.signal(signal.SIGINT, sigint))
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:  # until the first cell has recorded an update
        if any(status == "running" and done >= 1 for _, status, done in jobs(db)):
            return process, db
        if process.poll() is not None:
            break
        time.sleep(0.2)
    kill_all(process)
    raise AssertionError(f"the sweep never started training: {(tmp_path / 'sweep.log').read_text()[-2000:]}")


@contextlib.contextmanager
def killed_afterwards(process: subprocess.Popen):
    """Whatever the test's outcome, the sweep and every worker it started are gone after it: a
    failed test must not leave trainers running for minutes."""
    try:
        yield descendants(process.pid)
    finally:
        kill_all(process)


def kill_all(process: subprocess.Popen) -> None:
    for pid in [*descendants(process.pid), process.pid]:
        if alive(pid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        process.wait(timeout=30)


def wait_until(condition, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.2)
    return condition()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_killing_the_sweep_leaves_no_worker(tmp_path, signum):
    process, db = start_sweep(tmp_path)
    with killed_afterwards(process) as workers:
        assert workers, "the sweep has worker processes"
        process.send_signal(signum)
        process.wait(timeout=30)
        assert wait_until(lambda: not any(alive(p) for p in workers), 30), \
            f"workers outlived the sweep: {[Path(f'/proc/{p}/cmdline').read_bytes() for p in workers if alive(p)]}"
    (cell,) = jobs(db)
    assert cell[0] == "CartPole-v1" and cell[1] == "interrupted"  # stopped cleanly, resumable


@pytest.mark.parametrize("inherited", [signal.SIG_DFL, signal.SIG_IGN], ids=["terminal", "nohup-background"])
def test_ctrl_c_checkpoints_the_running_cell_and_starts_no_other(tmp_path, inherited):
    process, db = start_sweep(tmp_path, inherited)
    with killed_afterwards(process) as workers:
        process.send_signal(signal.SIGINT)  # to the sweep alone, as `kill -INT` does
        assert process.wait(timeout=60) == 130
        log = (tmp_path / "sweep.log").read_text()
        assert "no new cell starts" in log and "Traceback" not in log
        assert wait_until(lambda: not any(alive(p) for p in workers), 30)
    (cell,) = jobs(db)  # Acrobot never started
    env, status, updates_done = cell
    assert env == "CartPole-v1" and status == "interrupted" and 1 <= updates_done < 10
    conn = sqlite3.connect(db)
    assert conn.execute("SELECT updates_done FROM checkpoints").fetchall() == [(updates_done,)]
    conn.close()


def test_a_diverged_cell_is_reported_and_not_trained_again(tmp_path):
    from ebo_bench.sweep import Cell, SweepAgent, run_sweep

    # Named by its override, as the recorded job is (ebo_bench.sweep.job_agent_name).
    agent = SweepAgent("ppo-c0.2+learning_rate=1e+08", "ppo", (("clip_eps", 0.2), ("learning_rate", 1e8)))
    cells = [Cell(agent, "CartPole-v1", (0,), 8192)]
    first = run_sweep(cells, tmp_path / "db", workers=1, out=None)
    assert [o.status for o in first.outcomes] == ["diverged"]
    ((label, why),) = first.diverged
    assert label == "ppo-c0.2+learning_rate=1e+08 on CartPole-v1"
    assert why.startswith("seed 0 diverged at update 0: policy_loss is nan")
    second = run_sweep(cells, tmp_path / "db", workers=1, out=None)
    assert second.skipped == 1
    assert second.diverged == [(label, "diverged in an earlier run, skipped")]
    assert [status for _, status, _ in jobs(tmp_path / "db")] == ["diverged"]


def test_a_sweep_never_runs_a_planted_checkpoint_it_resumes(tmp_path):
    """A sweep resumes partial cells on its own: with a planted pickle it starts the cell over."""
    from ebo_bench.results import ResultsStore
    from ebo_bench.runner import train
    from ebo_bench.sweep import Cell, SweepAgent, run_sweep
    from tests.test_checkpoint import malicious_blobs

    cell = Cell(SweepAgent("ppo-c0.2", "ppo", (("clip_eps", 0.2),)), "CartPole-v1", (0,), 2 * 8192)
    marker, db = tmp_path / "ran", tmp_path / "db"

    def crash(update, metrics):
        raise RuntimeError("crash after the first update's checkpoint")

    with ResultsStore(db) as store:
        with pytest.raises(RuntimeError):
            train("ppo", "CartPole-v1", [0], store, overrides=cell.agent.settings, total_timesteps=cell.total_timesteps,
                  checkpoint_every=1, progress=False, on_update=crash)
        store.save_checkpoint(store.jobs()[0]["job_id"], 1, malicious_blobs(marker)["with header"])
    report = run_sweep([cell], db, workers=1, out=None)
    assert [o.status for o in report.outcomes] == ["finished"] and not marker.exists()
    assert [status for _, status, _ in jobs(db)] == ["failed", "finished"]  # started over as a new job
