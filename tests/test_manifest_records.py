"""The manifest's record and its SQL: ``ManifestRow`` has the table's columns, ``Status`` is
what the SQL and the runs table list, the named field groups are columns, the ingest's modules
name statuses only through the enum, and every ``sql/manifest`` file is run by the module and
binds against a real warehouse."""

from __future__ import annotations

import ast
import dataclasses
import re
from pathlib import Path

import pytest

from pipeline.warehouse import db, tables
from pipeline.ingest import manifest
from pipeline.ingest.worker import IngestResult
from pipeline.ingest.manifest import ManifestRow, Status
from pipeline.paths import SQL_DIR
from pipeline.warehouse.sqlfiles import statement
from pipeline.paths import Warehouse

REPO = Path(__file__).resolve().parent.parent
#: the modules that pass manifest rows hand to hand
INGEST_MODULES = ("pipeline/ingest/worker.py", "pipeline/ingest/manifest.py", "pipeline/ingest/doctor.py", "flows/ingest.py",
                  "cli/commands/ingest.py", "flows/events.py")


def test_the_row_has_the_table_columns_in_order():
    assert tuple(f.name for f in dataclasses.fields(ManifestRow)) == tables.MANIFEST.names
    required = {n for n, t in tables.MANIFEST.columns if "not null" in t}
    no_default = {f.name for f in dataclasses.fields(ManifestRow) if f.default is dataclasses.MISSING}
    assert no_default == required
    # the worker's result adds what the work cost, after the columns
    extra = [f.name for f in dataclasses.fields(IngestResult)][len(tables.MANIFEST.names):]
    assert extra and not set(extra) & set(tables.MANIFEST.names)


@pytest.mark.parametrize("group", ["GAME_FIELDS", "CONTENT_FIELDS", "VERDICT_FIELDS", "PARQUET_FIELDS", "MCAP_FIELDS",
                                   "OUTPUT_FIELDS", "STORED_FIELDS", "PATH_FIELDS"])
def test_each_field_group_is_made_of_columns(group):
    fields = getattr(manifest, group)
    assert fields and len(set(fields)) == len(fields) and set(fields) <= set(tables.MANIFEST.names)


def test_the_path_group_is_every_path_column():
    assert set(manifest.PATH_FIELDS) == {n for n in tables.MANIFEST.names if n.endswith("_path")}


def test_status_groups_are_statuses():
    for group in (manifest.STORED_STATUSES, manifest.WRITTEN_STATUSES, manifest.REJECTED_STATUSES,
                  manifest.LIVE_STATUSES):
        assert all(isinstance(s, Status) for s in group) and len(set(group)) == len(group)
    assert set(manifest.WRITTEN_STATUSES) < set(manifest.STORED_STATUSES)
    assert manifest.ALL_STATUSES == tuple(Status)


def test_stg_games_lists_the_stored_statuses():
    text = (SQL_DIR / "staging" / "stg_games.sql").read_text()
    lists = re.findall(r"status\s+in\s*\(([^)]*)\)", text)
    assert len(lists) == 1, lists
    assert tuple(re.findall(r"'([^']*)'", lists[0])) == tuple(s.value for s in manifest.STORED_STATUSES)


def test_the_runs_table_and_finish_run_count_every_status():
    assert {s.value for s in Status} <= set(tables.INGEST_RUNS.names)
    text = statement("manifest/finish_run")
    assert {s.value for s in Status} <= set(re.findall(r"^\s*(\w+) = \$\1,?$", text, re.M))


def _bare_statuses(tree: ast.AST) -> list[ast.Constant]:
    """String constants equal to a status value, other than keys (a dict's, a subscript's, a
    ``.get``'s: the report's keys ``repaired`` and the like are names, not statuses), docstrings
    and the ``Status`` class itself."""
    values = {s.value for s in Status}
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef) and node.name == "Status":
            skip |= {id(n) for n in ast.walk(node)}
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef)) and ast.get_docstring(node) is not None:
            skip.add(id(node.body[0].value))
        if isinstance(node, ast.Dict):
            skip |= {id(k) for k in node.keys if k is not None}
        if isinstance(node, ast.Subscript):
            skip.add(id(node.slice))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get" and node.args:
            skip.add(id(node.args[0]))
    return [n for n in ast.walk(tree) if isinstance(n, ast.Constant) and n.value in values and id(n) not in skip]


