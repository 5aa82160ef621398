"""Atomic, durable writes: temporary name in the same directory, fsync, rename, fsync dir.

A crash at any point leaves either the old file or the new one visible, never a part.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import uuid
from pathlib import Path
from typing import Iterator

from pipeline.paths import NAME_MAX, fit_name

TMP_MARK = ".tmp-"


def tmp_name(path: Path) -> Path:
    """A temporary name next to ``path``; a name too long for one (``NAME_MAX`` bytes with the
    mark and the random tag) keeps a prefix and a hash of itself."""
    tag = f".{uuid.uuid4().hex[:8]}"
    return path.with_name(TMP_MARK + fit_name(path.name, tag, NAME_MAX - len(TMP_MARK)))


def fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write; on success it is fsynced and renamed to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_name(path)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
        fsync_dir(path.parent)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def remove_stale_temporaries(root: str | Path) -> int:
    """Delete temporaries a killed run left behind; returns how many."""
    n = 0
    root = Path(root)
    if not root.exists():
        return 0
    for p in root.rglob(f"{TMP_MARK}*"):
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
        n += 1
    return n
