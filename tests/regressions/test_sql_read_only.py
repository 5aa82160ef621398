"""Issue 17: ``ss2d sql --file F`` without ``--write`` wrote files: ``COPY ... TO`` a lake Parquet
(the game's file became 192 bytes), ``COPY ... TO`` the warehouse's ``ss2d.duckdb`` (cut to 4
bytes), ``EXPORT DATABASE``. A read-only DuckDB connection still writes files. Now a read-only
run holds only SELECT statements (DuckDB's parser) on a connection that DuckDB's own settings
confine (no file outside the lake and the snapshots, no extension install/load, configuration
locked): each route is refused in one line naming ``--write``, exit 2, and no file changes.
With ``--write`` the same statements run as asked."""

from __future__ import annotations

import hashlib
from pathlib import Path

import duckdb
import pytest

from cli.main import main
from pipeline.warehouse import db
from pipeline import warehouse as W
from pipeline.warehouse import queries
from tests.test_warehouse import make_lake


@pytest.fixture()
def wh(tmp_path):
    wh = make_lake(tmp_path / "wh", n_games=2, batches=("b1",))
    W.open_warehouse(wh).close()
    return wh


def _bytes(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` (the spill directory aside)."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and ".duckdb_tmp" not in p.parts}


def _lake_file(wh) -> Path:
    b, g = W.lake_games(wh)[0]
    return wh.frames_file(b, g)


def _routes(wh, out: Path) -> dict[str, str]:
    """Each way a statement can write a file, as the issue found them and beyond."""
    q = lambda p: db.quote_path(p)  # noqa: E731
    return {
        "copy_to_lake_parquet": f"copy (select 1 as x) to {q(_lake_file(wh))} (format parquet);",
        "copy_to_database": f"copy (select 1 as x) to {q(wh.database)} (format csv);",
        "copy_to_elsewhere": f"copy (select 1 as x) to {q(out / 'x.csv')} (format csv);",
        "export_database": f"export database {q(out / 'export')};",
        "export_into_lake": f"export database {q(wh.frames / 'export')};",
        "install": "install json;",
        "load": "load json;",
        "attach_new_file": f"attach {q(out / 'new.duckdb')} as other;",
        "create_secret": "create secret s3 (type s3, key_id 'a', secret 'b');",
        "set_external_access": "set enable_external_access = true;\nselect 1 as x;",
        "explain_analyze_copy": f"explain analyze copy (select 1 as x) to {q(_lake_file(wh))} (format parquet);",
        "select_then_copy": f"select 1 as x;\ncopy (select 1 as x) to {q(out / 'y.csv')} (format csv);\nselect 2 as y;",
    }


ROUTES = ("copy_to_lake_parquet", "copy_to_database", "copy_to_elsewhere", "export_database", "export_into_lake",
          "install", "load", "attach_new_file", "create_secret", "set_external_access", "explain_analyze_copy",
          "select_then_copy")


def test_every_route_is_listed(wh, tmp_path):
    assert set(_routes(wh, tmp_path)) == set(ROUTES)


@pytest.mark.parametrize("route", ROUTES)
def test_each_write_route_is_refused_and_nothing_changes(wh, tmp_path, capsys, route):
    out = tmp_path / "out"
    out.mkdir()
    f = tmp_path / f"{route}.sql"
    f.write_text(_routes(wh, out)[route])
    before = _bytes(wh.root)
    rc = main(["sql", "--file", str(f), "--warehouse", str(wh.root)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "--write" in err, err
    assert _bytes(wh.root) == before
    assert list(out.iterdir()) == []


def test_duckdb_settings_alone_stop_every_file_outside_the_lake(wh, tmp_path):
    """The first guard without the second: a confined connection (``db.confine``) refuses every
    route that reaches a file outside the lake and the snapshots, and any SET of its settings."""
    out = tmp_path / "out"
    out.mkdir()
    routes = _routes(wh, out)
    before = _bytes(wh.root)
    con = db.connect(wh, read_only=True, confined=True)
    try:
        for route in ("copy_to_database", "copy_to_elsewhere", "export_database", "install", "attach_new_file",
                      "create_secret", "set_external_access"):
            with pytest.raises(duckdb.Error):
                con.execute(routes[route])
        ext = out / "evil.duckdb_extension"
        with pytest.raises(duckdb.Error):
            con.execute(f"load {db.quote_path(ext)}")
        for setting in ("lock_configuration = false", "allowed_directories = ['/']", "autoinstall_known_extensions = true",
                        "autoload_known_extensions = true", "enable_external_access = true"):
            with pytest.raises(duckdb.Error, match="locked"):
                con.execute(f"set {setting}")
        with pytest.raises(duckdb.Error, match="locked"):
            con.execute("reset enable_external_access")
        # what the analyses need still works
        assert con.execute("select count(*) from stg_frames").fetchone()[0] > 0
    finally:
        con.close()
    assert _bytes(wh.root) == before
    assert list(out.iterdir()) == []


def test_selects_over_the_lake_still_run(wh, tmp_path, capsys):
    f = tmp_path / "q.sql"
    f.write_text("select count(*) as n from stg_frames;\n")
    assert main(["sql", "--file", str(f), "--warehouse", str(wh.root), "--csv"]) == 0
    n = int(capsys.readouterr().out.split()[1])
    assert n == sum(r[0] for r in duckdb.sql(
        f"select count(*) from read_parquet({db.quote_path(str(wh.frames) + '/*/*/*.parquet')})").fetchall())
    for name in queries.analysis_names():
        assert main(["sql", name, "--warehouse", str(wh.root)]) == 0, name


def test_reading_a_file_outside_the_warehouse_needs_write(wh, tmp_path, capsys):
    mine = tmp_path / "mine.csv"
    mine.write_text("a\n1\n2\n")
    f = tmp_path / "q.sql"
    f.write_text(f"select count(*) as n from read_csv({db.quote_path(mine)});\n")
    rc = main(["sql", "--file", str(f), "--warehouse", str(wh.root)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "--write" in err, err
    assert main(["sql", "--file", str(f), "--warehouse", str(wh.root), "--write", "--csv"]) == 0
    assert capsys.readouterr().out.split() == ["n", "2"]


def test_with_write_the_same_statements_run(wh, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    routes = _routes(wh, out)
    for route, made in (("copy_to_elsewhere", out / "x.csv"), ("export_database", out / "export"),
                        ("attach_new_file", out / "new.duckdb")):
        f = tmp_path / f"{route}.sql"
        f.write_text(routes[route])
        assert main(["sql", "--file", str(f), "--warehouse", str(wh.root), "--write"]) == 0, capsys.readouterr().err
        assert made.exists(), route
    assert (out / "x.csv").read_text().split() == ["x", "1"]
    capsys.readouterr()
    f = tmp_path / "set.sql"
    f.write_text("set threads = 1;\nselect current_setting('threads') as x;")
    assert main(["sql", "--file", str(f), "--warehouse", str(wh.root), "--write", "--csv"]) == 0
    assert capsys.readouterr().out.split() == ["x", "1"]
    # a statement DuckDB refuses is one line too
    f.write_text(routes["set_external_access"])
    rc = main(["sql", "--file", str(f), "--warehouse", str(wh.root), "--write"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
