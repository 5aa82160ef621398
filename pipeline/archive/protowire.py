"""Protobuf wire format for many rows at once: fixed-size records built column-wise with numpy.

A record is a list of *parts*: constant ``bytes`` (tags, lengths, fields that never change),
a ``(rows, k)`` column array (little-endian, any fixed-width dtype, copied in as that dtype)
or a ``Block`` of equal items with a few varying doubles. ``Packer`` lays the constant bytes
out once as a template row and then, per range of rows, copies the columns and the blocks'
fields in: one strided assignment per field, no Python per message.

Kept hand-written by measurement (``bench/archive_writers.py``; docs/performance.md,
"Archive writer: hand-written against maintained"): building a game's ``/noisy``,
``/accurate`` and ``/scene`` messages as protobuf objects (``foxglove_schemas_protobuf`` for
the scene) and ``SerializeToString`` costs ~24x the CPU of this packer (0.42 against 0.018
CPU-s a game), more than the whole ingest of the file. The bytes are the same messages:
``tests/test_archive.py`` parses them with Foxglove's own classes.

Examples
--------
>>> varint(300).hex(), key(2, 2).hex()
('ac02', '12')
>>> bytes(pack([key(1, 5), np.array([[7]], "<u4")], 1)[0]).hex()
'0d07000000'
"""

from __future__ import annotations

import struct

import numpy as np

#: wire types (protobuf encoding): varint, 64-bit, length-delimited, 32-bit
VARINT, I64, LEN, I32 = 0, 1, 2, 5


def varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b, n = n & 0x7F, n >> 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def varint_cols(v: np.ndarray, length: int) -> np.ndarray:
    """``(rows, length)`` varint bytes of values that all take ``length`` bytes (a smaller
    value padded with continuation bytes of zeros: decoders read the same number)."""
    v = np.asarray(v, dtype=np.uint64)
    out = np.empty((len(v), length), dtype=np.uint8)
    for k in range(length):
        out[:, k] = ((v >> np.uint64(7 * k)) & np.uint64(0x7F)).astype(np.uint8) | (0x80 if k < length - 1 else 0)
    return out


def key(field: int, wire: int) -> bytes:
    """A field's tag: number and wire type."""
    return varint(field << 3 | wire)


class Block:
    """``n`` items of one fixed-size record (``template``, ``n`` x stride bytes) whose double
    fields at ``fills`` (offset within an item -> ``(rows, n)`` values) vary by row: one
    strided assignment per field instead of one per item."""

    def __init__(self, template: bytes, n: int, fills: dict[int, np.ndarray]):
        self.template, self.n, self.fills = template, n, fills

    def __len__(self) -> int:
        return len(self.template)


def part_size(p) -> int:
    """Bytes per row of a part; a column part is a ``(rows, k)`` array of any fixed-width
    little-endian dtype (copied in as that dtype: 8-byte elements, not 8 single bytes)."""
    return p.shape[1] * p.itemsize if isinstance(p, np.ndarray) else len(p)


def size(parts: list) -> int:
    """Bytes per row of a record."""
    return sum(part_size(p) for p in parts)


def sub(field: int, parts: list) -> list:
    """A length-delimited field around ``parts``."""
    return [key(field, LEN) + varint(size(parts))] + parts


def f64(field: int, value) -> list:
    """A double field: a constant or a column."""
    if np.isscalar(value):
        return [key(field, I64) + struct.pack("<d", value)]
    return [key(field, I64), np.asarray(value, dtype="<f8").reshape(-1, 1)]


class Packer:
    """The records of ``parts`` for any range of rows: the constant bytes laid out once as a
    template row, then per call the columns and the blocks' fields copied in."""

    def __init__(self, parts: list):
        self.size = size(parts)
        self.template = np.zeros(self.size, dtype=np.uint8)
        # (offset, (rows, k) values, dtype written, stride): a column part as its own dtype, a
        # block's fields as the doubles they are in the record, whatever the values' dtype
        self.fills: list[tuple[int, np.ndarray, np.dtype, int]] = []
        o = 0
        for p in parts:
            if isinstance(p, np.ndarray):
                self.fills.append((o, p, p.dtype, p.itemsize))
            else:
                self.template[o:o + len(p)] = np.frombuffer(p if isinstance(p, bytes) else p.template, dtype=np.uint8)
                if isinstance(p, Block):
                    self.fills += [(o + off, v, np.dtype("<f8"), len(p) // p.n) for off, v in p.fills.items()]
            o += part_size(p)

    def rows(self, lo: int, hi: int) -> np.ndarray:
        """``(hi - lo, size)`` uint8 array of rows ``lo..hi``."""
        n = hi - lo
        out = np.empty((n, self.size), dtype=np.uint8)
        out[:] = self.template
        if n:
            for offset, values, dtype, stride in self.fills:
                view = np.ndarray((n, values.shape[1]), dtype=dtype, buffer=out, offset=offset,
                                  strides=(self.size, stride))
                view[...] = values[lo:hi]
        return out


def pack(parts: list, rows: int) -> np.ndarray:
    """``(rows, size)`` uint8 array of the record for all rows of the parts."""
    return Packer(parts).rows(0, rows)
