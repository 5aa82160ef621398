"""Issue 17: a game file with no data rows (a Layout C header line alone) was stored as a 0-row
game, and then every build-training failed its ``manifest_rows_equal_lake_rows`` assertion while
a re-ingest said "unchanged". Reason codes misled: a cycle of 10**12 or a pos_count of 70000 came
out ``non_numeric`` ("conversion error to int32"), and Layouts B and C cast such values silently
(65537 became a pos_count of 1, a cycle 1.5 became 1); a file with old-Mac CR-only line endings was
``unknown_layout`` "first row has 10912 fields". Now: at least one data row, else ``empty_file``,
whatever the layout and whatever blank lines follow; a stored 0-row game of an old warehouse is
named by doctor and quarantined by a re-ingest; the codes say what is wrong, with the file, row,
column and rule."""

from __future__ import annotations

import pytest

from pipeline.warehouse import db
from pipeline.ingest import manifest
from pipeline.ingest.doctor import check_warehouse, problems_of
from pipeline.formats import LAYOUTS
from pipeline.ingest.gamefile import GameFile, read_game_bytes
from pipeline.ingest.ingest_options import DEFAULTS
from pipeline.ingest.worker import _write_outputs
from pipeline.paths import Warehouse
from pipeline.problems import Reason, Report
from tests.badfiles import set_field
from tests.test_ingest import batch_rows
from tests.test_ingest_batches import GOLDEN, good_name, good_variant


@pytest.fixture(scope="module")
def golden():
    gf = read_game_bytes(GOLDEN.read_bytes(), "g.csv")
    assert gf.ok
    return gf


def _header(golden) -> bytes:
    return LAYOUTS["C"].write(golden.table, header=True).split(b"\n", 1)[0]


@pytest.mark.parametrize("tail", [b"\n", b"\n\n\n", b"", b"\r\n\r\n", b"\n \n"])
def test_a_header_line_alone_is_an_empty_file(golden, tail):
    name = good_name(0)
    gf = read_game_bytes(_header(golden) + tail, name)
    assert gf.report.reason == Reason.EMPTY_FILE, gf.report.summary()
    p = gf.report.problems[0]
    assert name in p.message and "no data row" in p.message and "layout C" in p.message and "rule:" in p.message
    assert gf.table is None


@pytest.mark.parametrize("layout", ["A", "B", "C"])
@pytest.mark.parametrize("field,token,code,column", [
    ("cycle", b"1000000000000", Reason.OUT_OF_DOMAIN, "cycle"),
    ("n_ball_pos_count", b"70000", Reason.COUNT_OUT_OF_RANGE, "n_ball_pos_count"),
    ("n_ball_pos_count", b"65537", Reason.COUNT_OUT_OF_RANGE, "n_ball_pos_count"),
])
def test_an_integer_beyond_its_type_is_out_of_its_domain(golden, layout, field, token, code, column):
    L = LAYOUTS[layout]
    data = L.write(golden.table) if layout != "C" else L.write(golden.table, header=True)
    header = 1 if layout == "C" else 0
    j = [c.name for c in L.file_columns].index(field)
    bad = set_field(data, 5 + header, j, token)
    gf = read_game_bytes(bad, "x.csv")
    p = gf.report.problems[0]
    assert p.code == code, gf.report.summary()
    assert p.row == 5 + header and p.column == column and f"row {5 + header}" in p.message
    assert token.decode() in p.message and "must lie in" in p.message and "rule:" in p.message


@pytest.mark.parametrize("layout", ["B", "C"])
def test_a_fraction_in_an_integer_column_is_not_cut(golden, layout):
    L = LAYOUTS[layout]
    data = L.write(golden.table) if layout != "C" else L.write(golden.table, header=True)
    header = 1 if layout == "C" else 0
    gf = read_game_bytes(set_field(data, 5 + header, 0, b"31.5"), "x.csv")
    p = gf.report.problems[0]
    assert p.code == Reason.NON_NUMERIC and p.column == "cycle" and "31.5" in p.message


def test_cr_only_line_endings_are_named(golden):
    gf = read_game_bytes(GOLDEN.read_bytes().replace(b"\n", b"\r"), "mac.csv")
    p = gf.report.problems[0]
    assert p.code == Reason.LINE_ENDINGS and p.row == 1
    assert "mac.csv" in p.message and "CR" in p.message and "old Mac" in p.message
    # CR LF stays fine
    assert read_game_bytes(GOLDEN.read_bytes().replace(b"\n", b"\r\n"), "dos.csv").ok


def test_a_header_only_file_is_quarantined_and_an_old_zero_row_game_is_judged_again(ingest, golden, tmp_path):
    batch, root = tmp_path / "b", tmp_path / "wh"
    batch.mkdir()
    (batch / good_name(0)).write_bytes(good_variant(0))
    hdr = _header(golden) + b"\n\n"
    (batch / good_name(1)).write_bytes(hdr)
    report = ingest(batch, root)
    assert report["counts"]["ingested"] == 1 and report["quarantined_by_reason"] == {"empty_file": 1}
    assert batch_rows(root, "b")[good_name(1)]["reason"] == "empty_file"

    # an old warehouse: the header-only file stored as a 0-row game (what the ingest wrote before)
    name = good_name(2)
    (batch / name).write_bytes(hdr + b"\n")
    wh = Warehouse.at(root)
    empty = golden.table.slice(0, 0)
    gf = GameFile(str(batch / name), read_game_bytes(hdr + b"\n", name).sha256, len(hdr) + 1, Report(name),
                  table=empty, layout="C")
    md = gf.metadata()
    row = {k: md[k] for k in ("game_id", "sha256", "bytes", "layout", "rows")} | \
        {"batch_id": "b", "source_name": name, "status": "ingested", "flow_run_id": "old"}
    row |= _write_outputs(gf, md, wh, "b", "old", DEFAULTS)
    row.pop("bytes_out")
    con = db.connect(wh)
    try:
        assert manifest.upsert(con, [row]) == []
    finally:
        con.close()
    findings = problems_of(check_warehouse(wh))
    assert [f.kind for f in findings] == ["invalid"] and name in findings[0].path
    assert "empty_file" in findings[0].detail and "re-ingest" in findings[0].detail

    again = ingest(batch, root)
    r = batch_rows(root, "b")[name]
    assert r["status"] == "quarantined" and r["reason"] == "empty_file" and r["parquet_path"] is None
    assert again["counts"]["unchanged"] == 1 and again["counts"]["quarantined"] == 2
    assert check_warehouse(wh) == []  # its 0-row Parquet and MCAP are gone
