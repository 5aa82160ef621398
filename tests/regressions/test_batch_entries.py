"""Issue 13: symbolic links were followed out of the batch directory (one to a system file was
copied into quarantine), and skipped entries (dangling links, fifos, hidden files, sub-folders)
were missing from the report. Now only regular files inside the batch directory are read, and
every entry appears in the report with what happened to it."""

from __future__ import annotations

import os

from pipeline.ingest.batch_report import format_report
from pipeline.warehouse import db
from pipeline.ingest import manifest
from pipeline.paths import Warehouse
from tests.test_ingest_batches import good_name, good_variant


def test_only_regular_files_inside_are_read_and_every_entry_is_reported(ingest, tmp_path):
    batch, root = tmp_path / "b", tmp_path / "wh"
    batch.mkdir()
    secret = tmp_path / "outside" / "secret.csv"
    secret.parent.mkdir()
    secret.write_bytes(good_variant(3))  # a valid game, so that reading it would store it
    (batch / good_name(0)).write_bytes(good_variant(0))
    (batch / ".hidden.csv").write_bytes(good_variant(1))
    (batch / "sub").mkdir()
    (batch / "sub" / good_name(2)).write_bytes(good_variant(2))
    os.mkfifo(batch / "pipe.csv")
    os.symlink(tmp_path / "nowhere.csv", batch / "dangling.csv")
    os.symlink(secret, batch / "leak.csv")
    os.symlink(batch / good_name(0), batch / "alias.csv")
    report = ingest(batch, root)
    assert report["files_seen"] == 1 and report["counts"]["ingested"] == 1
    skipped = {d["file"]: d["reason"] for d in report["skipped"]}
    assert skipped == {".hidden.csv": "hidden", "sub": "directory", "pipe.csv": "not_regular",
                       "dangling.csv": "dangling_symlink", "leak.csv": "symlink_outside", "alias.csv": "symlink"}
    leak = next(d for d in report["skipped"] if d["file"] == "leak.csv")
    assert str(secret) in leak["message"] and "outside the batch directory" in leak["message"]
    con = db.connect(Warehouse(root))
    try:
        rows = manifest.read_batch(con, "b")
        runs = con.execute("select skipped from ingest_runs").fetchall()
    finally:
        con.close()
    assert set(rows) == {good_name(0)} and runs == [(6,)]
    # nothing outside the batch was read: no output holds the secret game's bytes
    assert not any(p.is_file() and p.read_bytes() == secret.read_bytes() for p in root.rglob("*"))
    assert len(list(Warehouse.at(root).frames.glob("*/*/part-0.parquet"))) == 1
    text = format_report(report)
    assert "## Skipped entries" in text and "| leak.csv | symlink_outside:" in text
