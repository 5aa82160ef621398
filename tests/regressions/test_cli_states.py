"""Issue 17, "misleading states": these printed a Python traceback where the command line
promises one line and exit code 2:

- an immutable, cut, overwritten or random-bytes ``ss2d.duckdb`` (``doctor``, ``sql``, ``ingest``
  and every other command that opens it);
- a warehouse on a read-only file system (``sql``, ``ingest``, ``build-training``): a real
  read-only bind mount in a private mount namespace (``unshare -m``; the tests run as root, who
  ignores permission bits, so a ``chmod`` would prove nothing);
- ``build-training`` with no stored games, or refused by the warehouse assertions (those are in
  ``test_no_flow_checks.py``);
- ``train`` on a lookback the snapshot lacks;
- Ctrl-C of ``ss2d ingest`` (a ``KeyboardInterrupt`` traceback, and with Prefect's temporary
  server the process hung for minutes: Ctrl-C had stopped the server too): now one line,
  exit code 130, and a rerun completes the batch;
- ``ss2d doctor | head`` (``BrokenPipeError``): now quiet, exit code 141.

``cli.main.main`` is the one boundary that turns these into one line (``cli.main.known``)."""

from __future__ import annotations

import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cli.main import EXIT_BROKEN_PIPE, EXIT_INTERRUPTED, main
from pipeline.paths import REPO_ROOT, Warehouse
from tests.conftest import GOLDEN
from tests.helpers_snapshot import golden_pieces, ingest_files

pytestmark = pytest.mark.timeout(600)


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> Path:
    """A warehouse of 4 games (the golden file cut in 4), refreshed once so that a read-only
    query (``ss2d sql --no-refresh``) has its tables; copied by each test."""
    root = tmp_path_factory.mktemp("stored") / "wh"
    ingest_files(golden_pieces(root.parent / "csv", 4), root, "golden")
    assert main(["sql", "pos_count_distribution", "--warehouse", str(root)]) == 0
    return root


@pytest.fixture()
def copy(stored, tmp_path):
    def make(name: str = "wh") -> Path:
        dst = tmp_path / name
        shutil.copytree(stored, dst)
        return dst
    return make


def one_line(capsys, command: str) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = [l for l in err.strip().splitlines() if l.startswith(f"ss2d {command}:")]
    assert len(lines) == 1, err
    return lines[0]


# ---------------------------------------------------------------- a damaged ss2d.duckdb

