"""The MCAP archive of one game: replayable in Foxglove, readable back into frames.

One file per game (``warehouse/archive/batch_id=B/<game_id>.mcap``), indexed, with
zstd-compressed chunks and these channels (protobuf messages; the schema records are
``FileDescriptorSet``s built at run time, ``ss2d.World`` from ``pipeline.schema``):

``/noisy``, ``/accurate``
    one ``ss2d.World`` message per row (cycle) of the file: ``fixed32 cycle = 1`` then one packed ``repeated
    float`` per field (``x = 2, y = 3, pos_count = 4, vx = 5, vy = 6, vel_count = 7,
    body = 8, body_count = 9``), each holding the 23 objects in ``schema.OBJECTS`` order, NaN
    for an unknown value. The compact, lossless copy (the frames are float32 and the counts
    small integers). 757 bytes a message.
``/scene``
    one ``foxglove.SceneUpdate`` every ``SCENE_EVERY`` rows (``scene_every``): the noisy world
    on the left pitch, the accurate world on the right one (offset ``SCENE_OFFSET_X`` metres),
    teammates blue, opponents red-orange, ball white; a noisy player fades with its
    pos_count. Foxglove's 3D panel draws it.
``/field``
    one ``foxglove.SceneUpdate`` at the first cycle: both pitches' lines and labels (lifetime
    0, so it stays while the player seeks).

The messages are encoded with numpy as fixed-size records, a chunk's rows at a time (see
``write_archive``); JSON (the first version) cost 3-4x the CPU and 2x the bytes before
compression.

Log time is the cycle: ``log_time = base + cycle * 100 ms`` where ``base`` is the file
name's kick-off time minus the first cycle (0 when the name carries no time). A metadata
record ``ss2d.provenance`` carries the same provenance as the Parquet partition.

Examples
--------
>>> [f.name for f in message_class(WORLD_SCHEMA_NAME).DESCRIPTOR.fields][:4]
['cycle', 'x', 'y', 'pos_count']
>>> len(world_messages(np.zeros((1, schema.N_OBJECTS, len(schema.FIELDS)), np.float32), [7])[0])
757
"""

from __future__ import annotations

import bisect
import datetime as dt
import math
import struct
from functools import lru_cache
from pathlib import Path

import numpy as np
import zstandard
from isal.isal_zlib import crc32  # zlib's CRC-32, 10x faster (CLMUL): 1 ms instead of 14 per game
import pyarrow as pa
from mcap.reader import make_reader

from pipeline import schema
from pipeline.atomic import atomic_path

CYCLE_NS = 100_000_000  # one rcssserver cycle is 100 ms
CHUNK_SIZE = 1 << 20
WORLD_SCHEMA_NAME = "ss2d.World"
SCENE_SCHEMA_NAME = "foxglove.SceneUpdate"
TOPICS = {"n": "/noisy", "a": "/accurate"}
SCENE_TOPIC = "/scene"
FIELD_TOPIC = "/field"
FRAME_ID = "pitch"
SCENE_OFFSET_X = 2 * schema.PITCH_HALF_LENGTH + 15.0  # accurate pitch to the right of the noisy one
PROVENANCE_RECORD = "ss2d.provenance"
#: ``/scene`` has a message every SCENE_EVERY rows of a file (5 Hz while play runs: a row is
#: a play-on cycle, 100 ms): the scene is three quarters of
#: an archive's bytes, and at every cycle it costs ~0.2x the plain parse's CPU more
#: (docs/performance.md, "Ingest"). ``scene_every=1`` (``ss2d ingest --scene-every 1``, the
#: flow's parameter) gives a scene per cycle; the world topics always have one.
SCENE_EVERY = 2
#: zstd level of the chunks, by measurement on a real game (docs/performance.md, "Ingest"):
#: the MCAP stage costs 0.060 CPU-s at level 1, 0.050 at -1, 0.045 at -3 and 0.044 at -5,
#: for 5.36, 5.49, 5.75 and 7.26 MB.
ZSTD_LEVEL = -3

#: Sphere colours (r, g, b): a zero component is not written (see ``_sphere``).
COLORS = {"ball": (1.0, 1.0, 1.0), "teammate": (0.0, 0.45, 1.0), "opponent": (1.0, 0.2, 0.0)}
SIZES = {"ball": 0.5, "teammate": 1.2, "opponent": 1.2}


# ----------------------------------------------------------------------------------------
# schemas: protobuf FileDescriptorSets built at run time (the schema records of the file)

_T = {"double": 1, "float": 2, "int64": 3, "uint64": 4, "int32": 5, "fixed32": 7, "bool": 8, "string": 9,
      "message": 11, "bytes": 12, "enum": 14}

