"""Issue 13: two ``ss2d ingest`` runs on one warehouse - the second died with a DuckDB lock
traceback; ``ss2d sql`` during an ingest printed "querying read-only" and then a traceback.
Now every opening of ``ss2d.duckdb`` goes through ``pipeline.warehouse.db.connect``: a writer waits for the
lock with a bounded, reported back-off, a reader reads a consistent copy when the writer keeps
it, and a wait that runs out is one line (exit 2), never a traceback.

The other process is real: a Python process that holds the database's write lock for a while
(as an ingest or a build does), and real ``ss2d`` processes."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.warehouse import db
from pipeline import warehouse as W
from pipeline.paths import REPO_ROOT, Warehouse
from tests.helpers_snapshot import golden_pieces, ingest_files
from tests.test_ingest_batches import make_mixed_batch

pytestmark = pytest.mark.timeout(300)

HOLD = """
import select, sys, time, duckdb
con = duckdb.connect(sys.argv[1])
con.execute("create table if not exists held (x int)")
print("locked", flush=True)
select.select([sys.stdin], [], [], float(sys.argv[2]))  # until the test says so, or the time is up
con.close()
"""


class Holder:
    """A process that holds the write lock of ``database`` for ``seconds`` or until ``release``."""

    def __init__(self, database: Path, seconds: float):
        self.proc = subprocess.Popen([sys.executable, "-c", HOLD, str(database), str(seconds)],
                                     stdout=subprocess.PIPE, stdin=subprocess.PIPE, text=True)
        assert self.proc.stdout.readline().strip() == "locked"

    def release(self) -> None:
        self.proc.stdin.write("go\n")
        self.proc.stdin.flush()
        assert self.proc.wait(timeout=30) == 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.proc.kill()
        self.proc.wait()


def ss2d(*argv, env=None, timeout=240):
    return subprocess.run([sys.executable, "-m", "cli.main", *argv], cwd=REPO_ROOT, capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, **(env or {})})


@pytest.fixture()
def lake(tmp_path):
    root = tmp_path / "wh"
    ingest_files(golden_pieces(tmp_path / "csv", 2), root, "b1")
    con = W.open_warehouse(Warehouse(root))
    con.close()
    return root


def test_writer_waits_for_the_lock_and_says_so(lake):
    lines = []
    with Holder(Warehouse.at(lake).database, 2.0) as h:
        t0 = time.monotonic()
        from pipeline.warehouse import db

        con = db.connect(Warehouse(lake), wait_s=60, notify=lines.append)
        waited = time.monotonic() - t0
        con.close()
        assert h.proc.wait(timeout=30) == 0
    assert waited >= 1.0
    assert len(lines) == 1 and f"process {h.proc.pid}" in lines[0] and "waiting up to 60 s" in lines[0]


def test_writer_gives_up_after_the_bound_in_one_line(lake):
    with Holder(Warehouse.at(lake).database, 60) as h:
        p = ss2d("build-training", "--warehouse", str(lake), "--no-flow", "--lookbacks", "1",
                 env={"SS2D_LOCK_WAIT_S": "1"})
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr
    assert len(err) == 2, p.stderr  # the wait, then the verdict
    assert "waiting up to 1 s" in err[0] and f"still locked by process {h.proc.pid}" in err[1]
    assert "SS2D_LOCK_WAIT_S" in err[1]


def test_sql_during_a_writer_reads_the_committed_state(lake):
    with Holder(Warehouse.at(lake).database, 60):
        p = ss2d("sql", "--file", str(REPO_ROOT / "sql" / "tests" / "unique_game_cycle.sql"), "--warehouse", str(lake),
                 "--csv", env={"SS2D_LOCK_WAIT_S": "1"})
        q = ss2d("sql", "sequence_lengths", "--warehouse", str(lake), "--csv", "--no-refresh",
                 env={"SS2D_LOCK_WAIT_S": "1"})
    for r in (p, q):
        assert r.returncode == 0, r.stderr
        assert "Traceback" not in r.stderr
        assert "reading a copy of its last committed state" in r.stderr
    assert "not refreshed" in p.stderr
    assert len(q.stdout.strip().splitlines()) > 1  # the header and the games' rows


def test_two_ingests_on_one_warehouse(prefect_harness, tmp_path):
    """Two real ``ss2d ingest`` runs at once, started while a third process holds the lock: both
    wait their turn and finish; the manifest holds both batches."""
    from prefect.settings import PREFECT_API_URL

    root = tmp_path / "wh"
    root.mkdir()
    batches = []
    for k, name in enumerate(("b1", "b2")):
        make_mixed_batch(tmp_path / name, 2, bad=False, first=2 * k)  # different games, not duplicates
        batches.append(tmp_path / name)
    env = dict(os.environ, PREFECT_API_URL=PREFECT_API_URL.value(), SS2D_WAREHOUSE=str(root))
    logs = [tmp_path / f"{b.name}.err" for b in batches]
    with Holder(Warehouse.at(root).database, 200) as holder:
        procs = [subprocess.Popen([sys.executable, "-m", "cli.main", "ingest", str(b), "--workers", "1",
                                   "--no-progress", "--no-mcap"], cwd=REPO_ROOT, env=env, text=True,
                                  stdout=subprocess.PIPE, stderr=open(log, "w")) for b, log in zip(batches, logs)]
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and not all("waiting up to" in log.read_text() for log in logs):
            assert all(p.poll() is None for p in procs), [log.read_text()[-2000:] for log in logs]
            time.sleep(0.2)
        holder.release()  # both are waiting for the lock now
        outs = [(p.communicate(timeout=240)[0], log.read_text()) for p, log in zip(procs, logs)]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err[-3000:]
        assert "Traceback" not in err
        assert "waiting up to" in err
    con = db.connect(Warehouse(root))
    try:
        got = con.execute("select batch_id, count(*) from manifest where status = 'ingested' group by 1 "
                          "order by 1").fetchall()
    finally:
        con.close()
    assert got == [("b1", 2), ("b2", 2)]
