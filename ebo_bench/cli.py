"""The ``ebo-bench`` command. Each subcommand lives in its own module, imported only when run,
and provides ``add_arguments(parser)`` and ``run(args) -> int``."""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, what the command does: one line of `ebo-bench --help` at 80 columns).
COMMANDS: dict[str, tuple[str, str]] = {
    "envs": ("ebo_bench.env_listing", "list every task: spaces, dtypes, episode limits"),
    "train": ("ebo_bench.train_command", "train an agent (PPO, DQN, ...) on a task, S seeds at once"),
    "tabular": ("ebo_bench.tabular.command", "regenerate the paper's tabular EBO figures"),
    "leaderboard": ("ebo_bench.leaderboard_command", "regenerate leaderboard/ from the results database"),
    "sweep": ("ebo_bench.sweep_command", "train every agent x task cell into the results database"),
    "deepsea": ("ebo_bench.deepsea_command", "bsuite's DeepSea ladder for any agents, and its score"),
}

# Line breaks as written: the formatter keeps the epilog's commands whole, so it wraps nothing.
DESCRIPTION = """\
Benchmark suite for uncertainty-aware RL: Gymnasium ports of the 17 Gymnax
discrete tasks, PPO/ECPPO and value-based EBO agents (DQN, BootDQN, ...) trained
many seeds at once, sweeps, leaderboard."""
# The README's two commands, so that --help alone gets a new user started.
INSTALL_AND_TRAIN = (
    'python -m venv .venv && . .venv/bin/activate && pip install torch==2.13.0 && pip install -e ".[dev]" '
    "&& ebo-bench train"
)
RUN_THE_TESTS = "python -m pytest -q"
EPILOG = f"""\
install and train (in a clone; trains PPO on CartPole-v1, 20 seeds at once):
  {INSTALL_AND_TRAIN}
run the tests:
  {RUN_THE_TESTS}

`ebo-bench COMMAND --help` lists a command's options."""


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the epilog's commands unwrapped, and sizes the command column for the indented
    command names: argparse (3.11) measures them at the outer indent, so a long name such as
    ``leaderboard`` pushed its help onto a second line."""

    def add_argument(self, action: argparse.Action) -> None:
        super().add_argument(action)
        if action.help is argparse.SUPPRESS:
            return
        for subaction in self._iter_indented_subactions(action):  # indents while it yields
            length = len(self._format_action_invocation(subaction)) + self._current_indent
            self._action_max_length = max(self._action_max_length, length)


class _Parser(argparse.ArgumentParser):
    """argparse, with a bad argument reported on one line (not the usage block) and exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from ebo_bench import __version__

    parser = _Parser(prog="ebo-bench", description=DESCRIPTION, epilog=EPILOG, formatter_class=_HelpFormatter)
    parser.add_argument("--version", action="version", version=f"ebo-bench {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    for name, (module, help_text) in COMMANDS.items():
        sub = commands.add_parser(name, help=help_text, description=help_text)
        sub.set_defaults(_module=module)
        importlib.import_module(module).add_arguments(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    return int(importlib.import_module(args._module).run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
