"""Shared parts of the issue-13 regression tests: one real Dask LocalCluster (process workers)
for the session, and the ingest flow run under the real Prefect test harness.

Prefect binds its console log handler to the ``sys.stderr`` of the moment it sets logging up:
at ``import prefect``, and again when a module defining flows is first imported. The tests here
call ``cli.main.main`` under ``capsys``, whose buffer closes with the test; importing those
modules here, at collection, keeps the handler on pytest's session-long stream (otherwise a
later test's flow logs to a closed file)."""

from __future__ import annotations

from pathlib import Path

import pytest

import flows.build_training  # noqa: F401
import flows.ingest  # noqa: F401


@pytest.fixture(scope="session")
def dask_address():
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None) as cluster:
        yield cluster.scheduler_address


@pytest.fixture()
def ingest(prefect_harness, dask_address):
    """``ingest(batch_dir, root, **kw)``: the real ingest flow on the session's cluster."""
    from flows.ingest import ingest as flow

    def run(batch: Path, root: Path, **kw) -> dict:
        return flow(batch_dir=str(batch), warehouse_root=str(root), dask_address=dask_address, **kw)

    return run
