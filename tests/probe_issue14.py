"""Rerun issue 14's probes as a demanding user would, through the command line: bad input, kills,
racing first writers, planted checkpoints, divergence. Not part of the test run (about five
minutes on a busy 2-core machine); run it from the repository root:

    python tests/probe_issue14.py

Prints one line per probe and exits 1 if any found a traceback or a lost or altered result.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.test_checkpoint import malicious_blobs  # noqa: E402
from tests.test_cli_errors import CASES, export_with_metric  # noqa: E402
from tests.test_sweep_signals import alive, descendants, jobs, start_sweep, wait_until  # noqa: E402

RESULTS: list[tuple[str, bool, str]] = []


def probe(name):
    def wrap(function):
        def run(*args):
            try:
                ok, detail = function(*args)
            except Exception as error:  # noqa: BLE001 - a probe that crashes is a failed probe
                ok, detail = False, f"{type(error).__name__}: {error}"
            RESULTS.append((name, ok, detail))
            print(f"{'ok  ' if ok else 'FAIL'} {name}: {detail}", flush=True)
        return run
    return wrap


def ebo(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "ebo_bench", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, **(env or {})})


def curve(db: Path) -> list[tuple]:
    conn = sqlite3.connect(db)
    try:
        return conn.execute("SELECT c.* FROM curves c JOIN runs USING (run_id) ORDER BY seed, update_index").fetchall()
    finally:
        conn.close()


def without_time(rows):
    names = ("run_id", "update_index", "env_steps", "paper_metric")
    return [row[: len(names)] for row in rows]  # elapsed_s differs run to run


@probe("bad input: one line, exit 2, no traceback, no database left")
def bad_inputs(tmp: Path):
    problems = []
    for case, (argv, message) in CASES.items():
        if case == "mnist data missing":
            continue  # the network may be reachable here; the test suite covers it offline
        work = tmp / case.replace(" ", "_")
        work.mkdir()
        (work / "a_file").write_text("x")
        (work / "empty.db").touch()
        places = {"db": work / "new.db", "file": work / "a_file", "out": work / "out",
                  "csv_abc": export_with_metric(work / "abc", "abc"),
                  "csv_inf": export_with_metric(work / "inf", "inf"), "empty": work / "empty.db"}
        done = ebo(*[a.format(**places) for a in argv])
        if done.returncode != 2 or "Traceback" in done.stderr or len(done.stderr.strip().splitlines()) != 1 \
                or message not in done.stderr or places["db"].exists():
            problems.append(f"{case}: exit {done.returncode}, {done.stderr.strip()[-200:]!r}")
    return not problems, "; ".join(problems) or f"{len(CASES) - 1} inputs"


TRAIN = ["train", "--seeds", "1", "--total-steps", str(4 * 8192), "--checkpoint-every", "1", "--no-progress"]


def start_train(db: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "ebo_bench", *TRAIN, "--db", str(db)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def updates_done(db: Path) -> int:
    rows = jobs(db)
    return rows[-1][2] if rows else 0


@probe("kill -9 / SIGTERM / Ctrl-C of train, then --resume: the uninterrupted curve bit for bit")
def kills_and_resume(tmp: Path):
    straight = tmp / "straight.db"
    done = ebo(*TRAIN, "--db", straight)
    assert done.returncode == 0, done.stderr
    expected = without_time(curve(straight))
    details = []
    for signum in (signal.SIGKILL, signal.SIGTERM, signal.SIGINT):
        db = tmp / f"{signum.name}.db"
        process = start_train(db)
        assert wait_until(lambda: updates_done(db) >= 2, 120), "no progress"  # noqa: B023
        process.send_signal(signum)
        process.wait(timeout=120)
        status = jobs(db)[-1][1]
        resumed = ebo(*TRAIN, "--db", db, "--resume")
        same = without_time(curve(db)) == expected
        wanted = {"SIGKILL": "running", "SIGTERM": "interrupted"}.get(signum.name, ("interrupted", "finished"))
        ok = same and resumed.returncode == 0 and (status in wanted if isinstance(wanted, tuple) else status == wanted)
        details.append(f"{signum.name}: left {status}, resume {'identical' if same else 'DIFFERENT'}"
                       + ("" if ok else f" (exit {resumed.returncode}: {resumed.stderr.strip()[-200:]})"))
        if not ok:
            return False, "; ".join(details)
    return True, "; ".join(details)


@probe("a planted pickle in a checkpoint: resume refuses it and runs nothing")
def planted_pickle(tmp: Path):
    db, marker = tmp / "shared.db", tmp / "payload-ran"
    process = start_train(db)
    assert wait_until(lambda: updates_done(db) >= 2, 120)
    process.kill()
    process.wait()
    details = []
    for kind, blob in malicious_blobs(marker).items():
        conn = sqlite3.connect(db)
        with conn:
            conn.execute("UPDATE checkpoints SET state = ?", (blob,))
        before = without_time(curve(db))
        conn.close()
        done = ebo(*TRAIN, "--db", db, "--resume")
        if done.returncode != 2 or marker.exists() or "Traceback" in done.stderr or without_time(curve(db)) != before:
            return False, f"{kind}: exit {done.returncode}, payload ran: {marker.exists()}, {done.stderr[-300:]}"
        details.append(kind)
    return True, f"refused ({', '.join(details)}): {done.stderr.strip()[:160]}..."


@probe("20 x 2 trainings creating one new database at the same moment")
def racing_first_writers(tmp: Path):
    failures = []
    for attempt in range(20):
        db = tmp / f"race{attempt}.db"
        pair = [subprocess.Popen([sys.executable, "-m", "ebo_bench", "train", "--seeds", str(seed), "--total-steps",
                                  "8192", "--no-progress", "--db", str(db)], cwd=ROOT, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE, text=True) for seed in ("1", "0,1")]
        outcomes = [(p.wait(timeout=300), p.stderr.read()) for p in pair]
        rows = jobs(db)
        if any(code != 0 for code, _ in outcomes) or [r[1] for r in rows] != ["finished", "finished"]:
            failures.append(f"try {attempt}: {[e.strip()[-160:] for c, e in outcomes if c]} jobs {rows}")
    return not failures, "; ".join(failures[:3]) or "every try: both trainings finished, every row there"


@probe("a diverged run: recorded as diverged with its update, no NaN stored, not ranked, train exits 1")
def divergence(tmp: Path):
    db = tmp / "diverged.db"
    script = ("import sys; from ebo_bench import runner, cli; real = runner.train; "
              "runner.train = lambda *a, overrides=None, **k: real(*a, overrides={**(overrides or {}), "
              "'learning_rate': 1e8}, **k); sys.exit(cli.main(sys.argv[1:]))")
    done = subprocess.run([sys.executable, "-c", script, "train", "--seeds", "2", "--total-steps", "16384",
                           "--no-progress", "--db", str(db)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    conn = sqlite3.connect(db)
    job = conn.execute("SELECT status, diverged_update, diverged_reason FROM jobs").fetchone()
    nulls = conn.execute("SELECT COUNT(*) FROM curves WHERE paper_metric IS NULL").fetchone()[0]
    conn.close()
    board = ebo("leaderboard", "--db", db, "--out", tmp / "board", "--no-figures")
    ok = done.returncode == 1 and job[0] == "diverged" and job[1] == 0 and nulls == 0 and "Traceback" not in done.stderr
    ok = ok and board.returncode == 2 and "holds no finished job (1 diverged)" in board.stderr
    return ok, f"exit {done.returncode}, job {job}; leaderboard: {board.stderr.strip()[-120:]}"


@probe("sweep killed with SIGTERM or SIGKILL: no worker left; Ctrl-C: no new cell")
def sweep_signals(tmp: Path):
    details = []
    for signum in (signal.SIGTERM, signal.SIGKILL):
        work = tmp / signum.name
        work.mkdir()
        process, db = start_sweep(work)
        workers = descendants(process.pid)
        process.send_signal(signum)
        process.wait(timeout=60)
        gone = wait_until(lambda: not any(alive(p) for p in workers), 30)  # noqa: B023
        for pid in workers:
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
        details.append(f"{signum.name}: {len(workers)} children, {'none left' if gone else 'SOME LEFT'}, "
                       f"cell {jobs(db)[0][1]}")
        if not gone:
            return False, "; ".join(details)
    work = tmp / "SIGINT"
    work.mkdir()
    process, db = start_sweep(work)
    process.send_signal(signal.SIGINT)
    code = process.wait(timeout=120)
    cells = jobs(db)
    details.append(f"SIGINT: exit {code}, cells {cells}")
    return code == 130 and len(cells) == 1 and cells[0][1] == "interrupted", "; ".join(details)


def main() -> int:
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as scratch:
        for number, function in enumerate((bad_inputs, kills_and_resume, planted_pickle, racing_first_writers,
                                           divergence, sweep_signals)):
            folder = Path(scratch) / str(number)
            folder.mkdir()
            function(folder)
    failed = [name for name, ok, _ in RESULTS if not ok]
    print(f"{len(RESULTS) - len(failed)}/{len(RESULTS)} probes held, {time.perf_counter() - start:.0f} s"
          + (f"; failed: {failed}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
