"""One gateway to ss2d.duckdb: every table declared once (pipeline.warehouse.tables), created by
``db.connect`` exactly as declared, old warehouses migrated, no DDL or connect elsewhere."""

from __future__ import annotations

import re

import duckdb
import pyarrow as pa
import pytest

from pipeline.warehouse import db, tables
from pipeline.paths import REPO_ROOT, Warehouse


def described(con, name: str) -> list[tuple[str, str, str]]:
    return [(r[0], r[1].lower(), r[2]) for r in con.execute(f"describe {name}").fetchall()]


def declared(t: tables.Table) -> list[tuple[str, str, str]]:
    return [(n, typ.split()[0], "NO" if "not null" in typ or n in t.key else "YES") for n, typ in t.columns]


def test_a_writer_connection_has_every_table_as_declared(tmp_path):
    con = db.connect(Warehouse(tmp_path / "wh"))
    try:
        for t in tables.TABLES:
            assert described(con, t.name) == declared(t), t.name
            keys = con.execute("select constraint_column_names from duckdb_constraints() where table_name = ? "
                               "and constraint_type = 'PRIMARY KEY'", [t.name]).fetchall()
            assert [tuple(k[0]) for k in keys] == ([t.key] if t.key else []), t.name
    finally:
        con.close()


def test_the_gateway_opens_a_warehouse_to_write_then_to_read(tmp_path):
    wh = Warehouse(tmp_path / "wh")
    con = db.connect(wh)
    con.close()
    assert wh.database.is_file()
    con = db.connect(wh, read_only=True)
    try:
        ref = duckdb.connect()
        ref.execute(f"set memory_limit = '{db.DEFAULT_MEMORY_LIMIT}'")
        want = ref.execute("select current_setting('memory_limit')").fetchone()
        ref.close()
        assert con.execute("select current_setting('memory_limit')").fetchone() == want
        with pytest.raises(duckdb.Error):
            con.execute("create table x (a int)")
    finally:
        con.close()


def test_old_metrics_and_decisions_tables_take_new_rows(tmp_path):
    """eval_metrics was created from the first Arrow table's inferred schema, model_decisions by
    retrain's own DDL: both equal the declarations, so old warehouses keep working."""
    database = tmp_path / "ss2d.duckdb"
    con = duckdb.connect(str(database))
    first = pa.Table.from_pylist([], schema=tables.arrow_schema(tables.EVAL_METRICS))
    con.register("new_metrics", first)
    con.execute("create table eval_metrics as select * from new_metrics limit 0")
    con.execute("create table model_decisions (decided_at timestamp, flow_run_id varchar, snapshot_id varchar, "
                "challenger varchar, champion_before varchar, champion_after varchar, promoted boolean, "
                "reason varchar, challenger_mean_pc_ge3 double, champion_mean_pc_ge3 double, eval_id varchar, "
                "detail json)")
    con.close()
    con = db.connect(Warehouse(tmp_path))
    try:
        for t in (tables.EVAL_METRICS, tables.MODEL_DECISIONS):
            assert [c[:2] for c in described(con, t.name)] == [c[:2] for c in declared(t)], t.name
    finally:
        con.close()


def test_a_column_added_to_a_declaration_reaches_an_old_table(tmp_path):
    database = tmp_path / "ss2d.duckdb"
    con = duckdb.connect(str(database))
    con.execute("create table dim_snapshots (snapshot_id varchar primary key, created_at timestamp)")
    con.execute("insert into dim_snapshots values ('s1', timestamp '2026-12-01 00:00:00')")
    con.close()
    con = db.connect(Warehouse(tmp_path))
    try:
        assert [c[0] for c in described(con, "dim_snapshots")] == list(tables.DIM_SNAPSHOTS.names)
        assert con.execute("select snapshot_id, n_games from dim_snapshots").fetchall() == [("s1", None)]
    finally:
        con.close()


def test_no_ddl_or_connect_outside_the_gateway():
    """Only pipeline/warehouse/tables.py declares tables and only pipeline/warehouse/db.py opens the file (the model
    runner's ``create ... as <model>`` and the snapshot builder's temporary table aside)."""
    ddl = re.compile(r"create\s+table\s+if\s+not\s+exists|alter\s+table", re.I)
    for path in sorted(p for d in ("pipeline", "flows", "training") for p in (REPO_ROOT / d).rglob("*.py")):
        text = path.read_text()
        rel = path.relative_to(REPO_ROOT).as_posix()
        if rel != "pipeline/warehouse/tables.py":
            assert not ddl.search(text), rel
        if rel != "pipeline/warehouse/db.py":
            assert "duckdb.connect(" not in text, rel