def damage(db: Path, how: str) -> None:
    data = db.read_bytes()
    if how == "4 bytes":  # what `COPY (SELECT 1) TO '.../ss2d.duckdb'` left
        db.write_bytes(data[:4])
    elif how == "random bytes":
        db.write_bytes(random.Random(17).randbytes(len(data)))
    elif how == "truncated copy":
        db.write_bytes(data[: len(data) // 3])
    elif how == "a damaged block":  # the header holds, a block's checksum does not
        db.write_bytes(data[:12288] + bytes(b ^ 0xFF for b in data[12288:16384]) + data[16384:])
    else:
        raise AssertionError(how)


DAMAGES = ("4 bytes", "random bytes", "truncated copy", "a damaged block")
READERS = {  # command -> argv after the command; {wh} is the warehouse
    "doctor": ["doctor", "--warehouse", "{wh}"],
    "sql": ["sql", "pos_count_distribution", "--warehouse", "{wh}"],
    "sql --no-refresh": ["sql", "pos_count_distribution", "--no-refresh", "--warehouse", "{wh}"],
    "ingest --show-last": ["ingest", "--show-last", "--warehouse", "{wh}"],
    "build-training": ["build-training", "--no-flow", "--lookbacks", "1", "--warehouse", "{wh}"],
    "predict": ["predict", "--game", "g0", "--warehouse", "{wh}"],
    "replay": ["replay", "g0", "--warehouse", "{wh}"],
    "evaluate": ["evaluate", "--batch", "golden", "--warehouse", "{wh}"],
}


@pytest.mark.parametrize("how", DAMAGES)
def test_a_damaged_database_is_one_line_naming_it(how, copy, capsys):
    wh = copy()
    database = Warehouse.at(wh).database
    damage(database, how)
    before = database.read_bytes()
    for name, argv in READERS.items():
        rc = main([a.replace("{wh}", str(wh)) for a in argv])
        line = one_line(capsys, argv[0])
        assert rc == 2, (name, line)
        assert f"the warehouse database {database} is damaged" in line, (name, line)
        assert "backup" in line and "ss2d doctor" in line, line
    assert database.read_bytes() == before  # nothing wrote over it


def test_a_damaged_database_during_an_ingest_is_one_line(prefect_harness, dask_address, copy, capsys):
    wh = copy()
    damage(Warehouse.at(wh).database, "4 bytes")
    batch = wh.parent / "batch"
    batch.mkdir()
    shutil.copy(GOLDEN, batch / GOLDEN.name)
    rc = main(["ingest", str(batch), "--warehouse", str(wh), "--dask-address", dask_address, "--no-progress"])
    line = one_line(capsys, "ingest")
    assert rc == 2 and "is damaged" in line and str(Warehouse.at(wh).database) in line, line
    assert not (wh / "lake" / "frames" / "batch_id=batch").exists()


# ---------------------------------------------------------------- an immutable ss2d.duckdb

@pytest.fixture()
def immutable(copy):
    """A warehouse whose database file is immutable (``chattr +i``: root cannot write it either)."""
    wh = copy()
    database = Warehouse.at(wh).database
    p = subprocess.run(["chattr", "+i", str(database)], capture_output=True, text=True)
    assert p.returncode == 0, f"this test needs chattr +i on {database.parent}: {p.stderr}"
    try:
        yield wh
    finally:
        subprocess.run(["chattr", "-i", str(database)], check=True)


def test_an_immutable_database_is_one_line(immutable, prefect_harness, dask_address, capsys):
    wh = immutable
    database = Warehouse.at(wh).database
    batch = wh.parent / "batch"
    batch.mkdir()
    shutil.copy(GOLDEN, batch / GOLDEN.name)
    for argv in (["sql", "pos_count_distribution"], ["build-training", "--no-flow", "--lookbacks", "1"],
                 ["ingest", str(batch), "--dask-address", dask_address, "--no-progress"]):
        rc = main([*argv, "--warehouse", str(wh)])
        line = one_line(capsys, argv[0])
        assert rc == 2 and f"cannot open {database}: Operation not permitted" in line and "chattr -i" in line, line
    # what only reads it still works
    assert main(["sql", "pos_count_distribution", "--no-refresh", "--warehouse", str(wh)]) == 0
    assert main(["doctor", "--warehouse", str(wh)]) in (0, 1)
    assert "Traceback" not in capsys.readouterr().err


def test_a_refused_write_elsewhere_is_one_line_naming_the_file(tmp_path, capsys):
    """An ``OSError`` the system raises for a write it refuses (here ``ss2d simulate --out`` into
    an immutable folder): one line naming the file, exit 2 (it was a traceback)."""
    out = tmp_path / "out"
    out.mkdir()
    p = subprocess.run(["chattr", "+i", str(out)], capture_output=True, text=True)
    assert p.returncode == 0, f"this test needs chattr +i on {tmp_path}: {p.stderr}"
    try:
        rc = main(["simulate", "--games", "1", "--cycles", "100", "--out", str(out / "batch"), "--quiet"])
    finally:
        subprocess.run(["chattr", "-i", str(out)], check=True)
    line = one_line(capsys, "simulate")
    assert rc == 2 and f"{out / 'batch'}: Operation not permitted" in line and "can write to" in line, line


# ---------------------------------------------------------------- a read-only file system

def _read_only(path: Path, argv: list[str], env: dict | None = None) -> subprocess.CompletedProcess:
    """``ss2d argv`` in a private mount namespace where ``path`` is a read-only bind mount."""
    script = 'mount --bind -o ro "$0" "$0" && exec "$@"'
    p = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c", script, str(path),
                        sys.executable, "-m", "cli.main", *argv], cwd=REPO_ROOT, capture_output=True, text=True,
                       timeout=300, env=env)
    assert "mount:" not in p.stderr and "unshare:" not in p.stderr, f"this test needs unshare -m: {p.stderr}"
    return p


