"""The MCAP archive of one game: replayable in Foxglove, readable back into frames.

One file per game (``warehouse/archive/batch_id=B/<game_id>.mcap``), indexed, with
zstd-compressed chunks and these channels (protobuf messages; the schema records are
``FileDescriptorSet``s: ``ss2d.World`` built from ``pipeline.schema``, ``foxglove.SceneUpdate``
from Foxglove's own ``foxglove_schemas_protobuf``):

``/noisy``, ``/accurate``
    one ``ss2d.World`` message per row (cycle) of the file (``archive.world``): the
    compact, lossless copy (the frames are float32 and the counts small integers), 757
    bytes a message.
``/scene``
    one ``foxglove.SceneUpdate`` every ``SCENE_EVERY`` rows (``scene_every``): the noisy world
    on the left pitch, the accurate world on the right one (``archive.scene``).
``/field``
    one ``foxglove.SceneUpdate`` at the first cycle: both pitches' lines and labels.

Log time is the cycle: ``log_time = base + cycle * 100 ms`` where ``base`` is the file
name's kick-off time minus the first cycle (0 when the name carries no time). A metadata
record ``ss2d.provenance`` carries the same provenance as the Parquet partition.

The package: ``schemas`` (descriptor sets, message classes), ``protowire`` (protobuf records
for many rows at once with numpy), ``world`` and ``scene`` (the messages), ``mcap_writer``
(the records of the file); this module lays a game out and reads it back.

Examples
--------
>>> [f.name for f in message_class(WORLD_SCHEMA_NAME).DESCRIPTOR.fields][:4]
['cycle', 'x', 'y', 'pos_count']
>>> len(world_messages(np.zeros((1, schema.N_OBJECTS, len(schema.FIELDS)), np.float32), [7])[0])
757
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pyarrow as pa
from mcap.reader import make_reader

from pipeline import schema
from pipeline.archive import protowire
from pipeline.archive.mcap_writer import (CHUNK_SIZE, COMPRESSION, MCAP_MAGIC, MESSAGE_HEAD, ZSTD_LEVEL,
                                          LeanMcapWriter, Op, message_header_parts)
from pipeline.archive.scene import (COLORS, FRAME_ID, SCENE_OFFSET_X, SIZES, field_message, scene_messages,
                                    scene_parts, stamp_widths)
from pipeline.archive.schemas import (DESCRIPTORS, ENCODING, SCENE_SCHEMA_NAME, WORLD_SCHEMA_NAME, message_class,
                                      scene_descriptor, world_descriptor)
from pipeline.archive.world import WORLD_BYTES, decode_worlds, world_cube, world_messages, world_parts
from pipeline.atomic import atomic_path

__all__ = [
    "CHANNEL_IDS", "CHUNK_SIZE", "COLORS", "COMPRESSION", "CYCLE_NS", "DESCRIPTORS", "ENCODING", "FIELD_TOPIC",
    "FRAME_ID", "MCAP_MAGIC", "Op", "PROVENANCE_RECORD", "SCENE_EVERY", "SCENE_OFFSET_X", "SCENE_SCHEMA_NAME",
    "SCENE_TOPIC", "SCHEMA_IDS", "SIZES", "TOPICS", "WORLD_SCHEMA_NAME", "ZSTD_LEVEL", "LeanMcapWriter",
    "archive_summary", "channels", "decode_worlds", "field_message", "message_class", "read_world",
    "scene_descriptor", "scene_messages", "time_base_ns", "world_cube", "world_descriptor", "world_messages",
    "write_archive",
]

CYCLE_NS = 100_000_000  # one rcssserver cycle is 100 ms
TOPICS = {"n": "/noisy", "a": "/accurate"}
SCENE_TOPIC = "/scene"
FIELD_TOPIC = "/field"
PROVENANCE_RECORD = "ss2d.provenance"
#: MCAP ids of the schema and channel records the archive writes (a reader goes by topic and
#: schema name; the ids only tie the file's records together)
SCHEMA_IDS = {WORLD_SCHEMA_NAME: 1, SCENE_SCHEMA_NAME: 2}
CHANNEL_IDS = {TOPICS["n"]: 1, TOPICS["a"]: 2, SCENE_TOPIC: 3, FIELD_TOPIC: 4}
#: ``/scene`` has a message every SCENE_EVERY rows of a file (5 Hz while play runs: a row is
#: a play-on cycle, 100 ms): the scene is three quarters of
#: an archive's bytes, and at every cycle it costs ~0.2x the plain parse's CPU more
#: (docs/performance.md, "Ingest"). ``scene_every=1`` (``ss2d ingest --scene-every 1``, the
#: flow's parameter) gives a scene per cycle; the world topics always have one.
SCENE_EVERY = 2


def time_base_ns(kickoff_time: str | dt.datetime | None, first_cycle: int) -> int:
    """Log time of cycle 0: the kick-off time of the file name (taken as UTC) minus the first cycle."""
    if not kickoff_time:
        return 0
    t = dt.datetime.fromisoformat(kickoff_time) if isinstance(kickoff_time, str) else kickoff_time
    ns = int(t.replace(tzinfo=dt.timezone.utc).timestamp()) * 1_000_000_000
    return max(0, ns - first_cycle * CYCLE_NS)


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
    scene_channel = CHANNEL_IDS[SCENE_TOPIC]

    def group(idxs: list[slice]) -> tuple[list, list]:
        """Parts and slots of rows whose j-th cycles are ``idxs[j]`` (slices: views, not copies,
        of the cubes)."""
        parts, slots, off = [], [], 0
        for j, idx in enumerate(idxs):
            for w in schema.WORLDS:
                ch = CHANNEL_IDS[TOPICS[w]]
                parts += message_header_parts(ch, WORLD_BYTES, seq[idx], times[idx]) + world_parts(cubes[w][idx],
                                                                                                   cycles[idx])
                slots.append((ch, off, times[idx]))
                off += MESSAGE_HEAD.size + WORLD_BYTES
            if j == 0 and with_scene:
                sp = scene_parts(cubes["n"][idx], cubes["a"][idx], sec[idx], nsec[idx], *widths)
                parts += message_header_parts(scene_channel, protowire.size(sp), seq[idx] // k, times[idx]) + sp
                slots.append((scene_channel, off, times[idx]))
                off += MESSAGE_HEAD.size + protowire.size(sp)
        return parts, slots

    full = rows // k
    kinds = [group([slice(j, full * k, k) for j in range(k)])] if full else []
    if rows > full * k:
        kinds.append(group([slice(full * k + j, full * k + j + 1) for j in range(rows - full * k)]))
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        w = LeanMcapWriter(f, chunk_size=CHUNK_SIZE, level=ZSTD_LEVEL,
                           library=f"ss2d-denoise {schema.PIPELINE_VERSION}")
        _records(w, with_scene=with_scene, every=k)
        if with_scene:
            # the pitch once, at the first cycle, in a chunk of its own
            w.add_messages([CHANNEL_IDS[FIELD_TOPIC]], [0], [int(times[0])], [field_message(int(times[0]))])
        # one chunk's rows at a time: each ~1 MB block is built, compressed and checksummed
        # while it is in cache, and no array of the whole game's records is ever made
        for parts, slots in kinds:
            packer = protowire.Packer(parts)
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


def channels(*, scene: bool = True, every: int = SCENE_EVERY) -> list[tuple[int, str, str, dict[str, str]]]:
    """``(channel id, topic, schema name, metadata)`` of each channel an archive has."""
    out = [(CHANNEL_IDS[TOPICS[w]], TOPICS[w], WORLD_SCHEMA_NAME, {"world": schema.WORLD_LABELS[w]})
           for w in schema.WORLDS]
    if scene:
        out += [(CHANNEL_IDS[SCENE_TOPIC], SCENE_TOPIC, SCENE_SCHEMA_NAME, {"every_rows": str(every)}),
                (CHANNEL_IDS[FIELD_TOPIC], FIELD_TOPIC, SCENE_SCHEMA_NAME, {})]
    return out


def _records(w: LeanMcapWriter, *, with_scene: bool, every: int) -> None:
    """The schema and channel records of an archive, each schema just before its first channel."""
    written: set[str] = set()
    for cid, topic, schema_name, metadata in channels(scene=with_scene, every=every):
        if schema_name not in written:
            w.schema(SCHEMA_IDS[schema_name], schema_name, ENCODING, DESCRIPTORS[schema_name]())
            written.add(schema_name)
        w.channel(cid, SCHEMA_IDS[schema_name], topic, ENCODING, metadata or None)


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
    times, datas = [], []
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(topics=[TOPICS[world]]):
            if channel.message_encoding != ENCODING:
                raise ValueError(f"{path}: {channel.topic} holds {channel.message_encoding} messages (an archive "
                                 "from before the protobuf encoding): ingest its batch again to rewrite it")
            times.append(message.log_time)
            datas.append(message.data)
    cycles, cube = decode_worlds(datas)
    return cycles, np.array(times, dtype=np.int64), cube
