"""Issue 13: ``ss2d sql NAME`` resolved ``../../...`` to any ``.sql`` file on the machine and ran
it read-write. NAME is one of ``ss2d sql --list``; a ``--file`` runs read-only unless the user
passes ``--write``."""

from __future__ import annotations

import pytest

from cli.main import main
from pipeline.warehouse import db
from pipeline import warehouse as W
from pipeline.warehouse import queries
from pipeline.paths import Warehouse


@pytest.fixture()
def wh(tmp_path):
    root = tmp_path / "wh"
    con = W.open_warehouse(Warehouse(root))
    con.close()
    return root


def _tables(root) -> set[str]:
    con = db.connect(Warehouse(root), read_only=True)
    try:
        return {r[0] for r in con.execute("select table_name from duckdb_tables()").fetchall()}
    finally:
        con.close()


def test_a_name_that_is_a_path_is_refused(wh, tmp_path, capsys):
    evil = tmp_path / "evil.sql"
    evil.write_text("create table pwned as select 1 as x;\nselect 1;\n")
    rel = "../../../../../../../../.." + str(evil.with_suffix(""))
    rc = main(["sql", rel, "--warehouse", str(wh)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "ss2d sql --list" in err, err
    assert "pwned" not in _tables(wh)


def test_every_listed_name_runs(wh, capsys):
    main(["sql", "--list"])
    names = capsys.readouterr().out.split()
    assert names == queries.analysis_names() and names
    assert main(["sql", names[0], "--warehouse", str(wh)]) == 0


def test_file_runs_read_only_unless_write(wh, tmp_path, capsys):
    f = tmp_path / "mine.sql"
    f.write_text("create table mine as select 42 as x;\nselect * from mine;\n")
    rc = main(["sql", "--file", str(f), "--warehouse", str(wh)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "--write" in err, err
    assert "mine" not in _tables(wh)

    assert main(["sql", "--file", str(f), "--warehouse", str(wh), "--write", "--csv"]) == 0
    assert capsys.readouterr().out.split() == ["x", "42"]
    assert "mine" in _tables(wh)


def test_read_only_file_query_runs(wh, tmp_path, capsys):
    f = tmp_path / "q.sql"
    f.write_text("select count(*) as n from manifest;\n")
    assert main(["sql", "--file", str(f), "--warehouse", str(wh), "--csv"]) == 0
    assert capsys.readouterr().out.split() == ["n", "0"]


def test_write_without_file_is_refused(wh, capsys):
    rc = main(["sql", queries.analysis_names()[0], "--write", "--warehouse", str(wh)])
    assert rc == 2 and "--write is for --file" in capsys.readouterr().err
