"""The one error type a user's mistake raises: ``UsageError``, a single line naming the cause
and the fix. Library code raises it; ``cli.main.main`` prints ``ss2d <command>: <message>`` and
exits with ``EXIT_USAGE``, without a traceback.

Examples
--------
>>> str(UsageError("no analysis named 'x'", fix="see `ss2d sql --list`"))
"no analysis named 'x': see `ss2d sql --list`"
"""

from __future__ import annotations

#: exit code of the command line for a usage error (argparse uses the same)
EXIT_USAGE = 2


class UsageError(ValueError):
    """A mistake in what the user asked for (an argument, a path, a name): one line, cause then
    fix. A ``ValueError``, so that code catching bad values keeps catching it."""

    def __init__(self, cause: str, *, fix: str | None = None):
        self.cause, self.fix = cause, fix
        super().__init__(f"{cause}: {fix}" if fix else cause)


class WarehouseBusy(UsageError):
    """Another process held the warehouse database's lock for longer than the bounded wait."""


class DamagedLake(UsageError):
    """A lake partition that DuckDB cannot read as frames (truncated, overwritten): one line naming
    the file, pointing at ``ss2d doctor`` and a re-ingest."""
