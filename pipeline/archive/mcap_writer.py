"""A lean MCAP writer: the same records as the ``mcap`` library writes (indexed, chunked,
summary with statistics, chunk and metadata indexes, summary offsets), built in bulk.

Records follow the MCAP specification (https://mcap.dev/spec): opcode byte, uint64 length,
body. ``add_rows`` takes message records that are already laid out (headers included) in
one array, a chunk's rows at a time, and writes their message indexes from the row offsets:
no Python per message.

Kept hand-written by measurement (``bench/archive_writers.py``; docs/performance.md,
"Archive writer: hand-written against maintained"). Given the same message bytes and 1 MB
chunks, foxglove-sdk's ``MCAPWriter`` (Rust) is as fast as ``add_messages`` at the same zstd
level (0.99x at level 1), but it takes levels from 1 up (1.14x this writer at the archive's
-3) and one Python call and one ``bytes`` per message: the archive written that way from the
table costs 1.6x ``write_archive``'s CPU (~0.065 against ~0.041 CPU-s a game), which the
ingest goal (2x a plain parse, met by ~2 %) cannot carry; its sequence numbers also start at
1. The ``mcap`` library's ``Writer`` costs 2.3-2.6x.

Examples
--------
>>> import io
>>> from mcap.reader import make_reader
>>> buf = io.BytesIO()
>>> w = LeanMcapWriter(buf)
>>> w.schema(1, "s", "jsonschema", b"{}")
1
>>> w.channel(1, 1, "/t", "json")
1
>>> w.add_messages([1, 1], [0, 1], [10, 20], [b"{}", b"{}"])
>>> w.finish()
>>> buf.seek(0) == 0 and [m.log_time for _s, _c, m in make_reader(buf).iter_messages()]
[10, 20]
"""

from __future__ import annotations

import bisect
import enum
import struct

import numpy as np
import zstandard
from isal.isal_zlib import crc32  # zlib's CRC-32, 10x faster (CLMUL): 1 ms instead of 14 per game

#: the bytes at both ends of every MCAP file (the spec's magic, version 0)
MCAP_MAGIC = b"\x89MCAP0\r\n"
#: uncompressed bytes of a chunk (the spec's and the libraries' usual 1 MB)
CHUNK_SIZE = 1 << 20
#: zstd level of the chunks, by measurement on a real game (docs/performance.md, "Ingest"):
#: the MCAP stage costs 0.060 CPU-s at level 1, 0.050 at -1, 0.045 at -3 and 0.044 at -5,
#: for 5.36, 5.49, 5.75 and 7.26 MB.
ZSTD_LEVEL = -3
COMPRESSION = "zstd"


class Op(enum.IntEnum):
    """Record opcodes of the MCAP specification (the ones this writer uses)."""

    HEADER = 0x01
    FOOTER = 0x02
    SCHEMA = 0x03
    CHANNEL = 0x04
    MESSAGE = 0x05
    CHUNK = 0x06
    MESSAGE_INDEX = 0x07
    CHUNK_INDEX = 0x08
    STATISTICS = 0x0B
    METADATA = 0x0C
    METADATA_INDEX = 0x0D
    SUMMARY_OFFSET = 0x0E
    DATA_END = 0x0F


#: a message record's head: opcode, record length, channel, sequence, log time, publish time
MESSAGE_HEAD = struct.Struct("<BQHIQQ")
#: bytes of a message record's body before its data (channel, sequence, log and publish time)
MESSAGE_FIELDS = MESSAGE_HEAD.size - 9


def _s(b: str | bytes) -> bytes:
    b = b.encode() if isinstance(b, str) else b
    return struct.pack("<I", len(b)) + b


