"""``ebo-bench deepsea``: its arguments, and a tiny ladder end to end (train, record every
episode, bsuite's analysis from the database)."""

from __future__ import annotations

import argparse

import pytest

from ebo_bench.cli import main
from ebo_bench.deepsea_command import _agents, budget, parse_sizes


def test_sizes_are_lists_ranges_and_steps():
    assert parse_sizes("10-50/2") == list(range(10, 51, 2))
    assert parse_sizes("12,10,12") == [10, 12]
    assert parse_sizes("4-6") == [4, 5, 6]


@pytest.mark.parametrize(("text", "message"), [
    ("0", "a DeepSea size must be a whole number >= 1, got '0'"),
    ("10.5", "sizes must be whole numbers"),
    ("ten", "sizes must be whole numbers"),
    ("10-20/0", "sizes must be whole numbers"),
])
def test_a_bad_size_is_one_clear_error(text, message):
    with pytest.raises(argparse.ArgumentTypeError, match=message):
        parse_sizes(text)


def test_agents_take_sweep_names_and_settings():
    point, ppo = _agents("langevin-dqn+variant=point,ppo-c0.2")
    assert (point.name, point.algo, point.overrides) == ("langevin-dqn+variant=point", "langevin-dqn",
                                                          (("variant", "point"),))
    assert (ppo.name, ppo.algo, ppo.overrides) == ("ppo-c0.2", "ppo", (("clip_eps", 0.2),))


@pytest.mark.parametrize(("argv", "message"), [
    (["--algos", "no-such-agent"], "no-such-agent"),
    (["--sizes", "0"], "a DeepSea size must be a whole number >= 1"),
    (["--episodes", "0"], "the episode budget must be a whole number >= 1, got '0'"),
])
def test_bad_arguments_are_one_line_before_anything_runs(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as exit_:
        main(["deepsea", "--db", str(tmp_path / "r.db"), *argv])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r.db").exists()


def test_budget_is_whole_iterations_of_the_episodes():
    assert budget(10, 10_000) == 13 * 8192  # 100,000 steps -> 13 iterations
    assert budget(50, 10_000) == 62 * 8192
