"""What a batch directory holds, entry by entry, and how a file of it is opened.

Only regular, non-hidden files directly inside the batch directory are read. Every other entry
is reported with why it was skipped (``SKIP_REASONS``): a symbolic link is never followed (one
that leaves the directory could copy any file of the machine into the warehouse; one inside
points at a file that is read under its own name), sub-folders are not descended into, fifos,
sockets and devices are not files. A file is opened without following links
(``O_NOFOLLOW``), so a file swapped for a link after the listing is not read either, and its
size is checked against the cap before a byte is read.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from pathlib import Path

#: Why an entry of a batch directory was not read.
SKIP_REASONS = {
    "hidden": "hidden entries (a leading '.') are not read",
    "directory": "sub-folders are not read (a batch is one flat directory)",
    "symlink_outside": "a symbolic link that leaves the batch directory is never followed",
    "symlink": "symbolic links are not followed (their target inside the batch directory is read under its own name)",
    "dangling_symlink": "a symbolic link to nothing",
    "not_regular": "not a regular file (fifo, socket or device)",
}


def escaped(text: str) -> str:
    """``text`` (a file name or path as the OS gave it) in the form the warehouse records: itself
    when it is valid UTF-8, else its bytes with each one that is not UTF-8 written ``\\xNN``
    (``backslashreplace``). A name that is not UTF-8 (``bad\\xffutf8.csv``) cannot be stored
    in the manifest, a report or a Prefect artifact; its file is quarantined (``bad_name``) under
    the escaped name. The one place this form is declared.

    >>> escaped("a.csv"), escaped(os.fsdecode(b"bad\\xffutf8.csv"))
    ('a.csv', 'bad\\\\xffutf8.csv')
    """
    try:
        text.encode("utf-8")
        return text
    except UnicodeEncodeError:
        return os.fsencode(text).decode("utf-8", "backslashreplace")


def utf8_problem(name: str) -> str | None:
    """Why file name ``name`` is not valid UTF-8 (the first bad byte and its offset), or None."""
    try:
        os.fsencode(name).decode("utf-8")
        return None
    except UnicodeDecodeError as exc:
        return (f"the file name is not valid UTF-8 (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}); "
                f"recorded as {escaped(name)!r}: rename the file to a UTF-8 name")


@dataclass(frozen=True)
class Skipped:
    name: str
    reason: str
    detail: str

    def to_dict(self) -> dict:
        return {"file": self.name, "reason": self.reason, "message": f"{self.detail}: {SKIP_REASONS[self.reason]}"}


def _inside(target: str, root: str) -> bool:
    return os.path.commonpath([target, root]) == root


def scan_batch(batch_dir: str | Path) -> tuple[list[Path], list[Skipped]]:
    """The files of ``batch_dir`` to read (sorted by name) and every other entry with why not."""
    root = os.path.realpath(batch_dir)
    files, skipped = [], []
    with os.scandir(root) as it:
        entries = sorted(it, key=lambda e: e.name)
    for e in entries:
        path = Path(root) / e.name
        shown = escaped(e.name)
        if e.name.startswith("."):
            skipped.append(Skipped(shown, "hidden", "hidden entry"))
            continue
        try:
            st = os.lstat(path)
        except OSError as exc:
            skipped.append(Skipped(shown, "not_regular", f"cannot stat: {escaped(str(exc))}"))
            continue
        if stat.S_ISLNK(st.st_mode):
            target = os.path.realpath(path)
            if not os.path.exists(target):
                skipped.append(Skipped(shown, "dangling_symlink", f"points to {escaped(os.readlink(path))}, which does not exist"))
            elif not _inside(target, root):
                skipped.append(Skipped(shown, "symlink_outside", f"points to {escaped(target)}, outside the batch directory"))
            else:
                skipped.append(Skipped(shown, "symlink", f"points to {escaped(target)}"))
        elif stat.S_ISDIR(st.st_mode):
            skipped.append(Skipped(shown, "directory", "sub-folder"))
        elif stat.S_ISREG(st.st_mode):
            files.append(path)
        else:
            kind = "fifo" if stat.S_ISFIFO(st.st_mode) else "socket" if stat.S_ISSOCK(st.st_mode) else "device"
            skipped.append(Skipped(shown, "not_regular", kind))
    return files, skipped


class TooLarge(Exception):
    def __init__(self, size: int, cap: int):
        super().__init__(f"{size} bytes, over the cap of {cap}")
        self.size, self.cap = size, cap


class NotRegular(OSError):
    pass


def open_regular(path: str | Path) -> tuple[int, int]:
    """Open a regular file for reading without following a link (and without blocking on a
    fifo): ``(fd, size)``. Raises ``OSError`` (``NotRegular`` for anything but a file)."""
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    fd = os.open(path, flags)
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise NotRegular(f"{path}: not a regular file")
    return fd, st.st_size


def read_regular(path: str | Path, max_bytes: int) -> bytes:
    """The bytes of regular file ``path``; ``TooLarge`` (before reading) when it holds more
    than ``max_bytes``."""
    fd, size = open_regular(path)
    with os.fdopen(fd, "rb") as f:
        if size > max_bytes:
            raise TooLarge(size, max_bytes)
        return f.read()
