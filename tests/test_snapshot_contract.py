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
from pipeline.paths import Warehouse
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
    rows = pq.read_table(built.path / S.FILES["rows"])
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
    assert pq.read_schema(built.path / S.FILES["windows"]).equals(S.window_schema(), check_metadata=False)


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


# -------------------------------------------------------------------------------------------
# A snapshot that describes itself: its manifest names its files and the window index's schema


def test_the_manifest_records_its_files_and_the_window_schema(built):
    raw = __import__("json").loads((built.path / paths.SNAPSHOT_MANIFEST).read_text())
    assert raw["files"] == S.FILES
    assert sorted(p.name for p in built.path.iterdir()) == sorted([paths.SNAPSHOT_MANIFEST, *S.FILES.values()])
    ws = raw["window_schema"]
    snap = S.open_snapshot(built.path)
    assert snap.window_schema == S.WindowSchema()
    # the columns and types it records are those of the file
    got = pq.read_schema(snap.file("windows"))
    assert got.equals(S.WindowSchema(**ws).arrow(), check_metadata=False)
    # the groups name columns of the file, one per opponent
    for group in ("targets", "pos_counts", "distances"):
        assert set(ws[group]) <= set(got.names) and len(ws[group]) in (11, 22), group
    # the file is in the recorded order, and its distances on the recorded step
    w = snap.window_index
    keys = list(zip(*(w.column(c).to_pylist() for c in ws["order"])))
    assert keys == sorted(keys) and len(keys) > 0
    d = S.column_array(w, ws["distances"], np.float64)
    d = d[np.isfinite(d)]
    assert d.size and np.allclose(d / ws["dist_step"], np.round(d / ws["dist_step"]), atol=1e-3)


def _copy_snapshot(src, dst, edit):
    import json
    import shutil

    shutil.copytree(src, dst)
    m = json.loads((dst / paths.SNAPSHOT_MANIFEST).read_text())
    edit(m, dst)
    (dst / paths.SNAPSHOT_MANIFEST).write_text(json.dumps(m))
    return dst


def test_an_old_manifest_without_files_or_schema_still_opens(built, tmp_path):
    def old(m, _):
        del m["files"], m["window_schema"]

    snap = S.open_snapshot(_copy_snapshot(built.path, tmp_path / "old", old))
    assert snap.manifest.files == S.FILES and snap.window_schema == S.WindowSchema()
    new = S.open_snapshot(built.path)
    for split in S.SPLITS:
        assert snap.windows(split, 5).equals(new.windows(split, 5))
    assert snap.features.shape == new.features.shape


def test_readers_take_the_file_names_the_manifest_gives(built, tmp_path):
    def renamed(m, d):
        (d / "windows.parquet").rename(d / "index.parquet")
        m["files"]["windows"] = "index.parquet"

    snap = S.open_snapshot(_copy_snapshot(built.path, tmp_path / "renamed", renamed))
    assert snap.file("windows").name == "index.parquet"
    assert snap.windows("train", 5).equals(S.open_snapshot(built.path).windows("train", 5))
    with pytest.raises(ValueError, match="files must name"):
        _copy_snapshot(built.path, tmp_path / "outside", lambda m, d: m["files"].update(windows="../x.parquet"))
        S.open_snapshot(tmp_path / "outside")


def test_snapshot_windows_filters_and_orders(built):
    snap = S.open_snapshot(built.path)
    for L in (1, 5):
        parts = []
        for split in S.SPLITS:
            t = snap.windows(split, L)
            assert t.num_rows == built.manifest.windows[str(L)][split]
            assert set(t.column("split").to_pylist()) <= {split} and set(t.column("lookback").to_pylist()) <= {L}
            ends = t.column("end_row").to_numpy()
            assert np.all(np.diff(ends) > 0)
            parts.append(t)
        every = snap.windows(None, L)
        assert every.num_rows == sum(p.num_rows for p in parts)
        assert np.all(np.diff(every.column("end_row").to_numpy()) > 0)
    assert snap.lookbacks == [1, 5]
    with pytest.raises(ValueError, match=r"no windows of lookback 7; it has \[1, 5\]"):
        snap.windows("train", 7)
    with pytest.raises(ValueError, match="split must be one of"):
        snap.windows("holdout", 5)


def test_load_windows_takes_the_groups_of_the_schema(built):
    from training.data import load_windows

    snap = S.open_snapshot(built.path)
    w = load_windows(snap, "train", 5)
    t = snap.windows("train", 5)
    assert w.targets.shape == (t.num_rows, 22) and w.pos_count.shape == w.dist.shape == (t.num_rows, 11)
    np.testing.assert_array_equal(w.end_rows, t.column("end_row").to_numpy())
    np.testing.assert_array_equal(w.targets[:, 3], t.column("a_opp2_y").to_numpy())
    pcs = t.column("n_opp4_pos_count").cast(pa.float64()).fill_null(np.nan).to_numpy()
    np.testing.assert_array_equal(w.pos_count[:, 3], pcs.astype(np.float32))
    np.testing.assert_array_equal(w.dist[:, 10], t.column("dist_opp11").to_numpy())


