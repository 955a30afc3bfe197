"""The reproducible mode is in force only when asked for before torch and numpy load, and a run
that asks for it and does not get it is refused rather than recorded as reproducible."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ebo_bench import numerics

ROOT = Path(__file__).resolve().parent.parent


def child(code: str, reproducible: str | None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in (numerics.SWITCH, *numerics.REPRODUCIBLE_ENVIRONMENT)}
    if reproducible is not None:
        env[numerics.SWITCH] = reproducible
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT,
                          timeout=300)


def test_asked_for_before_torch_loads_it_is_in_force_and_recorded():
    done = child("import ebo_bench, json; from ebo_bench import numerics; numerics.check(); "
                 "print(json.dumps(numerics.platform()))", "1")
    assert done.returncode == 0, done.stderr
    assert '"mode": "reproducible"' in done.stdout and '"mkl_branch": "COMPATIBLE"' in done.stdout
    assert '"cpu_capability": "AVX2"' in done.stdout


def test_asked_for_after_torch_loaded_it_is_refused_with_what_is_in_force():
    done = child("import torch; torch.ones(8).exp(); import ebo_bench; from ebo_bench import numerics; "
                 "numerics.check()", "1")
    assert done.returncode != 0
    assert "NumericsError" in done.stderr and "set EBO_BENCH_REPRODUCIBLE=1 before Python starts" in done.stderr


def test_not_asked_for_it_is_native():
    done = child("import ebo_bench; from ebo_bench import numerics; print(numerics.platform()['numerics']['mode'])",
                 None)
    assert done.returncode == 0 and done.stdout.strip() == "native", done.stderr


@pytest.mark.parametrize(("value", "wanted"), [("1", True), ("true", True), ("0", False), ("", False)])
def test_the_switch_values(value, wanted):
    assert numerics.requested({numerics.SWITCH: value}) is wanted


def test_a_bad_switch_value_names_it_and_what_is_valid():
    with pytest.raises(ValueError, match="EBO_BENCH_REPRODUCIBLE='maybe': valid values are 1, true, yes"):
        numerics.requested({numerics.SWITCH: "maybe"})