def test_a_read_only_file_system_is_one_line(prefect_harness, dask_address, copy):
    from prefect.settings import PREFECT_API_URL

    wh = copy()
    database = Warehouse.at(wh).database
    batch = wh.parent / "batch"
    batch.mkdir()
    shutil.copy(GOLDEN, batch / GOLDEN.name)
    env = dict(os.environ, PREFECT_API_URL=PREFECT_API_URL.value())
    for argv in (["sql", "pos_count_distribution"], ["build-training", "--no-flow", "--lookbacks", "1"],
                 ["ingest", str(batch), "--dask-address", dask_address, "--no-progress"]):
        p = _read_only(wh, [*argv, "--warehouse", str(wh)], env)
        assert p.returncode == 2, p.stderr[-3000:]
        assert "Traceback" not in p.stderr, p.stderr[-3000:]
        lines = [l for l in p.stderr.splitlines() if l.startswith(f"ss2d {argv[0]}:")]
        assert len(lines) == 1 and f"cannot open {database}: Read-only file system" in lines[0], p.stderr
        assert "writable --warehouse" in lines[0]
    # the fix the line names: what only reads works on the read-only warehouse
    for argv, ok in ((["sql", "pos_count_distribution", "--no-refresh"], (0,)), (["doctor"], (0, 1))):
        p = _read_only(wh, [*argv, "--warehouse", str(wh)])  # doctor: 1 when it finds a problem
        assert p.returncode in ok and "Traceback" not in p.stderr, p.stderr[-3000:]
    assert not (wh / "lake" / "frames" / "batch_id=batch").exists()


# ---------------------------------------------------------------- build-training refused

def test_the_build_training_flow_refused_is_one_line(prefect_harness, copy, tmp_path):
    """The flow (not ``--no-flow``, which ``test_no_flow_checks.py`` covers) on a warehouse the
    assertions refuse and on one with no games: Prefect's failed-task records are one line too."""
    from prefect.settings import PREFECT_API_URL

    from pipeline.warehouse import db

    broken = copy("broken")
    con = db.connect(Warehouse(broken))
    try:
        con.execute("update manifest set rows = rows + 1")
    finally:
        con.close()
    (tmp_path / "empty").mkdir()
    env = dict(os.environ, PREFECT_API_URL=PREFECT_API_URL.value())
    for wh, word in ((broken, "warehouse assertions failed: manifest_rows_equal_lake_rows"),
                     (tmp_path / "empty", "no games stored")):
        p = subprocess.run([sys.executable, "-m", "cli.main", "build-training", "--lookbacks", "1",
                            "--warehouse", str(wh)], cwd=REPO_ROOT, env=env, capture_output=True, text=True,
                           timeout=300)
        assert p.returncode == 2, p.stderr[-3000:]
        assert "Traceback" not in p.stderr and "| ERROR" not in p.stderr, p.stderr[-3000:]
        lines = [l for l in p.stderr.splitlines() if l.startswith("ss2d build-training:")]
        assert len(lines) == 1 and word in lines[0], p.stderr[-3000:]
        assert not Warehouse.at(wh).snapshots.exists() or not any(Warehouse.at(wh).snapshots.iterdir())


# ---------------------------------------------------------------- train on a lookback the snapshot lacks

def test_train_on_a_lookback_the_snapshot_lacks(copy, capsys):
    wh = copy()
    games = sorted(p.name.removeprefix("game_id=") for p in (wh / "lake" / "frames" / "batch_id=golden").iterdir())
    assert main(["build-training", "--no-flow", "--lookbacks", "1,5", "--split", "games", "--warehouse", str(wh),
                 "--validation-games", games[0], "--test-games", games[1], "--snapshot-id", "s1"]) == 0
    capsys.readouterr()
    rc = main(["train", "--snapshot", "s1", "--lookback", "10", "--epochs", "1", "--quiet", "--warehouse", str(wh)])
    line = one_line(capsys, "train")
    assert rc == 2 and "no windows of lookback 10" in line and "1, 5" in line and "--lookbacks 1,5,10" in line, line
    assert not (Warehouse.at(wh).root / "models" / "runs").exists() or not any((wh / "models" / "runs").iterdir())


# ---------------------------------------------------------------- a closed stdout

