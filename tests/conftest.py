"""Shared fixtures. Prefect's test harness is started once per session (it takes a while here)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("DO_NOT_TRACK", "1")

DATA = Path(__file__).parent / "data"
GOLDEN = DATA / "golden" / "2026-12-12-10-30-15_9_E6000.csv"


@pytest.fixture(scope="session")
def golden_path() -> Path:
    return GOLDEN


@pytest.fixture(scope="session")
def golden_bytes() -> bytes:
    return GOLDEN.read_bytes()


@pytest.fixture(scope="session")
def prefect_harness():
    """A real temporary Prefect server (SQLite) for the whole session."""
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=180):
        yield


@pytest.fixture()
def warehouse_root(tmp_path) -> Path:
    root = tmp_path / "warehouse"
    root.mkdir()
    return root


@pytest.fixture()
def batch_dir(tmp_path, golden_path) -> Path:
    d = tmp_path / "batch"
    d.mkdir()
    shutil.copy(golden_path, d / golden_path.name)
    return d
