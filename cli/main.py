"""The ``ss2d`` command line: one subcommand per module, each exposing ``register(subparsers)``.

A new subcommand is one line in ``COMMANDS``.

A user's mistake is one line on stderr and exit code 2 (``pipeline.errors.EXIT_USAGE``), never a
traceback: argparse errors print ``ss2d <command>: <message> (see ss2d <command> --help)``, and a
``pipeline.errors.UsageError`` raised anywhere below (library code included) is printed by
``main`` as ``ss2d <command>: <message>``.

``main`` is the one boundary for the other states a user meets, for every command (``known``):

- a warehouse database DuckDB cannot use (damaged, cut, on a read-only file system, immutable:
  ``pipeline.warehouse.db.database_problem``) and a file the system refuses to write (``OSError``
  read-only, permission, immutable, disk full): one line naming the file, the problem and the
  fix, exit code 2;
- Ctrl-C (``KeyboardInterrupt``): ``ss2d <command>: interrupted; ...`` saying how to resume,
  exit code 130 (128 + SIGINT, what a shell reports for a program Ctrl-C stopped);
- a closed stdout (``ss2d doctor | head``, ``BrokenPipeError``): nothing more is printed and the
  exit code is 141 (128 + SIGPIPE, as for ``cat`` in ``cat big | head``), after Python's recipe
  (stdout pointed at devnull, so the exit's flush cannot fail again).

Any other exception keeps its traceback: it is a bug to see and report.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import logging
import os
import sys

from pipeline.errors import EXIT_USAGE, UsageError

#: exit code after Ctrl-C (128 + SIGINT) and after a closed stdout (128 + SIGPIPE)
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141
#: how to go on after Ctrl-C, per command (default: run it again)
RESUME = {
    "ingest": "run the same ss2d ingest again: the games stored so far are kept and the rest is ingested",
    "build-training": "run it again (an interrupted build leaves no snapshot; the next build clears its remains)",
    "train": "`ss2d train --resume RUN_ID` continues the run from its last finished epoch (`ss2d models list` "
             "shows its id); before the first epoch ends there is nothing to resume: train again",
    "evaluate": "run it again (metrics are stored when an evaluation finishes)",
}
#: errno values of a file system that refuses a write, and of one that is full
_WRITE_REFUSED = {errno.EROFS, errno.EACCES, errno.EPERM}
_FULL = {errno.ENOSPC, errno.EDQUOT}

#: subcommand modules, in the order ``ss2d --help`` lists them
COMMANDS = [
    "cli.commands.inspect",
    "cli.commands.train",
    "cli.commands.evaluate",
    "cli.commands.predict",
    "cli.commands.ingest",
    "cli.commands.server",
    "cli.commands.sql",
    "cli.commands.build_training",
    "cli.commands.simulate",
    "cli.commands.replay",
    "cli.commands.doctor",
]


class OneLineParser(argparse.ArgumentParser):
    """argparse, with a bad argument reported in one line (the usage block is in ``--help``)."""

    def error(self, message: str):  # noqa: D102 - argparse's hook
        print(f"{self.prog}: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(EXIT_USAGE)

    def parse_args(self, args=None, namespace=None):  # noqa: D102
        # argparse reports unknown arguments from the top parser ("ss2d: ..."); name the command
        ns, extra = self.parse_known_args(args, namespace)
        if extra:
            getattr(ns, "_parser", self).error(f"unrecognized arguments: {' '.join(extra)}")
        return ns


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="ss2d", description="RoboCup 2D match-log pipeline and trainer")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(name).register(sub)
    _remember_parsers(parser)
    return parser


def _remember_parsers(parser: argparse.ArgumentParser) -> None:
    """Each (sub)command's parser as the default ``_parser`` of what it parses (for its errors)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                sub.set_defaults(_parser=sub)
                _remember_parsers(sub)


class _NoUsageTracebacks(logging.Filter):
    """Prefect logs a failed flow or task with its traceback; for a ``UsageError`` the one line
    ``main`` prints says all, so those records are dropped."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if exc is not None and (isinstance(exc, KeyboardInterrupt) or known(exc) is not None):
            return False
        msg = record.getMessage()
        if "interrupt signal" in msg or "KeyboardInterrupt" in msg:  # Prefect's "Crash detected!" lines
            return False
        if any(t in msg for t in _KNOWN_TEXT):
            return False
        return not any(f"{cls.__name__}(" in msg or f"{cls.__name__}:" in msg for cls in _usage_classes())


#: words of the errors ``known`` turns into one line, as Prefect's state messages quote them
_KNOWN_TEXT = ("Read-only file system", "Permission denied", "Operation not permitted", "No space left on device",
               "Disk quota exceeded", "not a valid DuckDB database file", "Corrupt database file",
               "Could not read enough bytes", "Failure while replaying WAL")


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


def known(exc: BaseException, warehouse: str | None = None) -> str | None:
    """The one line (cause: fix) for an error a user can act on, or None for anything else (a
    bug, which keeps its traceback). ``warehouse``: the command's ``--warehouse``, to name the
    database when DuckDB's message does not."""
    if isinstance(exc, UsageError):
        return str(exc)
    from pipeline.paths import Warehouse

    try:
        wh = Warehouse.at(warehouse)
    except Exception:  # noqa: BLE001 - only a name for the message
        wh = None
    if "duckdb" in sys.modules:  # a DuckDB error exists only once duckdb is imported
        from pipeline.warehouse import db

        problem = db.database_problem(exc, None if wh is None else wh.database)
        if problem is not None:
            return str(problem)
    if isinstance(exc, OSError) and exc.filename is not None:
        name = os.fsdecode(exc.filename)
        if exc.errno in _WRITE_REFUSED:
            from pipeline.warehouse.db import write_fix

            inside = wh is not None and os.path.abspath(name).startswith(str(wh.root) + os.sep)
            fix = write_fix(exc.strerror or "") if inside else "give a path this user can write to"
            return f"{name}: {exc.strerror}: {fix}"
        if exc.errno in _FULL:
            return f"{name}: {exc.strerror}: free some space and run it again"
    return None


def _say(line: str) -> None:
    """One line on stderr; a closed stderr is not an error worth another traceback."""
    try:
        print(line, file=sys.stderr, flush=True)
    except (BrokenPipeError, ValueError):
        pass


def _stdout_to_devnull() -> None:
    """Python's recipe for a closed pipe: point stdout at devnull so that the flush at exit
    cannot raise (and print "Exception ignored ...") again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # stdout without a file descriptor (a test's capture)
        pass


def main(argv: list[str] | None = None) -> int:
    args = None
    try:
        args = build_parser().parse_args(argv)
        quiet_usage_errors()
        rc = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not in the exit's flush
        return rc
    except KeyboardInterrupt:
        command = getattr(args, "command", None)
        _say(f"ss2d{' ' + command if command else ''}: interrupted; {RESUME.get(command, 'run it again')}")
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _stdout_to_devnull()
        return EXIT_BROKEN_PIPE
    except Exception as exc:
        line = known(exc, getattr(args, "warehouse", None))
        if line is None or args is None:
            raise
        _say(f"ss2d {args.command}: {line}")
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
