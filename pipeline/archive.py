"""The MCAP archive of one game: replayable in Foxglove, readable back into frames.

One file per game (``warehouse/archive/batch_id=B/<game_id>.mcap``), indexed, with
zstd-compressed chunks and these channels (JSON messages, JSON schemas derived from
``pipeline.schema``):

``/noisy``, ``/accurate``
    one ``ss2d.World`` message per cycle: ``{"cycle": c, "objects": [[x, y, pos_count, vx,
    vy, vel_count, body, body_count] x 23]}`` in ``schema.OBJECTS`` order, ``null`` for an
    unknown value. This is the compact, lossless copy (float32 values print exactly).
``/scene``
    one ``foxglove.SceneUpdate`` per cycle: the noisy world on the left pitch, the accurate
    world on the right one (offset ``SCENE_OFFSET_X`` metres), teammates blue, opponents red,
    ball white; a noisy player fades with its pos_count. Foxglove's 3D panel draws it.
``/field``
    one ``foxglove.SceneUpdate`` at the first cycle: both pitches' lines and labels (lifetime
    0, so it stays while the player seeks).

Log time is the cycle: ``log_time = base + cycle * 100 ms`` where ``base`` is the file
name's kick-off time minus the first cycle (0 when the name carries no time). A metadata
record ``ss2d.provenance`` carries the same provenance as the Parquet partition.

Examples
--------
>>> sorted(world_json_schema()["properties"])
['cycle', 'objects']
"""

from __future__ import annotations

import datetime as dt
import json
import math
import struct
import zlib
from pathlib import Path

import numpy as np
import orjson
import zstandard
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
#: zstd level of the chunks: level 1 costs about half the CPU of level 3 for 5 % more bytes
#: on these files (measured in bench/ingest.py).
ZSTD_LEVEL = 1

COLORS = {"ball": (1.0, 1.0, 1.0), "teammate": (0.15, 0.35, 1.0), "opponent": (1.0, 0.15, 0.15)}
SIZES = {"ball": 0.5, "teammate": 1.2, "opponent": 1.2}


# ----------------------------------------------------------------------------------------
# schemas


def world_json_schema() -> dict:
    """JSON schema of a ``/noisy`` or ``/accurate`` message, derived from ``pipeline.schema``."""
    number = {"type": ["number", "null"]}
    obj_items = []
    for o in schema.OBJECTS:
        fields = [{"title": f, **number, **({"type": ["integer", "null"]} if f in schema.COUNT_FIELDS else {})}
                  for f in schema.FIELDS]
        obj_items.append({"title": o, "type": "array", "prefixItems": fields, "minItems": len(schema.FIELDS),
                          "maxItems": len(schema.FIELDS)})
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": WORLD_SCHEMA_NAME,
        "description": "One cycle of one world: objects in order " + ", ".join(schema.OBJECTS)
                       + "; fields in order " + ", ".join(schema.FIELDS)
                       + "; metres, metres per cycle, degrees, cycles; null = unknown. "
                       + f"pipeline {schema.PIPELINE_VERSION}",
        "type": "object",
        "properties": {
            "cycle": {"type": "integer"},
            "objects": {"type": "array", "prefixItems": obj_items, "minItems": schema.N_OBJECTS,
                        "maxItems": schema.N_OBJECTS},
        },
        "required": ["cycle", "objects"],
    }


def _vec(*names: str) -> dict:
    return {"type": "object", "properties": {n: {"type": "number"} for n in names}}


