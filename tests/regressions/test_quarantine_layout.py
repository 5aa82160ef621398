"""Issue 13: quarantine copies and their reasons shared one folder, so a batch holding
``x.csv`` and ``x.csv.reason.json`` overwrote a reason with a copy (or the other way round).
Now copies live in ``quarantine/batch_id=B/files/`` and reasons in ``.../reasons/``
(``pipeline.paths``), and a quarantine of the old layout is moved on re-ingest."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from pipeline.warehouse import db
from pipeline.paths import LEGACY_REASON_SUFFIX, Warehouse
from tests.test_ingest import batch_rows
from tests.test_ingest_batches import bad_files


def test_clashing_names_keep_their_copies_and_reasons_apart(ingest, tmp_path):
    batch, root = tmp_path / "b", tmp_path / "wh"
    batch.mkdir()
    cases = [v for n, v in sorted(bad_files().items())][:3]
    names = ["x.csv", "x.csv.reason.json", "x.csv.json"]
    for name, (_code, data) in zip(names, cases):
        (batch / name).write_bytes(data + name.encode())  # distinct bytes
    report = ingest(batch, root)
    assert report["counts"]["quarantined"] == 3
    wh = Warehouse.at(root)
    rows = batch_rows(root, "b")
    for name, (code, _data) in zip(names, cases):
        q = wh.path(rows[name]["quarantine_path"])
        assert q == wh.quarantine_file("b", name)
        assert q.read_bytes() == (batch / name).read_bytes()
        reason = json.loads(wh.quarantine_reason("b", name).read_text())
        assert reason["source_name"] == name and reason["reason"] == rows[name]["reason"]

    # a quarantine written in the old layout (copy and <copy>.reason.json side by side) is
    # moved to the new one by a re-ingest, and the old files go
    old = wh.quarantine_dir("b") / "x.csv"
    shutil.move(wh.path(rows["x.csv"]["quarantine_path"]), old)
    shutil.move(wh.quarantine_reason("b", "x.csv"), str(old) + LEGACY_REASON_SUFFIX)
    con = db.connect(wh)
    try:
        con.execute("update manifest set quarantine_path = ? where source_name = 'x.csv'", [str(old)])
    finally:
        con.close()
    ingest(batch, root)
    assert wh.quarantine_file("b", "x.csv").read_bytes() == (batch / "x.csv").read_bytes()
    assert json.loads(wh.quarantine_reason("b", "x.csv").read_text())["source_name"] == "x.csv"
    assert not old.exists() and not Path(str(old) + LEGACY_REASON_SUFFIX).exists()
    assert sorted(p.name for p in wh.quarantine_dir("b").iterdir()) == ["files", "reasons"]
