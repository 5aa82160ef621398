"""End to end with the project's own commands: start the Prefect server, serve the
deployments for a warehouse W (``ss2d server serve --warehouse W``), read their defaults back,
run ``retrain/nightly`` and ``ingest/batch`` with the Prefect CLI naming no warehouse (the
retrain on the still empty W: Failed in one line; the ingest: Completed, into W, and the
retrain it triggers on W), stop. The cron's runs, made by the server's scheduler, name W too."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.paths import REPO_ROOT
from tests.test_ingest import manifest_rows
from tests.test_ingest_batches import make_mixed_batch
from tests.waiting import wait_for

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]
PREFECT = str(Path(sys.executable).with_name("prefect"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]




def _flow_run_id(cli_output: str) -> str:
    """The id ``prefect deployment run`` prints for the run it created."""
    m = re.search(r"UUID: ([0-9a-f-]{36})", cli_output)
    assert m, cli_output
    return m.group(1)


def test_serve_and_run_deployment(tmp_path):
    from prefect.client.orchestration import get_client
    from prefect.settings import PREFECT_API_URL, temporary_settings

    from flows.retrain import DEFAULT_CRON

    port = _free_port()
    url = f"http://127.0.0.1:{port}/api"
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_")}
    env.update(PREFECT_HOME=str(tmp_path / "prefect-home"), SS2D_PREFECT_PORT=str(port),
               PREFECT_SERVER_ANALYTICS_ENABLED="false")
    env.pop("SS2D_WAREHOUSE", None)
    ss2d = [sys.executable, "-m", "cli.main", "server"]
    wh = (tmp_path / "wh").resolve()  # the served warehouse: no run below names it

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
        r = run(ss2d + ["serve", "--detach", "--warehouse", str(tmp_path / "wh")])
        assert r.returncode == 0, r.stdout + r.stderr
        assert f"for the warehouse {wh}" in r.stdout
        r = run(ss2d + ["status"])
        assert r.returncode == 0 and json.loads(r.stdout)["served_warehouse"] == str(wh), r.stdout + r.stderr

        with temporary_settings(updates={PREFECT_API_URL: url}), get_client(sync_client=True) as client:
            deps = {n: client.read_deployment_by_name(n) for n in ("ingest/batch", "retrain/nightly")}
            assert {n: d.parameters.get("warehouse_root") for n, d in deps.items()} == {n: str(wh) for n in deps}
            nightly = deps["retrain/nightly"]
            assert [s.schedule.cron for s in nightly.schedules] == [DEFAULT_CRON]

            def cron_runs():  # the runs the server's scheduler made from the cron
                return [fr for fr in client.read_flow_runs(limit=20) if fr.deployment_id == nightly.id
                        and "auto-scheduled" in fr.tags]

            assert {fr.parameters.get("warehouse_root") for fr in wait_for("the cron's scheduled runs", cron_runs, 90)} \
                == {str(wh)}

            # a manual retrain naming no warehouse runs on W, still empty: Failed, one line
            r = run([PREFECT, "deployment", "run", "retrain/nightly", "--watch", "--watch-timeout", "150"],
                    extra={"PREFECT_API_URL": url})
            manual = _flow_run_id(r.stdout)
            fr = client.read_flow_run(manual)
            assert fr.parameters.get("warehouse_root") == str(wh), fr.parameters
            assert fr.state.is_failed(), (fr.state, r.stdout + r.stderr)
            assert fr.state.message == f"no games stored in {wh}: ingest a batch first", fr.state.message

            # the README's ingest, naming no warehouse: into W
            r = run([PREFECT, "deployment", "run", "ingest/batch", "--param", f"batch_dir={batch}",
                     "--param", "workers=1", "--watch", "--watch-timeout", "180"], extra={"PREFECT_API_URL": url})
            assert r.returncode == 0, r.stdout + r.stderr
            assert "Completed" in r.stdout
            assert client.read_flow_run(_flow_run_id(r.stdout)).parameters.get("warehouse_root") == str(wh)

            def triggered():  # the retrain the ingest's new games triggered: the event's warehouse, W
                return [fr for fr in client.read_flow_runs(limit=50) if fr.deployment_id == nightly.id
                        and "auto-scheduled" not in fr.tags and str(fr.id) != manual]

            assert [fr.parameters.get("warehouse_root") for fr in wait_for("the triggered retrain", triggered, 90)] \
                == [str(wh)]
    finally:
        r = run(ss2d + ["stop"], timeout=90)
        assert r.returncode == 0, r.stdout + r.stderr
    rows = manifest_rows(wh)
    assert {n: rows[n]["status"] for n in expect} == {n: "ingested" for n in expect}
    assert rows["bad.csv"]["status"] == "quarantined" and rows["bad.csv"]["reason"] == "not_text"
    serve_log = (tmp_path / "prefect-home" / "serve.log").read_text(errors="replace")
    assert "no games stored in" in serve_log and "Traceback" not in serve_log, serve_log[-3000:]
    r = run(ss2d + ["status"])
    assert r.returncode == 1  # stopped
    assert json.loads(r.stdout)["served_warehouse"] is None