#: Foxglove's SceneUpdate and what it uses (foxglove/schemas, package ``foxglove``), field for
#: field: (name, number, type, repeated). Types starting with "." are messages or enums.
_FOXGLOVE: dict[str, list[tuple[str, int, str, bool]]] = {
    "Vector3": [("x", 1, "double", False), ("y", 2, "double", False), ("z", 3, "double", False)],
    "Point3": [("x", 1, "double", False), ("y", 2, "double", False), ("z", 3, "double", False)],
    "Quaternion": [("x", 1, "double", False), ("y", 2, "double", False), ("z", 3, "double", False),
                   ("w", 4, "double", False)],
    "Color": [("r", 1, "double", False), ("g", 2, "double", False), ("b", 3, "double", False),
              ("a", 4, "double", False)],
    "Pose": [("position", 1, ".foxglove.Vector3", False), ("orientation", 2, ".foxglove.Quaternion", False)],
    "KeyValuePair": [("key", 1, "string", False), ("value", 2, "string", False)],
    "ArrowPrimitive": [("pose", 1, ".foxglove.Pose", False), ("shaft_length", 2, "double", False),
                       ("shaft_diameter", 3, "double", False), ("head_length", 4, "double", False),
                       ("head_diameter", 5, "double", False), ("color", 6, ".foxglove.Color", False)],
    "CubePrimitive": [("pose", 1, ".foxglove.Pose", False), ("size", 2, ".foxglove.Vector3", False),
                      ("color", 3, ".foxglove.Color", False)],
    "SpherePrimitive": [("pose", 1, ".foxglove.Pose", False), ("size", 2, ".foxglove.Vector3", False),
                        ("color", 3, ".foxglove.Color", False)],
    "CylinderPrimitive": [("pose", 1, ".foxglove.Pose", False), ("size", 2, ".foxglove.Vector3", False),
                          ("bottom_scale", 3, "double", False), ("top_scale", 4, "double", False),
                          ("color", 5, ".foxglove.Color", False)],
    "LinePrimitive": [("type", 1, ".foxglove.LinePrimitive.Type", False), ("pose", 2, ".foxglove.Pose", False),
                      ("thickness", 3, "double", False), ("scale_invariant", 4, "bool", False),
                      ("points", 5, ".foxglove.Point3", True), ("color", 6, ".foxglove.Color", False),
                      ("colors", 7, ".foxglove.Color", True), ("indices", 8, "fixed32", True)],
    "TriangleListPrimitive": [("pose", 1, ".foxglove.Pose", False), ("points", 2, ".foxglove.Point3", True),
                              ("color", 3, ".foxglove.Color", False), ("colors", 4, ".foxglove.Color", True),
                              ("indices", 5, "fixed32", True)],
    "TextPrimitive": [("pose", 1, ".foxglove.Pose", False), ("billboard", 2, "bool", False),
                      ("font_size", 3, "double", False), ("scale_invariant", 4, "bool", False),
                      ("color", 5, ".foxglove.Color", False), ("text", 6, "string", False)],
    "ModelPrimitive": [("pose", 1, ".foxglove.Pose", False), ("scale", 2, ".foxglove.Vector3", False),
                       ("color", 3, ".foxglove.Color", False), ("override_color", 4, "bool", False),
                       ("url", 5, "string", False), ("media_type", 6, "string", False),
                       ("data", 7, "bytes", False)],
    "SceneEntityDeletion": [("timestamp", 1, ".google.protobuf.Timestamp", False),
                            ("type", 2, ".foxglove.SceneEntityDeletion.Type", False), ("id", 3, "string", False)],
    "SceneEntity": [("timestamp", 1, ".google.protobuf.Timestamp", False), ("frame_id", 2, "string", False),
                    ("id", 3, "string", False), ("lifetime", 4, ".google.protobuf.Duration", False),
                    ("frame_locked", 5, "bool", False), ("metadata", 6, ".foxglove.KeyValuePair", True),
                    ("arrows", 7, ".foxglove.ArrowPrimitive", True), ("cubes", 8, ".foxglove.CubePrimitive", True),
                    ("spheres", 9, ".foxglove.SpherePrimitive", True),
                    ("cylinders", 10, ".foxglove.CylinderPrimitive", True),
                    ("lines", 11, ".foxglove.LinePrimitive", True),
                    ("triangles", 12, ".foxglove.TriangleListPrimitive", True),
                    ("texts", 13, ".foxglove.TextPrimitive", True), ("models", 14, ".foxglove.ModelPrimitive", True)],
    "SceneUpdate": [("deletions", 1, ".foxglove.SceneEntityDeletion", True),
                    ("entities", 2, ".foxglove.SceneEntity", True)],
}
_FOXGLOVE_ENUMS = {"LinePrimitive": ("Type", ["LINE_STRIP", "LINE_LOOP", "LINE_LIST"]),
                   "SceneEntityDeletion": ("Type", ["MATCHING_ID", "ALL"])}
_ENUM_NAMES = {".foxglove.LinePrimitive.Type", ".foxglove.SceneEntityDeletion.Type"}