def _rec(op: Op, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _string_map(d: dict[str, str]) -> bytes:
    body = b"".join(_s(k) + _s(v) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


def message_header_parts(channel: int, size: int, seq: np.ndarray, times: np.ndarray) -> list:
    """An MCAP message record's head per row (opcode, length, channel, sequence, log and
    publish time) for a message of ``size`` bytes, as ``protowire`` parts."""
    t = np.asarray(times).astype("<u8").reshape(-1, 1)
    return [struct.pack("<BQH", Op.MESSAGE, MESSAGE_FIELDS + size, channel),
            np.asarray(seq).astype("<u4").reshape(-1, 1), t, t]


class LeanMcapWriter:
    """Write schemas, channels, time-ordered messages and metadata records as an indexed,
    zstd-chunked MCAP file. ``add_messages`` takes whole lists at once, ``add_rows`` ready
    message records."""

    def __init__(self, f, *, chunk_size: int = CHUNK_SIZE, level: int = ZSTD_LEVEL, library: str = ""):
        self.f = f
        self.chunk_size = chunk_size
        self.zstd = zstandard.ZstdCompressor(level=level)
        self.pos = 0
        self.schemas: list[bytes] = []
        self.channels: list[bytes] = []
        self.chunk_indexes: list[bytes] = []
        self.metadata_indexes: list[bytes] = []
        self.counts: dict[int, int] = {}
        self.start = self.end = None
        #: CRC-32 of every byte written (the manifest's ``mcap_crc32``), kept as they go out
        self.crc = 0
        self._write(MCAP_MAGIC + _rec(Op.HEADER, _s("") + _s(library)))

    def _write(self, b: bytes) -> None:
        self.f.write(b)
        self.pos += len(b)
        self.crc = crc32(b, self.crc)

    def schema(self, sid: int, name: str, encoding: str, data: bytes) -> int:
        r = _rec(Op.SCHEMA, struct.pack("<H", sid) + _s(name) + _s(encoding) + _s(data))
        self.schemas.append(r)
        self._write(r)
        return sid

    def channel(self, cid: int, schema_id: int, topic: str, encoding: str, metadata: dict | None = None) -> int:
        r = _rec(Op.CHANNEL, struct.pack("<HH", cid, schema_id) + _s(topic) + _s(encoding)
                 + _string_map(metadata or {}))
        self.channels.append(r)
        self._write(r)
        self.counts[cid] = 0
        return cid

    def add_messages(self, channel_ids: list[int], sequences: list[int], times: list[int], datas: list[bytes]) -> None:
        """Messages in log-time order (parallel lists)."""
        pack = MESSAGE_HEAD.pack
        parts: list[bytes] = []
        index: dict[int, list[int]] = {}
        size = 0
        t0 = t1 = None
        for ch, seq, t, d in zip(channel_ids, sequences, times, datas):
            if t0 is None:
                t0 = t
            idx = index.get(ch)
            if idx is None:
                idx = index[ch] = []
            idx += (t, size)
            parts.append(pack(Op.MESSAGE, MESSAGE_FIELDS + len(d), ch, seq, t, t))
            parts.append(d)
            size += MESSAGE_HEAD.size + len(d)
            t1 = t
            if size >= self.chunk_size:
                self._chunk(b"".join(parts), index, t0, t1)
                parts, index, size, t0 = [], {}, 0, None
        if parts:
            self._chunk(b"".join(parts), index, t0, t1)

    def add_rows(self, blob, offsets: np.ndarray, slots: list[tuple[int, int, np.ndarray]]) -> None:
        """Rows of ready message records: row ``r`` is ``blob[offsets[r]:offsets[r + 1]]`` and
        holds, for each ``(channel, offset, times)`` of ``slots``, one message record (header
        included) at that offset within the row with log time ``times[r]``; records within a
        row and rows are in log-time order. Chunks are cut between rows."""
        mv = memoryview(blob).cast("B")
        offsets = np.asarray(offsets, dtype=np.int64)
        slots = [(ch, off, np.asarray(t, dtype=np.int64)) for ch, off, t in slots]
        rows, s = len(offsets) - 1, 0
        cut = offsets.tolist()  # bisect on a list: np.searchsorted cost ~0.2 ms a call here
        while s < rows:
            e = bisect.bisect_left(cut, cut[s] + self.chunk_size, lo=s)
            e = min(max(e, s + 1), rows)
            start = offsets[s:e] - offsets[s]
            entries: dict[int, list[np.ndarray]] = {}
            for ch, off, t in slots:
                entries.setdefault(ch, []).append(np.stack([t[s:e], start + off], axis=1))
            index = {}
            for ch, parts in entries.items():
                arr = parts[0] if len(parts) == 1 else np.concatenate(parts)
                index[ch] = arr if len(parts) == 1 else arr[np.argsort(arr[:, 0], kind="stable")]
            raw = mv[offsets[s]:offsets[e]]
            self._chunk(raw, index, min(int(t[s]) for _c, _o, t in slots), max(int(t[e - 1]) for _c, _o, t in slots))
            s = e

    def _chunk(self, raw, index: dict, t0: int, t1: int) -> None:
        size = len(raw)
        comp = self.zstd.compress(raw)
        body = (struct.pack("<QQQI", t0, t1, size, crc32(raw)) + _s(COMPRESSION) + struct.pack("<Q", len(comp))
                + comp)
        chunk_start = self.pos
        self._write(_rec(Op.CHUNK, body))
        chunk_len = self.pos - chunk_start
        offsets = []
        mi_start = self.pos
        for ch, entries in index.items():
            arr = np.asarray(entries, dtype="<u8").tobytes()
            offsets.append(struct.pack("<HQ", ch, self.pos))
            self._write(_rec(Op.MESSAGE_INDEX, struct.pack("<HI", ch, len(arr)) + arr))
            self.counts[ch] += len(arr) // 16  # an entry: log time, offset (two uint64)
        off_map = b"".join(offsets)
        self.chunk_indexes.append(_rec(Op.CHUNK_INDEX, struct.pack("<QQQQ", t0, t1, chunk_start, chunk_len)
                                       + struct.pack("<I", len(off_map)) + off_map
                                       + struct.pack("<Q", self.pos - mi_start) + _s(COMPRESSION)
                                       + struct.pack("<QQ", len(comp), size)))
        self.start = t0 if self.start is None else min(self.start, t0)
        self.end = t1 if self.end is None else max(self.end, t1)

    def metadata(self, name: str, data: dict[str, str]) -> None:
        r = _rec(Op.METADATA, _s(name) + _string_map(data))
        self.metadata_indexes.append(_rec(Op.METADATA_INDEX, struct.pack("<QQ", self.pos, len(r)) + _s(name)))
        self._write(r)

    def finish(self) -> None:
        self._write(_rec(Op.DATA_END, struct.pack("<I", 0)))
        summary_start = self.pos
        groups = []
        counts = b"".join(struct.pack("<HQ", c, n) for c, n in self.counts.items())
        stats = _rec(Op.STATISTICS, struct.pack("<QHIIIIQQ", sum(self.counts.values()), len(self.schemas),
                                                len(self.channels), 0, len(self.metadata_indexes),
                                                len(self.chunk_indexes), self.start or 0, self.end or 0)
                     + struct.pack("<I", len(counts)) + counts)
        for op, recs in ((Op.SCHEMA, self.schemas), (Op.CHANNEL, self.channels), (Op.STATISTICS, [stats]),
                         (Op.CHUNK_INDEX, self.chunk_indexes), (Op.METADATA_INDEX, self.metadata_indexes)):
            if recs:
                start = self.pos
                self._write(b"".join(recs))
                groups.append((op, start, self.pos - start))
        offset_start = self.pos
        self._write(b"".join(_rec(Op.SUMMARY_OFFSET, struct.pack("<BQQ", op, s, n)) for op, s, n in groups))
        self._write(_rec(Op.FOOTER, struct.pack("<QQI", summary_start, offset_start, 0)) + MCAP_MAGIC)
