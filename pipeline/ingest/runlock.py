"""Which batches an ingest is writing right now: a lock file per batch (``Warehouse.ingest_lock``)
that the ingest flow holds, shared, for the whole run, and that the kernel releases when the run
ends, however it ends (SIGKILL included; no stale lock to clean up).

The database's own lock cannot say this: the flow holds it only while it flushes manifest rows.
``ss2d doctor`` asks ``running_batches``; it never creates or writes a file (it opens a lock file
read-only and tries an exclusive lock without waiting).

Examples
--------
>>> import tempfile
>>> from pipeline.paths import Warehouse
>>> wh = Warehouse(tempfile.mkdtemp())
>>> with holding(wh, "b1"):
...     running_batches(wh)
['b1']
>>> running_batches(wh)
[]
"""

from __future__ import annotations

import fcntl
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from pipeline.paths import Warehouse


@contextmanager
def holding(wh: Warehouse, batch_id: str) -> Iterator[None]:
    """Hold batch ``batch_id``'s ingest lock (shared: two ingests of one batch still take turns at
    the database, as before) while the block runs."""
    path = wh.ingest_lock(batch_id)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:
        # a warehouse that cannot take the file (read-only): the run fails or goes on as it would
        # have; doctor just cannot tell that it runs
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)  # releases the lock


def is_running(wh: Warehouse, batch_id: str) -> bool:
    """Whether some process holds batch ``batch_id``'s ingest lock now."""
    return _held(wh.ingest_lock(batch_id))


def _held(path: Path) -> bool:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False  # no lock file: no ingest ever ran here since locks exist
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        os.close(fd)
    return False


def running_batches(wh: Warehouse) -> list[str]:
    """The batches an ingest is writing now, by id."""
    d = wh.ingest_locks
    if not d.is_dir():
        return []
    return sorted(p.stem for p in d.glob("*.lock") if _held(p))
