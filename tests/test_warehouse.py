"""The DuckDB warehouse: generated SQL in sync with the schema, staging views over a real Parquet
lake, PlayOn sequences against numpy, the sql/tests assertions (and that they catch what they
promise to), incremental observation cells, a moved warehouse.

``make_lake`` (also used by the window and SQL tests) writes golden-derived games - the real
Layout A fixture, copies with a per-game position shift and dropped rows, so gaps differ -
through ``pipeline.lake.write_frames`` with their manifest rows.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from pipeline import schema
from pipeline.warehouse import db, sqlfiles
from pipeline import warehouse as W
from pipeline.warehouse import queries
from pipeline.ingest.gamefile import read_game
from pipeline.lake import write_frames
from pipeline.paths import SQL_DIR, Warehouse

GOLDEN = Path(__file__).parent / "data" / "golden" / "2026-12-12-10-30-15_9_E6000.csv"

INSERT = ("insert or replace into manifest (batch_id, source_name, game_id, sha256, bytes, layout, rows, cycle_min, "
          "cycle_max, observer_unum, status, parquet_path, parquet_bytes, first_seen_at, updated_at) "
          "values (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)")


def variant(table: pa.Table, i: int) -> pa.Table:
    """Game ``i`` derived from a real one: positions shifted, a few rows dropped (0: unchanged)."""
    if i == 0:
        return table
    rng = np.random.default_rng(i)
    d = {"x": float(rng.uniform(-1, 1)), "y": float(rng.uniform(-1, 1))}
    cols = []
    for name in table.column_names:
        c = schema.COLUMN_BY_NAME[name]
        col = table.column(name)
        if c.field in d:
            col = pc.add(col, pa.scalar(d[c.field], pa.float32())).cast(pa.float32())
        cols.append(col)
    t = pa.Table.from_arrays(cols, schema=schema.FRAME_SCHEMA)
    keep = np.ones(t.num_rows, bool)
    keep[rng.choice(t.num_rows, size=3 + i, replace=False)] = False
    return t.filter(pa.array(keep))


def add_game(con, wh: Warehouse, table: pa.Table, batch_id: str, name: str, *, observer: int = 9,
             rows: int | None = None) -> str:
    sha = hashlib.sha256(f"{batch_id}/{name}/{table.num_rows}".encode()).hexdigest()
    gid = "g" + sha[:16]
    r = write_frames(table, wh, batch_id, gid, {"source_name": name, "sha256": sha, "layout": "A"})
    cyc = table.column("cycle")
    now = dt.datetime(2026, 12, 12, 12, 0, 0)
    con.execute(INSERT, [batch_id, name, gid, sha, 1000, "A", table.num_rows if rows is None else rows,
                         pc.min(cyc).as_py(), pc.max(cyc).as_py(), observer, "ingested", wh.stored(r["path"]), r["bytes"],
                         now, now])
    return gid


def make_lake(root: Path, n_games: int = 6, batches: tuple[str, ...] = ("b1", "b2")) -> Warehouse:
    wh = Warehouse(Path(root))
    base = read_game(GOLDEN).table
    con = db.connect(wh)
    for i in range(n_games):
        add_game(con, wh, variant(base, i), batches[i % len(batches)], f"game-{i:02d}.csv")
    con.close()
    return wh


@pytest.fixture(scope="module")
def lake(tmp_path_factory) -> Warehouse:
    return make_lake(tmp_path_factory.mktemp("wh") / "warehouse")


def lake_tables(wh: Warehouse) -> dict[tuple[str, str], pa.Table]:
    out = {}
    for b, g in W.lake_games(wh):
        out[(b, g)] = pq.read_table(wh.frames_file(b, g)).sort_by("cycle")
    return out


def test_every_sql_file_renders_and_parses():
    """Nothing in sql/ is generated: every file is a template that renders from the schema and
    its parameters, and DuckDB parses what it renders (``python -m pipeline.warehouse check``)."""
    assert W.check_templates() == []
    assert W.main(["check"]) == 0


def test_check_names_a_file_that_does_not_render(tmp_path):
    (tmp_path / "staging").mkdir()
    (tmp_path / "staging" / "stg_bad.sql").write_text("with\n\nfinal as (select {% for x in %}{{ x }}{% endfor %})\n\nselect * from final\n")
    (tmp_path / "staging" / "stg_bad2.sql").write_text("with\n\nfinal as (selec 1)\n\nselect * from final\n")
    bad = W.check_templates(tmp_path)
    assert [b.split(":")[0] for b in bad] == ["staging/stg_bad.sql", "staging/stg_bad2.sql"], bad


#: statements that write (the manifest's, under sql/manifest/): lower case, but no CTE chain to end in
WRITE_STATEMENTS = ("insert", "update", "delete")


def test_sql_files_follow_the_conventions():
    for path in sorted(SQL_DIR.rglob("*.sql")):
        if path.parent.name == "macros":  # Jinja macros, imported by the models
            continue
        text = path.read_text()
        body = "\n".join(l for l in text.splitlines() if not l.strip().startswith("--"))
        if body.split(None, 1)[0] not in WRITE_STATEMENTS:  # a query: CTEs, then the final one
            assert body.rstrip().rstrip(";").rstrip().endswith("select * from final"), path
            assert "with\n" in body and "final as (" in body, path
        for kw in ("SELECT ", "FROM ", "WHERE ", "GROUP BY", "WITH\n", " JOIN "):
            assert kw not in body, f"{path}: upper-case keyword {kw.strip()!r}"


def test_staging_views_rename_and_cast_to_the_schema(lake):
    con = W.open_warehouse(lake)
    desc = con.execute("describe stg_frames").fetchall()
    con.close()
    assert [r[0] for r in desc] == [n for n, _ in sqlfiles.frame_columns_sql()]
    types = {r[0]: r[1].lower() for r in desc}
    for c in schema.COLUMNS:
        assert types[c.name] == sqlfiles.sql_type(c.type), c.name


def numpy_sequences(cycles: np.ndarray) -> list[tuple[int, int, int, int | None]]:
    breaks = np.flatnonzero(np.diff(cycles) != 1)
    starts = np.r_[0, breaks + 1]
    ends = np.r_[breaks, len(cycles) - 1]
    out = []
    for k, (s, e) in enumerate(zip(starts, ends)):
        gap = int(cycles[e + 1] - cycles[e] - 1) if e + 1 < len(cycles) else None
        out.append((int(cycles[s]), int(cycles[e]), int(e - s + 1), gap))
    return out


def test_playon_sequences_equal_numpy(lake):
    con = W.open_warehouse(lake)
    got = {}
    for b, g, sid, s, e, n, r, gap, ended in con.sql(
            "select batch_id, game_id, sequence_id, start_cycle, end_cycle, length, start_row, gap_after, ended_by "
            "from int_playon_sequences order by all").fetchall():
        got.setdefault((b, g), []).append((s, e, n, gap))
        assert ended == ("end of game" if gap is None else "gap")
    con.close()
    tables = lake_tables(lake)
    assert set(got) == set(tables)
    for key, t in tables.items():
        assert got[key] == numpy_sequences(t.column("cycle").to_numpy()), key
    assert sum(len(v) for v in got.values()) > len(got)  # the variants have gaps


def test_sql_assertions_pass_on_a_clean_lake(lake):
    con = W.open_warehouse(lake)
    results = W.run_sql_tests(con)
    con.close()
    assert {r.name for r in results} >= {"unique_game_cycle", "manifest_rows_equal_lake_rows",
                                         "windows_inside_one_sequence", "window_counts_match_sequences"}
    assert all(r.ok for r in results), [(r.name, r.sample) for r in results if not r.ok]


def test_assertions_catch_duplicates_and_manifest_drift(tmp_path):
    wh = make_lake(tmp_path / "w", n_games=2)
    con = db.connect(wh)
    base = read_game(GOLDEN).table
    # the same game (same content -> same game id) written into a second batch
    (b, g), = [k for k in W.lake_games(wh) if k[1] == W.lake_games(wh)[0][1]][:1]
    shutil.copytree(wh.frames_partition(b, g), wh.frames_partition("b9", g))
    # a manifest row whose row count disagrees with its partition
    add_game(con, wh, base.slice(0, 50), "b3", "short.csv", rows=49)
    # a manifest row without a partition
    con.execute(INSERT, ["b3", "lost.csv", "gdeadbeef", "00", 1, "A", 10, 1, 10, 9, "ingested", None, None, None, None])
    W.refresh(con, wh)
    res = {r.name: r for r in W.run_sql_tests(con)}
    con.close()
    assert res["unique_game_cycle"].failures == base.num_rows
    problems = {row[-1] for row in res["manifest_rows_equal_lake_rows"].sample}
    assert problems == {"row counts differ", "manifest row without a lake partition",
                        "lake partition without a manifest row"}


def test_empty_warehouse_has_every_object(tmp_path):
    con = W.open_warehouse(Warehouse(tmp_path / "empty"))
    for name in ("stg_frames", "stg_games", "int_playon_sequences", "int_observations",
                 "int_observation_cells", "fct_windows"):
        assert con.sql(f"select count(*) from {name}").fetchall() == [(0,)], name
    assert all(r.ok for r in W.run_sql_tests(con))
    con.close()


def test_a_moved_warehouse_reads_its_own_lake(tmp_path):
    """The views name the lake relative to the root (issue 17): a moved warehouse reads its
    own files, refreshed or not, and the view definitions name no root."""
    lake = make_lake(tmp_path / "w", n_games=2)
    con = W.open_warehouse(lake)
    con.close()
    moved = tmp_path / "elsewhere"
    shutil.move(lake.root, moved)
    con = db.connect(Warehouse(moved), read_only=True)
    try:
        n = con.sql("select count(*) from stg_frames").fetchall()[0][0]
        views = con.sql("select sql from duckdb_views() where view_name = 'stg_frames'").fetchall()[0][0]
    finally:
        con.close()
    assert n == sum(pq.read_metadata(p).num_rows for p in (moved / "lake").rglob("*.parquet")) > 0
    assert str(moved) not in views and str(lake.root) not in views and "'lake/frames/" in views


def test_observation_cells_follow_the_lake(tmp_path):
    wh = make_lake(tmp_path / "w", n_games=3)
    con = W.open_warehouse(wh)
    total = lambda: con.sql("select sum(samples) from int_observation_cells").fetchall()[0][0]
    n_frames = con.sql("select count(*) from stg_frames").fetchall()[0][0]
    assert total() == 23 * n_frames
    # the cells equal the long per-row view they summarize
    a = con.sql("select object, unum, pos_count, count(*) from (select object, unum, "
                "case when is_unknown then null else n_pos_count end as pos_count from int_observations) "
                "group by all order by all").fetchall()
    b = con.sql("select object, unum, case when is_unknown then null else pos_count end as p, sum(samples) "
                "from int_observation_cells group by all order by all").fetchall()
    assert a == b
    b0, g0 = W.lake_games(wh)[0]
    shutil.rmtree(wh.frames_partition(b0, g0))
    con.execute("delete from manifest where game_id = ?", [g0])
    W.refresh(con, wh)
    n_after = con.sql("select count(*) from stg_frames").fetchall()[0][0]
    assert total() == 23 * n_after < 23 * n_frames
    assert con.sql("select count(*) from int_observation_cells where game_id = ?", params=[g0]).fetchall() == [(0,)]
    con.close()


def test_statements_keep_quoted_semicolons():
    """DuckDB's own parser splits a text (and says each statement's kind)."""
    sts = queries.statements("select ';' as a; -- x;\nselect 2;")
    assert [" ".join(s.query.split()) for s in sts] == ["select ';' as a", "-- x; select 2;"]
    assert queries.statements("-- a comment only\n") == []