def scene_json_schema() -> dict:
    """The parts of Foxglove's ``foxglove.SceneUpdate`` JSON schema this archive uses."""
    time = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
    pose = {"type": "object", "properties": {"position": _vec("x", "y", "z"), "orientation": _vec("x", "y", "z", "w")}}
    color = _vec("r", "g", "b", "a")
    prim = {"type": "object", "properties": {"pose": pose, "size": _vec("x", "y", "z"), "color": color}}
    line = {"type": "object", "properties": {
        "type": {"type": "integer"}, "pose": pose, "thickness": {"type": "number"},
        "scale_invariant": {"type": "boolean"}, "points": {"type": "array", "items": _vec("x", "y", "z")},
        "color": color, "colors": {"type": "array", "items": color},
        "indices": {"type": "array", "items": {"type": "integer"}}}}
    text = {"type": "object", "properties": {"pose": pose, "billboard": {"type": "boolean"},
                                             "font_size": {"type": "number"}, "scale_invariant": {"type": "boolean"},
                                             "color": color, "text": {"type": "string"}}}
    arr = lambda items: {"type": "array", "items": items}  # noqa: E731
    entity = {"type": "object", "properties": {
        "timestamp": time, "frame_id": {"type": "string"}, "id": {"type": "string"}, "lifetime": time,
        "frame_locked": {"type": "boolean"},
        "metadata": arr({"type": "object", "properties": {"key": {"type": "string"}, "value": {"type": "string"}}}),
        "arrows": arr(prim), "cubes": arr(prim), "spheres": arr(prim), "cylinders": arr(prim), "lines": arr(line),
        "triangles": arr({"type": "object"}), "texts": arr(text), "models": arr({"type": "object"})}}
    return {"title": SCENE_SCHEMA_NAME, "type": "object", "properties": {
        "deletions": arr({"type": "object"}), "entities": arr(entity)}}


# ----------------------------------------------------------------------------------------
# encoding


def world_cube(table: pa.Table, world: str) -> np.ndarray:
    """``(rows, 23, 8)`` float32 array of one world, NaN for NULL."""
    out = np.empty((table.num_rows, schema.N_OBJECTS, len(schema.FIELDS)), dtype=np.float32)
    for i, o in enumerate(schema.OBJECTS):
        for j, f in enumerate(schema.FIELDS):
            col = table.column(f"{world}_{o}_{f}")
            if col.null_count:
                col = col.cast(pa.float32()).fill_null(np.nan)
            out[:, i, j] = col.to_numpy()
    return out


def _stamp(ns: int) -> bytes:
    return b'{"sec":%d,"nsec":%d}' % divmod(ns, 1_000_000_000)


_EMPTY = b'"arrows":[],"cubes":[],"cylinders":[],"triangles":[],"models":[],"metadata":[]'


def _entity(stamp: bytes, ident: str, spheres: bytes = b"", lines: bytes = b"", texts: bytes = b"") -> bytes:
    return (b'{"timestamp":' + stamp + b',"frame_id":"' + FRAME_ID.encode() + b'","id":"' + ident.encode()
            + b'","lifetime":{"sec":0,"nsec":0},"frame_locked":false,' + _EMPTY + b',"spheres":[' + spheres
            + b'],"lines":[' + lines + b'],"texts":[' + texts + b"]}")


def _sphere(obj: str, alpha: bool) -> str:
    cls = schema.object_class(obj)
    r, g, b = COLORS[cls]
    s = SIZES[cls]
    # numbers are printed as integers in hundredths ("1234e-2" is JSON for 12.34): %d is
    # 2.5x faster than %.2f, and the printf is most of the scene's cost
    return ('{"pose":{"position":{"x":%de-2,"y":%de-2,"z":0.3},"orientation":{"x":0,"y":0,"z":0,"w":1}},'
            f'"size":{{"x":{s},"y":{s},"z":{s}}},"color":{{"r":{r},"g":{g},"b":{b},"a":'
            + ("%de-2" if alpha else "1") + "}}")


def _scene_template() -> str:
    """printf template of one cycle's SceneUpdate: 23 noisy spheres (x, y, alpha), 23 accurate (x, y).
    The timestamp is filled in as two integers."""
    stamp = '{"sec":%d,"nsec":%d}'

    def ent(ident, spheres):
        return _entity(b"STAMP", ident, spheres.encode()).decode().replace("STAMP", stamp)
    noisy = ",".join(_sphere(o, True) for o in schema.OBJECTS)
    accurate = ",".join(_sphere(o, False) for o in schema.OBJECTS)
    return '{"deletions":[],"entities":[' + ent("noisy", noisy) + "," + ent("accurate", accurate) + "]}"


