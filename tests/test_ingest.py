"""The ingest flow under Prefect's test harness, on a real Dask LocalCluster (process workers):
a mixed batch, a rerun, a changed file, a SIGKILL mid-run followed by a rerun."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pipeline import archive
from pipeline.warehouse import db
from pipeline.ingest import manifest
from pipeline.paths import REPO_ROOT, Warehouse
from tests.test_ingest_batches import good_name, good_variant, make_mixed_batch

pytestmark = pytest.mark.timeout(300)


@pytest.fixture(scope="module")
def dask_address():
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        yield cluster.scheduler_address


def run_flow(batch, root, address=None, **kw):
    from flows.ingest import ingest

    return ingest(batch_dir=str(batch), warehouse_root=str(root), dask_address=address, **kw)


def batch_rows(root: Path, batch_id: str) -> dict[str, dict]:
    """The manifest rows of one batch, by file name."""
    con = db.connect(Warehouse(root))
    try:
        return manifest.read_batch(con, batch_id)
    finally:
        con.close()


def manifest_rows(root: Path) -> dict[str, dict]:
    con = db.connect(Warehouse(root))
    try:
        rows = {}
        for b in [r[0] for r in con.execute("select distinct batch_id from manifest").fetchall()]:
            rows.update(manifest.read_batch(con, b))
        return rows
    finally:
        con.close()


def normalized_state(root: Path) -> tuple[dict, dict]:
    """Manifest rows and output files with run ids, timestamps and the root taken out."""
    rows = {}
    for name, r in manifest_rows(root).items():
        # the outputs' CRC-32 covers their bytes, which hold the run id (provenance)
        r = {k: (v.replace(str(root), "<root>") if isinstance(v, str) else v) for k, v in r.items()
             if k not in ("flow_run_id", "first_seen_at", "updated_at", "parquet_crc32", "mcap_crc32")}
        rows[name] = r
    files = {}
    for p in sorted(root.rglob("*")):
        if not p.is_file() or p.name.startswith("ss2d.duckdb"):
            continue
        rel = str(p.relative_to(root))
        if p.suffix == ".parquet":
            files[rel] = pq.read_table(p).replace_schema_metadata(None).to_pydict()
        elif p.suffix == ".mcap":
            s = archive.archive_summary(p)
            s["provenance"].pop("flow_run_id", None)
            files[rel] = s
        elif p.parent.name == "reasons":
            d = json.loads(p.read_text())
            d.pop("flow_run_id")
            files[rel] = d
        else:
            files[rel] = p.read_bytes()
    return rows, files


def test_mixed_batch(prefect_harness, dask_address, tmp_path):
    batch, root = tmp_path / "b1", tmp_path / "wh"
    expect = make_mixed_batch(batch, 3)
    report = run_flow(batch, root, dask_address)
    wh = Warehouse.at(root)
    rows = manifest_rows(root)
    assert set(rows) == set(expect)
    n_bad = sum(not e["ok"] for e in expect.values())
    assert report["counts"]["ingested"] == 3 and report["counts"]["quarantined"] == n_bad
    assert report["files_seen"] == len(expect) and report["worker_processes"] >= 1
    for name, e in expect.items():
        r = rows[name]
        if e["ok"]:
            assert r["status"] == "ingested", r["message"]
            assert r["rows"] == e["rows"]
            # no row lost: CSV rows = Parquet rows = MCAP messages per world
            assert pq.read_metadata(wh.path(r["parquet_path"])).num_rows == e["rows"]
            assert wh.path(r["parquet_path"]) == wh.frames_file("b1", r["game_id"])
            assert r["parquet_path"] == wh.stored(wh.frames_file("b1", r["game_id"]))  # relative
            msgs = archive.archive_summary(wh.path(r["mcap_path"]))["messages"]
            assert msgs["/noisy"] == msgs["/accurate"] == e["rows"] == r["mcap_messages"]
            c, _, _ = archive.read_world(wh.path(r["mcap_path"]), "a")
            assert len(c) == e["rows"]
            prov = {k.decode(): v.decode() for k, v in pq.read_schema(wh.path(r["parquet_path"])).metadata.items()}
            assert prov["ss2d.sha256"] == r["sha256"] and prov["ss2d.source_name"] == name
            assert prov["ss2d.flow_run_id"] == r["flow_run_id"] == report["flow_run_id"]
            assert prov["ss2d.layout"] == "A" and prov["ss2d.pipeline_version"]
        else:
            assert r["status"] == "quarantined" and r["reason"] == e["reason"], (name, r["reason"])
            q = wh.path(r["quarantine_path"])
            assert q.read_bytes() == (batch / name).read_bytes()  # never lost
            assert q == wh.quarantine_file("b1", name)
            reason = json.loads(wh.reason_of(q).read_text())
            assert reason["reason"] == e["reason"] and name in reason["message"]
            assert r["parquet_path"] is None
    assert report["rows"] == sum(e["rows"] for e in expect.values() if e["ok"])
    assert report["quarantined_by_reason"]["not_text"] == 2
    assert not list(root.rglob(".tmp-*"))
    # the run is recorded as finished, with its report
    con = db.connect(wh)
    try:
        fin = con.execute("select finished_at, ingested from ingest_runs where flow_run_id = ?",
                          [report["flow_run_id"]]).fetchone()
    finally:
        con.close()
    assert fin[0] is not None and fin[1] == 3
    # the report is a Prefect artifact (markdown) beside a table artifact
    from prefect.artifacts import Artifact

    md = Artifact.get("ingest-b1")
    assert md is not None and "# Ingest report: batch `b1`" in md.data and "not_text" in md.data
    assert Artifact.get("ingest-b1-table") is not None

    # a rerun changes nothing
    before = {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file() and "duckdb" not in p.name}
    state = normalized_state(root)
    again = run_flow(batch, root, dask_address)
    assert again["counts"]["unchanged"] == 3 and again["counts"]["quarantined"] == n_bad
    assert again["counts"]["ingested"] == again["counts"]["replaced"] == 0
    after = {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file() and "duckdb" not in p.name}
    assert after == before
    rows2, files2 = normalized_state(root)
    assert files2 == state[1]
    assert {n: r["status"] for n, r in rows2.items()} == {
        n: ("unchanged" if e["ok"] else "quarantined") for n, e in expect.items()}

    # a changed file is replaced: new partition, old one gone; a fixed bad file is ingested
    old = rows2[good_name(0)]
    first_seen = manifest_rows(root)[good_name(0)]["first_seen_at"]
    (batch / good_name(0)).write_bytes(good_variant(7))
    fixed = next(n for n, e in expect.items() if e["reason"] == "out_of_domain")
    (batch / fixed).write_bytes(good_variant(9))
    third = run_flow(batch, root, dask_address)
    assert third["counts"]["replaced"] == 2
    rows3 = manifest_rows(root)
    new = rows3[good_name(0)]
    assert new["status"] == "replaced" and new["rows"] == 400 - 7 and new["game_id"] != old["game_id"]
    assert wh.path(new["parquet_path"]).exists() and wh.path(new["mcap_path"]).exists()
    assert not wh.path(old["parquet_path"]).exists()
    assert not wh.path(old["mcap_path"]).exists()
    assert not wh.frames_partition("b1", old["game_id"]).exists()
    f = rows3[fixed]
    assert f["status"] == "replaced" and f["reason"] is None and f["quarantine_path"] is None
    assert not wh.quarantine_file("b1", fixed).exists()
    assert not wh.quarantine_reason("b1", fixed).exists()
    assert pq.read_metadata(wh.path(f["parquet_path"])).num_rows == 400 - 9
    assert rows3[good_name(0)]["first_seen_at"] == first_seen


def test_cli_prints_report(prefect_harness, tmp_path, capsys):
    """`ss2d ingest DIR` runs the flow directly (here on its own LocalCluster) and prints the report."""
    from cli.main import main

    batch = tmp_path / "b2"
    make_mixed_batch(batch, 2, bad=False)
    (batch / "junk.csv").write_bytes(b"1,2,3\n")
    rc = main(["ingest", str(batch), "--warehouse", str(tmp_path / "wh"), "--workers", "1", "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "# Ingest report: batch `b2`" in out and "unknown_layout" in out
    assert "| 3 | 2 | 0 | 0 | 1 | 0 |" in out


def test_sigkill_then_rerun_equals_clean_run(prefect_harness, dask_address, tmp_path):
    from prefect.settings import PREFECT_API_URL

    batch = tmp_path / "b3"
    make_mixed_batch(batch, 10)
    clean = tmp_path / "clean"
    run_flow(batch, clean, dask_address)

    crashed = tmp_path / "crashed"
    env = dict(os.environ, PREFECT_API_URL=PREFECT_API_URL.value(), SS2D_WAREHOUSE=str(crashed))
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "ingest", str(batch), "--workers", "1",
                             "--no-progress"], cwd=REPO_ROOT, env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    want = random.Random(0).randint(2, 6)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list((crashed / "lake").rglob("*.parquet"))) + len(list(crashed.glob("quarantine/*/reasons/*"))) >= want:
                break
            time.sleep(0.01)
        assert proc.poll() is None, "the run ended before it could be killed"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the flow process and its Dask workers
        proc.wait()
    partial = len(list((crashed / "lake").rglob("*.parquet")))
    assert 0 < partial < 10

    report = run_flow(batch, crashed, dask_address)
    assert report["counts"]["failed"] == 0
    assert normalized_state(crashed) == normalized_state(clean)
