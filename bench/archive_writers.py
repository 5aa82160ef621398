"""Benchmark: the archive's hand-written parts against the maintained ones, on the same game
in the same run (maintained parts over copies).

    python bench/archive_writers.py [GAME.csv] [--repeat 7] [--scene-every K]

Without a file, game 0 of ``ss2d simulate``'s batch 0 (a full match) is made in memory.

Writers, given the same message bytes (the archive's ``/noisy``, ``/accurate``, ``/scene`` and
``/field`` messages, in log-time order), the same schemas, channels, metadata and 1 MB
chunks with zstd:

(a) ``pipeline.archive.LeanMcapWriter.add_messages`` (ours),
(b) ``foxglove.open_mcap`` / ``MCAPWriter`` of foxglove-sdk (Rust; one Python call a message),
(c) the ``mcap`` library's ``Writer`` (Python).

A writer's CPU includes the CRC-32 of the file the manifest records (the lean writer keeps it
as it writes; for the others the finished file is read back). foxglove-sdk takes zstd levels
from 1 up and the ``mcap`` library compresses at zstd's default (3), while the archive uses
-3: (a) runs at the archive's level and at 1, and ratios are given to both. Also
``write_archive`` itself (encoding and writing in bulk, what ingest runs).

Encoders, for the same messages: ``protowire``'s packer (``world_messages``,
``scene_messages``) against protobuf message objects (``ss2d.World`` from the archive's
descriptor, ``foxglove_schemas_protobuf.SceneUpdate_pb2.SceneUpdate``) and
``SerializeToString``; both decode to equal messages (checked).

Every variant runs once per round, rounds interleaved (the machine is shared): the figure is
the median CPU over the rounds, its ratio to (a), and the bytes written. Every file written is
checked: read back with the ``mcap`` library (CRCs on), ``pipeline.ingest.integrity.check`` (size,
magic, CRC-32), and ``read_world`` equal to the frames.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from pipeline import archive, schema  # noqa: E402
from pipeline.ingest import integrity  # noqa: E402


def load_game(path: Path | None):
    """The game's table and metadata: from a CSV file, or simulated in memory."""
    from pipeline.ingest.gamefile import read_game, read_game_bytes

    if path is not None:
        gf = read_game(path)
    else:
        from pipeline.simulate.game import simulate_game

        f = simulate_game(0, 0, None)["files"][0]
        gf = read_game_bytes(f["data"], f["name"])
    if gf.table is None:
        raise SystemExit(f"{path}: not a valid game file")
    return gf.table, gf.metadata()


