"""Issue 13: a truncated or damaged Parquet, MCAP or quarantine copy was reported ``unchanged``
on re-ingest (only existence was checked) and every later query failed. Now the manifest holds
each output's size and CRC-32; a re-ingest checks size and magic bytes and rewrites what does
not match (``repaired``), and ``ss2d doctor`` checks a whole warehouse (CRC-32, sha256 too),
one line per problem, exit 1 when there is any."""

from __future__ import annotations

import shutil
from pathlib import Path

import pyarrow.parquet as pq

from pipeline import archive, integrity, manifest
from pipeline.paths import Warehouse
from tests.test_ingest_batches import bad_files, good_name, good_variant


def _rows(root: Path) -> dict:
    con = manifest.connect(Warehouse.at(root).database)
    try:
        return manifest.read_batch(con, "b")
    finally:
        con.close()


def _doctor(root: Path, capsys) -> tuple[int, list[str]]:
    from flows.cli import main

    capsys.readouterr()
    rc = main(["doctor", "--warehouse", str(root)])
    return rc, capsys.readouterr().out.splitlines()


def test_damaged_outputs_are_repaired_and_doctor_finds_them(ingest, tmp_path, capsys):
    batch, root = tmp_path / "b", tmp_path / "wh"
    batch.mkdir()
    for i in range(4):
        (batch / good_name(i)).write_bytes(good_variant(i))
    bad_name, (_code, bad_data) = next((n, v) for n, v in bad_files().items() if n.endswith("_non_numeric.csv"))
    (batch / bad_name).write_bytes(bad_data)
    ingest(batch, root)
    rows = _rows(root)
    r0, r1, r2, r3 = (rows[good_name(i)] for i in range(4))
    assert r0["parquet_crc32"] == integrity.crc32_file(r0["parquet_path"])
    assert r0["mcap_crc32"] == integrity.crc32_file(r0["mcap_path"])
    assert _doctor(root, capsys) == (0, [])

    # damage: a truncated Parquet, an MCAP whose footer is overwritten (same size), a missing
    # MCAP, a quarantine copy cut short, one flipped byte inside a Parquet (same size, magic
    # intact: only the CRC sees it), and an orphaned partition
    p0 = Path(r0["parquet_path"])
    p0.write_bytes(p0.read_bytes()[:-100])
    m1 = Path(r1["mcap_path"])
    m1.write_bytes(m1.read_bytes()[:-8] + b"\0" * 8)
    Path(r2["mcap_path"]).unlink()
    q = Path(rows[bad_name]["quarantine_path"])
    q.write_bytes(q.read_bytes()[:10])
    p3 = Path(r3["parquet_path"])
    data = bytearray(p3.read_bytes())
    data[len(data) // 2] ^= 0xFF
    p3.write_bytes(bytes(data))
    orphan = Warehouse.at(root).frames_file("b", "g0000000000000000")
    orphan.parent.mkdir(parents=True)
    shutil.copy(r1["parquet_path"], orphan)

    rc, lines = _doctor(root, capsys)
    assert rc == 1
    text = "\n".join(lines)
    assert len(lines) == 6, text
    assert any(l.startswith("damaged: lake/frames/") and good_name(0) in l and "size" in l for l in lines)
    assert any(l.startswith("damaged: archive/") and good_name(1) in l and "magic" in l for l in lines)
    assert any(l.startswith("missing: archive/") and good_name(2) in l for l in lines)
    assert any(l.startswith("damaged: lake/frames/") and good_name(3) in l and "CRC-32" in l for l in lines)
    assert any(l.startswith("damaged: quarantine/") and bad_name in l for l in lines)
    assert any(l.startswith("orphaned: lake/frames/batch_id=b/game_id=g0000000000000000") for l in lines)

    report = ingest(batch, root)
    c = report["counts"]
    # the flipped byte passes the cheap checks (size, magic): doctor's CRC finds it, and a
    # re-ingest after removing the file repairs it
    assert c["repaired"] == 3 and c["unchanged"] == 1 and c["quarantined"] == 1, c
    assert {d["file"] for d in report["repaired"]} == {good_name(0), good_name(1), good_name(2), bad_name}
    rows = _rows(root)
    for i in range(2):
        r = rows[good_name(i)]
        assert r["status"] == "repaired"
        n = good_variant(i).count(b"\n")
        assert pq.read_table(r["parquet_path"]).num_rows == n
        msgs = archive.archive_summary(r["mcap_path"])["messages"]
        assert msgs["/noisy"] == msgs["/accurate"] == n
    assert Path(rows[bad_name]["quarantine_path"]).read_bytes() == (batch / bad_name).read_bytes()
    assert not orphan.parent.exists()
    rc, lines = _doctor(root, capsys)
    assert rc == 1 and len(lines) == 1 and lines[0].startswith("damaged: lake/frames/") and "CRC-32" in lines[0]
    Path(rows[good_name(3)]["parquet_path"]).unlink()
    report = ingest(batch, root)
    assert report["counts"]["repaired"] == 1 and report["counts"]["unchanged"] == 3
    assert _doctor(root, capsys) == (0, [])
