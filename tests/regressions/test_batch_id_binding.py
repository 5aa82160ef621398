"""Issue 13: the default batch id is the folder's name, so ``ss2d ingest /a/week1`` then
``ss2d ingest /b/week1`` replaced the first folder's games. Now a batch id is bound to the
directory it was first ingested from; another directory under that id is refused (naming both
paths and ``--batch-id``) unless ``--replace-batch`` moves the batch."""

from __future__ import annotations

from pathlib import Path

import duckdb
import pytest

from pipeline.warehouse import db
from pipeline.ingest import manifest
from pipeline.paths import Warehouse
from tests.test_ingest import normalized_state
from tests.test_ingest_batches import good_name, good_variant


def _folders(tmp_path: Path) -> tuple[Path, Path]:
    a, b = tmp_path / "a" / "week1", tmp_path / "b" / "week1"
    a.mkdir(parents=True)
    b.mkdir(parents=True)
    (a / good_name(0)).write_bytes(good_variant(0))
    (a / good_name(1)).write_bytes(good_variant(1))
    (b / good_name(0)).write_bytes(good_variant(2))  # same name, other game
    return a, b


def test_another_folder_under_the_same_id_is_refused_and_moves_only_when_asked(ingest, tmp_path, capsys):
    from cli.main import main

    a, b = _folders(tmp_path)
    root = tmp_path / "wh"
    ingest(a, root)
    before = normalized_state(root)
    # the flow refuses before writing anything
    with pytest.raises(manifest.BatchDirConflict) as err:
        ingest(b, root)
    msg = str(err.value)
    assert str(a.resolve()) in msg and str(b.resolve()) in msg and "--batch-id" in msg and "--replace-batch" in msg
    assert normalized_state(root) == before
    # the command says so in one line, exit 2, before any Prefect work
    capsys.readouterr()
    assert main(["ingest", str(b), "--warehouse", str(root), "--no-progress"]) == 2
    err_out = capsys.readouterr().err.strip()
    assert "\n" not in err_out and str(a.resolve()) in err_out and str(b.resolve()) in err_out
    assert normalized_state(root) == before
    # a warehouse from before the binding (no batches table) is bound from its runs on open
    con = duckdb.connect(str(Warehouse.at(root).database))
    con.execute(f"drop table {manifest.BATCHES_TABLE}")
    con.close()
    with pytest.raises(manifest.BatchDirConflict):
        ingest(b, root)
    assert normalized_state(root) == before
    # an id of its own: both folders' games are kept
    report = ingest(b, root, batch_id="week1-b")
    assert report["counts"]["ingested"] == 1
    con = db.connect(Warehouse(root))
    try:
        assert len(manifest.read_batch(con, "week1")) == 2 and len(manifest.read_batch(con, "week1-b")) == 1
    finally:
        con.close()
    # --replace-batch moves the batch: b's file replaces a's, a's other file leaves the batch
    # (b's game is stored already, as week1-b: week1's row is a duplicate of it, stored once)
    report = ingest(b, root, replace_batch=True)
    assert report["moved_from"] == str(a.resolve()) and report["dropped"] == [good_name(1)]
    assert report["counts"]["duplicate"] == 1
    con = db.connect(Warehouse(root))
    try:
        week1 = manifest.read_batch(con, "week1")
        assert manifest.bound_dir(con, "week1") == str(b.resolve())
    finally:
        con.close()
    assert set(week1) == {good_name(0)} and week1[good_name(0)]["duplicate_of"] == f"week1-b/{good_name(0)}"
    assert not list((Warehouse.at(root).frames / "batch_id=week1").glob("*/*.parquet"))
    # another game in b: now stored under week1
    (b / good_name(3)).write_bytes(good_variant(3))
    report = ingest(b, root)
    assert report["counts"]["ingested"] == 1 and report["counts"]["duplicate"] == 1
    # and now a is the other folder
    with pytest.raises(manifest.BatchDirConflict):
        ingest(a, root)


def test_the_refusal_is_a_users_mistake_wherever_it_is_raised():
    # the CLI's pre-check may be skipped (a busy or older warehouse): the flow's own refusal is
    # then one line and exit code 2 too, through the one UsageError handler of cli.main
    from pipeline.errors import UsageError

    err = manifest.BatchDirConflict("week1", "/a/week1", "/b/week1")
    assert isinstance(err, UsageError) and "--replace-batch" in err.fix and "/a/week1" in str(err)
