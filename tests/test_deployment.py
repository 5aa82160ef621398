"""End to end with the project's own commands: start the Prefect server, serve the
deployments, trigger ``ingest/batch`` with the Prefect CLI, wait for Completed, stop."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.paths import REPO_ROOT
from tests.test_ingest import manifest_rows
from tests.test_ingest_batches import make_mixed_batch

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]
PREFECT = str(Path(sys.executable).with_name("prefect"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_serve_and_run_deployment(tmp_path):
    port = _free_port()
    url = f"http://127.0.0.1:{port}/api"
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_")}
    env.update(PREFECT_HOME=str(tmp_path / "prefect-home"), SS2D_PREFECT_PORT=str(port),
               PREFECT_SERVER_ANALYTICS_ENABLED="false")
    ss2d = [sys.executable, "-m", "flows.cli", "server"]

    def run(cmd, timeout=200, extra=None):
        return subprocess.run(cmd, cwd=REPO_ROOT, env={**env, **(extra or {})}, capture_output=True, text=True,
                              timeout=timeout)

    batch = tmp_path / "b5"
    expect = make_mixed_batch(batch, 2, bad=False)
    (batch / "bad.csv").write_bytes(b"\x00\x01")
    try:
        r = run(ss2d + ["start"])
        assert r.returncode == 0, r.stdout + r.stderr
        assert f"export PREFECT_API_URL={url}" in r.stdout
        r = run(ss2d + ["serve", "--detach"])
        assert r.returncode == 0, r.stdout + r.stderr
        r = run([PREFECT, "deployment", "run", "ingest/batch", "--param", f"batch_dir={batch}",
                 "--param", f"warehouse_root={tmp_path / 'wh'}", "--param", "workers=1", "--watch",
                 "--watch-timeout", "180"], extra={"PREFECT_API_URL": url})
        assert r.returncode == 0, r.stdout + r.stderr
        assert "Completed" in r.stdout
    finally:
        r = run(ss2d + ["stop"], timeout=90)
        assert r.returncode == 0, r.stdout + r.stderr
    rows = manifest_rows(tmp_path / "wh")
    assert {n: rows[n]["status"] for n in expect} == {n: "ingested" for n in expect}
    assert rows["bad.csv"]["status"] == "quarantined" and rows["bad.csv"]["reason"] == "not_text"
    r = run(ss2d + ["status"])
    assert r.returncode == 1  # stopped
