"""Options and shared results of the pytest-benchmark benchmarks (``tests/benchmarks/test_*.py``).

    python -m pytest tests/benchmarks --benchmark-only --benchmark-json=results/benchmarks.json \
        [--gymnax-python .venv-gymnax/bin/python] [--train-updates 2]
    python tools/benchmark_tables.py results/benchmarks.json --readme README.md --figure docs/figures/cost_curves.png

Each benchmark puts what its rate needs in ``extra_info`` (``env_steps_per_call``: env steps of
one timed call, summed over envs or seeds); ``tools/benchmark_tables.py`` divides it by the
median call time. A full training run (one call) records ``train_speed.run_one``'s own row.
Gymnax (jit + vmap + scan) runs in its own environment, once per session, in the same run as
the ports; its rates are put beside the port's in ``extra_info`` and in the
JSON's ``ebo_bench`` section.
"""

from __future__ import annotations

import os

import pytest

from tests.benchmarks import env_speed


def pytest_addoption(parser):
    group = parser.getgroup("ebo-bench benchmarks")
    group.addoption("--gymnax-python", default=os.environ.get("EBO_BENCH_GYMNAX_PYTHON") or None,
                    help="python of an environment with gymnax, timed beside the ports (default: "
                         "$EBO_BENCH_GYMNAX_PYTHON, else gymnax in this environment if it imports); 'none': no Gymnax")
    group.addoption("--gymnax-seconds", type=float, default=1.0, help="Gymnax time per task and batch (default 1)")
    group.addoption("--train-updates", type=int, default=2,
                    help="timed updates per training-throughput benchmark, after one untimed (default 2)")
    group.addoption("--train-run-updates", type=int, default=None,
                    help="updates of each full training run (default: 200 PPO CartPole, 40 ECPPO CartPole, "
                         "15 on Breakout, as in the README)")


@pytest.fixture(scope="session")
def gymnax_rates(request) -> dict:
    """Gymnax env-steps/s per task and batch (``{task: {"1024": rate}}``; ``{}`` without Gymnax),
    measured once, at ``env_speed.BATCHES``, for the tasks of the selected benchmarks."""
    python = request.config.getoption("--gymnax-python")
    if python == "none":
        return {}
    params = [item.callspec.params for item in request.session.items if hasattr(item, "callspec")]
    tasks = sorted({p["task"] for p in params if "task" in p})
    timed = env_speed.time_gymnax(tasks, request.config.getoption("--gymnax-seconds"), python)
    request.config.ebo_bench_gymnax = timed
    # Over the median call, as the ports are (a timer from before that statistic has only the mean).
    return timed.get("_median", timed)


def pytest_benchmark_update_json(config, benchmarks, output_json):
    """What every rate depends on, beside pytest-benchmark's machine info."""
    output_json["ebo_bench"] = {
        "gymnax": getattr(config, "ebo_bench_gymnax", None),
        "load_average_at_end": os.getloadavg(),
        "cpu_count": os.cpu_count(),
        "rate": "env_steps_per_call / median seconds per call",
    }
