"""Issue 17: a stored game's source file was replaced by a cut copy (``head -c``); the re-ingest
quarantined the new bytes and removed the stored version's Parquet and MCAP, reporting only
"quarantined". Now a stored game is replaced only by a version that passes validation: a damaged
new version is quarantined beside the kept one (status ``kept``), the report says "kept the stored
version", and the stored files stay byte-identical. Reruns are idempotent; the good version back
in place is ``unchanged`` again and the rejected copy goes."""

from __future__ import annotations

import json

from pipeline.ingest.doctor import check_warehouse, problems_of
from pipeline.paths import Warehouse
from tests.test_ingest import batch_rows
from tests.test_ingest_batches import good_name, make_mixed_batch


def _outputs(row: dict, root) -> dict[str, bytes]:
    """The stored version's Parquet and MCAP bytes (the manifest's paths are relative to the root)."""
    wh = Warehouse.at(root)
    return {k: wh.path(row[k]).read_bytes() for k in ("parquet_path", "mcap_path")}


def test_a_cut_new_version_keeps_the_stored_game(ingest, tmp_path):
    batch, root = tmp_path / "b", tmp_path / "wh"
    make_mixed_batch(batch, 2, bad=False)
    assert ingest(batch, root)["counts"]["ingested"] == 2
    name = good_name(0)
    before = batch_rows(root, "b")[name]
    stored = _outputs(before, root)
    good = (batch / name).read_bytes()
    cut = good[:100_000]  # head -c 100000: the last row is cut
    (batch / name).write_bytes(cut)

    report = ingest(batch, root)
    assert report["counts"]["kept"] == 1 and report["counts"]["quarantined"] == 0
    assert report["counts"]["unchanged"] == 1
    row = batch_rows(root, "b")[name]
    assert row["status"] == "kept" and row["reason"] == "truncated_last_row"
    assert row["message"].startswith("kept the stored version") and name in row["message"]
    for k in ("sha256", "rows", "game_id", "parquet_path", "mcap_path", "parquet_crc32", "mcap_crc32"):
        assert row[k] == before[k], k
    assert _outputs(row, root) == stored  # byte-identical
    problem = next(p for p in report["problems"] if p["file"] == name)
    assert problem["status"] == "kept" and "kept the stored version" in problem["message"]
    from pipeline.ingest.batch_report import format_report
    assert "kept the stored version" in format_report(report)
    # the rejected version sits in the quarantine, with its reason
    wh = Warehouse.at(root)
    assert wh.quarantine_file("b", name).read_bytes() == cut
    reason = json.loads(wh.quarantine_reason("b", name).read_text())
    assert reason["reason"] == "truncated_last_row" and reason["bytes"] == len(cut)
    # doctor shows it, and finds nothing wrong (the rejected copy is not orphaned)
    findings = check_warehouse(wh)
    assert not problems_of(findings), findings
    assert [f.kind for f in findings] == ["kept"] and "truncated_last_row" in findings[0].detail

    # a rerun: the same, nothing rewritten
    mtime = wh.quarantine_file("b", name).stat().st_mtime_ns
    again = ingest(batch, root)
    assert again["counts"]["kept"] == 1
    assert batch_rows(root, "b")[name] | {"updated_at": None, "flow_run_id": None} == \
        row | {"updated_at": None, "flow_run_id": None}
    assert wh.quarantine_file("b", name).stat().st_mtime_ns == mtime
    assert _outputs(row, root) == stored

    # the good version back: unchanged, the rejected copy removed
    (batch / name).write_bytes(good)
    back = ingest(batch, root)
    assert back["counts"]["unchanged"] == 2 and back["counts"]["kept"] == 0
    row = batch_rows(root, "b")[name]
    assert row["status"] == "unchanged" and row["quarantine_path"] is None and row["reason"] is None
    assert not wh.quarantine_file("b", name).exists()
    assert check_warehouse(wh) == []


def test_a_too_large_new_version_keeps_the_stored_game(ingest, tmp_path):
    batch, root = tmp_path / "b", tmp_path / "wh"
    make_mixed_batch(batch, 1, bad=False)
    ingest(batch, root)
    name = good_name(0)
    before = batch_rows(root, "b")[name]
    stored = _outputs(before, root)
    (batch / name).write_bytes((batch / name).read_bytes() * 2)
    report = ingest(batch, root, max_file_bytes=1_000_000)
    row = batch_rows(root, "b")[name]
    assert report["counts"]["kept"] == 1 and row["status"] == "kept" and row["reason"] == "too_large"
    assert row["sha256"] == before["sha256"] and _outputs(row, root) == stored
