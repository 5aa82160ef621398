"""Numeric options: each declared once as a ``Range`` (name, bounds, integer or not), checked
the same way by the command line (``Range.arg`` as an argparse ``type``) and by the library
(``Range.check`` on a flow's or a function's parameter) before any work starts. The message
always gives the valid range.

Examples
--------
>>> WORKERS.check(2)
2
>>> WORKERS.check(-1)
Traceback (most recent call last):
...
pipeline.errors.UsageError: workers must be an integer from 1 to 256, got -1
>>> Range("lr", 0, None, integer=False, lo_open=True).describe()
'a number greater than 0'
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

from pipeline.errors import UsageError


@dataclass(frozen=True)
class Range:
    """``lo <= value <= hi`` (``hi`` None: no upper bound; ``lo_open``: ``lo < value``)."""

    name: str
    lo: float
    hi: float | None = None
    integer: bool = True
    lo_open: bool = False

    def describe(self) -> str:
        kind = "an integer" if self.integer else "a number"
        fmt = (lambda v: str(int(v))) if self.integer else (lambda v: f"{v:g}")
        lo = fmt(self.lo)
        if self.hi is None:
            return f"{kind} greater than {lo}" if self.lo_open else f"{kind} of {lo} or more"
        if self.lo_open:
            return f"{kind} greater than {lo} and at most {fmt(self.hi)}"
        return f"{kind} from {lo} to {fmt(self.hi)}"

    def problem(self, value) -> str | None:
        """Why ``value`` is out of range (None when it is in range)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"must be {self.describe()}, got {value!r}"
        if self.integer and not float(value).is_integer():
            return f"must be {self.describe()}, got {value!r}"
        if not math.isfinite(value) or value < self.lo or (self.lo_open and value == self.lo) or (
                self.hi is not None and value > self.hi):
            return f"must be {self.describe()}, got {value!r}"
        return None

    def check(self, value, *, label: str | None = None):
        """``value`` (an int for integer ranges) when in range, else a ``UsageError``."""
        why = self.problem(value)
        if why:
            raise UsageError(f"{label or self.name} {why}")
        return int(value) if self.integer else float(value)

    def check_optional(self, value, *, label: str | None = None):
        return None if value is None else self.check(value, label=label)

    def parse(self, text: str):
        """The value of a command-line word; ``ValueError`` with the range when it is not one."""
        try:
            value = int(text) if self.integer else float(text)
        except (TypeError, ValueError):
            raise ValueError(f"must be {self.describe()}, got {text!r}") from None
        why = self.problem(value)
        if why:
            raise ValueError(why)
        return value

    def arg(self):
        """An argparse ``type``: ``p.add_argument("--workers", type=WORKERS.arg())``."""
        def convert(text: str):
            try:
                return self.parse(text)
            except ValueError as exc:
                raise argparse.ArgumentTypeError(str(exc)) from None
        convert.__name__ = self.name  # argparse names the type in some messages
        return convert

    def list_arg(self):
        """An argparse ``type`` for a comma-separated list of such values (at least one)."""
        def convert(text: str):
            words = [w for w in text.split(",") if w.strip()]
            if not words:
                raise argparse.ArgumentTypeError(f"needs at least one value ({self.describe()}), got {text!r}")
            try:
                return [self.parse(w.strip()) for w in words]
            except ValueError as exc:
                raise argparse.ArgumentTypeError(str(exc)) from None
        convert.__name__ = self.name
        return convert


#: process workers of a LocalCluster or of a process pool
MAX_WORKERS = 256
WORKERS = Range("workers", 1, MAX_WORKERS)
#: a scene message every k cycles (pipeline.archive)
SCENE_EVERY = Range("scene_every", 1, 10_000)
#: window lengths of a snapshot (cycles)
LOOKBACK = Range("lookback", 1, 1000)
#: a fraction of the games (the hash split)
FRACTION = Range("fraction", 0, 1, integer=False)
SEED = Range("seed", 0, 2**32 - 1)
PORT = Range("port", 1, 65535)
SECONDS = Range("seconds", 0, 86_400, integer=False, lo_open=True)
MINUTES = Range("minutes", 0, 100_000, integer=False, lo_open=True)
#: rows printed by ``ss2d sql``
ROW_LIMIT = Range("limit", 0, 10**9)
COUNT = Range("count", 1, 10**9)
NON_NEGATIVE = Range("value", 0, None, integer=False)
POSITIVE = Range("value", 0, None, integer=False, lo_open=True)
THREADS = Range("threads", 1, 1024)
#: the decay per step of the trainer's average of the weights (0: none; 1 would never move)
EMA_DECAY = Range("ema", 0, 0.99999, integer=False)
MEGABYTES = Range("MB", 0, 10**6, integer=False, lo_open=True)
FILE_BYTES = Range("bytes", 1, 10**12)
#: A replay's speed: a factor of the game's pace (``ss2d replay --speed``).
SPEED = Range("speed", 0, 10_000, integer=False, lo_open=True)
