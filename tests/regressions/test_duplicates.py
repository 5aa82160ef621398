"""Issue 13: the same game twice (one content under two names in a batch, or in two batches)
was accepted twice and doubled every count. Now the manifest knows content by sha256: a later
copy is ``duplicate`` with ``duplicate_of`` naming the stored one, it is stored once, and the
report lists it."""

from __future__ import annotations


import pyarrow.parquet as pq

from pipeline import archive
from pipeline.warehouse import db
from pipeline.ingest import manifest
from pipeline.lake import read_provenance
from pipeline.paths import Warehouse
from tests.test_ingest import normalized_state
from tests.test_ingest_batches import good_name, good_variant


def _batch(con, b: str) -> dict:
    return manifest.read_batch(con, b)


def test_same_content_twice_is_stored_once(ingest, tmp_path):
    root = tmp_path / "wh"
    wh = Warehouse.at(root)
    b1 = tmp_path / "b1"
    b1.mkdir()
    first, second, other = good_name(5), good_name(6), good_name(7)
    (b1 / second).write_bytes(good_variant(0))
    (b1 / first).write_bytes(good_variant(0))  # same bytes, the first name in order
    (b1 / other).write_bytes(good_variant(1))
    report = ingest(b1, root)
    assert report["counts"]["ingested"] == 2 and report["counts"]["duplicate"] == 1
    assert report["duplicates"] == [{"file": second, "duplicate_of": f"b1/{first}"}]
    assert report["rows"] == good_variant(0).count(b"\n") + good_variant(1).count(b"\n")
    con = db.connect(wh)
    try:
        rows = _batch(con, "b1")
    finally:
        con.close()
    assert rows[second]["status"] == "duplicate" and rows[second]["duplicate_of"] == f"b1/{first}"
    assert rows[second]["parquet_path"] is None and rows[second]["mcap_path"] is None
    assert rows[second]["sha256"] == rows[first]["sha256"]
    parts = sorted(p.parent.name for p in (wh.frames / "batch_id=b1").glob("*/part-0.parquet"))
    assert parts == sorted(f"game_id={rows[n]['game_id']}" for n in (first, other))
    assert len(list((root / "archive" / "batch_id=b1").glob("*.mcap"))) == 2
    # the stored copy's provenance names the copy the manifest keeps
    assert read_provenance(wh.path(rows[first]["parquet_path"]))["source_name"] == first
    assert archive.archive_summary(wh.path(rows[first]["mcap_path"]))["provenance"]["source_name"] == first
    # a rerun changes nothing
    state = normalized_state(root)
    again = ingest(b1, root)
    assert again["counts"]["duplicate"] == 1 and again["counts"]["unchanged"] == 2
    rows_after, files_after = normalized_state(root)
    assert files_after == state[1]
    assert rows_after[second] == state[0][second]

    # the same content in another batch: a duplicate of the stored copy, nothing stored for it
    b2 = tmp_path / "b2"
    b2.mkdir()
    (b2 / good_name(8)).write_bytes(good_variant(1))
    (b2 / good_name(9)).write_bytes(good_variant(2))
    report = ingest(b2, root)
    assert report["counts"]["ingested"] == 1 and report["counts"]["duplicate"] == 1
    assert report["duplicates"] == [{"file": good_name(8), "duplicate_of": f"b1/{other}"}]
    con = db.connect(wh)
    try:
        rows2 = _batch(con, "b2")
        stored = con.execute("select count(*), count(distinct sha256) from manifest where list_contains(?, status)",
                             [list(manifest.STORED_STATUSES)]).fetchone()
    finally:
        con.close()
    assert rows2[good_name(8)]["status"] == "duplicate" and rows2[good_name(8)]["parquet_path"] is None
    assert stored == (3, 3)
    assert [p.parent.name for p in (wh.frames / "batch_id=b2").glob("*/part-0.parquet")] == \
        [f"game_id={rows2[good_name(9)]['game_id']}"]
    assert len(list((root / "archive" / "batch_id=b2").glob("*.mcap"))) == 1
    total = sum(pq.read_metadata(p).num_rows for p in wh.frames.glob("*/*/part-0.parquet"))
    assert total == sum(good_variant(i).count(b"\n") for i in range(3))
    assert "## Duplicates" in __import__("pipeline.ingest.batch_report", fromlist=["format_report"]).format_report(report)
