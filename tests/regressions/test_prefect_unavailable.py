"""Issue 13: ``ss2d ingest DIR`` with no Prefect server started Prefect's temporary server, which
timed out on a loaded machine: a traceback, nothing ingested. Now the command uses the project's
server when one runs, gives the temporary one ``START_TIMEOUT_S`` (Prefect's default, 20 s, is
too short here), and when it still cannot start says so in one line with the fix, exit 2.

A real ``ss2d ingest`` process, without ``PREFECT_API_URL``, whose temporary server is given one
second (``PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS``): too short to start on any machine
here, as 20 s was on a loaded one."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import pytest

from pipeline.paths import REPO_ROOT
from tests.test_ingest_batches import make_mixed_batch

pytestmark = pytest.mark.timeout(300)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(tmp_path, **extra) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_API")}
    env.update(PREFECT_HOME=str(tmp_path / "prefect"), SS2D_PREFECT_PORT=str(_free_port()),  # no project server
               SS2D_WAREHOUSE=str(tmp_path / "wh"), **extra)
    return env


def test_temporary_server_that_cannot_start_is_one_line(tmp_path):
    batch = tmp_path / "b1"
    make_mixed_batch(batch, 1, bad=False)
    p = subprocess.run([sys.executable, "-m", "cli.main", "ingest", str(batch), "--workers", "1", "--no-progress"],
                       cwd=REPO_ROOT, env=_env(tmp_path, PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS="1"),
                       capture_output=True, text=True, timeout=240)
    assert p.returncode == 2, p.stderr[-3000:]
    assert "Traceback" not in p.stderr
    line = [l for l in p.stderr.splitlines() if l.startswith("ss2d ingest:")]
    assert len(line) == 1 and "ss2d server start" in line[0] and "did not start within 1 s" in line[0], p.stderr
    assert not (tmp_path / "wh" / "lake").exists()


def test_startup_timeout_fits_slow_machines():
    """The temporary server's wait is ours (180 s), not Prefect's 20 s, unless the user sets it."""
    from cli.commands import server

    assert server.START_TIMEOUT_S >= 120
    from prefect.settings import PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS

    assert server.ENV_EPHEMERAL_TIMEOUT == PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS.name


def test_configured_api_is_used(prefect_harness):
    from cli.commands.server import ensure_api
    from prefect.settings import PREFECT_API_URL

    assert ensure_api() == (PREFECT_API_URL.value(), "configured")


@pytest.mark.slow
def test_project_server_is_used_when_it_runs(tmp_path):
    """With the project's server up (``ss2d server start``) and no ``PREFECT_API_URL``, the run is
    recorded there: no temporary server is started."""
    env = _env(tmp_path)
    port = env["SS2D_PREFECT_PORT"]

    def ss2d(*argv, timeout=240):
        return subprocess.run([sys.executable, "-m", "cli.main", *argv], cwd=REPO_ROOT, env=env,
                              capture_output=True, text=True, timeout=timeout)

    start = ss2d("server", "start", "--port", port, "--no-services")
    try:
        assert start.returncode == 0, start.stderr[-3000:]
        batch = tmp_path / "b1"
        make_mixed_batch(batch, 1, bad=False)
        p = ss2d("ingest", str(batch), "--workers", "1", "--no-progress", "--no-mcap")
        assert p.returncode == 0, p.stderr[-3000:]
        assert f"recording the run on the project's Prefect server at http://127.0.0.1:{port}/api" in p.stderr
        assert "Starting temporary server" not in p.stderr
    finally:
        ss2d("server", "stop", "--port", port)
