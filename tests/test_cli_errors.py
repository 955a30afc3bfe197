"""Every bad input of issue 14 (items 6 and 7): one line on stderr, exit status 2, no traceback,
and no database file left behind by a command that failed before training."""

from __future__ import annotations

import csv

import pytest

from ebo_bench import cli
from ebo_bench.leaderboard import CELL_FIELDS, CURVE_FIELDS
from ebo_bench.results import ResultsStore
from ebo_bench.runner import train

TRAIN = ["train", "--seeds", "1", "--total-steps", "8192", "--no-progress"]

# (arguments, what the message says); {db} is a fresh database path, {file} an existing file,
# {csv_abc} / {csv_inf} an export whose paper_metric is abc / inf, {empty} a 0-byte file.
CASES = {
    "mnist data missing": (["train", "--env", "MNISTBandit-bsuite", "--seeds", "1", "--total-steps", "8192",
                            "--no-progress", "--db", "{db}"], "needs the four MNIST IDX files in"),
    "95 GiB of seeds": (["train", "--seeds", "0-99999999", "--db", "{db}"], "more than 4096 seeds in one job"),
    "seed above int64": (["train", "--seeds", "9223372036854775808,1", "--db", "{db}"],
                         "seed 9223372036854775808 is above the largest seed, 8796093022207"),
    "total steps 1e400": (["train", "--total-steps", "1e400", "--db", "{db}"], "'1e400' is not a finite number"),
    "total steps 1e30": (["train", "--total-steps", "1e30", "--db", "{db}"],
                         "'1e30' is not an integer from 1 to 1,000,000,000,000"),
    "total steps 8192.5": (["train", "--total-steps", "8192.5", "--db", "{db}"], "'8192.5' is not a whole number"),
    "total steps 15000": ([*TRAIN[:3], "--total-steps", "15000", "--no-progress", "--db", "{db}"],
                          "total steps 15,000 is not a whole number of updates of 8,192 env steps per seed; "
                          "give 8,192 or 16,384"),
    # --set total_timesteps is the budget --total-steps sets: checked the same way, and not twice.
    "set total_timesteps 12345": ([*TRAIN[:3], "--set", "total_timesteps=12345", "--no-progress", "--db", "{db}"],
                                  "total steps 12,345 is not a whole number of updates of 8,192 env steps per seed"),
    "two budgets": ([*TRAIN, "--set", "total_timesteps=16384", "--db", "{db}"],
                    "two budgets: --total-steps 8,192 and --set total_timesteps=16,384"),
    # An agent setting without its value: the hint names that setting, not a task parameter (size=20).
    "set a key alone": ([*TRAIN, "--set", "batch_size", "--db", "{db}"],
                        "--set 'batch_size' has no value: give --set batch_size=VALUE"),
    "set no key": ([*TRAIN, "--set", "=3", "--db", "{db}"], "give key=value, e.g. --set learning_rate=0.001"),
    "clip 1e308": (["train", "--clip-eps", "1e308", "--db", "{db}"], "'1e308' is not a clip range in (0, 1]"),
    "clip inf": (["train", "--clip-eps", "inf", "--db", "{db}"], "'inf' is not a clip range in (0, 1]"),
    "clip nan": (["train", "--clip-eps", "nan", "--db", "{db}"], "'nan' is not a clip range in (0, 1]"),
    "1000 threads": (["train", "--threads", "1000", "--db", "{db}"], "(this machine's cores)"),
    "db under a file": ([*TRAIN, "--db", "{file}/sub/results.db"], "is a file, not a folder"),
    "db in a read-only folder": ([*TRAIN, "--db", "/proc/ebo-bench-test.db"],
                                 "cannot open results database /proc/ebo-bench-test.db"),
    "configuration error": ([*TRAIN, "--bootstrap-truncation", "--db", "{db}"],
                            "bootstrap_truncation needs Gymnax 1.0.1 semantics"),
    "leaderboard out is a file": (["leaderboard", "--db", "{db}", "--out", "{file}"], "is a file; give a folder"),
    "leaderboard csv abc": (["leaderboard", "--from", "{csv_abc}", "--out", "{out}", "--no-figures"],
                            "paper_metric 'abc' on line 2 (ppo-c0.2 on CartPole-v1) is not a finite number"),
    "leaderboard csv inf": (["leaderboard", "--from", "{csv_inf}", "--out", "{out}", "--no-figures"],
                            "paper_metric 'inf' on line 2 (ppo-c0.2 on CartPole-v1) is not a finite number"),
    "leaderboard empty file": (["leaderboard", "--db", "{empty}", "--out", "{out}"],
                               "is empty, not an ebo-bench results database"),
    "tabular mdps 0": (["tabular", "--mdps", "0", "--out", "{out}"], "argument --mdps: '0' is not a positive integer"),
    "tabular seed -1": (["tabular", "--seed", "-1", "--out", "{out}"], "'-1' is not a non-negative integer seed"),
    "tabular out is a file": (["tabular", "--out", "{file}"], "is a file; give a folder"),
    "sweep envs ,": (["sweep", "--envs", ",", "--db", "{db}"], "',' names nothing"),
    "sweep envs repeated": (["sweep", "--envs", "CartPole-v1,Catch-bsuite,CartPole-v1", "--db", "{db}"],
                            "names CartPole-v1 more than once"),
    "sweep algos repeated": (["sweep", "--algos", "ppo-c0.2,ppo-c0.2", "--db", "{db}"],
                             "names ppo-c0.2 more than once"),
    "sweep seeds": (["sweep", "--seeds", "0-99999999", "--db", "{db}"], "more than 4096 seeds in one job"),
}


