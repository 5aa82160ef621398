"""The per-file worker as plain Python: statuses, IO errors, the sweep."""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.ingest import worker as iw
from pipeline.paths import Warehouse
from tests.test_ingest_batches import bad_files, good_name, good_variant


def test_ingest_unchanged_replaced(tmp_path):
    root = tmp_path / "wh"
    f = tmp_path / good_name(0)
    f.write_bytes(good_variant(0))
    r1 = iw.ingest_file(str(f), "b", Warehouse(root), None, flow_run_id="r1")
    assert r1["status"] == "ingested" and r1["rows"] == 400 and r1["mcap_messages"] == 400
    assert r1["peak_rss_mb"] > 0 and r1["cpu_s"] > 0
    r2 = iw.ingest_file(str(f), "b", Warehouse(root), r1, flow_run_id="r2")
    assert r2["status"] == "unchanged" and r2["parquet_path"] == r1["parquet_path"]
    f.write_bytes(good_variant(3))
    r3 = iw.ingest_file(str(f), "b", Warehouse(root), r1, flow_run_id="r3")
    assert r3["status"] == "replaced" and r3["game_id"] != r1["game_id"] and r3["rows"] == 397
    wh = Warehouse.at(root)
    assert not Path(r1["parquet_path"]).is_absolute()  # stored relative to the root
    assert wh.path(r1["parquet_path"]).exists()
    removed = iw.sweep_batch(wh, "b", {r3["parquet_path"], r3["mcap_path"]})
    assert not wh.path(r1["parquet_path"]).exists() and not wh.path(r1["mcap_path"]).exists()
    assert wh.path(r3["parquet_path"]).exists() and len(removed) == 2


def test_quarantine_keeps_bytes_and_reason(tmp_path):
    name, (code, data) = next(iter(bad_files().items()))
    f = tmp_path / name
    f.write_bytes(data)
    r = iw.ingest_file(str(f), "b", Warehouse(tmp_path / "wh"), None)
    assert r["status"] == "quarantined" and r["reason"] == code.value
    q = Warehouse.at(tmp_path / "wh").path(r["quarantine_path"])
    assert q.read_bytes() == data
    assert json.loads(Warehouse.at(tmp_path / "wh").reason_of(q).read_text())["reason"] == code.value
    again = iw.ingest_file(str(f), "b", Warehouse(tmp_path / "wh"), r)
    assert again["status"] == "quarantined" and again["reason"] == code.value


def test_io_error_is_retried_then_failed(tmp_path, monkeypatch):
    monkeypatch.setattr(iw, "IO_BACKOFF_S", 0.0)
    d = tmp_path / "not-a-file.csv"
    d.mkdir()  # reading it raises IsADirectoryError, an OSError
    r = iw.ingest_file(str(d), "b", Warehouse(tmp_path / "wh"), None)
    assert r["status"] == "failed" and r["reason"] == "io_error" and r["sha256"] is None
    assert r["io_tries"] == iw.IO_RETRIES and "cannot read" in r["message"]


def test_two_names_same_content_share_a_partition(tmp_path):
    """Changing one of two identical files must not remove the other's partition."""
    root = tmp_path / "wh"
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_bytes(good_variant(1))
    b.write_bytes(good_variant(1))
    ra = iw.ingest_file(str(a), "b", Warehouse(root), None)
    rb = iw.ingest_file(str(b), "b", Warehouse(root), None)
    assert ra["parquet_path"] == rb["parquet_path"]
    a.write_bytes(good_variant(2))
    ra2 = iw.ingest_file(str(a), "b", Warehouse(root), ra)
    wh = Warehouse.at(root)
    iw.sweep_batch(wh, "b", {ra2["parquet_path"], ra2["mcap_path"], rb["parquet_path"], rb["mcap_path"]})
    assert wh.path(rb["parquet_path"]).exists() and wh.path(ra2["parquet_path"]).exists()


def test_ingest_files_isolates_a_failing_file(tmp_path):
    """A group of files in one task: a good file, a bad one (quarantined) and one whose ingest
    raises (here a malformed manifest row) each get their own row; the group goes on."""
    (code, data) = next(iter(bad_files().values()))
    paths = []
    for i, content in enumerate((good_variant(0), data, good_variant(1))):
        f = tmp_path / good_name(i)
        f.write_bytes(content)
        paths.append(str(f))
    rows = iw.ingest_files(paths, "b", Warehouse(tmp_path / "wh"), [None, None, "not a manifest row"], flow_run_id="r")
    assert [r["source_name"] for r in rows] == [Path(p).name for p in paths]
    assert [r["status"] for r in rows] == ["ingested", "quarantined", "failed"]
    assert rows[1]["reason"] == code.value
    assert "worker error AttributeError" in rows[2]["message"] and rows[2]["flow_run_id"] == "r"


def test_tune_malloc_takes_on_glibc():
    import platform

    assert iw.tune_malloc() is (platform.system() == "Linux" and platform.libc_ver()[0] == "glibc")