def test_the_ingest_modules_name_statuses_through_the_enum():
    found = [f"{rel}:{n.lineno}: {n.value!r}" for rel in INGEST_MODULES
             for n in _bare_statuses(ast.parse((REPO / rel).read_text()))]
    assert found == []
    # (the check finds a bare status)
    assert len(_bare_statuses(ast.parse("if row.status == 'kept':\n    pass\n"))) == 1


def test_a_row_stores_its_status_as_plain_text(tmp_path):
    con = db.connect(Warehouse(tmp_path))
    try:
        row = IngestResult(batch_id="b", source_name="x.csv", status=Status.KEPT, rows=3, cpu_s=0.5)
        assert manifest.upsert(con, [row, {"batch_id": "b", "source_name": "y.csv", "status": "duplicate",
                                           "duplicate_of": "b/x.csv"}]) == []
        assert con.execute("select source_name, status from manifest order by 1").fetchall() == [
            ("x.csv", "kept"), ("y.csv", "duplicate")]
        back = manifest.read_batch(con, "b")
    finally:
        con.close()
    assert back["x.csv"].status is Status.KEPT and back["y.csv"].status is Status.DUPLICATE
    assert back["x.csv"].rows == 3 and back["x.csv"]["rows"] == 3 and back["y.csv"].duplicate_of == "b/x.csv"
    assert set(back["x.csv"]) == set(tables.MANIFEST.names)


def test_a_row_takes_only_its_fields():
    row = ManifestRow(batch_id="b", source_name="x.csv", status=Status.INGESTED)
    with pytest.raises(AttributeError):
        row.update(statsu=Status.FAILED)
    with pytest.raises(KeyError):
        row["statsu"]
    with pytest.raises(TypeError):
        ManifestRow(batch_id="b", source_name="x.csv", status=Status.INGESTED, cpu_s=1.0)
    # as a mapping of its fields (the columns as data): ``|`` makes a dict, the row stays as it is
    merged = row | {"status": None}
    assert isinstance(merged, dict) and merged["status"] is None and row.status is Status.INGESTED
    assert dict(row)["source_name"] == "x.csv" and row.get("statsu") is None


def _manifest_statements() -> set[str]:
    """The ``manifest/...`` statements the code runs."""
    used = set()
    for top in ("pipeline", "flows", "training"):
        for p in (REPO / top).rglob("*.py"):
            used |= set(re.findall(r"""statement\(\s*["']manifest/(\w+)["']""", p.read_text()))
    return used


def test_every_manifest_statement_is_a_file_and_every_file_is_run():
    files = {p.stem for p in (SQL_DIR / "manifest").glob("*.sql")}
    assert files and _manifest_statements() == files


def test_the_manifest_module_runs_no_inline_sql():
    text = (REPO / "pipeline" / "ingest" / "manifest.py").read_text()
    inline = re.findall(r"""con\.execute\(\s*f?["'](?!begin|commit|rollback)""", text)
    assert inline == []


@pytest.mark.parametrize("name", sorted(p.stem for p in (SQL_DIR / "manifest").glob("*.sql")))
def test_each_manifest_statement_binds_on_a_warehouse(name, tmp_path):
    """Prepared on a writer's connection (every table as declared): a parse error, a table or
    a column that is not there fails here."""
    con = db.connect(Warehouse(tmp_path))
    try:
        con.register(manifest.UPSERT_VIEW, tables.arrow_schema(tables.MANIFEST).empty_table())
        con.execute("prepare manifest_statement as " + statement(f"manifest/{name}"))
        con.execute("deallocate manifest_statement")
    finally:
        con.close()
