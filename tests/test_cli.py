"""The ``ebo-bench`` entry point and ``ebo-bench envs``."""

import json
import re
from pathlib import Path

import gymnasium as gym
import pytest

from ebo_bench.cli import COMMANDS, main
from envs.registry import TASKS


def test_envs_lists_every_task_with_its_spaces_and_semantics(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("EBO_BENCH_MNIST_DIR", str(tmp_path))  # no data there: listed from the class
    assert main(["envs", "--json", "--gymnax-compat", "0.0.x"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [row["id"] for row in rows] == [f"ebo_bench/{t}" for t in TASKS]
    for row in rows:
        assert row["gymnax_compat"] == "0.0.x"
        if "note" in row:
            assert row["id"] == "ebo_bench/MNISTBandit-bsuite" and str(tmp_path) in row["note"]
            continue
        env = gym.make(row["id"])
        assert tuple(row["observation_shape"]) == env.observation_space.shape
        assert row["observation_dtype"] == env.observation_space.dtype.name
        assert row["num_actions"] == env.action_space.n
    deep_sea = next(row for row in rows if row["id"] == "ebo_bench/DeepSea-bsuite")
    assert deep_sea["max_steps_in_episode"] == 2000  # 0.0.x's DeepSea limit; 1.0.1 uses the size
    assert main(["envs"]) == 0
    table = capsys.readouterr().out
    assert "ebo_bench/Pong-misc" in table and "30x40x3" in table and "note 1: MNISTBandit-bsuite" in table


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "envs" in capsys.readouterr().out


def test_train_runs_on_built_in_defaults():
    from ebo_bench.cli import build_parser

    args = build_parser().parse_args(["train"])
    assert (args.algo, args.env, args.seeds, args.total_steps) == ("ppo", "CartPole-v1", list(range(20)), None)


def readme_command(heading: str) -> str:
    """The one-line command of the README's fenced block under ``heading``."""
    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    block = re.search(re.escape(heading) + r".*?```bash\n(.*?)\n```", readme, re.S)
    assert block, f"README has no bash block under {heading!r}"
    return block.group(1).strip()


def test_help_has_one_line_per_command_and_the_readme_commands(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")  # argparse wraps at the terminal's width
    with pytest.raises(SystemExit) as exited:
        main(["--help"])
    assert exited.value.code == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    for name, (_, help_text) in COMMANDS.items():
        assert any(re.fullmatch(rf"\s+{name}\s+{re.escape(help_text)}", line) for line in lines), (
            f"{name!r} and its help are not one line of:\n{text}")
    assert all(len(line) <= 80 for line in lines if "pip install" not in line), text
    for heading in ("**Install and run**", "**Run the tests:**"):
        assert readme_command(heading) in text
    assert "subcommand" not in text  # the module's developer docstring stays out of the help
