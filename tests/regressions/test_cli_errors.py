"""Issue 13: errors of the command line (a warehouse path that is a file, a missing batch
directory, an unknown SQL name, a bad snapshot reference ...) were Prefect or Python tracebacks.
Each is one line naming the cause and the fix, exit code 2; a real ``ss2d`` process is checked
too (no traceback reaches the terminal)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from flows.cli import main
from pipeline.paths import REPO_ROOT


@pytest.fixture()
def places(tmp_path):
    (tmp_path / "afile").write_text("not a directory\n")
    (tmp_path / "batch").mkdir()
    return tmp_path


CASES = {
    "warehouse is a file (ingest)": (["ingest", "{t}/batch", "--warehouse", "{t}/afile", "--no-progress"],
                                     "not a directory"),
    "warehouse is a file (sql)": (["sql", "pos_count_distribution", "--warehouse", "{t}/afile"], "not a directory"),
    "warehouse under a file": (["build-training", "--warehouse", "{t}/afile/wh", "--no-flow"], "is a file"),
    "missing batch directory": (["ingest", "{t}/nope", "--warehouse", "{t}/wh"], "does not exist"),
    "batch directory is a file": (["ingest", "{t}/afile", "--warehouse", "{t}/wh"], "is not a directory"),
    "no batch directory": (["ingest", "--warehouse", "{t}/wh"], "batch directory is required"),
    "unknown SQL name": (["sql", "no_such_analysis", "--warehouse", "{t}/wh"], "ss2d sql --list"),
    "missing SQL file": (["sql", "--file", "{t}/nope.sql", "--warehouse", "{t}/wh"], "no SQL file"),
    "read-only query of no warehouse": (["sql", "--tests", "--no-refresh", "--warehouse", "{t}/wh"],
                                        "no warehouse database"),
    "bad snapshot ref (train)": (["train", "--snapshot", "../../etc", "--warehouse", "{t}/wh"], "snapshot"),
    "unknown snapshot id (train)": (["train", "--snapshot", "s404", "--warehouse", "{t}/wh"], "build-training"),
    "bad snapshot ref (evaluate)": (["evaluate", "--snapshot", "nope", "--warehouse", "{t}/wh"], "snapshot"),
    "unknown model": (["models", "promote", "nope", "--warehouse", "{t}/wh"], "ss2d models list"),
    "unknown run to resume": (["train", "--resume", "r404", "--warehouse", "{t}/wh"], "ss2d models list"),
    "show-last of no warehouse": (["ingest", "--show-last", "--warehouse", "{t}/wh"], "no warehouse database"),
    "unknown option": (["ingest", "--frobnicate"], "--help"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_one_line_exit_2(name, places, capsys):
    argv, word = CASES[name]
    argv = [a.replace("{t}", str(places)) for a in argv]
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse's own errors
        rc = e.code
    err = capsys.readouterr().err.strip()
    assert rc == 2, (rc, err)
    assert len(err.splitlines()) == 1, err
    assert err.startswith("ss2d") and word in err, err
    assert not (places / "wh").exists()


def test_real_process_prints_no_traceback(places):
    """The console script's process: one line on stderr, nothing on stdout, exit code 2."""
    for argv in (["ingest", str(places / "nope"), "--warehouse", str(places / "wh")],
                 ["sql", "../../x", "--warehouse", str(places / "afile")]):
        p = subprocess.run([sys.executable, "-m", "flows.cli", *argv], cwd=REPO_ROOT, capture_output=True,
                           text=True, timeout=120)
        assert p.returncode == 2, p.stderr
        assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
        assert p.stdout == ""


def test_a_users_own_query_and_an_empty_warehouse_are_one_line(tmp_path, capsys):
    import duckdb

    wh = tmp_path / "wh"
    wh.mkdir()
    duckdb.connect(str(wh / "ss2d.duckdb")).close()  # a warehouse database no ingest has written to
    bad = tmp_path / "bad.sql"
    for text, word in (("selec 1", "syntax error"), ("select * from no_such_table", "no_such_table")):
        bad.write_text(text)
        assert main(["sql", "--file", str(bad), "--no-refresh", "--warehouse", str(wh)]) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and word in err and str(bad) in err and len(err.strip().splitlines()) == 1
    assert main(["ingest", "--show-last", "--warehouse", str(wh)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and "no finished ingest run recorded" in err
