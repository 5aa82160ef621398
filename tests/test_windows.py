"""Training snapshots from the warehouse: the window index against an independent numpy
computation over the same Parquet, gathered inputs against the lake rows they came from, splits
frozen per game, lineage to the CSV checksums, the flow and the command line."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from pipeline import schema
from pipeline.warehouse import db
from pipeline import snapshot as S
from pipeline import warehouse as W
from pipeline.snapshot.features import make_features
from pipeline.snapshot import open_snapshot
from pipeline.snapshot.build import build_snapshot
from pipeline.paths import Warehouse
from pipeline.snapshot.splits import SplitSpec, assign_splits
from tests.test_warehouse import lake_tables, make_lake

LOOKBACKS = (5, 10, 15)


@pytest.fixture(scope="module")
def lake(tmp_path_factory):
    return make_lake(tmp_path_factory.mktemp("wh") / "warehouse", n_games=6)


@pytest.fixture(scope="module")
def built(lake):
    return build_snapshot(lake, lookbacks=LOOKBACKS, split=SplitSpec(fractions=(0.5, 0.25, 0.25)))


def _f(table: pa.Table, name: str) -> np.ndarray:
    return table.column(name).cast(pa.float64()).fill_null(np.nan).to_numpy()


def numpy_windows(table: pa.Table, lookback: int, observer: int, row_start: int) -> dict[str, np.ndarray]:
    """Windows of one game computed from its Parquet table alone."""
    cycles = table.column("cycle").to_numpy().astype(np.int64)
    seq = np.concatenate([[0], np.cumsum(np.diff(cycles) != 1)])
    run_start = np.r_[0, np.flatnonzero(np.diff(cycles) != 1) + 1][seq]
    ends = np.flatnonzero(np.arange(len(cycles)) - run_start >= lookback - 1)
    out = {"end_row": ends + row_start, "end_cycle": cycles[ends], "sequence_id": seq[ends]}
    ox, oy = _f(table, f"a_tm{observer}_x")[ends], _f(table, f"a_tm{observer}_y")[ends]
    for c in schema.TARGET_COLUMNS:
        out[c] = _f(table, c)[ends].astype(np.float32)
    for o in schema.OPPONENTS:
        out[f"n_{o}_pos_count"] = _f(table, f"n_{o}_pos_count")[ends]
        out[f"dist_{o}"] = np.hypot(_f(table, f"a_{o}_x")[ends] - ox, _f(table, f"a_{o}_y")[ends] - oy)
    return out


def test_window_counts_and_targets_equal_numpy(lake, built):
    snap = open_snapshot(built.path)
    tables = lake_tables(lake)
    w = snap.window_index
    for g in snap.manifest.games:
        t = tables[(g.batch_id, g.game_id)]
        assert g.rows == t.num_rows
        for L in LOOKBACKS:
            mine = w.filter(pc.and_(pc.equal(w.column("game_id"), g.game_id),
                                    pc.equal(w.column("lookback"), L))).sort_by("end_row")
            ref = numpy_windows(t, L, 9, g.row_start)
            assert mine.num_rows == len(ref["end_row"]) > 0, (g.game_id, L)
            assert snap.manifest.windows[str(L)][g.split] >= mine.num_rows
            for k in ("end_row", "end_cycle", "sequence_id"):
                np.testing.assert_array_equal(mine.column(k).to_numpy(), ref[k], err_msg=k)
            for c in schema.TARGET_COLUMNS:
                np.testing.assert_array_equal(mine.column(c).to_numpy(), ref[c], err_msg=c)
            for o in schema.OPPONENTS:
                np.testing.assert_array_equal(_f(mine, f"n_{o}_pos_count"), ref[f"n_{o}_pos_count"])
                np.testing.assert_allclose(mine.column(f"dist_{o}").to_numpy(), ref[f"dist_{o}"],
                                           atol=S.DIST_STEP / 2 + 1e-4)
            assert set(mine.column("split").to_pylist()) == {g.split}
    total = {str(L): sum(snap.manifest.windows[str(L)].values()) for L in LOOKBACKS}
    assert total == {str(L): int(pc.sum(pc.equal(w.column("lookback"), L)).as_py()) for L in LOOKBACKS}


def test_gathered_inputs_equal_the_lake_rows(lake, built):
    snap = open_snapshot(built.path)
    tables = lake_tables(lake)
    games = {g.game_id: g for g in snap.manifest.games}
    w = snap.window_index.filter(pc.equal(snap.window_index.column("lookback"), 15))
    rng = np.random.default_rng(0)
    for i in rng.choice(w.num_rows, size=40, replace=False):
        r = {k: w.column(k)[int(i)].as_py() for k in ("game_id", "end_row", "end_cycle")}
        g = games[r["game_id"]]
        t = tables[(g.batch_id, g.game_id)]
        cyc = t.column("cycle")
        rows = t.filter(pc.and_(pc.greater(cyc, r["end_cycle"] - 15), pc.less_equal(cyc, r["end_cycle"])))
        assert rows.num_rows == 15  # one sequence: 15 consecutive cycles
        np.testing.assert_array_equal(snap.features[r["end_row"] - 14:r["end_row"] + 1], make_features(rows))
    assert snap.features.shape == (sum(t.num_rows for t in tables.values()), 184)
    rows = snap.rows()
    assert rows.column("row").to_pylist() == list(range(snap.manifest.n_rows))


def test_splits_are_by_game_and_frozen_in_the_manifest(lake, built):
    m = built.manifest
    spec = SplitSpec.from_dict(m.parameters["split"])
    frozen = assign_splits([(g.game_id, g.batch_id) for g in m.games], spec)
    for g in m.games:
        assert g.split == frozen[g.game_id]
    assert sum(len(m.games_in(s)) for s in ("train", "validation", "test")) == 6
    assert [g.game_id for g in m.games] == sorted(g.game_id for g in m.games)
    # lineage: every game's ingest manifest row with the CSV's checksum
    assert {s["sha256"] for s in m.sources} == {g.sha256 for g in m.games}
    assert all(s["source_name"].endswith(".csv") for s in m.sources)


def test_rebuilding_gives_the_same_snapshot(lake, built):
    again = build_snapshot(lake, lookbacks=LOOKBACKS, split=SplitSpec(fractions=(0.5, 0.25, 0.25)))
    assert again.snapshot_id == built.snapshot_id
    for name in ("features.f32", "windows.parquet", "rows.parquet"):
        assert (again.path / name).read_bytes() == (built.path / name).read_bytes(), name


def test_batch_holdout_and_explicit_games(lake, tmp_path):
    res = build_snapshot(lake, lookbacks=(5,), split=SplitSpec(method="batch", test_batches=("b2",)),
                         snapshot_id="by-batch")
    assert {g.split for g in res.manifest.games if g.batch_id == "b2"} == {"test"}
    assert {g.split for g in res.manifest.games if g.batch_id == "b1"} == {"train"}
    some = [g.game_id for g in res.manifest.games[:2]]
    res2 = build_snapshot(lake, lookbacks=(7,), games=some, unknown="code",
                          split=SplitSpec(method="games", validation_games=(some[0],)))
    assert [g.game_id for g in res2.manifest.games] == sorted(some)
    assert res2.manifest.games_in("validation")[0].game_id == some[0]
    assert res2.manifest.lookbacks == [7]
    con = W.open_warehouse(lake)
    res_tests = W.run_sql_tests(con)
    n = con.sql("select count(distinct snapshot_id) from fct_windows").fetchall()[0][0]
    con.close()
    assert all(r.ok for r in res_tests), [(r.name, r.sample) for r in res_tests if not r.ok]
    assert n >= 3


def test_window_files_stay_small(built):
    b = built.bytes
    assert (b["windows.parquet"] + b["rows.parquet"]) < 0.3 * b["features.f32"]


def test_a_window_that_crosses_a_sequence_is_caught(lake, built, tmp_path):
    import shutil

    good = built.path / "windows.parquet"
    keep = tmp_path / "windows.parquet"
    shutil.copy(good, keep)
    w = pq.read_table(good)
    i = int(pc.index(w.column("lookback"), 15).as_py())
    end = w.column("end_cycle").to_numpy().copy()
    end[i] -= 5  # now starts 5 cycles before its sequence (or lands in another one)
    w = w.set_column(w.schema.get_field_index("end_cycle"), "end_cycle", pa.array(end, pa.int32()))
    pq.write_table(w, good)
    try:
        con = W.open_warehouse(lake)
        res = {r.name: r for r in W.run_sql_tests(con)}
        con.close()
        assert not res["windows_inside_one_sequence"].ok
    finally:
        shutil.copy(keep, good)


def test_other_directories_under_snapshots_are_not_windows(lake, built):
    other = lake.snapshots / "adhoc-by-the-trainer"
    other.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table({"sequence_id": ["x:1"], "lookback": pa.array([5], pa.int32())}),
                   other / "windows.parquet")
    con = W.open_warehouse(lake)
    ids = {r[0] for r in con.sql("select distinct snapshot_id from fct_windows").fetchall()}
    con.close()
    assert built.snapshot_id in ids and None not in ids


def test_bad_options_fail_before_any_io(tmp_path):
    with pytest.raises(ValueError, match="lookbacks"):
        build_snapshot(Warehouse(tmp_path / "nowhere"), lookbacks=(0,))
    with pytest.raises(ValueError, match="unknown"):
        build_snapshot(Warehouse(tmp_path / "nowhere"), unknown="sentinel")
    assert not (tmp_path / "nowhere").exists()


def test_command_line_builds_and_queries(lake, tmp_path, capsys):
    from cli.main import main

    assert main(["build-training", "--no-flow", "--warehouse", str(lake.root), "--lookbacks", "5",
                 "--test-batches", "b1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["games"]["test"] == 3 and out["games"]["train"] == 3
    png = tmp_path / "s.png"
    assert main(["sql", "samples_per_pos_count", "--warehouse", str(lake.root), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0].split() == ["pos_count", "samples", "share", "mean_error"]
    assert png.stat().st_size > 5000
    assert main(["sql", "--tests", "--warehouse", str(lake.root)]) == 0


@pytest.mark.slow
def test_build_training_flow(lake, prefect_harness):
    from flows.build_training import build_training

    summary = build_training(warehouse_root=str(lake.root), lookbacks=[5, 10], snapshot_id="flow-snap")
    snap = open_snapshot(summary["path"])
    assert snap.snapshot_id == "flow-snap"
    assert summary["n_rows"] == snap.features.shape[0]
    assert set(summary["windows"]) == {"5", "10"}


def test_a_failed_build_leaves_nothing_behind(lake, monkeypatch):
    import pipeline.snapshot.build as B

    def broken(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(B, "write_features", broken)
    with pytest.raises(OSError, match="disk full"):
        B.build_snapshot(lake, lookbacks=(5,), snapshot_id="never")
    assert not lake.snapshot_dir("never").exists()
    assert not list((lake.root / ".tmp").glob("snapshot-never-*"))
    con = db.connect(lake)
    assert con.sql("select count(*) from dim_snapshot_games where snapshot_id = 'never'").fetchall() == [(0,)]
    con.close()
