"""``ss2d.World`` messages (``/noisy``, ``/accurate``): one per row (cycle) of a game, from
and back to a ``(rows, 23, 8)`` float32 cube.

``fixed32 cycle = 1`` then one packed ``repeated float`` per field of ``schema.FIELDS``
(numbers 2..9), each holding the 23 objects in ``schema.OBJECTS`` order, NaN for an unknown
value: every message has the same 757 bytes, so the writer lays them out as one array and
the reader takes them apart with numpy.

Examples
--------
>>> len(world_messages(np.zeros((1, schema.N_OBJECTS, len(schema.FIELDS)), np.float32), [7])[0])
757
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from pipeline import schema
from pipeline.archive import protowire as pw
from pipeline.archive.schemas import CYCLE_FIELD_NUMBER, FIRST_FIELD_NUMBER, WORLD_SCHEMA_NAME, message_class

#: bytes of the ``cycle`` field (tag + fixed32), then of one packed field (tag, length, 23 floats)
CYCLE_BYTES = 1 + 4
FIELD_HEAD = 2
FIELD_BYTES = FIELD_HEAD + 4 * schema.N_OBJECTS
WORLD_BYTES = CYCLE_BYTES + len(schema.FIELDS) * FIELD_BYTES


def world_cube(table: pa.Table, world: str) -> np.ndarray:
    """``(rows, 23, 8)`` float32 array of one world, NaN for NULL (read from the Arrow value
    buffers and validity bitmaps into one contiguous row per column)."""
    n = table.num_rows
    names = [f"{world}_{o}_{f}" for o in schema.OBJECTS for f in schema.FIELDS]
    out = np.empty((len(names), n), dtype=np.float32)
    for k, name in enumerate(names):
        col = table.column(name)
        a = col.chunk(0) if col.num_chunks == 1 else col.combine_chunks()
        validity, values = a.buffers()[:2]
        out[k] = np.frombuffer(values, dtype=a.type.to_pandas_dtype(), count=len(a) + a.offset)[a.offset:]
        if a.null_count:
            bits = np.unpackbits(np.frombuffer(validity, dtype=np.uint8), count=len(a) + a.offset,
                                 bitorder="little")[a.offset:]
            out[k][bits == 0] = np.nan
    # a view: the records are gathered a chunk at a time, which is where the transposing happens
    return out.T.reshape(n, schema.N_OBJECTS, len(schema.FIELDS))


def world_parts(cube: np.ndarray, cycles: np.ndarray) -> list:
    """Parts of one ``ss2d.World`` message per row: 5 + 8 x (2 + 4 x 23) = 757 bytes each."""
    parts = [pw.key(CYCLE_FIELD_NUMBER, pw.I32), np.asarray(cycles).astype("<u4").reshape(-1, 1)]
    for j in range(len(schema.FIELDS)):
        col = cube[:, :, j].astype("<f4", copy=False)
        parts += [pw.key(FIRST_FIELD_NUMBER + j, pw.LEN) + pw.varint(4 * col.shape[1]), col]
    return parts


def world_messages(cube: np.ndarray, cycles) -> list[bytes]:
    """One serialized ``ss2d.World`` per cycle."""
    rec = pw.pack(world_parts(cube, np.asarray(cycles)), cube.shape[0])
    return [bytes(r) for r in rec]


def _values(j: int) -> slice:
    """Bytes of the 23 floats of field ``schema.FIELDS[j]`` within a message."""
    start = CYCLE_BYTES + j * FIELD_BYTES + FIELD_HEAD
    return slice(start, start + 4 * schema.N_OBJECTS)


def decode_worlds(datas: list[bytes]) -> tuple[np.ndarray, np.ndarray]:
    """``(cycles, cube)`` from serialized ``ss2d.World`` messages: numpy over the fixed layout
    this module writes, the protobuf runtime for any other encoding of the same message."""
    n = len(datas)
    cube = np.full((n, schema.N_OBJECTS, len(schema.FIELDS)), np.nan, dtype=np.float32)
    cycles = np.zeros(n, dtype=np.int64)
    ref = pw.pack(world_parts(np.zeros((1,) + cube.shape[1:], dtype=np.float32), np.zeros(1)), 1)[0]
    assert len(ref) == WORLD_BYTES
    const = np.ones(WORLD_BYTES, dtype=bool)  # the tag and length bytes every message shares
    const[1:CYCLE_BYTES] = False
    for j in range(len(schema.FIELDS)):
        const[_values(j)] = False
    fixed = [i for i, d in enumerate(datas) if len(d) == WORLD_BYTES]
    done: set[int] = set()
    if fixed:
        arr = np.frombuffer(b"".join(datas[i] for i in fixed), dtype=np.uint8).reshape(-1, WORLD_BYTES)
        ok = np.all(arr[:, const] == ref[const], axis=1)
        idx = np.asarray(fixed)[ok]
        good = arr[ok]
        cycles[idx] = good[:, 1:CYCLE_BYTES].copy().view("<u4")[:, 0]
        for j in range(len(schema.FIELDS)):
            cube[idx, :, j] = good[:, _values(j)].copy().view("<f4")
        done = set(idx.tolist())
    cls = message_class(WORLD_SCHEMA_NAME)
    for i in (i for i in range(n) if i not in done):
        m = cls.FromString(datas[i])
        cycles[i] = m.cycle
        for j, f in enumerate(schema.FIELDS):
            vals = list(getattr(m, f))
            cube[i, :len(vals), j] = vals
    return cycles, cube
