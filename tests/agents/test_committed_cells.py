"""Refactors change no number: cells of the committed CPU-tier leaderboard, re-run with the current
code, reproduce their numbers exactly, on any x86-64 machine.

The last bits of a float32 result depend on the code paths a CPU takes (``ebo_bench.numerics``),
and after one update a flipped bit flips a sampled action, so an exact comparison only holds
between machines that take the same paths, and a tolerance would let through what it is meant to
catch (a one-ulp change of the learning rate moves the curve as much as another CPU does). Hence
two checks:

- against the leaderboard's recorded curves, exactly, on the kind of machine that recorded them
  (skipped elsewhere, saying why);
- everywhere: the same cells in the reproducible mode (``EBO_BENCH_REPRODUCIBLE=1``: the same
  kernels on every x86-64 CPU with AVX2), in a child process, against ``reproducible_cells.json``:
  the curves and a digest of the agents' whole state after training. The state catches what two
  updates' curves can miss: a one-ulp change of the learning rate leaves this PPO cell's curve as
  it is and changes its parameters, and the last test checks that it is caught.

An intended change of the numbers re-records the reference:
``EBO_BENCH_REPRODUCIBLE=1 python tests/agents/cell_digest.py --record``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

import ebo_bench  # noqa: F401  (registers the ids)
from ebo_bench import numerics
from ebo_bench.agents import default_config
from tests.agents.cell_digest import CELLS, REFERENCE, RESULTS, cell_seeds, run_cell

ROOT = Path(__file__).resolve().parents[2]
CELL_TABLE = ROOT / "leaderboard" / "cells.csv"
# The CPU tier predates recording torch's CPU capability; the Intel Xeon that trained it ran torch's
# AVX512 kernels and MKL's own dispatch (on an AVX2-only AMD EPYC the Catch cell differs in 2 of 20
# values, in 3 with ATEN_CPU_CAPABILITY=default).
RECORDED_CAPABILITY = "AVX512"


def recorded_cpu(name: str, env: str) -> str:
    cells = pd.read_csv(CELL_TABLE)
    (hardware,) = cells[(cells.agent == name) & (cells.env == env)].hardware
    return json.loads(hardware)["cpu"]


@pytest.mark.parametrize(("name", "algo", "clip", "env", "updates"), CELLS)
def test_committed_cpu_tier_cell_is_reproduced_exactly(name, algo, clip, env, updates):
    here = numerics.platform()
    machine = (recorded_cpu(name, env), RECORDED_CAPABILITY, "native")
    if (here["cpu_model"], here["cpu_capability"], here["numerics"]["mode"]) != machine:
        pytest.skip(f"{name} on {env} was recorded on {machine[0]} with torch's {machine[1]} kernels and native "
                    f"numerics; this is {here['cpu_model']} with {here['cpu_capability']} and "
                    f"{here['numerics']['mode']} numerics: its exact bits differ (the reproducible-mode reference "
                    "checks this machine)")
    recorded = pd.read_csv(RESULTS)
    recorded = recorded[(recorded.agent == name) & (recorded.env == env)].sort_values(["seed", "update"])
    seeds = cell_seeds(name, env)
    got = np.array(run_cell(algo, clip, env, updates, seeds)["curve"])
    np.testing.assert_array_equal(got, recorded.paper_metric.to_numpy().reshape(len(seeds), updates))


def _reproducible_child(*args: str) -> dict:
    """``cell_digest.py`` run in the reproducible mode in a fresh interpreter (torch and numpy pick
    their kernels when they load); SIGINT at its default there, whatever this process inherited."""
    env = {**os.environ, numerics.SWITCH: "1"}
    done = subprocess.run([sys.executable, str(ROOT / "tests" / "agents" / "cell_digest.py"), *args],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=600,
                          preexec_fn=_default_sigint if os.name == "posix" else None)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


def _default_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture(scope="module")
def reference() -> dict:
    return json.loads(REFERENCE.read_text())


def test_cells_reproduce_the_reproducible_reference_on_this_machine(reference):
    got = _reproducible_child()
    assert got["platform"]["numerics"]["mode"] == "reproducible", got["platform"]
    assert got["torch_version"] == reference["torch_version"], (
        f"the reference was recorded with torch {reference['torch_version']}, this is {got['torch_version']}: "
        "install the README's torch (pinned) or re-record")
    assert sorted(got["cells"]) == sorted(reference["cells"])
    for cell, want in reference["cells"].items():
        np.testing.assert_array_equal(np.array(got["cells"][cell]["curve"]), np.array(want["curve"]),
                                      err_msg=f"{cell}: curve (reference from {reference['platform']})")
        assert got["cells"][cell]["state_sha256"] == want["state_sha256"], (
            f"{cell}: the agents' state after training differs from the reference recorded on "
            f"{reference['platform']} (this is {got['platform']}): the arithmetic changed")


def test_the_reference_catches_a_one_ulp_change_of_the_learning_rate(reference):
    name, algo, clip, env, updates = CELLS[0]
    default = default_config(algo, env).learning_rate
    # One ulp of the float32 that the optimiser computes with (a float64 ulp is rounded away).
    nudged = float(np.nextafter(np.float32(default), np.float32(1)))
    assert torch.tensor(nudged, dtype=torch.float32).item() != torch.tensor(default, dtype=torch.float32).item()
    got = _reproducible_child("--cells", name, "--set", f"learning_rate={nudged!r}")
    cell = f"{name} {env}"
    assert got["cells"][cell]["state_sha256"] != reference["cells"][cell]["state_sha256"], (
        f"learning rate {nudged!r} instead of {default!r} left the state digest unchanged: the guard has no teeth")
