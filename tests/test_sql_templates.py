"""The model files that loop over the schema (Jinja ``{% for %}``, ``sql/macros/``, DuckDB's
``columns(...)``) give the same columns, types and rows as the files once generated from it
(kept in tests/data/sql_generated/), on a fixture lake of real frames."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline import warehouse as W
from pipeline.paths import SQL_DIR
from pipeline.warehouse.sqlfiles import render
from tests.test_warehouse import make_lake

BEFORE = Path(__file__).parent / "data" / "sql_generated"
#: former generated file -> today's file
MODELS = {"stg_frames": "staging/stg_frames", "int_observations": "intermediate/int_observations",
          "int_observation_cells": "intermediate/int_observation_cells", "fct_windows": "marts/fct_windows"}


@pytest.fixture(scope="module")
def con(tmp_path_factory):
    wh = make_lake(tmp_path_factory.mktemp("wh") / "warehouse", n_games=3)
    con = W.open_warehouse(wh)
    # a snapshot's games as the builder registers them: every game, rows in game order
    con.execute("create temp table snapshot_games_t as select 's1' as snapshot_id, game_id, batch_id, observer_unum, "
                "case when game_id < 'g8' then 'train' else 'validation' end as split, "
                "(sum(rows) over (order by game_id) - rows)::bigint as row_start from stg_games")
    params = {"frames_source": W.frames_source(wh), "games_filter": "true", "snapshot_games": "snapshot_games_t",
              "snapshot_id": "s1", "lookbacks": [1, 5, 10], "dist_steps_per_m": 128}
    yield con, params
    con.close()


def _relation(con, text: str, params: dict, name: str) -> tuple[list, int]:
    con.execute(f"create or replace temp view {name} as\n" + render(text, **params))
    return [tuple(r[:2]) for r in con.execute(f"describe {name}").fetchall()], \
        con.execute(f"select count(*) from {name}").fetchone()[0]


@pytest.mark.parametrize("model", list(MODELS))
def test_a_model_gives_the_rows_and_types_of_its_generated_file(con, model):
    con, params = con
    cols_now, n_now = _relation(con, (SQL_DIR / f"{MODELS[model]}.sql").read_text(), params, "now_" + model)
    cols_then, n_then = _relation(con, (BEFORE / f"{model}.sql").read_text(), params, "then_" + model)
    assert cols_now == cols_then  # names, order and DuckDB types
    assert n_now == n_then > 0
    for a, b in ((f"now_{model}", f"then_{model}"), (f"then_{model}", f"now_{model}")):
        differ = con.execute(f"select count(*) from (select * from {a} except all select * from {b})").fetchone()[0]
        assert differ == 0, (model, a, b, differ)


@pytest.mark.parametrize("model", list(MODELS))
def test_a_model_runs_the_physical_plan_of_its_generated_file(con, model):
    """Not slower by construction: DuckDB plans today's file exactly as the generated one (the
    loops render the same expressions; ``columns(...)`` binds to the same columns)."""
    con, params = con
    plans = [con.execute("explain " + render(p.read_text(), **params)).fetchall()[0][1]
             for p in (SQL_DIR / f"{MODELS[model]}.sql", BEFORE / f"{model}.sql")]
    assert plans[0] == plans[1]

