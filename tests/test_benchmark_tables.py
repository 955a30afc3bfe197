"""tools/benchmark_tables.py: the README's speed tables and the cost-curve figure from a
pytest-benchmark JSON file; and the benchmarks in tests/benchmarks writing such a file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tools.benchmark_tables import main, replace_blocks, tables

ROOT = Path(__file__).resolve().parent.parent


def bench(kind: str, median: float, **info) -> dict:
    name = f"test_{kind}[{'-'.join(str(v) for v in info.values())}]"
    return {"name": name, "fullname": name, "group": kind, "extra_info": {"kind": kind, **info},
            "stats": {"median": median, "mean": median}}


def synthetic() -> dict:
    """Medians chosen so every rate is a round number."""
    benchmarks = [
        bench("env_step", 1e-5, task="CartPole-v1", num_envs=1, env_steps_per_call=1, curve=True),  # 0.1M
        bench("env_step", 1e-4, task="CartPole-v1", num_envs=64, env_steps_per_call=64, curve=True),  # 0.64M
        bench("env_step", 1e-3, task="CartPole-v1", num_envs=1024, env_steps_per_call=1024, curve=False,
              gymnax_env_steps_per_s=0.512e6),  # 1.024M, 2.0x Gymnax
        bench("env_step", 2e-3, task="CartPole-v1", num_envs=4096, env_steps_per_call=4096, curve=True),  # 2.048M
        bench("env_step", 1e-3, task="Pong-misc", num_envs=1024, env_steps_per_call=1024),  # no Gymnax
        bench("gymnasium_cartpole", 5e-5, task="CartPole-v1", num_envs=64, env_steps_per_call=64),  # 1.28M
        bench("training", 0.1, algo="ppo", env="CartPole-v1", seeds=1, env_steps_per_call=8192),  # 81.9k
        bench("training", 0.5, algo="ppo", env="CartPole-v1", seeds=5, env_steps_per_call=5 * 8192),  # 81.9k
        bench("training", 0.5, algo="ecppo", env="CartPole-v1", seeds=1, env_steps_per_call=8192),  # 16.4k
        bench("training_run", 99.0, algo="ppo", env="CartPole-v1", seeds=20, updates=200, env_steps_per_s=157e3,
              final_metric=464.5, mean_metric=439.4, final_metric_min=152.0, update_gflops_achieved=30.0,
              fraction_of_bmm=0.45),
    ]
    return {"benchmarks": benchmarks, "datetime": "2026-12-15T21:00:00", "commit_info": {"id": "abc"},
            "machine_info": {"cpu": {"brand_raw": "Test CPU", "count": 2}}}


def test_rates_are_env_steps_per_call_over_the_median_call_time():
    made = tables(synthetic())
    assert "| CartPole-v1 | 0.100 | 0.640 | 1.02 | 0.512 | 2.0x |" in made["env-speed"]
    assert "| Pong-misc |  |  | 1.02 | n/a | n/a |" in made["env-speed"]  # no Gymnax rate, no ratio
    assert "0.640M env-steps/s against Gymnasium's own `CartPoleVectorEnv` at 1.28M (0.50x)" in made["env-speed"]
    # The cost curve holds only the curve's batches: 1, 64 and 4096, not 1024.
    assert "| task | batch 1 | batch 64 | batch 4096 |" in made["env-cost"]
    assert "| CartPole-v1 | 10 us, 0.100M | 100 us, 0.640M | 2,000 us, 2.05M |" in made["env-cost"]
    assert "| PPO CartPole-v1 | 81.9k | 81.9k |" in made["training-throughput"]
    assert "| ECPPO CartPole-v1 | 16.4k |  |" in made["training-throughput"]
    # A full run reports its own rate (updates only), not its one call's time.
    run = "| PPO | CartPole-v1 | 20 | 200 | 157.0k | 464.5 (439.4); worst seed 152.0 | 30.0, 45% |"
    assert run in made["training-runs"]
    assert "Test CPU, 2 cores" in made["env-speed"]


def test_readme_blocks_are_replaced_and_the_rest_kept(tmp_path):
    made = tables(synthetic())
    readme = ("# title\nbefore\n<!-- benchmark-table: env-speed -->\nold table\n<!-- /benchmark-table -->\n"
              "between\n<!-- benchmark-table: training-runs -->\nold runs\n<!-- /benchmark-table -->\nafter\n")
    text, replaced = replace_blocks(readme, {"env-speed": made["env-speed"]})
    assert replaced == ["env-speed"]
    assert "old table" not in text and made["env-speed"] in text
    assert "old runs" in text and text.startswith("# title\nbefore\n") and text.endswith("after\n")
    with pytest.raises(ValueError, match=r"\['no-such-table'\].*valid names"):
        replace_blocks("<!-- benchmark-table: no-such-table -->\nx\n<!-- /benchmark-table -->", made)
    # The command writes the file and a figure of both curves.
    source, target, figure = tmp_path / "b.json", tmp_path / "README.md", tmp_path / "figures" / "cost.png"
    source.write_text(json.dumps(synthetic()))
    target.write_text(readme)
    assert main([str(source), "--readme", str(target), "--figure", str(figure)]) == 0
    assert "old table" not in target.read_text() and "old runs" not in target.read_text()
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_figure_needs_both_curves(tmp_path):
    data = synthetic()
    data["benchmarks"] = [b for b in data["benchmarks"] if b["extra_info"]["kind"] != "training"]
    source = tmp_path / "b.json"
    source.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="0 agents"):
        main([str(source), "--figure", str(tmp_path / "f.png")])


def test_the_benchmarks_write_json_the_tables_read(tmp_path):
    """The plumbing, in seconds: a few of the real benchmarks, minimal rounds."""
    out = tmp_path / "b.json"
    command = [sys.executable, "-m", "pytest", "tests/benchmarks", "--benchmark-only", "-q", "-p", "no:cacheprovider",
               f"--benchmark-json={out}", "--benchmark-max-time=0.01", "--benchmark-min-rounds=2",
               "--train-updates=1", "--gymnax-python=none",
               "-k", "CartPole-v1-1] or CartPole-v1-64] or gymnasium_cartpole or throughput[ppo-1]"]
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    made = tables(json.loads(out.read_text()))
    assert "| CartPole-v1 | " in made["env-speed"] and "CartPoleVectorEnv" in made["env-speed"]
    assert "| PPO CartPole-v1 | " in made["training-throughput"]
