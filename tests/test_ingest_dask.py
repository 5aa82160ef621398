"""The same flow against an external Dask cluster: a scheduler and two workers started as
``dask scheduler`` / ``dask worker`` subprocesses on loopback; only the address changes."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pipeline.paths import REPO_ROOT, Warehouse
from tests.test_ingest import manifest_rows, run_flow
from tests.test_ingest_batches import make_mixed_batch

pytestmark = pytest.mark.timeout(240)
DASK = str(Path(sys.executable).with_name("dask"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def external_cluster(tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = []
    log = open(tmp_path / "dask.log", "wb")
    try:
        procs.append(subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                       "--dashboard-address", ":0"], cwd=REPO_ROOT, stdout=log,
                                      stderr=subprocess.STDOUT, start_new_session=True))
        for i in range(2):
            procs.append(subprocess.Popen([DASK, "worker", address, "--nworkers", "1", "--nthreads", "1",
                                           "--name", f"w{i}", "--host", "127.0.0.1", "--dashboard-address", ":0"],
                                          cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT,
                                          start_new_session=True))
        from distributed import Client

        deadline = time.monotonic() + 90
        while True:
            try:
                with Client(address, timeout=5) as c:
                    c.wait_for_workers(2, timeout=max(1, deadline - time.monotonic()))
                break
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        yield address
    finally:
        for p in reversed(procs):
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        for p in reversed(procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def test_external_scheduler_two_workers(prefect_harness, external_cluster, tmp_path, monkeypatch):
    """Files go out in groups (here two tasks of three files, as a large batch would): every
    file still gets its own manifest row, and both workers take a group."""
    import flows.ingest as fi

    monkeypatch.setattr(fi, "GROUP_SPREAD", 1)
    assert fi.group_size(6, 2) == 3
    batch = tmp_path / "b4"
    expect = make_mixed_batch(batch, 6, bad=False)
    report = run_flow(batch, tmp_path / "wh", external_cluster)
    assert report["counts"]["ingested"] == 6
    assert report["worker_processes"] == 2
    rows = manifest_rows(tmp_path / "wh")
    for name, e in expect.items():
        assert pq.read_metadata(Warehouse.at(tmp_path / "wh").path(rows[name]["parquet_path"])).num_rows == e["rows"]


#: a file whose ingest takes its worker process down (the test below)
DOOMED = 1


def ingest_files_killing_on_doomed(paths, *args, **kw):
    """``ingest_files``, except that a group holding the doomed file kills its worker process,
    as a segfault in a native library would. Module level: workers import it by name."""
    from pipeline.ingest.worker import ingest_files

    from tests.test_ingest_batches import good_name

    if any(Path(p).name == good_name(DOOMED) for p in paths):
        os._exit(1)
    return ingest_files(paths, *args, **kw)


def test_lost_worker_fails_only_its_file(prefect_harness, tmp_path, monkeypatch):
    """A group whose worker dies is sent again one file a task: only the file that kills its
    worker ends ``failed`` (with the error), its group mates are ingested."""
    import dask
    from distributed import LocalCluster

    import flows.ingest as fi
    from tests.test_ingest_batches import good_name

    monkeypatch.setattr(fi, "GROUP_SPREAD", 1)  # 6 files, 2 workers: 2 groups of 3
    monkeypatch.setattr(fi, "ingest_files", ingest_files_killing_on_doomed)
    batch = tmp_path / "b6"
    make_mixed_batch(batch, 6, bad=False)
    assert (batch / good_name(DOOMED)).exists()
    # the flow's own LocalCluster settings, and no retry of a task whose worker died (Dask's
    # retries would only make the test slower: the doomed file kills every worker it meets)
    with dask.config.set({**fi.LOCAL_CLUSTER_CONFIG, "distributed.scheduler.allowed-failures": 0}):
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
            report = run_flow(batch, tmp_path / "wh", cluster.scheduler_address)
    assert report["counts"]["ingested"] == 5 and report["counts"]["failed"] == 1
    rows = manifest_rows(tmp_path / "wh")
    doomed = rows[good_name(DOOMED)]
    assert doomed["status"] == "failed" and "KilledWorker" in doomed["message"]
    assert all(r["status"] == "ingested" for n, r in rows.items() if n != good_name(DOOMED))
