"""Issue 13: a killed ``build-training`` left a pre-sized temporary snapshot folder, registered
``dim_snapshot_games`` rows and orphaned worker processes. Now the feature workers die with the
build, the games reach ``dim_snapshot_games`` only with the snapshot (one transaction), and the
next build (or ``pipeline.snapshot.build.clean_dead_builds``) removes what a dead one left.

A real ``ss2d build-training`` process is SIGKILLed while its workers write features; then the
next build equals a clean one."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

from pipeline.warehouse import db
from pipeline import warehouse as W
from pipeline.paths import REPO_ROOT, Warehouse
from pipeline.snapshot.build import build_snapshot
from tests.helpers_snapshot import golden_pieces, ingest_files

pytestmark = pytest.mark.timeout(300)
GAMES = 40


@pytest.fixture(scope="module")
def lakes(tmp_path_factory):
    out = tmp_path_factory.mktemp("killed")
    pieces = golden_pieces(out / "csv", GAMES)
    for name in ("crashed", "clean"):
        ingest_files(pieces, out / name, "b1")
    return out


def _games_rows(root):
    con = db.connect(Warehouse(root), read_only=True)
    try:
        return con.execute("select * exclude (snapshot_id) from dim_snapshot_games order by game_id").fetchall(), \
            con.execute("select snapshot_id, n_rows, n_games from dim_snapshots").fetchall()
    finally:
        con.close()


def test_sigkill_mid_build_then_rebuild_equals_clean(lakes):
    crashed, clean = lakes / "crashed", lakes / "clean"
    tmp_root = crashed / ".tmp"
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "build-training", "--warehouse", str(crashed),
                             "--no-flow", "--no-check", "--lookbacks", "1", "--snapshot-id", "s1"],
                            cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: list[psutil.Process] = []
    deadline = time.monotonic() + 180
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if tmp_root.exists() and list(tmp_root.glob("snapshot-s1-*/features.f32")):
                workers = psutil.Process(proc.pid).children(recursive=True)
                if workers:
                    break
            time.sleep(0.005)
        assert proc.poll() is None and workers, "the build ended before its workers could be caught"
    finally:
        proc.send_signal(signal.SIGKILL)  # the build only: its workers are not signalled
        proc.wait()
    # the workers exit with their parent
    gone, alive = psutil.wait_procs(workers, timeout=30)
    assert not alive, f"orphaned workers: {[p.pid for p in alive]}"
    assert list(tmp_root.glob(f"snapshot-s1-{proc.pid}")), "the killed build left its folder (as a SIGKILL does)"
    rows, snaps = _games_rows(crashed)
    assert rows == [] and snaps == []  # no game of an unrecorded snapshot

    res = build_snapshot(Warehouse(crashed), lookbacks=(1,), snapshot_id="s1", workers=2)
    ref = build_snapshot(Warehouse(clean), lookbacks=(1,), snapshot_id="s1", workers=2)
    assert not list(tmp_root.glob("snapshot-*"))
    for name in ("features.f32", "rows.parquet", "windows.parquet"):
        assert (res.path / name).read_bytes() == (ref.path / name).read_bytes(), name
    assert _games_rows(crashed) == _games_rows(clean)


def test_clean_dead_builds_removes_leftovers(tmp_path):
    """What a build killed before these rules left: its folder, a replaced snapshot on its way out,
    games of a snapshot never recorded. A live process's folder stays."""
    from pipeline.snapshot.build import clean_dead_builds

    root = tmp_path / "wh"
    ingest_files(golden_pieces(tmp_path / "csv", 2), root, "b1")
    wh = Warehouse(root)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    (root / ".tmp" / f"snapshot-sx-{dead}").mkdir(parents=True)
    (root / ".tmp" / f"snapshot-sx-{dead}" / "features.f32").write_bytes(b"\0" * 4096)
    (root / ".tmp" / f"snapshot-sy-{os.getppid()}").mkdir()  # a live process (pytest's parent)
    wh.snapshots.mkdir()
    (wh.snapshots / f".old-sz-{dead}").mkdir()
    con = W.open_warehouse(wh)
    con.execute("insert into dim_snapshot_games values ('sx', 'g', 'b1', null, 'f.csv', 9, 'train', 10, 0)")
    try:
        removed = clean_dead_builds(wh, con)
        left = con.execute("select count(*) from dim_snapshot_games").fetchone()[0]
    finally:
        con.close()
    assert removed == {"temporary_folders": [f"snapshot-sx-{dead}"], "old_snapshots": [f".old-sz-{dead}"],
                       "unrecorded_snapshot_games": ["sx"]}
    assert left == 0
    assert (root / ".tmp" / f"snapshot-sy-{os.getppid()}").exists()
    assert clean_dead_builds(wh) == {"temporary_folders": [], "old_snapshots": [], "unrecorded_snapshot_games": []}
