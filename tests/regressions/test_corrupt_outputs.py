"""Issue 13: a truncated or damaged Parquet, MCAP or quarantine copy was reported ``unchanged``
on re-ingest (only existence was checked) and every later query failed. Now the manifest holds
each output's size and CRC-32; a re-ingest checks size and magic bytes and rewrites what does
not match (``repaired``), and ``ss2d doctor`` checks a whole warehouse (CRC-32, sha256 too),
one line per problem, exit 1 when there is any."""

from __future__ import annotations

import shutil
from pathlib import Path

import pyarrow.parquet as pq

from pipeline import archive
from pipeline.warehouse import db
from pipeline.ingest import integrity, manifest
from pipeline.paths import Warehouse
from tests.test_ingest import batch_rows
from tests.test_ingest_batches import bad_files, good_name, good_variant


def _doctor(root: Path, capsys) -> tuple[int, list[str]]:
    from cli.main import main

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
    rows = batch_rows(root, "b")
    wh = Warehouse.at(root)
    r0, r1, r2, r3 = (rows[good_name(i)] for i in range(4))
    assert r0["parquet_crc32"] == integrity.crc32_file(wh.path(r0["parquet_path"]))
    assert r0["mcap_crc32"] == integrity.crc32_file(wh.path(r0["mcap_path"]))
    assert _doctor(root, capsys) == (0, [])

    # damage: a truncated Parquet, an MCAP whose footer is overwritten (same size), a missing
    # MCAP, a quarantine copy cut short, one flipped byte inside a Parquet (same size, magic
    # intact: only the CRC sees it), and an orphaned partition
    p0 = wh.path(r0["parquet_path"])
    p0.write_bytes(p0.read_bytes()[:-100])
    m1 = wh.path(r1["mcap_path"])
    m1.write_bytes(m1.read_bytes()[:-8] + b"\0" * 8)
    wh.path(r2["mcap_path"]).unlink()
    q = wh.path(rows[bad_name]["quarantine_path"])
    q.write_bytes(q.read_bytes()[:10])
    p3 = wh.path(r3["parquet_path"])
    data = bytearray(p3.read_bytes())
    data[len(data) // 2] ^= 0xFF
    p3.write_bytes(bytes(data))
    orphan = Warehouse.at(root).frames_file("b", "g0000000000000000")
    orphan.parent.mkdir(parents=True)
    shutil.copy(wh.path(r1["parquet_path"]), orphan)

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
    rows = batch_rows(root, "b")
    for i in range(2):
        r = rows[good_name(i)]
        assert r["status"] == "repaired"
        n = good_variant(i).count(b"\n")
        assert pq.read_table(wh.path(r["parquet_path"])).num_rows == n
        msgs = archive.archive_summary(wh.path(r["mcap_path"]))["messages"]
        assert msgs["/noisy"] == msgs["/accurate"] == n
    assert wh.path(rows[bad_name]["quarantine_path"]).read_bytes() == (batch / bad_name).read_bytes()
    assert not orphan.parent.exists()
    rc, lines = _doctor(root, capsys)
    assert rc == 1 and len(lines) == 1 and lines[0].startswith("damaged: lake/frames/") and "CRC-32" in lines[0]
    wh.path(rows[good_name(3)]["parquet_path"]).unlink()
    report = ingest(batch, root)
    assert report["counts"]["repaired"] == 1 and report["counts"]["unchanged"] == 3
    assert _doctor(root, capsys) == (0, [])


#: The manifest's and ingest_runs' columns before issue 13 (what older warehouses hold).
OLD_MANIFEST = ("batch_id varchar not null, source_name varchar not null, game_id varchar, sha256 varchar, "
                "bytes bigint, layout varchar, rows bigint, cycle_min integer, cycle_max integer, "
                "observer_unum tinyint, kickoff_time timestamp, server_port integer, status varchar not null, "
                "reason varchar, message varchar, parquet_path varchar, parquet_bytes bigint, mcap_path varchar, "
                "mcap_bytes bigint, mcap_messages bigint, quarantine_path varchar, flow_run_id varchar, "
                "first_seen_at timestamp, updated_at timestamp, primary key (batch_id, source_name)")
OLD_RUNS = ("flow_run_id varchar primary key, batch_id varchar not null, batch_dir varchar, started_at timestamp, "
            "finished_at timestamp, files_seen integer, ingested integer, unchanged integer, replaced integer, "
            "quarantined integer, failed integer, rows bigint, bytes_in bigint, bytes_out bigint, wall_s double, "
            "report_json varchar")


def test_a_warehouse_from_before_opens_and_gains_the_columns(tmp_path):
    import duckdb

    database = tmp_path / "ss2d.duckdb"
    con = duckdb.connect(str(database))
    con.execute(f"create table manifest ({OLD_MANIFEST})")
    con.execute(f"create table ingest_runs ({OLD_RUNS})")
    con.execute("insert into manifest (batch_id, source_name, status, sha256) values ('b', 'x.csv', 'ingested', 'ab')")
    con.execute("insert into ingest_runs (flow_run_id, batch_id, batch_dir) values ('r', 'b', '/data/b')")
    con.close()
    con = db.connect(Warehouse(tmp_path))
    try:
        assert manifest.read_batch(con, "b")["x.csv"]["parquet_crc32"] is None
        assert manifest.bound_dir(con, "b") == "/data/b"
        manifest.upsert(con, [{"batch_id": "b", "source_name": "y.csv", "status": "duplicate",
                               "duplicate_of": "b/x.csv", "parquet_crc32": 7}])
        assert manifest.read_batch(con, "b")["y.csv"]["duplicate_of"] == "b/x.csv"
        manifest.finish_run(con, "r", {"counts": {"repaired": 2}, "files_seen": 2, "rows": 0, "bytes_in": 0,
                                       "bytes_out": 0, "wall_s": 1.0, "skipped": [{}]})
        assert con.execute("select repaired, skipped from ingest_runs").fetchall() == [(2, 1)]
    finally:
        con.close()
