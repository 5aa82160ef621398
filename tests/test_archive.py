"""MCAP archive: indexed, zstd chunks, schema from pipeline.schema, one message per cycle and
world, read back equal to the frames; a Foxglove SceneUpdate topic."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader

from pipeline import archive, schema
from pipeline.ingest.gamefile import read_game


def _write(tmp_path, golden_path, **kw):
    gf = read_game(golden_path)
    md = gf.metadata()
    path = tmp_path / "g.mcap"
    res = archive.write_archive(gf.table, path, {"source_name": md["source_name"], "sha256": gf.sha256},
                                kickoff_time=md["kickoff_time"], **kw)
    return gf, path, res


@pytest.mark.parametrize("every,rows", [(1, 400), (2, 399), (3, 400), (archive.SCENE_EVERY, 400)])
def test_round_trip_equals_frames(tmp_path, golden_path, every, rows):
    """World topics: one message per cycle, read back equal to the frames; ``/scene`` every
    ``every`` cycles (the first, then every k-th, a last shorter group included), every
    message in log-time order through the chunk and message indexes."""
    import io

    from mcap.reader import SeekingReader

    gf = read_game(golden_path)
    table = gf.table.slice(0, rows)
    path = tmp_path / "g.mcap"
    md = gf.metadata()
    res = archive.write_archive(table, path, {"source_name": md["source_name"], "sha256": gf.sha256},
                                kickoff_time=md["kickoff_time"], scene_every=every)
    assert res["messages"] == rows
    summ = archive.archive_summary(path)
    n_scene = -(-rows // every)
    assert summ["messages"]["/noisy"] == summ["messages"]["/accurate"] == rows
    assert summ["messages"]["/scene"] == n_scene and summ["messages"]["/field"] == 1
    assert summ["compression"] == ["zstd"] and summ["chunks"] >= 1
    assert summ["provenance"]["sha256"] == gf.sha256
    cycles = table.column("cycle").to_numpy()
    for w in schema.WORLDS:
        c, t, cube = archive.read_world(path, w)
        assert np.array_equal(c, cycles)
        ref = archive.world_cube(table, w)
        assert np.array_equal(np.isnan(cube), np.isnan(ref))
        assert np.array_equal(np.nan_to_num(cube), np.nan_to_num(ref))  # float32 stored exactly
        # log time from the cycle: 100 ms per cycle
        assert np.all(np.diff(t) == np.diff(c) * archive.CYCLE_NS)
    data = path.read_bytes()
    msgs = [(ch.topic, m.log_time, m.sequence) for _s, ch, m in
            SeekingReader(io.BytesIO(data), validate_crcs=True).iter_messages(log_time_order=True)]
    assert len(msgs) == 2 * rows + n_scene + 1
    assert [t for _tp, t, _q in msgs] == sorted(t for _tp, t, _q in msgs)
    scene = [(t, q) for tp, t, q in msgs if tp == archive.SCENE_TOPIC]
    _c, t_world, _cube = archive.read_world(path, "n")
    assert [t for t, _q in scene] == t_world[::every].tolist()
    assert [q for _t, q in scene] == list(range(n_scene))


def _classes_from_file(path):
    """Message classes built from the file's own schema records (as Foxglove does)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    out = {}
    for s in summary.schemas.values():
        assert s.encoding == "protobuf"
        pool = descriptor_pool.DescriptorPool()
        for fd in descriptor_pb2.FileDescriptorSet.FromString(s.data).file:
            pool.Add(fd)
        out[s.name] = message_factory.GetMessageClass(pool.FindMessageTypeByName(s.name))
    return summary, out


