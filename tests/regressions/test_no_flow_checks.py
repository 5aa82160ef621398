"""Issue 11, part 5: ``ss2d build-training --no-flow`` skipped the ``sql/tests`` assertions that
the flow runs before building, and so built a snapshot over a lake that breaks them. Both now
call the same ``pipeline.build_training`` steps."""

from __future__ import annotations

import pytest

from flows.cli import main
from pipeline import db
from pipeline.paths import Warehouse
from tests.helpers_snapshot import golden_pieces, ingest_files


@pytest.fixture()
def broken_lake(tmp_path):
    """Two games whose manifest row counts disagree with their partitions."""
    root = tmp_path / "wh"
    ingest_files(golden_pieces(tmp_path / "csv", 2), root, "b1")
    con = db.connect(Warehouse.at(root))
    try:
        con.execute("update manifest set rows = rows + 1")
    finally:
        con.close()
    return root


def test_no_flow_refuses_a_lake_that_breaks_the_sql_tests(broken_lake):
    with pytest.raises(ValueError, match="warehouse assertions failed: manifest_rows_equal_lake_rows"):
        main(["build-training", "--no-flow", "--warehouse", str(broken_lake), "--lookbacks", "1"])
    assert not any(Warehouse.at(broken_lake).snapshots.glob("*"))


def test_no_check_skips_them(broken_lake):
    """``--no-check`` skips the assertions (the builder's own count check still refuses)."""
    with pytest.raises(ValueError) as e:
        main(["build-training", "--no-flow", "--no-check", "--warehouse", str(broken_lake), "--lookbacks", "1"])
    assert "warehouse assertions failed" not in str(e.value) and "the manifest says 201 rows" in str(e.value)
