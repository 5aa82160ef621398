"""Retraining when new data lands, on the real (temporary) Prefect server: the served
``retrain/nightly`` deployment (its trigger and concurrency limit as ``flows/deployments.py``
declares them) gets a run when an ingest stores new games, none when an ingest stores nothing
new, and two quick triggers never give two runs at once."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.paths import REPO_ROOT
from tests.helpers_snapshot import golden_pieces
from tests.waiting import wait_for

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]

#: the project's deployment, served as ``flows/serving.py`` does, with a tiny training recipe
SERVE = """import json, sys
from prefect import serve
from flows.deployments import retrain_deployment
d = retrain_deployment(sys.argv[2])  # served for another warehouse: the event's must win
d.parameters.update(json.loads(sys.argv[1]))
serve(d, limit=4)
"""
TERMINAL = {"COMPLETED", "CANCELLED", "FAILED", "CRASHED"}


def _game_ids(files: list[Path]) -> list[str]:
    import hashlib

    from pipeline.ingest.gamefile import game_id_for

    return [game_id_for(hashlib.sha256(f.read_bytes()).hexdigest()) for f in files]




def _runs(client, deployment_id) -> list:
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterDeploymentId

    return client.read_flow_runs(flow_run_filter=FlowRunFilter(deployment_id=FlowRunFilterDeploymentId(any_=[deployment_id])))


def test_new_games_trigger_one_retrain_at_a_time(prefect_harness, tmp_path):
    from prefect.client.orchestration import get_client
    from prefect.settings import PREFECT_API_URL

    from flows.events import ingest_completed
    from flows.ingest import ingest
    from flows.retrain import retrain_triggers

    batch = tmp_path / "b1"
    gids = _game_ids(golden_pieces(batch, 10))  # the retrain flow's floors: 3 train, 2 validation, 5 test
    root = tmp_path / "wh"
    fast = {"model": "dnn1", "lookback": 5, "epochs": 2, "max_minutes": 1.0, "export_onnx": False,
            "split": {"method": "games", "validation_games": gids[3:5], "test_games": gids[5:]},
            "train_overrides": {"eval_batches": 2, "num_threads": 1}}
    env = {**os.environ, "PREFECT_API_URL": PREFECT_API_URL.value(), "PREFECT_RUNNER_POLL_FREQUENCY": "1",
           "OMP_NUM_THREADS": "1"}
    log = open(tmp_path / "serve.log", "wb")
    served = tmp_path / "served"
    proc = subprocess.Popen([sys.executable, "-c", SERVE, json.dumps(fast), str(served)], cwd=REPO_ROOT, env=env,
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        with get_client(sync_client=True) as client:
            name = retrain_triggers()[0].name
            wait_for("the served deployment's trigger", lambda: proc.poll() is None and client.read_automations_by_name(name),
                  180)
            dep = client.read_deployment_by_name("retrain/nightly")
            assert dep.global_concurrency_limit.limit == 1 and dep.parameters["warehouse_root"] == str(served)

            first = ingest(str(batch), warehouse_root=str(root), workers=1)
            assert first["counts"]["ingested"] == 10
            runs = wait_for("a retrain run after the ingest of new games", lambda: _runs(client, dep.id), 90)
            assert len(runs) == 1 and runs[0].parameters["warehouse_root"] == str(root.resolve())

            again = ingest(str(batch), warehouse_root=str(root), workers=1)  # nothing new: no event
            assert again["counts"]["unchanged"] == 10 and ingest_completed(again, str(root)) is None
            for _ in range(2):  # two quick triggers
                assert ingest_completed(first, str(root.resolve())) is not None

            def all_done():
                runs = _runs(client, dep.id)
                return runs if len(runs) >= 3 and all(r.state.type.value in TERMINAL for r in runs) else None

            runs = wait_for("the triggered runs to finish", all_done, 360, every=2.0)
    finally:
        proc.terminate()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()
    serve_log = (tmp_path / "serve.log").read_text(errors="replace")[-3000:]
    states = sorted(r.state.type.value for r in runs)
    # one run for the first ingest, one per quick trigger, none for the ingest with nothing new
    assert len(runs) == 3, (states, serve_log)
    assert "COMPLETED" in states, (states, serve_log)
    # a run that would start while another holds the deployment's slot is cancelled, never run
    cancelled = [r for r in runs if r.state.type.value == "CANCELLED"]
    assert cancelled and all("concurrency limit" in (r.state.message or "") and r.run_count == 0
                             for r in cancelled), (states, serve_log)
    ran = sorted((r.start_time, r.end_time) for r in runs if r.run_count > 0)
    assert len(ran) + len(cancelled) == 3, (states, serve_log)
    assert all(a_end <= b_start for (_a, a_end), (b_start, _b) in zip(ran, ran[1:])), ran  # never two at once
