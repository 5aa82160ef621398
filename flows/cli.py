"""The ``ss2d`` command line: one subcommand per module, each exposing ``register(subparsers)``.

A new subcommand is one line in ``COMMANDS``.

A user's mistake is one line on stderr and exit code 2 (``pipeline.errors.EXIT_USAGE``), never a
traceback: argparse errors print ``ss2d <command>: <message> (see ss2d <command> --help)``, and a
``pipeline.errors.UsageError`` raised anywhere below (library code included) is printed by
``main`` as ``ss2d <command>: <message>``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from pipeline.errors import EXIT_USAGE, UsageError

#: subcommand modules, in the order ``ss2d --help`` lists them
COMMANDS = [
    "flows.commands.inspect",
    "flows.commands.train",
    "flows.commands.evaluate",
    "flows.commands.predict",
    "flows.commands.ingest",
    "flows.commands.server",
    "flows.commands.sql",
    "flows.commands.build_training",
    "flows.commands.simulate",
    "flows.commands.replay",
    "flows.commands.doctor",
]


class OneLineParser(argparse.ArgumentParser):
    """argparse, with a bad argument reported in one line (the usage block is in ``--help``)."""

    def error(self, message: str):  # noqa: D102 - argparse's hook
        print(f"{self.prog}: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(EXIT_USAGE)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="ss2d", description="RoboCup 2D match-log pipeline and trainer")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(name).register(sub)
    return parser


class _NoUsageTracebacks(logging.Filter):
    """Prefect logs a failed flow or task with its traceback; for a ``UsageError`` the one line
    ``main`` prints says all, so those records are dropped."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if isinstance(exc, UsageError):
            return False
        msg = record.getMessage()
        return not any(f"{cls.__name__}(" in msg or f"{cls.__name__}:" in msg for cls in _usage_classes())


def _usage_classes() -> list[type]:
    out, todo = [], [UsageError]
    while todo:
        c = todo.pop()
        out.append(c)
        todo.extend(c.__subclasses__())
    return out


def quiet_usage_errors() -> None:
    """Install the filter on Prefect's run loggers (idempotent)."""
    for name in ("prefect.flow_runs", "prefect.task_runs", "prefect.engine", "prefect"):
        log = logging.getLogger(name)
        if not any(isinstance(f, _NoUsageTracebacks) for f in log.filters):
            log.addFilter(_NoUsageTracebacks())


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    quiet_usage_errors()
    try:
        return int(args.func(args) or 0)
    except UsageError as exc:
        print(f"ss2d {args.command}: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