def scene_messages(cube_n: np.ndarray, cube_a: np.ndarray, times: list[int]) -> list[bytes]:
    """One SceneUpdate per cycle, each one printf of a fixed template over a row of integers
    (per-object dicts were what made MCAP encoding slow). An unknown noisy object is drawn
    transparent at the centre spot, so that every message has the same shape."""
    rows = cube_n.shape[0]
    k = schema.N_OBJECTS
    known = ~np.isnan(cube_n[:, :, 0])
    alpha = np.clip(1.0 - np.nan_to_num(cube_n[:, :, 2], nan=0.0) / schema.FORGET_COUNT, 0.25, 1.0)
    alpha[:, 0] = 1.0  # the ball's pos_count is not a staleness to fade with
    alpha[~known] = 0.0
    sec, nsec = np.divmod(np.asarray(times, dtype=np.int64), 1_000_000_000)
    args = np.empty((rows, 4 + 3 * k + 2 * k), dtype=np.int64)
    args[:, 0], args[:, 1] = sec, nsec
    cm = lambda v: np.rint(np.asarray(v, dtype=np.float64) * 100.0)  # noqa: E731
    args[:, 2:2 + 3 * k:3] = cm(np.where(known, cube_n[:, :, 0], 0.0))
    args[:, 3:3 + 3 * k:3] = cm(-np.where(known, cube_n[:, :, 1], 0.0))  # y down, as rcssmonitor draws it
    args[:, 4:4 + 3 * k:3] = cm(alpha)
    o = 2 + 3 * k
    args[:, o], args[:, o + 1] = sec, nsec
    args[:, o + 2::2] = cm(cube_a[:, :, 0] + SCENE_OFFSET_X)
    args[:, o + 3::2] = cm(-cube_a[:, :, 1])
    tmpl = _scene_template().encode()
    return [tmpl % tuple(r) for r in args.tolist()]


def world_messages(cube: np.ndarray, cycles: list[int]) -> list[bytes]:
    """One ``ss2d.World`` message per cycle (orjson prints float32 shortest, NaN as null).
    One orjson call per row measured faster than one call for the whole cube cut at the rows."""
    dumps, opt = orjson.dumps, orjson.OPT_SERIALIZE_NUMPY
    return [dumps({"cycle": c, "objects": cube[r]}, option=opt) for r, c in enumerate(cycles)]


def field_message(stamp: bytes) -> bytes:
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
                          "color": white, "colors": [], "indices": []})
        texts.append({"pose": {"position": p(0, -W - 4), "orientation": ident["orientation"]}, "billboard": True,
                      "font_size": 3.0, "scale_invariant": False, "color": white, "text": label})
    lb = b",".join(orjson.dumps(x) for x in lines)
    tb = b",".join(orjson.dumps(x) for x in texts)
    return b'{"deletions":[],"entities":[' + _entity(stamp, "field", lines=lb, texts=tb) + b"]}"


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

    def __init__(self, f, *, chunk_size: int = CHUNK_SIZE, level: int = 1, library: str = ""):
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
        self._write(_MAGIC + _rec("header", _s("") + _s(library)))

    def _write(self, b: bytes) -> None:
        self.f.write(b)
        self.pos += len(b)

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
                self._chunk(parts, index, t0, t1, size)
                parts, index, size, t0 = [], {}, 0, None
        if parts:
            self._chunk(parts, index, t0, t1, size)

    def _chunk(self, parts: list[bytes], index: dict[int, list[int]], t0: int, t1: int, size: int) -> None:
        raw = b"".join(parts)
        comp = self.zstd.compress(raw)
        body = struct.pack("<QQQI", t0, t1, size, zlib.crc32(raw)) + _s("zstd") + struct.pack("<Q", len(comp)) + comp
        chunk_start = self.pos
        self._write(_rec("chunk", body))
        chunk_len = self.pos - chunk_start
        offsets = []
        mi_start = self.pos
        for ch, entries in index.items():
            arr = np.asarray(entries, dtype="<u8").tobytes()
            offsets.append(struct.pack("<HQ", ch, self.pos))
            self._write(_rec("message_index", struct.pack("<HI", ch, len(arr)) + arr))
            self.counts[ch] += len(entries) // 2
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