def test_a_closed_stdout_is_quiet(copy):
    """``ss2d doctor | head -0`` and ``ss2d sql --list | head -0``: the reader is gone before the
    first write (the end of stdout closed at once); no traceback, no "Exception ignored", 141."""
    wh = copy()
    next((wh / "lake" / "frames").rglob("*.parquet")).unlink()  # a finding for doctor to print
    for argv in (["doctor", "--warehouse", str(wh)], ["sql", "--list"], ["inspect", str(GOLDEN)]):
        p = subprocess.Popen([sys.executable, "-m", "cli.main", *argv], cwd=REPO_ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        p.stdout.close()
        err = p.stderr.read()
        assert p.wait(timeout=120) == EXIT_BROKEN_PIPE, err
        assert "Traceback" not in err and "Exception ignored" not in err and "BrokenPipe" not in err, err


# ---------------------------------------------------------------- Ctrl-C of ss2d ingest

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


#: the second cycle column of a Layout A row (0-based field)
CYCLE2 = 185


def long_games(folder: Path, n: int, copies: int = 20) -> None:
    """``n`` distinct valid games of ``copies`` x 400 rows: the golden rows repeated with their
    cycles moved on (500 a copy, and ``i`` for game ``i``), long enough to be mid-ingest."""
    folder.mkdir()
    rows = GOLDEN.read_bytes().splitlines(keepends=True)
    for i in range(n):
        out = []
        for k in range(copies):
            for r in rows:
                f = r.split(b",")
                f[0] = f[CYCLE2] = b"%d" % (int(f[0]) + 500 * k + i)  # both cycle columns of Layout A
                out.append(b",".join(f))
        (folder / f"2026-12-12-11-{i:02d}-00_9_E6000.csv").write_bytes(b"".join(out))


def test_ctrl_c_of_ingest_is_one_line_and_a_rerun_completes(tmp_path, prefect_harness, dask_address, capsys):
    """SIGINT to the command's whole process group, as a terminal's Ctrl-C sends it (to the
    temporary Prefect server and the Dask workers too), once the first game is stored."""
    batch, wh = tmp_path / "b1", tmp_path / "wh"
    long_games(batch, 8)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_API")}
    env.update(PREFECT_HOME=str(tmp_path / "prefect"), SS2D_PREFECT_PORT=str(_free_port()))  # the temporary server
    log = tmp_path / "ingest.err"
    with open(log, "w") as err:
        p = subprocess.Popen([sys.executable, "-m", "cli.main", "ingest", str(batch), "--warehouse", str(wh),
                              "--workers", "1", "--no-progress"], cwd=REPO_ROOT, env=env, stdout=subprocess.PIPE,
                             stderr=err, text=True, start_new_session=True)
        frames = wh / "lake" / "frames" / "batch_id=b1"
        deadline = time.monotonic() + 300
        while not any(frames.glob("*/part-*.parquet")):
            assert p.poll() is None and time.monotonic() < deadline, log.read_text()[-3000:]
            time.sleep(0.05)
        os.killpg(p.pid, signal.SIGINT)
        try:
            rc = p.wait(timeout=120)  # it hung for minutes when Ctrl-C stopped the temporary server
        finally:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
    text = log.read_text()
    assert rc == EXIT_INTERRUPTED, text[-3000:]
    assert "Traceback" not in text and "KeyboardInterrupt" not in text and "| ERROR" not in text, text[-3000:]
    lines = [l for l in text.splitlines() if l.startswith("ss2d ingest:")]
    assert len(lines) == 1 and "interrupted" in lines[0] and "again" in lines[0], text[-3000:]
    stored = len(list(frames.glob("*/part-*.parquet")))
    assert 1 <= stored < 8, stored  # interrupted mid-batch
    # the rerun resumes: every game stored, nothing failed, the warehouse matches its manifest
    capsys.readouterr()
    assert main(["ingest", str(batch), "--warehouse", str(wh), "--dask-address", dask_address, "--no-progress",
                 "--json"]) == 0
    import json

    counts = json.loads(capsys.readouterr().out)["counts"]
    assert counts["failed"] == 0 and counts["ingested"] + counts["unchanged"] == 8, counts
    assert main(["doctor", "--warehouse", str(wh)]) == 0, capsys.readouterr().err
