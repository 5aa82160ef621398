"""Issue 13: one bad file name stopped the whole batch. A port that overflows the manifest's
integer crashed the flush (no file of the batch recorded, on every rerun); an impossible date
or an observer unum outside 1..11 ended ``failed`` or was accepted; a name so long that its
temporary name passed 255 bytes failed forever. Now every property of a name is checked and a
bad one quarantines that file (``bad_name``), the manifest checks every row before writing it
(one row never rolls back the others), and long names get short temporary names."""

from __future__ import annotations

import datetime as dt

import pyarrow.parquet as pq

from pipeline.warehouse import db
from pipeline.ingest import manifest
from pipeline.paths import Warehouse
from pipeline.problems import Reason
from tests.test_ingest import batch_rows
from tests.test_ingest_batches import bad_files, good_name, good_variant

BAD_NAMES = {
    "2026-13-45-10-30-15_9_E6000.csv": "not a real date",
    "2026-12-12-10-30-15_12_E6001.csv": "observer unum 12",
    "2026-12-12-10-30-15_0_E6002.csv": "observer unum 0",
    "2026-12-12-10-30-15_9_E99999999999.csv": "server port 99999999999",
    "2026-12-12-10-30-15_9_E0.csv": "server port 0",
}
LONG_GOOD = "g" * 246 + ".csv"  # 250 bytes: its own name fits, ".tmp-<name>.<tag>" would not
LONG_BAD = "b" * 246 + ".csv"


def test_bad_names_quarantine_their_file_and_the_batch_goes_on(ingest, tmp_path):
    batch, root = tmp_path / "b", tmp_path / "wh"
    batch.mkdir()
    for i, name in enumerate(BAD_NAMES):
        (batch / name).write_bytes(good_variant(i + 1))
    (batch / good_name(0)).write_bytes(good_variant(0))
    (batch / LONG_GOOD).write_bytes(good_variant(7))
    (batch / LONG_BAD).write_bytes(next(d for n, (_c, d) in bad_files().items() if n.endswith("_non_numeric.csv")))
    for _ in range(2):  # and the same on a rerun: nothing failed, nothing retried forever
        report = ingest(batch, root)
        assert report["counts"]["failed"] == 0, report["problems"]
        rows = batch_rows(root, "b")
        assert len(rows) == len(BAD_NAMES) + 3
        for name, why in BAD_NAMES.items():
            r = rows[name]
            assert r["status"] == "quarantined" and r["reason"] == Reason.BAD_NAME.value, r
            assert why in r["message"] and name in r["message"]
            assert (Warehouse.at(root).quarantine_file("b", name)).read_bytes() == (batch / name).read_bytes()
        assert rows[good_name(0)]["status"] in ("ingested", "unchanged")
        assert rows[good_name(0)]["server_port"] == 6000 and rows[good_name(0)]["observer_unum"] == 9
        assert rows[LONG_GOOD]["status"] in ("ingested", "unchanged")
        assert pq.read_metadata(Warehouse.at(root).path(rows[LONG_GOOD]["parquet_path"])).num_rows == good_variant(7).count(b"\n")
        assert rows[LONG_BAD]["status"] == "quarantined" and rows[LONG_BAD]["reason"] == Reason.NON_NUMERIC.value
        reason = Warehouse.at(root).reason_of(Warehouse.at(root).path(rows[LONG_BAD]["quarantine_path"]))
        assert reason.is_file() and len(reason.name.encode()) <= 255


def test_a_row_the_manifest_cannot_hold_never_fails_the_others(tmp_path):
    con = db.connect(Warehouse(tmp_path))
    try:
        good = {"batch_id": "b", "source_name": "a.csv", "status": "ingested", "server_port": 6000,
                "kickoff_time": dt.datetime(2026, 1, 1)}
        bad = {"batch_id": "b", "source_name": "z.csv", "status": "ingested", "server_port": 99999999999}
        odd = {"batch_id": "b", "source_name": "y.csv", "status": "ingested", "observer_unum": 300}
        rejected = manifest.upsert(con, [good, bad, odd])
        rows = manifest.read_batch(con, "b")
    finally:
        con.close()
    assert rows["a.csv"]["status"] == "ingested" and rows["a.csv"]["server_port"] == 6000
    for name, col in (("z.csv", "server_port"), ("y.csv", "observer_unum")):
        assert rows[name]["status"] == "failed" and rows[name]["sha256"] is None
        assert col in rows[name]["message"]
    assert sorted(r["source_name"] for r in rejected) == ["y.csv", "z.csv"]