def test_schemas_derive_from_pipeline_schema(tmp_path, golden_path):
    gf, path, _ = _write(tmp_path, golden_path)
    summary, classes = _classes_from_file(path)
    world = classes[archive.WORLD_SCHEMA_NAME]
    assert [f.name for f in world.DESCRIPTOR.fields] == ["cycle"] + list(schema.FIELDS)
    assert {c.message_encoding for c in summary.channels.values()} == {"protobuf"}
    # the numpy encoding is the message the protobuf runtime decodes: same values, object order
    with open(path, "rb") as f:
        _s, _c, m = next(iter(make_reader(f).iter_messages(topics=["/accurate"])))
    msg = world.FromString(m.data)
    assert msg.cycle == gf.table.column("cycle")[0].as_py()
    assert len(msg.x) == schema.N_OBJECTS
    for i, o in enumerate(schema.OBJECTS):
        for f in schema.FIELDS:
            want = gf.table.column(f"a_{o}_{f}")[0].as_py()
            assert getattr(msg, f)[i] == np.float32(want), (o, f)
    # and the runtime's own encoding of it decodes to the same cube (the general decoder path)
    c, cube = archive.decode_worlds([msg.SerializeToString(deterministic=True), m.data])
    assert np.array_equal(cube[0], cube[1]) and c[0] == c[1] == msg.cycle