def export_with_metric(folder, value):
    folder.mkdir()
    with open(folder / "results.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(CURVE_FIELDS)
        writer.writerow(["ppo-c0.2", "CartPole-v1", 0, 1, 8192, value])
    with open(folder / "cells.csv", "w", newline="") as f:
        csv.writer(f).writerow(CELL_FIELDS)
        csv.writer(f).writerow(["x"] * len(CELL_FIELDS))
    return folder / "results.csv"


def run_cli(argv, capsys):
    try:
        code = cli.main(argv)
    except SystemExit as exit_:  # argparse
        code = exit_.code
    captured = capsys.readouterr()
    return code, captured.err


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_is_one_line_and_exit_2(case, tmp_path, capsys, monkeypatch):
    import envs.bsuite.mnist_bandit as mnist

    def offline(*args, **kwargs):
        raise OSError("offline (test)")

    monkeypatch.setattr(mnist, "download", offline)  # never the network
    monkeypatch.setenv("EBO_BENCH_MNIST_DIR", str(tmp_path / "no-mnist"))
    (tmp_path / "a_file").write_text("not a folder")
    (tmp_path / "empty.db").touch()
    places = {"db": tmp_path / "results" / "new.db", "file": tmp_path / "a_file", "out": tmp_path / "out",
              "csv_abc": export_with_metric(tmp_path / "abc", "abc"),
              "csv_inf": export_with_metric(tmp_path / "inf", "inf"), "empty": tmp_path / "empty.db"}
    argv, message = CASES[case]
    code, err = run_cli([arg.format(**places) for arg in argv], capsys)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert message in err
    assert not places["db"].exists()  # nothing left behind
    assert (tmp_path / "empty.db").stat().st_size == 0


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_resume_from_a_damaged_checkpoint_names_the_job_and_runs_nothing(damage, tmp_path, capsys):
    db = tmp_path / "db"
    with ResultsStore(db) as store:
        with pytest.raises(RuntimeError):
            def crash(update, metrics):
                raise RuntimeError("crash")
            # The configuration `train --seeds 1 --total-steps 16384 --checkpoint-every 1` records.
            train("ppo", "CartPole-v1", [0], store, total_timesteps=16384, checkpoint_every=1, progress=False,
                  on_update=lambda u, m: crash(u, m) if u == 1 else None)
        job_id = store.jobs()[0]["job_id"]
        blob = store.checkpoint(job_id)[1]
        store.save_checkpoint(job_id, 1, blob[: len(blob) // 3] if damage == "truncated" else b"\x00garbage" * 99)
    code, err = run_cli(["train", "--seeds", "1", "--total-steps", "16384", "--checkpoint-every", "1",
                         "--no-progress", "--db", str(db), "--resume"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert f"job {job_id} of ppo on CartPole-v1" in err and "Start the job over" in err
    assert ("truncated or corrupt" if damage == "truncated" else "not an ebo-bench checkpoint") in err
    with ResultsStore(db) as store:
        assert store.jobs()[0]["status"] == "failed" and store.jobs()[0]["updates_done"] == 2


@pytest.mark.parametrize("state", ["'hello'", "1000000000000", "NULL-free zeroblob"],
                         ids=["text", "integer", "oversized-blob"])
def test_resume_from_a_checkpoint_that_is_not_checkpoint_bytes_names_the_job_before_reading_it(
        state, tmp_path, capsys, monkeypatch):
    """A shared database edited by hand (`update checkpoints set state=...`): a text or an integer
    state (bytes(10**12) would allocate a terabyte), or a blob larger than this machine can unpack
    (here: a machine of 1 MiB), is refused with the job named, and nothing is allocated for it."""
    import sqlite3

    from ebo_bench import memory

    db = tmp_path / "db"
    with ResultsStore(db) as store:
        with pytest.raises(RuntimeError):
            def crash(update, metrics):
                raise RuntimeError("crash")
            train("ppo", "CartPole-v1", [0], store, total_timesteps=16384, checkpoint_every=1, progress=False,
                  on_update=lambda u, m: crash(u, m) if u == 1 else None)
        job_id = store.jobs()[0]["job_id"]
    conn = sqlite3.connect(db)
    with conn:
        value = "zeroblob(600000)" if state.startswith("NULL-free") else state
        conn.execute(f"UPDATE checkpoints SET state = {value}")
    conn.close()
    if state.startswith("NULL-free"):
        monkeypatch.setattr(memory, "machine_memory", lambda: (2**20, 2**20))
    code, err = run_cli(["train", "--seeds", "1", "--total-steps", "16384", "--checkpoint-every", "1",
                         "--no-progress", "--db", str(db), "--resume"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert f"job {job_id} of ppo on CartPole-v1" in err and "Start the job over" in err
    assert ("more than this machine" if state.startswith("NULL-free") else "is not a checkpoint") in err


def test_a_job_that_stops_with_no_update_recorded_prints_no_nan(tmp_path, capsys):
    """Diverged in its first update, a job has no curve: it says so instead of `final nan +- nan`."""
    code = cli.main([*TRAIN[:2], "2", "--total-steps", "8192", "--no-progress", "--set", "learning_rate=1e8",
                     "--db", str(tmp_path / "db")])
    out = capsys.readouterr().out
    assert code == 1, out
    assert "0/1 updates" in out and "no update was recorded" in out and "nan" not in out.lower(), out


def test_a_job_being_trained_is_locked_against_a_second_resume_and_a_dead_owners_lock_is_released(
        tmp_path, capsys):
    """A job `running` in another live process is not taken over by `--resume` (it would be trained
    twice into one curve); once that process is gone its lock is stale, and `--resume` continues."""
    import json
    import signal
    import sqlite3
    import subprocess
    import sys

    from ebo_bench.results import process_identity

    db = tmp_path / "db"
    resume = ["train", "--seeds", "1", "--total-steps", "16384", "--checkpoint-every", "1", "--no-progress",
              "--db", str(db), "--resume"]
    with ResultsStore(db) as store:
        with pytest.raises(RuntimeError):
            def crash(update, metrics):
                raise RuntimeError("crash")
            train("ppo", "CartPole-v1", [0], store, total_timesteps=16384, checkpoint_every=1, progress=False,
                  on_update=lambda u, m: crash(u, m) if u == 1 else None)
        job_id = store.jobs()[0]["job_id"]
    # Another process "trains" it: a live child holds the lock, as a `train` that runs would.
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"],
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        conn = sqlite3.connect(db)
        with conn:
            conn.execute("UPDATE jobs SET status = 'running', owner = ?", (json.dumps(process_identity(other.pid)),))
        conn.close()
        code, err = run_cli(resume, capsys)
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert f"job {job_id} is being trained by process {other.pid}" in err and "locked" in err
        with ResultsStore(db) as store:
            job = store.job(job_id)
            assert job["status"] == "running" and job["owner"]["pid"] == other.pid and job["updates_done"] == 2
    finally:
        other.kill()
        other.wait()
    code, err = run_cli(resume, capsys)  # its owner is gone: the stale lock is released
    assert code == 0, err
    with ResultsStore(db) as store:
        job = store.job(job_id)
        assert job["status"] == "finished" and job["owner"] is None and len(store.jobs()) == 1
