"""The snapshot's one contract (pipeline/snapshot/__init__.py) and the build's plan (pipeline/snapshot/plan.py):
the Python sequence ids equal the warehouse's, the writer refuses rows that disagree with the SQL's
plan, the window mart yields the declared columns, the fct_windows view follows a build, and a
reference to a snapshot resolves (or fails in one line) from pipeline.snapshot."""

from __future__ import annotations

import dataclasses

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from pipeline import paths, schema
from pipeline.warehouse import db
from pipeline import snapshot as S
from pipeline import warehouse as W
from pipeline.errors import UsageError
from pipeline.ingest.gamefile import playon_sequences
from pipeline.lake import write_frames
from pipeline.snapshot.build import build_snapshot, windows_query, write_features
from pipeline.snapshot.plan import GamePlan, plan_build
from pipeline.snapshot.splits import SplitSpec
from tests.test_warehouse import lake_tables, make_lake


@pytest.fixture(scope="module")
def lake(tmp_path_factory):
    return make_lake(tmp_path_factory.mktemp("contract") / "warehouse", n_games=4)


@pytest.fixture(scope="module")
def built(lake):
    return build_snapshot(lake, lookbacks=(1, 5), workers=1, overlap=False, snapshot_id="contract")


def _sql_sequences(con) -> dict:
    out: dict = {}
    for b, g, s, n in con.execute("select batch_id, game_id, start_cycle, length from int_playon_sequences "
                                  "order by batch_id, game_id, sequence_id").fetchall():
        out.setdefault((b, g), []).append((s, n))
    return out


def test_python_sequence_ids_equal_the_warehouse(lake):
    con = W.open_warehouse(lake)
    want = _sql_sequences(con)
    con.close()
    tables = lake_tables(lake)
    assert set(want) == set(tables)
    for key, t in tables.items():
        cycles = t.column("cycle").to_numpy()
        seq = schema.sequence_ids(cycles)
        starts = np.flatnonzero(np.r_[True, np.diff(seq) != 0])
        got = list(zip(cycles[starts].tolist(), np.diff(np.r_[starts, len(seq)]).tolist()))
        assert got == want[key], key
        assert playon_sequences(cycles) == len(want[key]) == int(seq.max()) + 1
    assert sum(len(v) for v in want.values()) > len(want)  # the variants have gaps


def test_rows_file_takes_the_sequences_of_the_warehouse(lake, built):
    rows = pq.read_table(built.path / paths.SNAPSHOT_ROWS)
    con = db.connect(lake, read_only=True)
    want = _sql_sequences(con)
    con.close()
    assert rows.schema.equals(S.rows_schema(False))
    for g in built.manifest.games:
        mine = rows.filter(pc.equal(rows.column("game_id"), g.game_id))
        assert mine.column("row").to_pylist() == list(range(g.row_start, g.row_start + g.rows))
        expected = np.repeat(np.arange(len(want[(g.batch_id, g.game_id)])),
                             [n for _, n in want[(g.batch_id, g.game_id)]])
        np.testing.assert_array_equal(mine.column("sequence_id").to_numpy(), expected)


def test_writer_refuses_rows_that_disagree_with_the_plan(tmp_path):
    wh = make_lake(tmp_path / "warehouse", n_games=2)
    con = db.connect(wh)
    try:
        W.refresh(con, wh, analysis=False)
        plan = plan_build(con, wh, lookbacks=(5,), split=SplitSpec(method="games"), unknown="paper")
    finally:
        con.close()
    out = tmp_path / "out"
    out.mkdir()
    assert write_features(wh, plan, out, workers=1)["n_rows"] == plan.n_rows  # as planned: fine
    # the same number of rows, but the last cycle moved 5 cycles on: one sequence more than the plan
    g = plan.games[0]
    t = pq.read_table(wh.frames_file(g.batch_id, g.game_id)).sort_by("cycle")
    cycles = t.column("cycle").to_numpy().copy()
    cycles[-1] += 5
    t = t.set_column(t.schema.get_field_index("cycle"), "cycle", pa.array(cycles, t.schema.field("cycle").type))
    write_frames(t, wh, g.batch_id, g.game_id, {"source_name": "moved.csv", "sha256": "x", "layout": "A"})
    with pytest.raises(ValueError, match=rf"game {g.game_id} .*PlayOn sequence {len(g.sequence_starts) - 1} "
                                         r".*int_playon_sequences"):
        write_features(wh, plan, out, workers=1)


def test_game_plan_is_frozen_and_checks_itself():
    g = GamePlan("g1", "b1", None, "f.csv", 9, "train", row_start=0, rows=5, sequence_starts=(10, 20),
                 sequence_lengths=(3, 2))
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.row_start = 3  # type: ignore[misc]
    with pytest.raises(ValueError, match="cover 5 rows, not 6"):
        dataclasses.replace(g, rows=6)
    with pytest.raises(ValueError, match="unknown split"):
        dataclasses.replace(g, split="holdout")
    with pytest.raises(ValueError, match="4 rows, expected 5"):
        g.check_rows(np.array([10, 11, 12, 20]))
    assert g.check_rows(np.array([10, 11, 12, 20, 21])).tolist() == [0, 0, 0, 1, 1]


def test_window_mart_yields_the_declared_columns(lake, built):
    con = db.connect(lake, read_only=True)
    try:
        rel = con.sql(windows_query(built.snapshot_id, (5,)))
        names, types = rel.columns, [str(t).lower() for t in rel.types]
    finally:
        con.close()
    assert names == [n for n, _ in S.WINDOW_COLUMNS]
    assert types == [t for _, t in S.WINDOW_COLUMNS]
    assert pq.read_schema(built.path / paths.SNAPSHOT_WINDOWS).equals(S.window_schema(), check_metadata=False)


def test_fct_windows_follows_a_build_without_a_refresh(lake, built):
    res = build_snapshot(lake, lookbacks=(3,), workers=1, snapshot_id="contract-2")
    con = db.connect(lake, read_only=True)  # no refresh: the view the build left
    try:
        got = dict(con.execute("select snapshot_id, count(*) from fct_windows group by all").fetchall())
    finally:
        con.close()
    assert got[built.snapshot_id] == sum(sum(c.values()) for c in built.manifest.windows.values())
    assert got[res.snapshot_id] == sum(res.manifest.windows["3"].values())


def test_summary_counts_games_per_split(built):
    s = built.summary()
    assert list(s["games"]) == list(S.SPLITS)
    assert sum(s["games"].values()) == len(built.manifest.games) == 4
    assert s["n_rows"] == sum(g.rows for g in built.manifest.games)


def test_resolve_snapshot_by_id_by_directory_or_one_line(lake, built):
    assert S.resolve_snapshot("contract", lake).snapshot_id == "contract"
    assert S.resolve_snapshot(str(built.path)).manifest.n_rows == built.manifest.n_rows
    with pytest.raises(UsageError, match="not a snapshot id"):
        S.resolve_snapshot("../nowhere", lake)
    with pytest.raises(UsageError, match="no manifest.json"):
        S.resolve_snapshot("missing", lake)


def test_splits_are_declared_once():
    import pipeline.snapshot.splits

    assert pipeline.snapshot.splits.SPLITS is S.SPLITS
