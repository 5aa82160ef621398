"""Issue 17: one file name that is not UTF-8 (``bad\\xffutf8.csv``) crashed the manifest upsert
(a 219-line traceback), left 41 orphaned outputs and failed the same way on every rerun. Now such
a name is recorded escaped (``pipeline.ingest.batchdir.escaped``: each byte that is not UTF-8 as
``\\xNN``) and its file quarantined as ``bad_name``; the rest of the batch is stored, and a rerun
changes nothing."""

from __future__ import annotations

import os

from pipeline.ingest.batchdir import escaped
from pipeline.ingest.doctor import check_warehouse
from pipeline.paths import Warehouse
from tests.test_ingest import batch_rows
from tests.test_ingest_batches import good_name, good_variant

RAW = os.fsdecode(b"bad\xffutf8.csv")
SHOWN = "bad\\xffutf8.csv"


def test_a_name_that_is_not_utf8_is_quarantined_and_the_batch_goes_on(ingest, tmp_path):
    batch, root = tmp_path / "b", tmp_path / "wh"
    batch.mkdir()
    for i in range(3):
        (batch / good_name(i)).write_bytes(good_variant(i))
    (batch / RAW).write_bytes(good_variant(3))
    os.mkdir(batch / os.fsdecode(b"sub\xfedir"))  # a skipped entry of such a name is reported too
    assert escaped(RAW) == SHOWN
    for run in range(2):
        report = ingest(batch, root)
        c = report["counts"]
        assert c["failed"] == 0 and c["quarantined"] == 1
        assert c["ingested" if run == 0 else "unchanged"] == 3
        rows = batch_rows(root, "b")
        assert set(rows) == {good_name(i) for i in range(3)} | {SHOWN}
        r = rows[SHOWN]
        assert r["status"] == "quarantined" and r["reason"] == "bad_name"
        assert SHOWN in r["message"] and "UTF-8" in r["message"] and "0xff" in r["message"]
        assert report["quarantined_by_reason"] == {"bad_name": 1}
        assert [s["file"] for s in report["skipped"]] == ["sub\\xfedir"]
        wh = Warehouse.at(root)
        assert wh.quarantine_file("b", SHOWN).read_bytes() == good_variant(3)
        assert check_warehouse(wh) == []  # nothing orphaned
    for i in range(3):
        assert rows[good_name(i)]["rows"] == 400 - i
