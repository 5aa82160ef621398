"""The games a snapshot takes are chosen and ordered by the SQL (sql/snapshot/games.sql,
sql/snapshot/stored_games.sql): one per game id, the first batch by id winning among the
batches asked for, by game id; and the row check of a build that skips the assertions is the
assertion's own (sql/tests/manifest_rows_equal_lake_rows.sql)."""

from __future__ import annotations

import datetime as dt

import pytest

from pipeline import warehouse as W
from pipeline.errors import UsageError
from pipeline.ingest.gamefile import read_game
from pipeline.lake import write_frames
from pipeline.snapshot.plan import check_rows_match, select_games, stored_games
from pipeline.warehouse import db
from tests.test_warehouse import GOLDEN, INSERT, variant
from pipeline.paths import Warehouse

#: (batch, game id, file name): g2 is stored in three batches, g1 and g3 in one
STORED = [("b3", "g2", "c.csv"), ("b2", "g3", "a.csv"), ("b2", "g2", "b.csv"), ("b1", "g2", "d.csv"),
          ("b3", "g1", "e.csv")]


@pytest.fixture(scope="module")
def con(tmp_path_factory):
    wh = Warehouse(tmp_path_factory.mktemp("wh") / "warehouse")
    base = read_game(GOLDEN).table
    con = db.connect(wh)
    now = dt.datetime(2026, 12, 12, 12, 0, 0)
    for i, (b, g, name) in enumerate(STORED):
        t = variant(base, i)
        r = write_frames(t, wh, b, g, {"source_name": name, "sha256": f"sha{i}", "layout": "A"})
        cyc = t.column("cycle")
        con.execute(INSERT, [b, name, g, f"sha{i}", 1000, "A", t.num_rows, cyc[0].as_py(), cyc[-1].as_py(), 9,
                             "ingested", wh.stored(r["path"]), r["bytes"], now, now])
    W.refresh(con, wh, analysis=False)
    yield con
    con.close()


def _chosen(rows) -> list[tuple[str, str]]:
    return [(r["game_id"], r["batch_id"]) for r in rows]


def test_one_row_a_game_the_first_batch_winning_by_game_id(con):
    assert _chosen(select_games(con)) == [("g1", "b3"), ("g2", "b1"), ("g3", "b2")]
    assert stored_games(con) == [("g1", "b3"), ("g2", "b1"), ("g3", "b2")]


def test_the_batches_asked_for_are_chosen_among_first(con):
    assert _chosen(select_games(con, batches=["b3", "b2"])) == [("g1", "b3"), ("g2", "b2"), ("g3", "b2")]
    assert stored_games(con, ["b3", "b2"]) == [("g1", "b3"), ("g2", "b2"), ("g3", "b2")]
    assert _chosen(select_games(con, batches=["b3"], games=["g2"])) == [("g2", "b3")]


def test_a_game_not_stored_is_refused(con):
    with pytest.raises(UsageError, match="games not in the warehouse"):
        select_games(con, batches=["b2"], games=["g1"])


def test_the_row_check_is_the_assertion_and_names_only_a_chosen_game(con):
    rows = select_games(con)
    check_rows_match(con, rows)  # every chosen game holds
    con.execute("update manifest set rows = rows + 1 where batch_id = 'b2' and game_id = 'g2'")
    try:
        check_rows_match(con, rows)  # b2's copy of g2 is not chosen: nothing to refuse
        with pytest.raises(UsageError, match=r"game g2 \(batch b2, b.csv\): the manifest says \d+ rows"):
            check_rows_match(con, select_games(con, batches=["b2"]))
    finally:
        con.execute("update manifest set rows = rows - 1 where batch_id = 'b2' and game_id = 'g2'")