def _add_message(fd, name: str, fields: list[tuple[str, int, str, bool]]):
    from google.protobuf import descriptor_pb2 as pb

    m = fd.message_type.add(name=name)
    for fname, num, ftype, repeated in fields:
        f = m.field.add(name=fname, number=num,
                        label=pb.FieldDescriptorProto.LABEL_REPEATED if repeated
                        else pb.FieldDescriptorProto.LABEL_OPTIONAL)
        if ftype.startswith("."):
            f.type = _T["enum"] if ftype in _ENUM_NAMES else _T["message"]
            f.type_name = ftype
        else:
            f.type = _T[ftype]
            if repeated:
                f.options.packed = True
    return m


@lru_cache(maxsize=None)
def world_descriptor() -> bytes:
    """Serialized ``FileDescriptorSet`` of ``ss2d.World``, derived from ``pipeline.schema``:
    ``fixed32 cycle = 1`` then one packed ``repeated float`` per field of ``schema.FIELDS``
    (numbers 2..9), each holding the 23 objects in ``schema.OBJECTS`` order; NaN = unknown."""
    from google.protobuf import descriptor_pb2 as pb

    fs = pb.FileDescriptorSet()
    fd = fs.file.add(name="ss2d/World.proto", package="ss2d", syntax="proto3")
    m = _add_message(fd, "World", [("cycle", 1, "fixed32", False)]
                     + [(f, j + 2, "float", True) for j, f in enumerate(schema.FIELDS)])
    m.options.SetInParent()
    fd.options.SetInParent()
    return fs.SerializeToString()


@lru_cache(maxsize=None)
def scene_descriptor() -> bytes:
    """Serialized ``FileDescriptorSet`` of ``foxglove.SceneUpdate`` (with the well-known
    Timestamp and Duration it imports)."""
    from google.protobuf import descriptor_pb2 as pb
    from google.protobuf import duration_pb2, timestamp_pb2

    fs = pb.FileDescriptorSet()
    for mod in (timestamp_pb2, duration_pb2):
        mod.DESCRIPTOR.CopyToProto(fs.file.add())
    fd = fs.file.add(name="foxglove/SceneUpdate.proto", package="foxglove", syntax="proto3",
                     dependency=["google/protobuf/timestamp.proto", "google/protobuf/duration.proto"])
    for name, fields in _FOXGLOVE.items():
        m = _add_message(fd, name, fields)
        if name in _FOXGLOVE_ENUMS:
            ename, values = _FOXGLOVE_ENUMS[name]
            e = m.enum_type.add(name=ename)
            for i, v in enumerate(values):
                e.value.add(name=v, number=i)
    return fs.SerializeToString()


@lru_cache(maxsize=None)
def message_class(name: str):
    """A google.protobuf message class for ``ss2d.World`` or ``foxglove.SceneUpdate``, from the
    descriptors above (what a reader of the file would build from its schema record)."""
    from google.protobuf import descriptor_pb2 as pb
    from google.protobuf import descriptor_pool, message_factory

    fs = pb.FileDescriptorSet.FromString(world_descriptor() if name == WORLD_SCHEMA_NAME else scene_descriptor())
    pool = descriptor_pool.DescriptorPool()
    for fd in fs.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


# ----------------------------------------------------------------------------------------
# encoding: fixed-size protobuf records for many rows at once, built column-wise with numpy.
# A record is a list of parts: constant ``bytes``, a ``(rows, k)`` column array (little-endian,
# any fixed-width dtype) or a ``_Block`` of equal items with a few varying doubles.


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


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b, n = n & 0x7F, n >> 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _varint_cols(v: np.ndarray, length: int) -> np.ndarray:
    """``(rows, length)`` varint bytes of values that all take ``length`` bytes."""
    v = np.asarray(v, dtype=np.uint64)
    out = np.empty((len(v), length), dtype=np.uint8)
    for k in range(length):
        out[:, k] = ((v >> np.uint64(7 * k)) & np.uint64(0x7F)).astype(np.uint8) | (0x80 if k < length - 1 else 0)
    return out


def _key(field: int, wire: int) -> bytes:
    return _varint(field << 3 | wire)


class _Block:
    """``n`` items of one fixed-size record (``template``, ``n`` x stride bytes) whose double
    fields at ``fills`` (offset within an item -> ``(rows, n)`` values) vary by row: one
    strided assignment per field instead of one per item."""

    def __init__(self, template: bytes, n: int, fills: dict[int, np.ndarray]):
        self.template, self.n, self.fills = template, n, fills

    def __len__(self) -> int:
        return len(self.template)


def _plen(p) -> int:
    """Bytes per row of a part; a column part is a ``(rows, k)`` array of any fixed-width
    little-endian dtype (copied in as that dtype: 8-byte elements, not 8 single bytes)."""
    return p.shape[1] * p.itemsize if isinstance(p, np.ndarray) else len(p)


def _size(parts: list) -> int:
    return sum(_plen(p) for p in parts)