class Game:
    """The archive's messages of one game, as per-message bytes in log-time order."""

    def __init__(self, table, kickoff_time, every: int):
        self.table, self.every = table, every
        self.cycles = table.column("cycle").to_numpy().astype(np.int64)
        base = archive.time_base_ns(kickoff_time, int(self.cycles[0]))
        self.times = base + self.cycles * archive.CYCLE_NS
        self.cubes = {w: archive.world_cube(table, w) for w in schema.WORLDS}
        self.worlds, self.scenes = encode_packer(self)
        self.field = archive.field_message(int(self.times[0]))
        ch = archive.CHANNEL_IDS
        out = [(ch[archive.FIELD_TOPIC], 0, int(self.times[0]), self.field)]
        for i, t in enumerate(self.times.tolist()):
            for w in schema.WORLDS:
                out.append((ch[archive.TOPICS[w]], i, t, self.worlds[w][i]))
            if i % every == 0:
                out.append((ch[archive.SCENE_TOPIC], i // every, t, self.scenes[i // every]))
        self.messages = out
        self.channels, self.sequences, self.log_times, self.datas = (list(c) for c in zip(*out))

    def topics(self) -> dict[int, tuple[str, str, dict]]:
        """channel id -> (topic, schema name, metadata), as ``write_archive`` writes them."""
        return {cid: (topic, sname, meta) for cid, topic, sname, meta in archive.channels(every=self.every)}


DESCRIPTORS = archive.DESCRIPTORS
LIBRARY = f"ss2d-denoise {schema.PIPELINE_VERSION}"


# ------------------------------------------------------------------------------- encoders

def encode_packer(g: Game, cubes: dict | None = None) -> tuple[dict[str, list[bytes]], list[bytes]]:
    cubes = g.cubes if cubes is None else cubes
    worlds = {w: archive.world_messages(cubes[w], g.cycles) for w in schema.WORLDS}
    k = g.every
    scenes = archive.scene_messages(cubes["n"][::k], cubes["a"][::k], g.times[::k])
    return worlds, scenes


def encode_objects(g: Game) -> tuple[dict[str, list[bytes]], list[bytes]]:
    """The same messages built as protobuf objects, field by field, and serialized."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    World = archive.message_class(archive.WORLD_SCHEMA_NAME)
    worlds = {}
    for w in schema.WORLDS:
        cube = g.cubes[w]
        out = []
        for i, c in enumerate(g.cycles.tolist()):
            m = World(cycle=c)
            for j, f in enumerate(schema.FIELDS):
                getattr(m, f).extend(cube[i, :, j].tolist())
            out.append(m.SerializeToString())
        worlds[w] = out
    classes = [schema.object_class(o) for o in schema.OBJECTS]
    forget = schema.FORGET_COUNT
    scenes = []
    for i in range(0, len(g.cycles), g.every):
        sec, nsec = divmod(int(g.times[i]), 1_000_000_000)
        m = SceneUpdate()
        for ident, cube, dx in (("noisy", g.cubes["n"], 0.0), ("accurate", g.cubes["a"], archive.SCENE_OFFSET_X)):
            e = m.entities.add(frame_id=archive.FRAME_ID, id=ident)
            e.timestamp.seconds, e.timestamp.nanos = sec, nsec
            e.lifetime.SetInParent()
            rows = cube[i, :, :3].tolist()
            for o, cls in enumerate(classes):
                x, y, pc = rows[o]
                known = x == x
                if ident == "noisy":
                    alpha = (1.0 if o == 0 else min(1.0, max(0.25, 1.0 - pc / forget))) if known else 0.0
                else:
                    alpha = 1.0
                sp = e.spheres.add()
                p = sp.pose.position
                p.x, p.y = (x + dx, -y) if known else (0.0, -0.0)  # as the packer: y = -0.0
                sp.pose.orientation.w = 1.0
                s = archive.SIZES[cls]
                sp.size.x = sp.size.y = sp.size.z = s
                sp.color.r, sp.color.g, sp.color.b = archive.COLORS[cls]
                sp.color.a = alpha
        scenes.append(m.SerializeToString())
    return worlds, scenes


def same_messages(g: Game, a, b) -> bool:
    """Two encodings of the game decode to equal messages (sampled rows)."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    World = archive.message_class(archive.WORLD_SCHEMA_NAME)
    n = len(a[1])
    rows = sorted({0, 1, n // 2, n - 1})
    ok = all(SceneUpdate.FromString(a[1][r]) == SceneUpdate.FromString(b[1][r]) for r in rows)
    for w in schema.WORLDS:
        ca, cb = archive.decode_worlds(a[0][w])[1], archive.decode_worlds(b[0][w])[1]
        ok &= np.array_equal(np.isnan(ca), np.isnan(cb)) and np.array_equal(np.nan_to_num(ca), np.nan_to_num(cb))
        ok &= World.FromString(a[0][w][0]) == World.FromString(b[0][w][0])
    return bool(ok)


# -------------------------------------------------------------------------------- writers

def write_lean(g: Game, path: Path, level: int) -> int:
    with open(path, "wb") as f:
        w = archive.LeanMcapWriter(f, chunk_size=archive.CHUNK_SIZE, level=level, library=LIBRARY)
        for name, sid in archive.SCHEMA_IDS.items():
            w.schema(sid, name, archive.ENCODING, DESCRIPTORS[name]())
        for cid, (topic, sname, meta) in g.topics().items():
            w.channel(cid, archive.SCHEMA_IDS[sname], topic, archive.ENCODING, meta)
        w.add_messages(g.channels, g.sequences, g.log_times, g.datas)
        w.metadata(archive.PROVENANCE_RECORD, {"bench": "lean"})
        w.finish()
    return w.crc


def write_foxglove(g: Game, path: Path, level: int, datas: list[bytes] | None = None) -> int:
    import foxglove
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    ctx = foxglove.Context()
    opts = MCAPWriteOptions(compression=MCAPCompression.Zstd, chunk_size=archive.CHUNK_SIZE,
                            compression_level=level, compression_threads=0, profile="")
    w = foxglove.open_mcap(path, allow_overwrite=True, context=ctx, writer_options=opts)
    schemas = {name: foxglove.Schema(name=name, encoding=archive.ENCODING, data=DESCRIPTORS[name]())
               for name in archive.SCHEMA_IDS}
    logs = {cid: foxglove.Channel(topic, schema=schemas[sname], message_encoding=archive.ENCODING, context=ctx,
                                  metadata=meta).base.log
            for cid, (topic, sname, meta) in g.topics().items()}
    for ch, t, d in zip(g.channels, g.log_times, g.datas if datas is None else datas):
        logs[ch](d, t)
    w.write_metadata(archive.PROVENANCE_RECORD, {"bench": "foxglove"})
    w.close()
    return integrity.crc32_file(path)


def write_mcap_library(g: Game, path: Path, level: int) -> int:
    from mcap.writer import CompressionType, Writer

    del level  # the library compresses at zstd's default level
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=archive.CHUNK_SIZE, compression=CompressionType.ZSTD)
        w.start(library=LIBRARY)
        sids = {name: w.register_schema(name, archive.ENCODING, DESCRIPTORS[name]()) for name in archive.SCHEMA_IDS}
        cids = {cid: w.register_channel(topic, archive.ENCODING, sids[sname], meta)
                for cid, (topic, sname, meta) in g.topics().items()}
        add = w.add_message
        for ch, seq, t, d in g.messages:
            add(cids[ch], log_time=t, data=d, publish_time=t, sequence=seq)
        w.add_metadata(archive.PROVENANCE_RECORD, {"bench": "mcap"})
        w.finish()
    return integrity.crc32_file(path)


def write_archive_bulk(g: Game, path: Path, level: int) -> int:
    del level
    return archive.write_archive(g.table, path, {"bench": "write_archive"}, scene_every=g.every,
                                 kickoff_time=None)["crc32"]


def write_foxglove_encoding(g: Game, path: Path, level: int) -> int:
    """What ``write_archive`` would be on foxglove-sdk: the packer's per-message bytes, then
    one ``log`` a message (from the table, and atomically, as ``write_archive``)."""
    worlds, scenes = encode_packer(g, {w: archive.world_cube(g.table, w) for w in schema.WORLDS})
    datas, k = [archive.field_message(int(g.times[0]))], g.every
    for i in range(len(g.cycles)):
        datas += [worlds[w][i] for w in schema.WORLDS]
        if i % k == 0:
            datas.append(scenes[i // k])
    from pipeline.atomic import atomic_path

    with atomic_path(path) as tmp:
        return write_foxglove(g, tmp, level, datas)


def check_file(g: Game, path: Path, crc: int, *, bulk: bool) -> str:
    """Empty when the file reads back whole; else what is wrong."""
    from mcap.reader import SeekingReader

    want = len(g.messages)
    with open(path, "rb") as f:
        n = sum(1 for _ in SeekingReader(f, validate_crcs=True).iter_messages())
    problems = [] if n == want else [f"{n} messages, not {want}"]
    bad = integrity.check(path, "mcap", path.stat().st_size, crc32=crc, full=True)
    if bad:
        problems.append(bad)
    c, _t, cube = archive.read_world(path, "a")
    ref = g.cubes["a"]
    if not (np.array_equal(c, g.cycles) and np.array_equal(np.nan_to_num(cube), np.nan_to_num(ref))):
        problems.append("read_world differs from the frames")
    if not bulk:
        with open(path, "rb") as f:
            seqs = [m.sequence for _s, ch, m in SeekingReader(f).iter_messages(topics=[archive.SCENE_TOPIC])]
        if seqs[:2] != [0, 1]:
            problems.append(f"/scene sequences start {seqs[:2]} (the archive's start at 0)")
    return "; ".join(problems)


def descriptor_cost() -> tuple[float, int]:
    """CPU-ms of the first ``scene_descriptor()`` in a fresh process (importing Foxglove's
    schema modules included; cached after it) and the bytes of the schema record."""
    import subprocess

    code = ("import time; from pipeline import archive; t = time.process_time(); d = archive.scene_descriptor(); "
            "print((time.process_time() - t) * 1e3, len(d))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parent.parent).stdout.split()
    return float(out[0]), int(out[1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("game", nargs="?", type=Path, help="a game CSV file (default: a simulated full match)")
    ap.add_argument("--repeat", type=int, default=7, help="interleaved rounds (median reported)")
    ap.add_argument("--scene-every", type=int, default=archive.SCENE_EVERY)
    ap.add_argument("--encode-repeat", type=int, default=3, help="rounds of the encoder comparison")
    args = ap.parse_args(argv)

    table, md = load_game(args.game)
    g = Game(table, md.get("kickoff_time"), args.scene_every)
    print(f"game: {args.game.name if args.game else 'simulated (seed 0, game 0)'}, {len(g.cycles)} rows, "
          f"{len(g.messages)} messages, {sum(map(len, g.datas)) / 1e6:.2f} MB of message bytes; "
          f"scene every {g.every}, chunks {archive.CHUNK_SIZE >> 10} KiB")

    lvl = archive.ZSTD_LEVEL
    variants = {
        f"(a) lean writer, zstd {lvl} (the archive's level)": (write_lean, lvl, False),
        "(a1) lean writer, zstd 1": (write_lean, 1, False),
        "(b) foxglove-sdk MCAPWriter, zstd 1 (its lowest)": (write_foxglove, 1, False),
        "(c) mcap library Writer, zstd 3 (its fixed level)": (write_mcap_library, 3, False),
        f"write_archive (encode + lean add_rows, zstd {lvl})": (write_archive_bulk, lvl, True),
        "encode + foxglove-sdk MCAPWriter, zstd 1": (write_foxglove_encoding, 1, False),
    }
    cpu: dict[str, list[float]] = {k: [] for k in variants}
    size: dict[str, int] = {}
    problems: dict[str, str] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeat):
            names = list(variants)
            names = names[r % len(names):] + names[:r % len(names)]  # rotate the order each round
            for name in names:
                fn, level, bulk = variants[name]
                path = Path(tmp) / f"{names.index(name)}.mcap"
                path.unlink(missing_ok=True)
                c0 = time.process_time()
                crc = fn(g, path, level)
                cpu[name].append(time.process_time() - c0)
                size[name] = path.stat().st_size
                if r == 0:
                    problems[name] = check_file(g, path, crc, bulk=bulk)

    med = {k: statistics.median(v) for k, v in cpu.items()}
    base, base1 = med[next(iter(variants))], med["(a1) lean writer, zstd 1"]
    print(f"\nwriters: CPU-s per game, median of {args.repeat} interleaved rounds (all threads of the process)")
    print(f"{'variant':<54} {'CPU-s':>7} {'x (a)':>6} {'x (a1)':>6} {'MB':>6}  check")
    for k in variants:
        print(f"{k:<54} {med[k]:7.4f} {med[k] / base:6.2f} {med[k] / base1:6.2f} {size[k] / 1e6:6.2f}  "
              f"{problems[k] or 'ok'}")

    enc = {"packer (protowire: world_messages, scene_messages)": encode_packer,
           "protobuf objects + SerializeToString": encode_objects}
    ecpu: dict[str, list[float]] = {k: [] for k in enc}
    outs = {}
    for r in range(args.encode_repeat):
        for k in (list(enc) if r % 2 == 0 else list(enc)[::-1]):
            c0 = time.process_time()
            outs[k] = enc[k](g)
            ecpu[k].append(time.process_time() - c0)
    emed = {k: statistics.median(v) for k, v in ecpu.items()}
    first = next(iter(enc))
    same = same_messages(g, *outs.values())
    print(f"\nencoding the game's {len(g.datas) - 1} world and scene messages: CPU-s, median of "
          f"{args.encode_repeat} interleaved rounds; same messages: {same}")
    for k in enc:
        print(f"{k:<54} {emed[k]:7.4f} {emed[k] / emed[first]:6.1f}x")
    ms, nbytes = descriptor_cost()
    print(f"\nfoxglove.SceneUpdate schema record from foxglove_schemas_protobuf: {nbytes} bytes (twice a file: "
          f"data and summary sections), first build {ms:.1f} CPU-ms a process (then cached)")


if __name__ == "__main__":
    main()
