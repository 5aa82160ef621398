"""Waiting for a real service in tests (a Prefect run, a served deployment)."""

from __future__ import annotations

import time


def wait_for(what: str, fn, timeout: float, every: float = 1.0):
    """``fn()``'s first truthy answer, polled every ``every`` seconds; an AssertionError naming
    ``what`` after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = fn()
        if got:
            return got
        time.sleep(every)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
