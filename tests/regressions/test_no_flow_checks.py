"""Issue 11, part 5: ``ss2d build-training --no-flow`` skipped the ``sql/tests`` assertions that
the flow runs before building, and so built a snapshot over a lake that breaks them. Both now
go through the same front door, ``pipeline.snapshot.build.build_snapshot``. Issue 17: the refusal is one line, exit code 2
(it was a traceback)."""

from __future__ import annotations

import pytest

from cli.main import main
from pipeline.warehouse import db
from pipeline.paths import Warehouse
from tests.helpers_snapshot import golden_pieces, ingest_files


@pytest.fixture()
def broken_lake(tmp_path):
    """Two games whose manifest row counts disagree with their partitions."""
    root = tmp_path / "wh"
    ingest_files(golden_pieces(tmp_path / "csv", 2), root, "b1")
    con = db.connect(Warehouse(root))
    try:
        con.execute("update manifest set rows = rows + 1")
    finally:
        con.close()
    return root


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_no_flow_refuses_a_lake_that_breaks_the_sql_tests(broken_lake, capsys):
    assert main(["build-training", "--no-flow", "--warehouse", str(broken_lake), "--lookbacks", "1"]) == 2
    err = _one_line(capsys)
    assert "warehouse assertions failed: manifest_rows_equal_lake_rows" in err and "ss2d sql --tests" in err, err
    assert not any(Warehouse.at(broken_lake).snapshots.glob("*"))


def test_no_check_skips_them(broken_lake, capsys):
    """``--no-check`` skips the assertions (the builder's own count check still refuses)."""
    assert main(["build-training", "--no-flow", "--no-check", "--warehouse", str(broken_lake), "--lookbacks", "1"]) == 2
    err = _one_line(capsys)
    assert "warehouse assertions failed" not in err and "the manifest says 201 rows" in err and "ss2d doctor" in err
