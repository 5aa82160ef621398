"""The ``ss2d`` command line: one subcommand per module, each exposing ``register(subparsers)``.

A new subcommand is one line in ``COMMANDS``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand modules, in the order ``ss2d --help`` lists them
COMMANDS = [
    "flows.commands.inspect",
    "flows.commands.train",
    "flows.commands.evaluate",
    "flows.commands.ingest",
    "flows.commands.server",
    "flows.commands.sql",
    "flows.commands.build_training",
    "flows.commands.simulate",
    "flows.commands.doctor",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ss2d", description="RoboCup 2D match-log pipeline and trainer")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
