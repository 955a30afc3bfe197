"""The ``ebo-bench`` command. Each subcommand lives in its own module, imported only when run,
and provides ``add_arguments(parser)`` and ``run(args) -> int``."""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "envs": ("ebo_bench.env_listing", "list every registered task and its spaces"),
    "train": ("ebo_bench.train_command", "train an agent on a task, S seeds at once"),
    "tabular": ("ebo_bench.tabular.command", "regenerate the paper's tabular EBO figures"),
    "leaderboard": ("ebo_bench.leaderboard_command", "regenerate leaderboard/ (tables, statistics, figures, CSV)"),
    "sweep": ("ebo_bench.sweep_command", "train every agent x task cell of a suite into the results database"),
}


class _Parser(argparse.ArgumentParser):
    """argparse, with a bad argument reported on one line (not the usage block) and exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from ebo_bench import __version__

    parser = _Parser(prog="ebo-bench", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"ebo-bench {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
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
