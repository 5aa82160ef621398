"""MCAP archive: indexed, zstd chunks, schema from pipeline.schema, one message per cycle and
world, read back equal to the frames; a Foxglove SceneUpdate topic."""

from __future__ import annotations

import json

import numpy as np
import orjson
from mcap.reader import make_reader

from pipeline import archive, schema
from pipeline.gamefile import read_game


def _write(tmp_path, golden_path, **kw):
    gf = read_game(golden_path)
    md = gf.metadata()
    path = tmp_path / "g.mcap"
    res = archive.write_archive(gf.table, path, {"source_name": md["source_name"], "sha256": gf.sha256},
                                kickoff_time=md["kickoff_time"], **kw)
    return gf, path, res


def test_round_trip_equals_frames(tmp_path, golden_path):
    gf, path, res = _write(tmp_path, golden_path)
    rows = gf.table.num_rows
    assert res["messages"] == rows
    summ = archive.archive_summary(path)
    assert summ["messages"]["/noisy"] == summ["messages"]["/accurate"] == summ["messages"]["/scene"] == rows
    assert summ["messages"]["/field"] == 1
    assert summ["compression"] == ["zstd"] and summ["chunks"] >= 1
    assert summ["provenance"]["sha256"] == gf.sha256
    cycles = gf.table.column("cycle").to_numpy()
    for w in schema.WORLDS:
        c, t, cube = archive.read_world(path, w)
        assert np.array_equal(c, cycles)
        ref = archive.world_cube(gf.table, w)
        assert np.array_equal(np.isnan(cube), np.isnan(ref))
        assert np.array_equal(np.nan_to_num(cube), np.nan_to_num(ref))  # float32 printed exactly
        # log time from the cycle: 100 ms per cycle
        assert np.all(np.diff(t) == np.diff(c) * archive.CYCLE_NS)


def test_schemas_derive_from_pipeline_schema(tmp_path, golden_path):
    _, path, _ = _write(tmp_path, golden_path)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    by_name = {s.name: s for s in summary.schemas.values()}
    world = json.loads(by_name[archive.WORLD_SCHEMA_NAME].data)
    objs = world["properties"]["objects"]["prefixItems"]
    assert [o["title"] for o in objs] == list(schema.OBJECTS)
    assert [f["title"] for f in objs[0]["prefixItems"]] == list(schema.FIELDS)
    assert by_name[archive.SCENE_SCHEMA_NAME].encoding == "jsonschema"
    assert {c.message_encoding for c in summary.channels.values()} == {"json"}


def test_scene_messages_are_scene_updates(tmp_path, golden_path):
    gf, path, _ = _write(tmp_path, golden_path)
    with open(path, "rb") as f:
        for _s, _c, m in make_reader(f).iter_messages(topics=[archive.SCENE_TOPIC]):
            d = orjson.loads(m.data)
            break
    noisy, accurate = d["entities"]
    assert (noisy["id"], accurate["id"]) == ("noisy", "accurate")
    assert len(noisy["spheres"]) == len(accurate["spheres"]) == schema.N_OBJECTS
    sec, nsec = noisy["timestamp"]["sec"], noisy["timestamp"]["nsec"]
    assert sec * 10**9 + nsec == m.log_time
    # the accurate pitch is drawn to the right of the noisy one
    ax = accurate["spheres"][0]["pose"]["position"]["x"]
    assert abs(ax - (gf.table.column("a_ball_x")[0].as_py() + archive.SCENE_OFFSET_X)) < 0.01
    # teammates blue, opponents red
    assert accurate["spheres"][1]["color"]["b"] > accurate["spheres"][1]["color"]["r"]
    assert accurate["spheres"][12]["color"]["r"] > accurate["spheres"][12]["color"]["b"]


def test_without_scene(tmp_path, golden_path):
    gf, path, _ = _write(tmp_path, golden_path, scene=False)
    assert set(archive.archive_summary(path)["messages"]) == {"/noisy", "/accurate"}


def test_file_structure_is_valid_mcap(tmp_path, golden_path):
    """Every record parses with CRC checks, linearly (no index) and through the summary."""
    import io
    from collections import Counter

    from mcap.reader import NonSeekingReader, SeekingReader
    from mcap.stream_reader import StreamReader

    gf, path, _ = _write(tmp_path, golden_path)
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
