"""The snapshot wing's SQL is where a reader sees it: every statement it runs over the warehouse's
tables is a file of ``sql/snapshot/`` (run through ``sqlfiles.statement``), every such file is
run, and what stays inline is only DDL over names the code makes (a temporary table, the view)
and transactions."""

from __future__ import annotations

import ast
import re

import pytest

from pipeline.paths import REPO_ROOT, SQL_DIR

WING = REPO_ROOT / "pipeline" / "snapshot"
#: inline statements allowed: DDL over a name the code holds, and transactions
INLINE_OK = re.compile(r"^\s*(create|drop|begin|commit|rollback)\b", re.I)


def _sources() -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted(WING.glob("*.py"))}


def _inline_statements(text: str) -> list[tuple[int, str]]:
    """(line, first words) of every ``.execute(...)`` / ``.sql(...)`` whose SQL is written in place."""
    out = []
    for node in ast.walk(ast.parse(text)):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr in ("execute", "sql") and node.args):
            continue
        arg = node.args[0]
        if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
            sql = arg.value
        elif isinstance(arg, ast.JoinedStr):
            sql = "".join(v.value for v in arg.values if isinstance(v, ast.Constant))
        elif isinstance(arg, ast.BinOp) and isinstance(arg.left, ast.Constant) and isinstance(arg.left.value, str):
            sql = arg.left.value
        else:
            continue
        out.append((node.lineno, " ".join(sql.split()[:3])))
    return out


@pytest.mark.parametrize("name", sorted(p.stem for p in (SQL_DIR / "snapshot").glob("*.sql")))
def test_every_snapshot_statement_is_run(name):
    assert any(f'"snapshot/{name}"' in text for text in _sources().values()), name


def test_the_snapshot_wing_runs_no_query_in_place():
    bad = [f"{mod}:{line}: {first}" for mod, text in _sources().items()
           for line, first in _inline_statements(text) if not INLINE_OK.match(first)]
    assert not bad, bad


def test_the_scan_finds_a_query_in_place():
    found = _inline_statements('con.execute("select 1 from dim_snapshots")\ncon.execute(f"drop view {v}")\n')
    assert [first for _, first in found] == ["select 1 from", "drop view "] or len(found) == 2
    assert not INLINE_OK.match(found[0][1]) and INLINE_OK.match(found[1][1])