# -------------------------------------------------------------------------------------------
# fct_windows: declared empty by the warehouse before any snapshot, made over files by publishing


def _view_sql(con) -> str:
    return con.execute("select sql from duckdb_views() where view_name = 'fct_windows' and not temporary").fetchone()[0]


def test_a_warehouse_without_snapshots_declares_an_empty_fct_windows(tmp_path):
    wh = make_lake(tmp_path / "w", n_games=2)
    con = W.open_warehouse(wh)
    try:
        desc = con.execute("describe fct_windows").fetchall()
        assert [(r[0], r[1].lower()) for r in desc] == list(S.WINDOW_COLUMNS)
        assert con.execute("select count(*) from fct_windows").fetchone()[0] == 0
        assert "read_parquet" not in _view_sql(con)
        assert all(r.ok for r in W.run_sql_tests(con))
    finally:
        con.close()


def test_publishing_makes_fct_windows_and_a_refresh_leaves_it(tmp_path):
    import shutil

    from pipeline.snapshot.view import renew_windows_view

    wh = make_lake(tmp_path / "w", n_games=3)
    one = build_snapshot(wh, lookbacks=(5,), workers=1, overlap=False, snapshot_id="one")
    two = build_snapshot(wh, lookbacks=(1,), workers=1, overlap=False, snapshot_id="two")
    con = db.connect(wh)
    try:
        made = _view_sql(con)
        assert "'snapshots/one/[w]indows.parquet'" in made and "'snapshots/two/[w]indows.parquet'" in made
        W.refresh(con, wh)
        assert _view_sql(con) == made  # the warehouse's refresh never makes it over files
        shutil.rmtree(one.path)  # deleted by hand
        assert renew_windows_view(con, wh) == 1
        got = dict(con.execute("select snapshot_id, count(*) from fct_windows group by all").fetchall())
        assert got == {"two": sum(two.manifest.windows["1"].values())}
        assert all(r.ok for r in W.run_sql_tests(con))
        shutil.rmtree(two.path)
        assert renew_windows_view(con, wh) == 0
        assert con.execute("select count(*) from fct_windows").fetchone()[0] == 0
        assert [r[0] for r in con.execute("describe fct_windows").fetchall()] == [n for n, _ in S.WINDOW_COLUMNS]
    finally:
        con.close()


def test_a_build_renews_the_view_after_a_snapshot_is_deleted_by_hand(tmp_path):
    import shutil

    wh = make_lake(tmp_path / "w", n_games=3)
    one = build_snapshot(wh, lookbacks=(5,), workers=1, overlap=False, snapshot_id="one")
    shutil.rmtree(one.path)
    # the build's assertions read fct_windows: they run on the renewed view, not the stale one
    two = build_snapshot(wh, lookbacks=(3,), workers=1, overlap=False, snapshot_id="two")
    con = db.connect(wh, read_only=True)
    try:
        got = dict(con.execute("select snapshot_id, count(*) from fct_windows group by all").fetchall())
    finally:
        con.close()
    assert got == {"two": sum(two.manifest.windows["3"].values())}


def test_a_confined_reader_of_a_moved_warehouse_reads_its_windows_or_says_to_refresh(tmp_path):
    import shutil

    import duckdb

    wh = make_lake(tmp_path / "w", n_games=2)
    built = build_snapshot(wh, lookbacks=(5,), workers=1, overlap=False, snapshot_id="one")
    moved = tmp_path / "moved"
    shutil.move(wh.root, moved)
    want = sum(built.manifest.windows["5"].values())
    con = db.connect(Warehouse(moved), read_only=True, confined=True)
    try:
        assert con.execute("select count(*) from fct_windows").fetchone()[0] == want
    finally:
        con.close()
    shutil.rmtree(moved / "snapshots" / "one")
    con = db.connect(Warehouse(moved), read_only=True, confined=True)
    try:
        with pytest.raises(duckdb.Error, match="out of date"):
            con.execute("select count(*) from fct_windows").fetchall()
    finally:
        con.close()


#: the golden snapshot's id as the builder of every earlier version computed it (a warehouse
#: records snapshots by this id; an explicit id reused on the same content is a no-op only while
#: the id stays): what a change to the content id's inputs must not move
GOLDEN_SNAPSHOT_ID = "s78b960005351"


def test_the_same_content_keeps_the_id_earlier_versions_gave_it(tmp_path):
    from tests.helpers_snapshot import golden_snapshot

    assert S.open_snapshot(golden_snapshot(tmp_path / "g")).snapshot_id == GOLDEN_SNAPSHOT_ID
