"""Issue 18: ``duckdb W/ss2d.duckdb < sql/analysis/pos_count_distribution.sql`` straight after an
ingest gave ``Catalog Error: Table with name int_observation_cells does not exist!``; it worked
only after ``ss2d sql`` had refreshed the derived tables, and a new batch's games were missing from
the analyses until the next refresh. Now every ingest that stores games refreshes the derived
layers on its writer connection before it ends: every ``sql/analysis`` file runs in the plain
``duckdb`` binary (the venv's, as users type it) straight after each ingest, with the new games."""

from __future__ import annotations

import csv
import io
import shutil
import subprocess
import sys
from pathlib import Path

import duckdb

from pipeline.warehouse import db
from pipeline import warehouse as W
from pipeline.warehouse import queries
from pipeline.paths import Warehouse


def _cli() -> str:
    cli = shutil.which("duckdb", path=str(Path(sys.executable).parent))
    assert cli, "the duckdb command-line tool is a project dependency (duckdb-cli)"
    return cli


def _run_every_analysis(database: Path, cwd: Path | None = None) -> dict[str, list[dict]]:
    """Each ``sql/analysis/*.sql`` through the ``duckdb`` binary, as a user types it
    (``cd warehouse && duckdb ss2d.duckdb < ../sql/analysis/X.sql``: the views name their files
    relative to the root): its rows."""
    out = {}
    for path in W.sql_files("analysis"):
        r = subprocess.run([_cli(), "-readonly", "-csv", database.name], input=path.read_text(), capture_output=True,
                           text=True, timeout=120, cwd=database.parent)
        assert r.returncode == 0 and not r.stderr.strip(), (path.name, r.stderr)
        out[path.stem] = list(csv.DictReader(io.StringIO(r.stdout)))
    assert set(out) == set(queries.analysis_names()) and len(out) >= 5
    return out


def _second_game(golden: bytes) -> bytes:
    """Another valid game: the golden file without its last row (another sha256)."""
    lines = golden.splitlines(keepends=True)
    return b"".join(lines[:-1])


def _two_batches(tmp_path, golden_path, golden_bytes):
    """(warehouse root, batch of the golden game, batch of a second game)."""
    b1, b2 = tmp_path / "b1", tmp_path / "b2"
    b1.mkdir()
    b2.mkdir()
    shutil.copy(golden_path, b1 / golden_path.name)
    (b2 / "second.csv").write_bytes(_second_game(golden_bytes))
    return tmp_path / "wh", b1, b2


def test_every_analysis_runs_in_the_duckdb_cli_after_each_ingest(ingest, tmp_path, golden_path, golden_bytes):
    root, b1, b2 = _two_batches(tmp_path, golden_path, golden_bytes)
    elsewhere = None

    report = ingest(b1, root)
    assert report["counts"]["ingested"] == 1 and report["derived"]["refreshed"], report["derived"]
    first = _run_every_analysis(Warehouse(root).database, elsewhere)
    assert {r["batch_id"] for r in first["pos_count_distribution"]} == {"b1"}
    assert {r["batch_id"] for r in first["sequence_lengths"]} == {"b1"}
    assert len(first["unknown_share"]) == 1

    report = ingest(b2, root)
    assert report["counts"]["ingested"] == 1 and report["derived"]["refreshed"], report["derived"]
    second = _run_every_analysis(Warehouse(root).database, elsewhere)
    assert {r["batch_id"] for r in second["pos_count_distribution"]} == {"b1", "b2"}
    assert {r["batch_id"] for r in second["sequence_lengths"]} == {"b1", "b2"}
    assert {r["batch_id"] for r in second["unknown_share"]} == {"b1", "b2"}
    rows = {r["batch_id"]: int(r["rows"]) for r in second["unknown_share"]}
    assert rows["b2"] == rows["b1"] - 1
    samples = lambda a: sum(int(r["samples"]) for r in a["samples_per_pos_count"])  # noqa: E731
    assert samples(second) == samples(first) + rows["b2"]

    # the derived tables equal a refresh from nothing (the incremental ones are exact)
    con = db.connect(Warehouse(root), read_only=True)
    try:
        kept = {n: con.execute(f"select * from {n} order by all").fetchall() for n in W.incremental_names()}
    finally:
        con.close()
    fresh = tmp_path / "fresh"
    shutil.copytree(root, fresh)
    con = db.connect(Warehouse(fresh))
    try:
        for n in W.incremental_names():
            con.execute(f"drop view {n}")
            con.execute(f"drop table {W.kept_table(n)}")
        W.refresh(con, Warehouse(fresh))
        assert {n: con.execute(f"select * from {n} order by all").fetchall() for n in W.incremental_names()} == kept
    finally:
        con.close()

    # `ss2d sql` stores the rows the ingest left for the views to compute; the answers stay the same
    from cli.main import main

    assert main(["sql", "samples_per_pos_count", "--warehouse", str(root)]) == 0
    con = db.connect(Warehouse(root), read_only=True)
    try:
        assert all(W.pending_games(con, Warehouse(root), n) == 0 for n in W.incremental_names())
    finally:
        con.close()
    assert _run_every_analysis(Warehouse(root).database, elsewhere) == second

    # nothing new: no refresh needed, the analyses still answer
    report = ingest(b2, root)
    assert report["counts"]["unchanged"] == 1 and report["derived"] == {"refreshed": False, "seconds": 0.0}
    assert _run_every_analysis(Warehouse(root).database, elsewhere)["unknown_share"] == second["unknown_share"]


def test_a_damaged_partition_elsewhere_does_not_fail_the_ingest(ingest, tmp_path, golden_path, golden_bytes):
    root, b1, b2 = _two_batches(tmp_path, golden_path, golden_bytes)
    ingest(b1, root)
    wh = Warehouse(root)
    (b, g), = W.lake_games(wh)
    bad = wh.frames_file(b, g)
    duckdb.sql(f"copy (select 1 as x) to {db.quote_path(bad)} (format parquet)")
    report = ingest(b2, root)
    assert report["counts"]["ingested"] == 1
    assert report["derived"]["refreshed"] is False and str(bad) in report["derived"]["error"], report["derived"]
