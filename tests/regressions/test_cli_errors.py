"""Issue 13: errors of the command line (a warehouse path that is a file, a missing batch
directory, an unknown SQL name, a bad snapshot reference ...) were Prefect or Python tracebacks.
Each is one line naming the cause and the fix, exit code 2; a real ``ss2d`` process is checked
too (no traceback reaches the terminal).

Issue 17: the cases cover every command: the commands are read from the parser
(``command_names``), and a command without a case here fails ``test_every_command_has_a_case``
(``ss2d simulate --writers 99`` exited 1 with a line lacking its command). The states of a
warehouse (damaged, read-only ...), Ctrl-C and a closed pipe: ``test_cli_states.py``."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from cli.main import build_parser, main
from pipeline.paths import REPO_ROOT


def command_names(parser: argparse.ArgumentParser | None = None, prefix: tuple[str, ...] = ()) -> list[str]:
    """Every command of ``ss2d``, nested ones as ``server start``, read from the parser."""
    parser = parser or build_parser()
    out = []
    for action in parser._actions:  # argparse keeps its subcommands only here
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out += command_names(sub, prefix + (name,)) or [" ".join(prefix + (name,))]
    return out


def command_of(argv: list[str]) -> str:
    """The command an argument list runs (its longest prefix that is a command name)."""
    names = set(command_names())
    return max((" ".join(argv[:k]) for k in range(1, len(argv) + 1) if " ".join(argv[:k]) in names), key=len)


@pytest.fixture()
def places(tmp_path):
    (tmp_path / "afile").write_text("not a directory\n")
    (tmp_path / "batch").mkdir()
    (tmp_path / "emptywh").mkdir()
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
    # issue 17: every other command
    "inspect without files": (["inspect"], "required"),
    "unknown model (train --resume is above; models export)": (["models", "export", "nope", "--warehouse", "{t}/wh"],
                                                              "ss2d models list"),
    "nothing to score (evaluate)": (["evaluate", "--warehouse", "{t}/wh"], "--snapshot"),
    "unknown game (predict)": (["predict", "--game", "nosuchgame", "--warehouse", "{t}/wh"], "not in the warehouse"),
    "unknown game (replay)": (["replay", "nosuchgame", "--warehouse", "{t}/wh"], "no warehouse database"),
    "bad speed (replay)": (["replay", "g1", "--speed", "0"], "--speed"),
    "no stored games (build-training)": (["build-training", "--no-flow", "--warehouse", "{t}/emptywh"],
                                         "ingest a batch first"),
    "bad lookbacks (build-training)": (["build-training", "--lookbacks", "0", "--warehouse", "{t}/wh"], "--lookbacks"),
    "simulate without --out": (["simulate", "--games", "1"], "--out"),
    "simulate bad writers": (["simulate", "--games", "1", "--out", "{t}/sim", "--writers", "99"], "--writers"),
    "doctor of no warehouse": (["doctor", "--warehouse", "{t}/wh"], "no warehouse database"),
    "doctor of a file": (["doctor", "--warehouse", "{t}/afile"], "not a directory"),
    **{f"bad port (server {c})": (["server", c, "--port", "70000"], "65535")
       for c in ("start", "serve", "stop", "status", "env")},
    "bad timeout (server stop)": (["server", "stop", "--timeout", "-1"], "--timeout"),
}


def test_every_command_has_a_case():
    """A command added to ``cli.main.COMMANDS`` (or a server subcommand) needs a mistake here."""
    names = command_names()
    assert {"ingest", "sql", "server start", "doctor"} <= set(names) and "server" not in names
    covered = {command_of(argv) for argv, _ in CASES.values()}
    assert set(names) - covered == set(), f"commands without a one-line case: {sorted(set(names) - covered)}"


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
    assert err.startswith(f"ss2d {command_of(argv)}:") and word in err, err
    assert "Traceback" not in err
    assert not (places / "wh").exists() and not (places / "sim").exists()


def test_real_process_prints_no_traceback(places):
    """The console script's process: one line on stderr, nothing on stdout, exit code 2."""
    for argv in (["ingest", str(places / "nope"), "--warehouse", str(places / "wh")],
                 ["sql", "../../x", "--warehouse", str(places / "afile")]):
        p = subprocess.run([sys.executable, "-m", "cli.main", *argv], cwd=REPO_ROOT, capture_output=True,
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