def _sub(field: int, parts: list) -> list:
    """A length-delimited field around ``parts``."""
    return [_key(field, 2) + _varint(_size(parts))] + parts


def _f64(field: int, value) -> list:
    """A double field: a constant or a column."""
    if np.isscalar(value):
        return [_key(field, 1) + struct.pack("<d", value)]
    return [_key(field, 1), np.asarray(value, dtype="<f8").reshape(-1, 1)]


class _Packer:
    """The records of ``parts`` for any range of rows: the constant bytes laid out once as a
    template row, then per call the columns and the blocks' fields copied in."""

    def __init__(self, parts: list):
        self.size = _size(parts)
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
                if isinstance(p, _Block):
                    self.fills += [(o + off, v, np.dtype("<f8"), len(p) // p.n) for off, v in p.fills.items()]
            o += _plen(p)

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


def _pack(parts: list, rows: int) -> np.ndarray:
    """``(rows, size)`` uint8 array of the record for all rows of the parts."""
    return _Packer(parts).rows(0, rows)


def world_parts(cube: np.ndarray, cycles: np.ndarray) -> list:
    """Parts of one ``ss2d.World`` message per row: 5 + 8 x (2 + 4 x 23) = 757 bytes each."""
    parts = [_key(1, 5), np.asarray(cycles).astype("<u4").reshape(-1, 1)]
    for j in range(len(schema.FIELDS)):
        col = cube[:, :, j].astype("<f4", copy=False)
        parts += [_key(j + 2, 2) + _varint(4 * col.shape[1]), col]
    return parts


def world_messages(cube: np.ndarray, cycles) -> list[bytes]:
    """One serialized ``ss2d.World`` per cycle."""
    rec = _pack(world_parts(cube, np.asarray(cycles)), cube.shape[0])
    return [bytes(r) for r in rec]


def decode_worlds(datas: list[bytes]) -> tuple[np.ndarray, np.ndarray]:
    """``(cycles, cube)`` from serialized ``ss2d.World`` messages: numpy over the fixed layout
    this module writes, the protobuf runtime for any other encoding of the same message."""
    n = len(datas)
    cube = np.full((n, schema.N_OBJECTS, len(schema.FIELDS)), np.nan, dtype=np.float32)
    cycles = np.zeros(n, dtype=np.int64)
    ref = _pack(world_parts(np.zeros((1,) + cube.shape[1:], dtype=np.float32), np.zeros(1)), 1)[0]
    size = len(ref)
    const = np.ones(size, dtype=bool)
    const[1:5] = False
    for j in range(len(schema.FIELDS)):
        const[5 + j * 94 + 2:5 + (j + 1) * 94] = False
    fixed = [i for i, d in enumerate(datas) if len(d) == size]
    if fixed:
        arr = np.frombuffer(b"".join(datas[i] for i in fixed), dtype=np.uint8).reshape(-1, size)
        ok = np.all(arr[:, const] == ref[const], axis=1)
        idx = np.asarray(fixed)[ok]
        good = arr[ok]
        cycles[idx] = good[:, 1:5].copy().view("<u4")[:, 0]
        for j in range(len(schema.FIELDS)):
            cube[idx, :, j] = good[:, 5 + j * 94 + 2:5 + (j + 1) * 94].copy().view("<f4")
        done = set(idx.tolist())
    else:
        done = set()
    cls = message_class(WORLD_SCHEMA_NAME)
    for i in (i for i in range(n) if i not in done):
        m = cls.FromString(datas[i])
        cycles[i] = m.cycle
        for j, f in enumerate(schema.FIELDS):
            vals = list(getattr(m, f))
            cube[i, :len(vals), j] = vals
    return cycles, cube


@lru_cache(maxsize=None)
def _sphere(cls: str, x: float, y: float, alpha: float) -> bytes:
    """One ``SpherePrimitive`` of an object class as the ``spheres`` field of a SceneEntity.
    x, y and alpha are always written (they vary per cycle), so that every sphere of a class
    has the same size; the zero doubles (z, the orientation's x, y, z, a colour's zero
    components) are left out, as proto3 does - every byte here is written, compressed and
    checksummed 4776 times a game."""
    r, g, b = COLORS[cls]
    s = SIZES[cls]
    position = _f64(1, x) + _f64(2, y)
    pose = _sub(1, position) + _sub(2, _f64(4, 1.0))  # orientation: identity
    color = [part for i, v in enumerate((r, g, b)) if v for part in _f64(i + 1, v)] + _f64(4, alpha)
    return b"".join(_sub(9, _sub(1, pose) + _sub(2, _f64(1, s) + _f64(2, s) + _f64(3, s)) + _sub(3, color)))


_MARK = {"x": 1.0e300, "y": -1.0e300, "a": 3.0e-300}


@lru_cache(maxsize=None)
def _sphere_layout(cls: str) -> dict[str, int]:
    """Where the x, y and alpha doubles lie in a sphere record of a class."""
    rec = _sphere(cls, _MARK["x"], _MARK["y"], _MARK["a"])
    offs = {k: rec.find(struct.pack("<d", v)) for k, v in _MARK.items()}
    assert all(o > 0 for o in offs.values()) and len(_sphere(cls, 0.0, 0.0, 1.0)) == len(rec)
    return offs


def _class_runs() -> list[tuple[str, int, int]]:
    """``(class, first, end)`` of the runs of ``schema.OBJECTS`` of one class (ball,
    teammates, opponents)."""
    runs: list[tuple[str, int, int]] = []
    for i, o in enumerate(schema.OBJECTS):
        cls = schema.object_class(o)
        if runs and runs[-1][0] == cls:
            runs[-1] = (cls, runs[-1][1], i + 1)
        else:
            runs.append((cls, i, i + 1))
    return runs


def _spheres(x: np.ndarray, y: np.ndarray, alpha) -> list:
    """The 23 spheres of one world, ``(rows, 23)`` positions and alpha (a column or 1): one
    block of equal records per class."""
    blocks = []
    for cls, i0, i1 in _class_runs():
        offs = _sphere_layout(cls)
        fills = {offs["x"]: x[:, i0:i1], offs["y"]: y[:, i0:i1]}
        if not np.isscalar(alpha):
            fills[offs["a"]] = alpha[:, i0:i1]
        blocks.append(_Block(_sphere(cls, 0.0, 0.0, 1.0) * (i1 - i0), i1 - i0, fills))
    return blocks


def _entity_head(ident: str, sec, nsec, ls: int, ln: int) -> list:
    """Timestamp, frame id, id and a zero lifetime of a SceneEntity."""
    stamp = [_key(1, 0), _varint_cols(sec, ls), _key(2, 0), _varint_cols(nsec, ln)]
    return (_sub(1, stamp) + [_key(2, 2) + _varint(len(FRAME_ID)) + FRAME_ID.encode(),
                              _key(3, 2) + _varint(len(ident)) + ident.encode(), _key(4, 2) + b"\x00"])


def scene_parts(cube_n: np.ndarray, cube_a: np.ndarray, sec, nsec, ls: int, ln: int) -> list:
    """Parts of one ``foxglove.SceneUpdate`` per row (rows whose timestamps' varints take
    ``ls`` and ``ln`` bytes): the noisy world's 23 spheres, the accurate world's 23 spheres
    to the right. An unknown noisy object is drawn transparent at the centre spot, so that
    every message has the same shape; a noisy player fades with its pos_count."""
    known = ~np.isnan(cube_n[:, :, 0])
    alpha = np.clip(1.0 - np.nan_to_num(cube_n[:, :, 2].astype(np.float64), nan=0.0) / schema.FORGET_COUNT, 0.25, 1.0)
    alpha[:, 0] = 1.0  # the ball's pos_count is not a staleness to fade with
    alpha[~known] = 0.0
    nx = np.where(known, cube_n[:, :, 0], 0.0).astype(np.float64)
    ny = -np.where(known, cube_n[:, :, 1], 0.0).astype(np.float64)  # y down, as rcssmonitor draws it
    ax = cube_a[:, :, 0].astype(np.float64) + SCENE_OFFSET_X
    ay = -cube_a[:, :, 1].astype(np.float64)
    noisy = _entity_head("noisy", sec, nsec, ls, ln) + _spheres(nx, ny, alpha)
    accurate = _entity_head("accurate", sec, nsec, ls, ln) + _spheres(ax, ay, 1.0)
    return _sub(2, noisy) + _sub(2, accurate)


def stamp_widths(times: np.ndarray) -> tuple[int, int]:
    """Bytes of the timestamp varints (seconds, nanoseconds) of a game's scene messages: the
    widest value's, every smaller value padded to it (a varint may carry continuation bytes
    of zeros: protobuf decoders read them as the same number), so that every scene message of
    the game has one size and all cycles are one array."""
    if len(times) == 0:
        return 1, 1
    sec, nsec = np.divmod(np.asarray(times, dtype=np.int64), 1_000_000_000)
    return len(_varint(int(sec.max()))), len(_varint(int(nsec.max())))


def scene_messages(cube_n: np.ndarray, cube_a: np.ndarray, times) -> list[bytes]:
    """One serialized ``foxglove.SceneUpdate`` per cycle."""
    times = np.asarray(times, dtype=np.int64)
    ls, ln = stamp_widths(times)
    sec, nsec = np.divmod(times, 1_000_000_000)
    return [bytes(r) for r in _pack(scene_parts(cube_n, cube_a, sec, nsec, ls, ln), len(times))]


def field_message(time_ns: int) -> bytes:
    """Both pitches: touch lines, half-way line, centre circle, goals, a label above each."""
    L, W = schema.PITCH_HALF_LENGTH, schema.PITCH_HALF_WIDTH
    white = {"r": 1, "g": 1, "b": 1, "a": 1}
    ident = {"position": {"x": 0, "y": 0, "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}
    lines, texts = [], []
    for dx, label in ((0.0, "noisy (observer's world model)"), (SCENE_OFFSET_X, "accurate (full state)")):
        def p(x, y):
            return {"x": x + dx, "y": y, "z": 0}
        strips = [[p(-L, -W), p(L, -W), p(L, W), p(-L, W), p(-L, -W)], [p(0, -W), p(0, W)],
                  [p(9.15 * math.cos(t), 9.15 * math.sin(t)) for t in (2 * math.pi * k / 48 for k in range(49))],
                  [p(-L, -7.01), p(-L - 2, -7.01), p(-L - 2, 7.01), p(-L, 7.01)],
                  [p(L, -7.01), p(L + 2, -7.01), p(L + 2, 7.01), p(L, 7.01)]]
        for pts in strips:
            lines.append({"type": 0, "pose": ident, "thickness": 0.2, "scale_invariant": False, "points": pts,
                          "color": white})
        texts.append({"pose": {"position": p(0, -W - 4), "orientation": ident["orientation"]}, "billboard": True,
                      "font_size": 3.0, "scale_invariant": False, "color": white, "text": label})
    sec, nsec = divmod(int(time_ns), 1_000_000_000)
    m = message_class(SCENE_SCHEMA_NAME)()
    e = m.entities.add(frame_id=FRAME_ID, id="field", frame_locked=False)
    e.timestamp.seconds, e.timestamp.nanos = sec, nsec
    e.lifetime.SetInParent()
    for ln in lines:
        _add_kw(e.lines, ln)
    for t in texts:
        _add_kw(e.texts, t)
    return m.SerializeToString()


def _add_kw(repeated, d: dict) -> None:
    msg = repeated.add()
    for k, v in d.items():
        if isinstance(v, dict):
            _set_sub(getattr(msg, k), v)
        elif isinstance(v, list):
            for item in v:
                _set_sub(getattr(msg, k).add(), item)
        else:
            setattr(msg, k, v)


def _set_sub(msg, d: dict) -> None:
    for k, v in d.items():
        if isinstance(v, dict):
            _set_sub(getattr(msg, k), v)
        else:
            setattr(msg, k, v)
    msg.SetInParent()


def time_base_ns(kickoff_time: str | dt.datetime | None, first_cycle: int) -> int:
    """Log time of cycle 0: the kick-off time of the file name (taken as UTC) minus the first cycle."""
    if not kickoff_time:
        return 0
    t = dt.datetime.fromisoformat(kickoff_time) if isinstance(kickoff_time, str) else kickoff_time
    ns = int(t.replace(tzinfo=dt.timezone.utc).timestamp()) * 1_000_000_000
    return max(0, ns - first_cycle * CYCLE_NS)


# ----------------------------------------------------------------------------------------
# A lean MCAP writer: the same records as the ``mcap`` library writes (indexed, chunked,
# summary with statistics, chunk and metadata indexes, summary offsets), built in bulk.
# The library's writer costs ~5 us of Python per message; this one ~1 us.

_MAGIC = b"\x89MCAP0\r\n"
_OP = {"header": 0x01, "footer": 0x02, "schema": 0x03, "channel": 0x04, "message": 0x05, "chunk": 0x06,
       "message_index": 0x07, "chunk_index": 0x08, "statistics": 0x0B, "metadata": 0x0C,
       "metadata_index": 0x0D, "summary_offset": 0x0E, "data_end": 0x0F}
_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log time, publish time


def _s(b: str | bytes) -> bytes:
    b = b.encode() if isinstance(b, str) else b
    return struct.pack("<I", len(b)) + b


def _rec(op: str, body: bytes) -> bytes:
    return struct.pack("<BQ", _OP[op], len(body)) + body


def _string_map(d: dict[str, str]) -> bytes:
    body = b"".join(_s(k) + _s(v) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


class LeanMcapWriter:
    """Write schemas, channels, time-ordered messages and metadata records as an indexed,
    zstd-chunked MCAP file. ``add_messages`` takes whole lists at once."""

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
        self._write(_MAGIC + _rec("header", _s("") + _s(library)))

    def _write(self, b: bytes) -> None:
        self.f.write(b)
        self.pos += len(b)
        self.crc = crc32(b, self.crc)

    def schema(self, sid: int, name: str, encoding: str, data: bytes) -> int:
        r = _rec("schema", struct.pack("<H", sid) + _s(name) + _s(encoding) + _s(data))
        self.schemas.append(r)
        self._write(r)
        return sid

    def channel(self, cid: int, schema_id: int, topic: str, encoding: str, metadata: dict | None = None) -> int:
        r = _rec("channel", struct.pack("<HH", cid, schema_id) + _s(topic) + _s(encoding)
                 + _string_map(metadata or {}))
        self.channels.append(r)
        self._write(r)
        self.counts[cid] = 0
        return cid

    def add_messages(self, channel_ids: list[int], sequences: list[int], times: list[int], datas: list[bytes]) -> None:
        """Messages in log-time order (parallel lists)."""
        pack = _MSG_HEAD.pack
        parts: list[bytes] = []
        index: dict[int, list[int]] = {}
        size = 0
        t0 = None
        for ch, seq, t, d in zip(channel_ids, sequences, times, datas):
            if t0 is None:
                t0 = t
            idx = index.get(ch)
            if idx is None:
                idx = index[ch] = []
            idx += (t, size)
            head = pack(0x05, 22 + len(d), ch, seq, t, t)
            parts.append(head)
            parts.append(d)
            size += 31 + len(d)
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
        body = struct.pack("<QQQI", t0, t1, size, crc32(raw)) + _s("zstd") + struct.pack("<Q", len(comp)) + comp
        chunk_start = self.pos
        self._write(_rec("chunk", body))
        chunk_len = self.pos - chunk_start
        offsets = []
        mi_start = self.pos
        for ch, entries in index.items():
            arr = np.asarray(entries, dtype="<u8").tobytes()
            offsets.append(struct.pack("<HQ", ch, self.pos))
            self._write(_rec("message_index", struct.pack("<HI", ch, len(arr)) + arr))
            self.counts[ch] += len(arr) // 16
        off_map = b"".join(offsets)
        self.chunk_indexes.append(_rec("chunk_index", struct.pack("<QQQQ", t0, t1, chunk_start, chunk_len)
                                       + struct.pack("<I", len(off_map)) + off_map
                                       + struct.pack("<Q", self.pos - mi_start) + _s("zstd")
                                       + struct.pack("<QQ", len(comp), size)))
        self.start = t0 if self.start is None else min(self.start, t0)
        self.end = t1 if self.end is None else max(self.end, t1)

    def metadata(self, name: str, data: dict[str, str]) -> None:
        r = _rec("metadata", _s(name) + _string_map(data))
        self.metadata_indexes.append(_rec("metadata_index", struct.pack("<QQ", self.pos, len(r)) + _s(name)))
        self._write(r)

    def finish(self) -> None:
        self._write(_rec("data_end", struct.pack("<I", 0)))
        summary_start = self.pos
        groups = []
        counts = b"".join(struct.pack("<HQ", c, n) for c, n in self.counts.items())
        stats = _rec("statistics", struct.pack("<QHIIIIQQ", sum(self.counts.values()), len(self.schemas),
                                               len(self.channels), 0, len(self.metadata_indexes),
                                               len(self.chunk_indexes), self.start or 0, self.end or 0)
                     + struct.pack("<I", len(counts)) + counts)
        for op, recs in (("schema", self.schemas), ("channel", self.channels), ("statistics", [stats]),
                         ("chunk_index", self.chunk_indexes), ("metadata_index", self.metadata_indexes)):
            if recs:
                start = self.pos
                self._write(b"".join(recs))
                groups.append((op, start, self.pos - start))
        offset_start = self.pos
        self._write(b"".join(_rec("summary_offset", struct.pack("<BQQ", _OP[op], s, n)) for op, s, n in groups))
        self._write(_rec("footer", struct.pack("<QQI", summary_start, offset_start, 0)) + _MAGIC)


def _header_parts(channel: int, size: int, seq: np.ndarray, times: np.ndarray) -> list:
    """An MCAP message record's header per row (opcode, length, channel, sequence, log and
    publish time) for a message of ``size`` bytes."""
    t = np.asarray(times).astype("<u8").reshape(-1, 1)
    return [struct.pack("<BQH", 0x05, 22 + size, channel), np.asarray(seq).astype("<u4").reshape(-1, 1), t, t]


def write_archive(table: pa.Table, path: str | Path, provenance: dict, *, kickoff_time=None,
                  scene: bool = True, scene_every: int = SCENE_EVERY) -> dict:
    """Write one game's archive atomically. Returns ``{"path", "bytes", "messages", "crc32"}`` where
    ``messages`` counts the per-cycle messages of each world topic; ``/scene`` has a message
    every ``scene_every`` cycles (the first cycle's, then every k-th).

    The records (MCAP message headers included) of ``scene_every`` consecutive cycles - their
    ``/noisy`` and ``/accurate`` messages and the first one's ``/scene`` - make one fixed-size
    row, built with numpy one chunk's rows at a time; a last, shorter group of cycles is a
    row of its own kind."""
    path = Path(path)
    cycles = table.column("cycle").to_numpy().astype(np.int64)
    rows = len(cycles)
    base = time_base_ns(kickoff_time, int(cycles[0]) if rows else 0)
    times = base + cycles * CYCLE_NS
    cubes = {w: world_cube(table, w) for w in schema.WORLDS}
    if int(scene_every) < 1:
        raise ValueError(f"scene_every must be 1 or more, got {scene_every}")
    if rows > 1 and not np.all(np.diff(cycles) > 0):
        raise ValueError("write_archive needs strictly increasing cycles (the validator's cycle_order rule)")
    with_scene = scene and rows > 0
    k = int(scene_every) if with_scene else 1
    seq = np.arange(rows, dtype=np.int64)
    sec, nsec = np.divmod(times, 1_000_000_000)
    widths = stamp_widths(times)
    wsize = _size(world_parts(cubes["n"][:0], cycles[:0]))

    def group(idxs: list[slice]) -> tuple[list, list]:
        """Parts and slots of rows whose j-th cycles are ``idxs[j]`` (slices: views, not copies,
        of the cubes); channel ids: 1 /noisy, 2 /accurate, 3 /scene, 4 /field."""
        parts, slots, off = [], [], 0
        for j, idx in enumerate(idxs):
            for ch, w in ((1, "n"), (2, "a")):
                parts += _header_parts(ch, wsize, seq[idx], times[idx]) + world_parts(cubes[w][idx], cycles[idx])
                slots.append((ch, off, times[idx]))
                off += 31 + wsize
            if j == 0 and with_scene:
                sp = scene_parts(cubes["n"][idx], cubes["a"][idx], sec[idx], nsec[idx], *widths)
                parts += _header_parts(3, _size(sp), seq[idx] // k, times[idx]) + sp
                slots.append((3, off, times[idx]))
                off += 31 + _size(sp)
        return parts, slots

    full = rows // k
    kinds = [group([slice(j, full * k, k) for j in range(k)])] if full else []
    if rows > full * k:
        kinds.append(group([slice(full * k + j, full * k + j + 1) for j in range(rows - full * k)]))
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        w = LeanMcapWriter(f, chunk_size=CHUNK_SIZE, level=ZSTD_LEVEL,
                           library=f"ss2d-denoise {schema.PIPELINE_VERSION}")
        w.schema(1, WORLD_SCHEMA_NAME, "protobuf", world_descriptor())
        for cid, wd in ((1, "n"), (2, "a")):
            w.channel(cid, 1, TOPICS[wd], "protobuf", {"world": schema.WORLD_LABELS[wd]})
        if with_scene:
            w.schema(2, SCENE_SCHEMA_NAME, "protobuf", scene_descriptor())
            w.channel(3, 2, SCENE_TOPIC, "protobuf", {"every_rows": str(k)})
            w.channel(4, 2, FIELD_TOPIC, "protobuf")
            # the pitch once, at the first cycle, in a chunk of its own
            w.add_messages([4], [0], [int(times[0])], [field_message(int(times[0]))])
        # one chunk's rows at a time: each ~1 MB block is built, compressed and checksummed
        # while it is in cache, and no array of the whole game's records is ever made
        for parts, slots in kinds:
            packer = _Packer(parts)
            n = len(slots[0][2])
            per_chunk = max(1, CHUNK_SIZE // packer.size)
            for lo in range(0, n, per_chunk):
                hi = min(lo + per_chunk, n)
                block = packer.rows(lo, hi)
                w.add_rows(block.reshape(-1), np.arange(hi - lo + 1) * packer.size,
                           [(ch, off, t[lo:hi]) for ch, off, t in slots])
        w.metadata(PROVENANCE_RECORD, {k: "" if v is None else str(v) for k, v in provenance.items()})
        w.finish()
    return {"path": str(path), "bytes": path.stat().st_size, "messages": rows, "crc32": w.crc}


# ----------------------------------------------------------------------------------------
# reading


def archive_summary(path: str | Path) -> dict:
    """Message counts per topic (from the summary section) and the provenance record."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.id: c.topic for c in summary.channels.values()}
        counts = {topics[cid]: n for cid, n in summary.statistics.channel_message_counts.items()}
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return {"messages": counts, "provenance": meta.get(PROVENANCE_RECORD, {}),
            "chunks": summary.statistics.chunk_count,
            "compression": sorted({c.compression for c in summary.chunk_indexes})}


def read_world(path: str | Path, world: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a world topic back by iterating its messages: ``(cycles, log_times, cube)``,
    cube ``(rows, 23, 8)`` float32 with NaN for unknown."""
    times, datas, encoding = [], [], "protobuf"
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(topics=[TOPICS[world]]):
            times.append(message.log_time)
            datas.append(message.data)
            encoding = channel.message_encoding
    if encoding == "json":  # archives written before the protobuf encoding
        import json

        objs = [json.loads(d) for d in datas]
        cycles = np.array([d["cycle"] for d in objs], dtype=np.int64)
        cube = np.array([[[np.nan if v is None else v for v in o] for o in d["objects"]] for d in objs],
                        dtype=np.float32).reshape(len(objs), schema.N_OBJECTS, len(schema.FIELDS))
    else:
        cycles, cube = decode_worlds(datas)
    return cycles, np.array(times, dtype=np.int64), cube
