"""Is an output still what the manifest says it wrote? Cheap checks for every re-ingest (size,
the format's magic bytes at both ends) and a full one for ``ss2d doctor`` (CRC-32 of the bytes,
sha256 of a quarantine copy).

The manifest stores, per output, its size and CRC-32 (``parquet_bytes``/``parquet_crc32``,
``mcap_bytes``/``mcap_crc32``); a quarantine copy is the input file itself, so its size and
sha256 are the file's (``bytes``, ``sha256``).

Examples
--------
>>> import tempfile, os
>>> p = os.path.join(tempfile.mkdtemp(), "x.parquet")
>>> _ = open(p, "wb").write(b"PAR1....PAR1")
>>> check(p, "parquet", 12) is None, check(p, "parquet", 13)
(True, 'size 12 bytes, the manifest says 13')
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from isal.isal_zlib import crc32  # zlib's CRC-32, ~7x faster (CLMUL): ~0.3 ms for a 3 MB partition

from pipeline.archive import MCAP_MAGIC

PARQUET_MAGIC = b"PAR1"
#: magic bytes at the start and the end of each output kind (None: a copy of the input, no magic)
MAGIC = {"parquet": PARQUET_MAGIC, "mcap": MCAP_MAGIC, "quarantine": None}
CHUNK = 1 << 20


def crc32_file(path: str | Path) -> int:
    """CRC-32 of a file's bytes (zlib's), read in 1 MB chunks (flat memory)."""
    crc = 0
    with open(path, "rb") as f:
        while chunk := f.read(CHUNK):
            crc = crc32(chunk, crc)
    return crc


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(CHUNK):
            h.update(chunk)
    return h.hexdigest()


def check(path: str | Path | None, kind: str, size: int | None, *, crc32: int | None = None,
          sha256: str | None = None, full: bool = False) -> str | None:
    """What is wrong with output ``path`` of ``kind`` (``parquet``, ``mcap``, ``quarantine``),
    or None. Always: it is a regular file of ``size`` bytes (when known) with the format's magic
    at both ends. ``full``: its CRC-32 (or, for a quarantine copy, sha256) is the one recorded."""
    if not path:
        return "no path recorded"
    p = Path(path)
    try:
        st = os.stat(p, follow_symlinks=False)
    except FileNotFoundError:
        return "missing"
    except OSError as exc:
        return f"cannot stat: {exc}"
    import stat

    if not stat.S_ISREG(st.st_mode):
        return "not a regular file"
    if size is not None and st.st_size != size:
        return f"size {st.st_size} bytes, the manifest says {size}"
    magic = MAGIC[kind]
    if magic is not None:
        n = len(magic)
        if st.st_size < 2 * n:
            return f"too short for a {kind} file ({st.st_size} bytes)"
        with open(p, "rb") as f:
            head = f.read(n)
            f.seek(-n, os.SEEK_END)
            tail = f.read(n)
        if head != magic or tail != magic:
            return f"no {kind} magic bytes at the {'start' if head != magic else 'end'}"
    if full:
        if crc32 is not None and crc32_file(p) != crc32:
            return "CRC-32 differs from the manifest's (damaged)"
        if sha256 is not None and sha256_file(p) != sha256:
            return "sha256 differs from the manifest's (damaged)"
    return None
