"""Issue 17: a warehouse could not be copied or moved. The manifest stored absolute paths: on a
``cp -a`` copy, ``ss2d doctor`` and ``ss2d ingest`` checked the ORIGINAL's files (a Parquet
deleted in the copy went unnoticed, and the re-ingest then deleted the copy's MCAP files as
unreferenced while reporting them unchanged); after ``mv`` doctor reported every file missing
and orphaned. Now every path a warehouse stores is relative to its root (manifest, runs,
``dim_snapshots``, the views' file patterns, snapshot manifests, the registry), resolved against
the current root, and an older warehouse's absolute paths are migrated by their layout suffix -
the original is never read or touched through a copy."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import duckdb
import pytest

from pipeline.warehouse import db, tables
from pipeline.errors import UsageError
from pipeline.paths import FRAMES_PATTERN, Warehouse, file_pattern, layout_suffix
from tests.test_ingest import batch_rows
from tests.test_ingest_batches import bad_files, good_name, good_variant


def _cli(capsys, *argv: str) -> tuple[int, str, str]:
    from cli.main import main

    capsys.readouterr()
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def _batch(tmp_path: Path, n: int = 4) -> Path:
    batch = tmp_path / "b"
    batch.mkdir()
    for i in range(n):
        (batch / good_name(i)).write_bytes(good_variant(i))
    bad_name, (_code, data) = next((k, v) for k, v in bad_files().items() if k.endswith("_non_numeric.csv"))
    (batch / bad_name).write_bytes(data)
    return batch


def _state(root: Path) -> dict[str, tuple]:
    """Every file under ``root``: size, mtime and sha256 (what touching it would change)."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.is_symlink():
            st = p.stat()
            out[str(p.relative_to(root))] = (st.st_size, st.st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
    return out


def _copy(src: Path, dst: Path) -> None:
    """``cp -a``."""
    shutil.copytree(src, dst, symlinks=True, copy_function=shutil.copy2)


def _stored_texts(root: Path) -> list[str]:
    """Everything the warehouse stores that may name a path: the path columns of its tables, the
    ingest runs' rows, its view definitions, and every JSON file under it (snapshot manifests,
    quarantine reasons, the registry)."""
    texts = []
    con = db.connect(Warehouse(root), read_only=True)
    try:
        for t in tables.TABLES:
            if t.paths:
                texts += [v for c in t.paths for (v,) in con.execute(f"select {c} from {t.name}").fetchall() if v]
        texts += [str(r) for r in con.execute("select * from ingest_runs").fetchall()]
        texts += [s for (s,) in con.execute("select sql from duckdb_views() where not internal").fetchall()]
    finally:
        con.close()
    for p in root.rglob("*"):
        if p.is_file() and p.suffix in (".json", ".jsonl"):
            texts.append(p.read_text())
    return texts


def test_stored_paths_are_relative_and_resolve_under_the_current_root(tmp_path):
    wh = Warehouse(tmp_path / "wh")
    f = wh.frames_file("b1", "g1")
    assert wh.stored(f) == "lake/frames/batch_id=b1/game_id=g1/part-0.parquet"
    assert wh.path(wh.stored(f)) == f
    # an absolute path of another (the original) root: its layout suffix, under this root
    assert wh.path("/some/where/old/archive/batch_id=b1/g1.mcap") == wh.archive_file("b1", "g1")
    assert layout_suffix("/x/quarantine/batch_id=b1/files/a.csv") == "quarantine/batch_id=b1/files/a.csv"
    assert layout_suffix("/x/snapshots/s1/windows.parquet") == "snapshots/s1/windows.parquet"
    for outside in ("/etc/passwd", "/x/lake/frames/batch_id=b1/part-0.parquet"):
        with pytest.raises(ValueError):
            wh.path(outside)
    with pytest.raises(ValueError):
        wh.stored("../elsewhere/x")
    assert file_pattern("snapshots/s1/windows.parquet") == "snapshots/s1/[w]indows.parquet"
    # a root DuckDB's file_search_path cannot name is one line, not a silent wrong lookup
    with pytest.raises(UsageError, match="comma"):
        db.connect(Warehouse(tmp_path / "a,b"))


def test_a_copy_checks_and_repairs_its_own_files_never_the_originals(ingest, tmp_path, capsys):
    batch, w = _batch(tmp_path), tmp_path / "W"
    ingest(batch, w)
    assert _cli(capsys, "doctor", "--warehouse", str(w))[0] == 0
    w2 = tmp_path / "W2"
    _copy(w, w2)
    before = _state(w)
    rows = batch_rows(w2, "b")
    wh2 = Warehouse.at(w2)
    gone = wh2.path(rows[good_name(1)]["parquet_path"])
    assert gone.is_relative_to(w2)
    gone.unlink()

    rc, out, _err = _cli(capsys, "doctor", "--warehouse", str(w2))
    assert rc == 1 and out.splitlines() == [l for l in out.splitlines() if l.startswith("missing: lake/frames/")]
    assert len(out.splitlines()) == 1 and good_name(1) in out
    mcaps = sorted(p.name for p in wh2.archive_batch("b").glob("*.mcap"))
    assert len(mcaps) == 4

    report = ingest(batch, w2)
    c = report["counts"]
    assert c["repaired"] == 1 and c["unchanged"] == 3 and c["quarantined"] == 1, c
    assert gone.is_file()
    assert sorted(p.name for p in wh2.archive_batch("b").glob("*.mcap")) == mcaps  # nothing of W2's deleted
    assert _cli(capsys, "doctor", "--warehouse", str(w2))[0] == 0
    assert _state(w) == before  # the original untouched

    # and nothing of the original is read: without it, the copy works the same
    shutil.rmtree(w)
    assert _cli(capsys, "doctor", "--warehouse", str(w2))[0] == 0
    again = ingest(batch, w2)
    assert again["counts"]["unchanged"] == 4 and again["counts"]["quarantined"] == 1, again["counts"]
    assert _cli(capsys, "doctor", "--warehouse", str(w2))[0] == 0
    for text in _stored_texts(w2):
        assert str(w) + os.sep not in text and str(w2) + os.sep not in text, text[:300]


def _count_query(tmp_path):
    """A user's SQL file counting the rows of both file views (the lake's frames, the windows)."""
    query = tmp_path / "q.sql"
    query.write_text("select (select count(*) from stg_frames) as frames, (select count(*) from fct_windows) as windows")
    return query


def test_a_moved_warehouse_works_as_before(ingest, tmp_path, capsys):
    batch, w = _batch(tmp_path), tmp_path / "W"
    ingest(batch, w)
    assert _cli(capsys, "build-training", "--no-flow", "--warehouse", str(w), "--lookbacks", "1")[0] == 0
    query = _count_query(tmp_path)
    rc, out, _ = _cli(capsys, "sql", "--file", str(query), "--warehouse", str(w), "--csv")
    assert rc == 0
    counts = out.splitlines()[1]
    frames, windows = map(int, counts.split(","))
    assert frames == sum(good_variant(i).count(b"\n") for i in range(4)) and windows > 0

    w3 = tmp_path / "W3"
    shutil.move(w, w3)
    assert not w.exists()
    rc, out, err = _cli(capsys, "doctor", "--warehouse", str(w3))
    assert (rc, out) == (0, ""), out + err
    # the views as they were stored (no refresh) read the moved lake and snapshots
    assert _cli(capsys, "sql", "--file", str(query), "--warehouse", str(w3), "--csv", "--no-refresh")[1] \
        .splitlines()[1] == counts
    assert _cli(capsys, "sql", "--file", str(query), "--warehouse", str(w3), "--csv")[1].splitlines()[1] == counts
    assert _cli(capsys, "build-training", "--no-flow", "--warehouse", str(w3), "--lookbacks", "2")[0] == 0
    snaps = sorted(p.name for p in (w3 / "snapshots").iterdir())
    assert len(snaps) == 2
    again = ingest(batch, w3)
    assert again["counts"]["unchanged"] == 4, again["counts"]
    assert _cli(capsys, "doctor", "--warehouse", str(w3))[0] == 0

    # no path the warehouse stores is absolute (the input batch directory lies outside it)
    con = db.connect(Warehouse(w3), read_only=True)
    try:
        for t in tables.TABLES:
            for c in t.paths:
                values = [v for (v,) in con.execute(f"select {c} from {t.name}").fetchall() if v]
                assert values, (t.name, c)  # every kind is there: stored games, a quarantined file, snapshots
                assert all(not v.startswith("/") for v in values), (t.name, c, values)
        views = dict(con.execute("select view_name, sql from duckdb_views() where not internal").fetchall())
    finally:
        con.close()
    assert f"'{FRAMES_PATTERN}'" in views["stg_frames"]
    # the views over files are the ones an older warehouse's migration rewrites
    assert {n for n, sql in views.items() if "read_parquet" in sql} == set(tables.FILE_VIEWS)
    assert all("'/" not in sql for sql in views.values()), views
    for s in snaps:
        manifest = json.loads((w3 / "snapshots" / s / "manifest.json").read_text())
        assert manifest["sources"] and all(not r["parquet_path"].startswith("/") for r in manifest["sources"])
    for text in _stored_texts(w3):
        assert str(tmp_path) + os.sep + "W" not in text, text[:300]


def _make_old(wh: Warehouse, original: Path) -> None:
    """Rewrite a warehouse the way versions before issue 17 stored it, as a copy of ``original``:
    absolute paths under the original's root in the manifest and ``dim_snapshots``, and views
    over the original's absolute paths (made while it exists, as the old code made them)."""
    con = duckdb.connect(str(wh.database))
    try:
        for t in tables.TABLES:
            for c in t.paths:
                con.execute(f"update {t.name} set {c} = ? || '/' || {c} where {c} is not null", [str(original)])
        for name, sql in con.execute("select view_name, sql from duckdb_views() where not internal").fetchall():
            old = sql.replace(f"'{FRAMES_PATTERN}'", f"'{original}/{FRAMES_PATTERN}'")
            for s in (wh.root / "snapshots").glob("*"):
                old = old.replace(f"'{file_pattern(f'snapshots/{s.name}/windows.parquet')}'",
                                  f"'{original}/snapshots/{s.name}/windows.parquet'")
            if old != sql:
                con.execute("CREATE OR REPLACE VIEW " + old[len("CREATE VIEW "):])
        assert any("'/" in s for (s,) in con.execute("select sql from duckdb_views() where not internal").fetchall())
    finally:
        con.close()


def test_an_old_copy_with_absolute_paths_is_migrated_without_reading_the_original(ingest, tmp_path, capsys):
    batch, w0 = _batch(tmp_path), tmp_path / "W0"
    ingest(batch, w0)
    assert _cli(capsys, "build-training", "--no-flow", "--warehouse", str(w0), "--lookbacks", "1")[0] == 0
    query = _count_query(tmp_path)
    counts = _cli(capsys, "sql", "--file", str(query), "--warehouse", str(w0), "--csv")[1].splitlines()[1]
    w1 = tmp_path / "W1"
    _copy(w0, w1)
    wh1 = Warehouse.at(w1)
    _make_old(wh1, w0)
    rows = batch_rows(w0, "b")  # (read from the original, before it goes)
    shutil.rmtree(w0)

    # readers first (no migration yet): doctor and a query on the views as stored
    rc, out, err = _cli(capsys, "doctor", "--warehouse", str(w1))
    assert (rc, out) == (0, ""), out + err
    assert _cli(capsys, "sql", "--file", str(query), "--warehouse", str(w1), "--csv", "--no-refresh")[1] \
        .splitlines()[1] == counts
    # a writer's connection migrates: every stored path relative, the views too
    con = db.connect(wh1)
    try:
        for t in tables.TABLES:
            for c in t.paths:
                values = [v for (v,) in con.execute(f"select {c} from {t.name}").fetchall() if v]
                assert all(not v.startswith("/") for v in values), (t.name, c, values)
        assert not [s for (s,) in con.execute("select sql from duckdb_views() where not internal").fetchall()
                    if "'/" in s]
        got = manifest_paths(con)
    finally:
        con.close()
    assert got == {n: r["parquet_path"] for n, r in rows.items() if r["parquet_path"]}
    report = ingest(batch, w1)
    assert report["counts"]["unchanged"] == 4 and report["counts"]["quarantined"] == 1, report["counts"]
    assert len(list(wh1.archive_batch("b").glob("*.mcap"))) == 4
    assert _cli(capsys, "doctor", "--warehouse", str(w1))[0] == 0
    assert _cli(capsys, "sql", "--file", str(query), "--warehouse", str(w1), "--csv")[1].splitlines()[1] == counts


def manifest_paths(con) -> dict[str, str]:
    return dict(con.execute("select source_name, parquet_path from manifest where parquet_path is not null").fetchall())


def test_a_moved_registry_resumes_and_exports_in_its_own_warehouse(tmp_path, capsys):
    """A run stores no root: config.json names the snapshot by id and no warehouse, so a run
    resumed after a move reads the moved snapshot and writes the moved registry."""
    from tests.helpers_snapshot import golden_snapshot

    snap_dir = golden_snapshot(tmp_path / "a")
    w, sid = snap_dir.parent.parent, snap_dir.name
    rc, out, err = _cli(capsys, "train", "--snapshot", sid, "--warehouse", str(w), "--model", "dnn1", "--epochs", "1",
                        "--eval-batches", "2", "--quiet")
    assert rc == 0, err
    run_id = json.loads(out)["run_id"]
    assert _cli(capsys, "models", "export", run_id, "--warehouse", str(w))[0] == 0
    w3 = tmp_path / "moved"
    shutil.move(w, w3)
    config = json.loads((w3 / "models" / "runs" / run_id / "config.json").read_text())
    assert config["snapshot"] == sid and config["warehouse"] is None
    rc, out, err = _cli(capsys, "train", "--resume", run_id, "--warehouse", str(w3), "--epochs", "2", "--quiet")
    assert rc == 0, err
    assert Path(json.loads(out)["run_dir"]).parent.parent.parent == w3
    assert not w.exists()
    for text in _stored_texts(w3):
        assert str(w) + os.sep not in text and str(w3) + os.sep not in text, text[:300]


def test_an_old_view_whose_files_are_gone_never_reads_the_original(tmp_path):
    """An old view over the original's lake, in a copy whose own lake is empty: a reader gets
    one line to refresh (not the original's rows), a writer drops the view until a refresh."""
    from pipeline import warehouse as W
    from tests.test_warehouse import make_lake

    w0 = make_lake(tmp_path / "W0", n_games=2, batches=("b1",))
    W.open_warehouse(w0).close()
    w1 = tmp_path / "W1"
    _copy(w0.root, w1)
    _make_old(Warehouse(w1), w0.root)
    shutil.rmtree(w1 / "lake")
    con = db.connect(Warehouse(w1), read_only=True)
    try:
        with pytest.raises(duckdb.Error, match="out of date"):
            con.execute("select count(*) from stg_frames").fetchall()
    finally:
        con.close()
    con = db.connect(Warehouse(w1))
    try:
        assert W.object_kind(con, "stg_frames") is None
        W.refresh(con, Warehouse(w1))
        assert con.execute("select count(*) from stg_frames").fetchone()[0] == 0
    finally:
        con.close()
    # the original is still there (an old view over it would have answered its rows)
    assert next((w0.root / "lake").rglob("*.parquet"), None) is not None
