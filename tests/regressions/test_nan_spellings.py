"""Issue 13: ``NAN``, ``-NaN``, ``+nan`` (any case, any sign) parsed to a float NaN that passed
every range check; one in the accurate block broke every query. Now every spelling is NULL on
both parse paths, a NULL where a value is required is a rejection naming row, cycle and column,
and no NaN is left in any column of what is stored."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline import schema
from pipeline.formats import LAYOUTS, fastcsv
from pipeline.ingest.gamefile import read_game_bytes
from pipeline.paths import Warehouse
from pipeline.problems import Reason
from pipeline.ingest.validate import validate_table
from tests.test_ingest import manifest_rows
from tests.test_ingest_batches import ACC_BALL_X, GOLDEN, _join, _lines, _set

SPELLINGS = ["NAN", "-NaN", "+nan", "nAn", "+NaN", "-NAN", "Nan"]
NAME = GOLDEN.name


def respelled(spellings: list[str]) -> bytes:
    """The golden file with every ``nan`` field written in the next of ``spellings``."""
    out, k = [], 0
    for line in _lines():
        f = line.split(",")
        for j, tok in enumerate(f):
            if tok == "nan":
                f[j] = spellings[k % len(spellings)]
                k += 1
        out.append(",".join(f))
    assert k > 100
    return _join(out)


def _float_nans(table: pa.Table) -> int:
    return sum(int(np.isnan(c.to_numpy(zero_copy_only=False)).sum()) for c in table.columns
               if pa.types.is_floating(c.type) and c.null_count == 0)


def test_every_spelling_is_null_and_the_table_equals_lowercase_nan(golden_bytes):
    want = read_game_bytes(golden_bytes, NAME)
    data = respelled(SPELLINGS)
    got = read_game_bytes(data, NAME)
    assert got.ok, got.report.summary()
    assert got.table.equals(want.table)
    # the general (pyarrow) path reads the same
    general = LAYOUTS["A"].parse_general(data, NAME)
    assert fastcsv.parse(data, *LAYOUTS["A"]._fast_fields()).equals(general)
    assert _float_nans(got.table) == 0


@pytest.mark.parametrize("tok", SPELLINGS)
def test_nan_in_the_accurate_block_is_rejected_with_row_cycle_column(tok):
    lines = _lines()
    data = _join(_set(lines, 20, ACC_BALL_X, tok))
    gf = read_game_bytes(data, NAME)
    assert not gf.ok
    p = gf.report.problems[0]
    assert p.code == Reason.MISSING_REQUIRED
    assert (p.row, p.cycle, p.column) == (21, int(lines[20].split(",")[0]), "a_ball_x")
    assert NAME in p.message and "row 21" in p.message and "a_ball_x" in p.message


def test_a_float_nan_left_by_any_parse_is_rejected(golden_bytes):
    t = read_game_bytes(golden_bytes, NAME).table
    i = t.column_names.index("n_ball_vx")
    vals = t.column(i).to_numpy(zero_copy_only=False).copy()
    vals[7] = np.nan
    t = t.set_column(i, "n_ball_vx", pa.array(vals, pa.float32()))
    problems = validate_table(t, NAME)
    assert [p.code for p in problems] == [Reason.NON_FINITE]
    assert problems[0].row == 8 and problems[0].column == "n_ball_vx"


def test_ingest_stores_no_nan_and_quarantines_a_required_nan(ingest, tmp_path):
    batch, root = tmp_path / "b", tmp_path / "wh"
    batch.mkdir()
    (batch / NAME).write_bytes(respelled(SPELLINGS))
    bad = "2026-12-12-10-31-15_9_E6001.csv"
    (batch / bad).write_bytes(_join(_set(_lines(), 20, ACC_BALL_X, "NAN")))
    report = ingest(batch, root)
    rows = manifest_rows(root)
    assert report["counts"]["ingested"] == 1 and report["counts"]["quarantined"] == 1
    assert rows[bad]["status"] == "quarantined" and rows[bad]["reason"] == Reason.MISSING_REQUIRED.value
    assert "row 21" in rows[bad]["message"] and "a_ball_x" in rows[bad]["message"]
    stored = pq.read_table(Warehouse.at(root).path(rows[NAME]["parquet_path"]))
    assert stored.num_rows == len(_lines())
    assert _float_nans(stored) == 0
    # the empty slots' 8-field blocks are NULL, as with lowercase nan
    assert stored.column("n_opp1_x").null_count == 22
    assert stored.select(list(schema.FRAME_COLUMNS)).equals(
        read_game_bytes(GOLDEN.read_bytes(), NAME).table.cast(stored.select(list(schema.FRAME_COLUMNS)).schema))