def test_scene_messages_are_scene_updates(tmp_path, golden_path):
    gf, path, _ = _write(tmp_path, golden_path, scene_every=1)
    _summary, classes = _classes_from_file(path)
    scene = classes[archive.SCENE_SCHEMA_NAME]
    with open(path, "rb") as f:
        msgs = [(m.log_time, scene.FromString(m.data)) for _s, _c, m in
                make_reader(f).iter_messages(topics=[archive.SCENE_TOPIC, archive.FIELD_TOPIC])]
    field = [d for _t, d in msgs if d.entities[0].id == "field"]
    assert len(field) == 1 and len(field[0].entities[0].lines) == 10 and len(field[0].entities[0].texts) == 2
    cube_n = archive.world_cube(gf.table, "n")
    frames = [(t, d) for t, d in msgs if d.entities[0].id != "field"]
    assert len(frames) == gf.table.num_rows
    for r in (0, 1, 2, 3, 7, len(frames) // 2, len(frames) - 1):  # rows of each timestamp varint length
        log_time, d = frames[r]
        noisy, accurate = d.entities
        assert (noisy.id, accurate.id) == ("noisy", "accurate")
        assert noisy.frame_id == accurate.frame_id == archive.FRAME_ID
        assert len(noisy.spheres) == len(accurate.spheres) == schema.N_OBJECTS
        for e in (noisy, accurate):
            assert e.timestamp.seconds * 10**9 + e.timestamp.nanos == log_time
            assert e.HasField("lifetime") and e.lifetime.seconds == e.lifetime.nanos == 0
        # the accurate pitch is drawn to the right of the noisy one, y down
        for i, o in enumerate(schema.OBJECTS):
            pos = accurate.spheres[i].pose.position
            assert pos.x == np.float64(np.float32(gf.table.column(f"a_{o}_x")[r].as_py())) + archive.SCENE_OFFSET_X
            assert pos.y == -np.float64(np.float32(gf.table.column(f"a_{o}_y")[r].as_py()))
            assert accurate.spheres[i].pose.orientation.w == 1.0 and accurate.spheres[i].color.a == 1.0
            sp = noisy.spheres[i]
            if np.isnan(cube_n[r, i, 0]):
                assert sp.color.a == 0.0
            else:
                # every double exactly what was meant (a float32 written into a double's slot
                # once gave alpha 1.0000002 here, which Python readers took without a word)
                want = 1.0 if i == 0 else min(1.0, max(0.25, 1.0 - float(cube_n[r, i, 2]) / schema.FORGET_COUNT))
                assert sp.pose.position.x == np.float64(cube_n[r, i, 0]) and sp.color.a == want
                assert sp.pose.position.y == -np.float64(cube_n[r, i, 1])
    # teammates blue, opponents red
    accurate = frames[0][1].entities[1]
    assert accurate.spheres[1].color.b > accurate.spheres[1].color.r
    assert accurate.spheres[12].color.r > accurate.spheres[12].color.b
    # the module's own scene_messages gives the same bytes as the archive's rows
    times = [t for t, _d in frames[:5]]
    own = archive.scene_messages(cube_n[:5], archive.world_cube(gf.table, "a")[:5], times)
    assert [scene.FromString(b) for b in own] == [d for _t, d in frames[:5]]


def test_scene_bytes_parse_as_foxgloves_own_scene_update(tmp_path, golden_path):
    """The packer's ``/scene`` bytes, parsed with Foxglove's own ``SceneUpdate`` class
    (``foxglove_schemas_protobuf``), equal a message built field by field with those classes;
    the file's scene schema record is Foxglove's descriptor set."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from google.protobuf import descriptor_pb2

    gf, path, _ = _write(tmp_path, golden_path, scene_every=1)
    with open(path, "rb") as f:
        reader = make_reader(f)
        record = next(s for s in reader.get_summary().schemas.values() if s.name == archive.SCENE_SCHEMA_NAME)
        msgs = [m for _s, _c, m in reader.iter_messages(topics=[archive.SCENE_TOPIC])]
    names = [fd.name for fd in descriptor_pb2.FileDescriptorSet.FromString(record.data).file]
    assert names[-1] == "foxglove/SceneUpdate.proto" and "google/protobuf/timestamp.proto" in names
    cube_n, cube_a = archive.world_cube(gf.table, "n"), archive.world_cube(gf.table, "a")
    classes = [schema.object_class(o) for o in schema.OBJECTS]
    unknown = np.flatnonzero(np.isnan(cube_n[:, :, 0]).any(axis=1))
    assert len(unknown)  # rows with an object the observer does not know: drawn transparent
    for r in sorted({0, 1, 5, len(msgs) - 1, int(unknown[0]), int(unknown[-1])}):
        m = msgs[r]
        sec, nsec = divmod(m.log_time, 10**9)
        want = SceneUpdate()
        for ident, cube, dx in (("noisy", cube_n, 0.0), ("accurate", cube_a, archive.SCENE_OFFSET_X)):
            e = want.entities.add(frame_id=archive.FRAME_ID, id=ident)
            e.timestamp.seconds, e.timestamp.nanos = sec, nsec
            e.lifetime.SetInParent()
            for i, cls in enumerate(classes):
                x, y, pos_count = (float(v) for v in cube[r, i, :3])
                known = not np.isnan(x)
                if ident == "noisy":
                    alpha = (1.0 if i == 0 else min(1.0, max(0.25, 1.0 - pos_count / schema.FORGET_COUNT))) \
                        if known else 0.0
                else:
                    alpha = 1.0
                sp = e.spheres.add()
                sp.pose.position.x = x + dx if known else 0.0
                sp.pose.position.y = -y if known else -0.0  # the packer negates the centre spot's 0
                sp.pose.orientation.w = 1.0
                sp.size.x = sp.size.y = sp.size.z = archive.SIZES[cls]
                sp.color.r, sp.color.g, sp.color.b = archive.COLORS[cls]
                sp.color.a = alpha
        got = SceneUpdate.FromString(m.data)
        assert got == want, r
        # and Foxglove's own encoding of it is the same message again
        assert SceneUpdate.FromString(want.SerializeToString()) == got


def test_without_scene(tmp_path, golden_path):
    gf, path, _ = _write(tmp_path, golden_path, scene=False)
    assert set(archive.archive_summary(path)["messages"]) == {"/noisy", "/accurate"}


def test_file_structure_is_valid_mcap(tmp_path, golden_path):
    """Every record parses with CRC checks, linearly (no index) and through the summary."""
    import io
    from collections import Counter

    from mcap.reader import NonSeekingReader, SeekingReader
    from mcap.stream_reader import StreamReader

    gf, path, _ = _write(tmp_path, golden_path, scene_every=1)
    data = path.read_bytes()
    kinds = Counter(type(r).__name__ for r in StreamReader(io.BytesIO(data), validate_crcs=True).records)
    assert kinds["Header"] == kinds["Footer"] == kinds["DataEnd"] == kinds["Statistics"] == 1
    assert kinds["ChunkIndex"] >= 1 and kinds["MessageIndex"] >= kinds["ChunkIndex"]
    assert kinds["Message"] == 3 * gf.table.num_rows + 1
    assert kinds["Metadata"] == kinds["MetadataIndex"] == 1 and kinds["SummaryOffset"] == 5
    n = gf.table.num_rows
    assert sum(1 for _ in NonSeekingReader(io.BytesIO(data), validate_crcs=True).iter_messages()) == 3 * n + 1
    stats = SeekingReader(io.BytesIO(data), validate_crcs=True).get_summary().statistics
    assert stats.message_count == 3 * n + 1 and stats.chunk_count == kinds["ChunkIndex"]
    # time-ranged reads use the chunk indexes
    t_mid = archive.read_world(path, "n")[1][n // 2]
    got = sum(1 for _ in SeekingReader(io.BytesIO(data)).iter_messages(topics=["/noisy"], log_time_order=True,
                                                                          start_time=int(t_mid)))
    assert got == n - n // 2


def test_every_row_size_decodes(tmp_path, golden_path):
    """Timestamp varints are padded to the game's widest (nanoseconds 0 take 5 bytes, like
    900 000 000): every scene message has one size and still decodes to its own timestamp,
    with and without a kick-off time; an empty and a one-row table write valid files."""
    gf = read_game(golden_path)
    path = tmp_path / "t0.mcap"
    archive.write_archive(gf.table, path, {}, kickoff_time=None, scene_every=1)
    _summary, classes = _classes_from_file(path)
    scene = classes[archive.SCENE_SCHEMA_NAME]
    sizes, nanos = set(), set()
    with open(path, "rb") as f:
        for _s, _c, m in make_reader(f).iter_messages(topics=[archive.SCENE_TOPIC]):
            sizes.add(len(m.data))
            e = scene.FromString(m.data).entities[0]
            assert e.timestamp.seconds * 10**9 + e.timestamp.nanos == m.log_time
            nanos.add(e.timestamp.nanos)
    assert len(sizes) == 1 and 0 in nanos and max(nanos) >= 2**28  # 1-byte values padded to 5
    c, t, cube = archive.read_world(path, "a")
    assert np.array_equal(cube, archive.world_cube(gf.table, "a"))
    for rows in (0, 1):
        p = tmp_path / f"r{rows}.mcap"
        archive.write_archive(gf.table.slice(0, rows), p, {}, kickoff_time=None)
        assert archive.archive_summary(p)["messages"].get("/noisy", 0) == rows
        assert len(archive.read_world(p, "n")[0]) == rows


def test_write_archive_refuses_what_it_cannot_write(tmp_path, golden_path):
    import pyarrow as pa

    gf = read_game(golden_path)
    with pytest.raises(ValueError, match="scene_every"):
        archive.write_archive(gf.table, tmp_path / "a.mcap", {}, scene_every=0)
    swapped = pa.concat_tables([gf.table.slice(1, 1), gf.table.slice(0, 1), gf.table.slice(2)])
    with pytest.raises(ValueError, match="increasing cycles"):
        archive.write_archive(swapped, tmp_path / "b.mcap", {})
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_cli_scene_every_must_be_positive(capsys):
    from cli.main import main

    with pytest.raises(SystemExit) as e:
        main(["ingest", "somewhere", "--scene-every", "0"])
    assert e.value.code == 2 and "must be an integer from 1" in capsys.readouterr().err


def test_read_world_refuses_json_archives(tmp_path):
    """Archives from before the protobuf encoding (JSON messages) are not read as if they
    were protobuf: the error names the file and says how to rewrite it."""
    from mcap.writer import Writer

    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("ss2d.World", "jsonschema", b"{}")
        cid = w.register_channel(archive.TOPICS["n"], "json", sid)
        w.add_message(cid, log_time=0, publish_time=0, data=b'{"cycle": 1, "objects": []}')
        w.finish()
    with pytest.raises(ValueError, match="old.mcap.*json messages.*ingest its batch again"):
        archive.read_world(path, "n")