def write_archive(table: pa.Table, path: str | Path, provenance: dict, *, kickoff_time=None,
                  scene: bool = True) -> dict:
    """Write one game's archive atomically. Returns ``{"path", "bytes", "messages"}`` where
    ``messages`` counts the per-cycle messages of each world topic."""
    path = Path(path)
    cycles = table.column("cycle").to_numpy().astype(np.int64)
    rows = len(cycles)
    base = time_base_ns(kickoff_time, int(cycles[0]) if rows else 0)
    times = (base + cycles * CYCLE_NS).tolist()
    cubes = {w: world_cube(table, w) for w in schema.WORLDS}
    cyc = cycles.tolist()
    worlds = [world_messages(cubes[wd], cyc) for wd in schema.WORLDS]
    with_scene = scene and rows > 0
    # channel ids: 1 /noisy, 2 /accurate, 3 /scene, 4 /field; messages interleaved by cycle
    per_row = [1, 2] + ([3] if with_scene else [])
    streams = worlds + ([scene_messages(cubes["n"], cubes["a"], times)] if with_scene else [])
    k = len(per_row)
    datas: list[bytes] = [b""] * (rows * k)
    for j, msgs in enumerate(streams):
        datas[j::k] = msgs
    chans = per_row * rows
    seqs = [r for r in range(rows) for _ in range(k)]
    tms = [t for t in times for _ in range(k)]
    if with_scene:  # the pitch once, at the first cycle
        datas.insert(0, field_message(_stamp(times[0])))
        chans.insert(0, 4)
        seqs.insert(0, 0)
        tms.insert(0, times[0])
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        w = LeanMcapWriter(f, chunk_size=CHUNK_SIZE, level=ZSTD_LEVEL,
                           library=f"ss2d-denoise {schema.PIPELINE_VERSION}")
        w.schema(1, WORLD_SCHEMA_NAME, "jsonschema", json.dumps(world_json_schema()).encode())
        for cid, wd in ((1, "n"), (2, "a")):
            w.channel(cid, 1, TOPICS[wd], "json", {"world": schema.WORLD_LABELS[wd]})
        if with_scene:
            w.schema(2, SCENE_SCHEMA_NAME, "jsonschema", json.dumps(scene_json_schema()).encode())
            w.channel(3, 2, SCENE_TOPIC, "json")
            w.channel(4, 2, FIELD_TOPIC, "json")
        w.add_messages(chans, seqs, tms, datas)
        w.metadata(PROVENANCE_RECORD, {k: "" if v is None else str(v) for k, v in provenance.items()})
        w.finish()
    return {"path": str(path), "bytes": path.stat().st_size, "messages": rows}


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
    cube ``(rows, 23, 8)`` float32 with NaN for null."""
    cycles, times, objs = [], [], []
    with open(path, "rb") as f:
        for _schema, _channel, message in make_reader(f).iter_messages(topics=[TOPICS[world]]):
            d = orjson.loads(message.data)
            cycles.append(d["cycle"])
            times.append(message.log_time)
            objs.append(d["objects"])
    cube = np.array([[[np.nan if v is None else v for v in o] for o in row] for row in objs], dtype=np.float32)
    return np.array(cycles, dtype=np.int64), np.array(times, dtype=np.int64), cube.reshape(
        len(objs), schema.N_OBJECTS, len(schema.FIELDS))
