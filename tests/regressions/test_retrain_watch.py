"""Issue 18, "Retraining you can watch and tune": every retrain used a fixed 30-minute budget that
no parameter changed, its Prefect log showed only the "snapshot ..." line for minutes, and failed
or cancelled challengers stayed in ``ss2d models list`` as candidates.

On the tests' real Prefect server: a retrain run's logs, read back through the Prefect client,
hold one line per epoch (epoch, train loss, validation error at pos_count >= 3, elapsed, budget
left) and the decision record; a tiny ``max_minutes`` on the ``cpu`` clock is honoured; the
deployment and its trigger carry the budget as parameters; a failed challenger is marked failed
and is never ``latest``.
"""

from __future__ import annotations

import re
import time

import pytest
import torch

from pipeline.paths import Warehouse
from tests.helpers_snapshot import golden_pieces, ingest_files
from training.registry import Registry

torch.set_num_threads(1)

pytestmark = pytest.mark.slow

EPOCH_LINE = re.compile(r"epoch (\d+)/(\d+): train loss [0-9.e+-]+, validation loss [0-9.e+-]+, validation error "
                        r"pc>=3 (?:[0-9.]+ m|-)(?: \(best\))?, elapsed \d+ s, budget left \d+ s \((wall|cpu)\)")


@pytest.fixture(scope="module")
def ingested(tmp_path_factory):
    root = tmp_path_factory.mktemp("wh")
    # the retrain flow's floors (training.promotion.RETRAIN_MIN_GAMES): 3 to train, 2 to validate, 5 to test
    rows = ingest_files(golden_pieces(tmp_path_factory.mktemp("batch"), 10), root, "b1")
    gids = [r["game_id"] for r in rows]
    return root, {"method": "games", "validation_games": gids[3:5], "test_games": gids[5:]}


def _logs(flow_run_id: str, want, timeout: float = 60.0) -> list[str]:
    """The messages of a flow run's logs (its tasks' included), read back from the server."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import LogFilter, LogFilterFlowRunId

    deadline = time.monotonic() + timeout
    with get_client(sync_client=True) as client:
        while True:
            got = [r.message for r in client.read_logs(
                log_filter=LogFilter(flow_run_id=LogFilterFlowRunId(any_=[flow_run_id])), limit=200)]
            if want(got) or time.monotonic() > deadline:
                return got
            time.sleep(0.5)


def test_epoch_lines_and_decision_in_the_flow_run_logs(prefect_harness, ingested):
    from flows.retrain import retrain

    root, split = ingested
    d = retrain(warehouse_root=str(root), model="dnn1", lookback=5, epochs=3, max_minutes=5.0, split=split,
                train_overrides={"eval_batches": 2, "num_threads": 1, "patience": 10}, export_onnx=False)
    logs = _logs(d["flow_run_id"], lambda got: sum(bool(EPOCH_LINE.search(m)) for m in got) >= 3
                 and any(m.startswith("decision record:") for m in got))
    epochs = [EPOCH_LINE.search(m) for m in logs if EPOCH_LINE.search(m)]
    assert [(int(m.group(1)), int(m.group(2)), m.group(3)) for m in epochs] == [(0, 3, "cpu"), (1, 3, "cpu"),
                                                                                 (2, 3, "cpu")], logs
    assert all(d["challenger"] in m for m in logs if EPOCH_LINE.search(m))
    record = next(m for m in logs if m.startswith("decision record:"))
    assert d["challenger"] in record and '"promoted": true' in record
    assert Registry(Warehouse(root)).run_status(d["challenger"])["status"] == "finished"
    assert Registry(Warehouse(root)).run_status(d["challenger"])["flow_run_id"] == d["flow_run_id"]


def test_a_tiny_budget_param_is_honoured(prefect_harness, ingested):
    from flows.retrain import retrain

    root, split = ingested
    snap = sorted((root / "snapshots").iterdir())[0] if (root / "snapshots").exists() else None
    budget_s = 0.02 * 60
    t0 = time.monotonic()
    d = retrain(warehouse_root=str(root), model="dnn1", lookback=5, epochs=100000, max_minutes=0.02,
                budget_clock="cpu", split=split, snapshot=str(snap) if snap else None,
                train_overrides={"eval_batches": 2, "num_threads": 1, "patience": 100000}, export_onnx=False)
    wall = time.monotonic() - t0
    run = next(r for r in Registry(Warehouse(root)).runs() if r["run_id"] == d["challenger"])
    tr = run["metrics"]["training"]
    assert tr["stopped"] == "time_budget" and tr["budget_clock"] == "cpu", tr["stopped"]
    assert budget_s <= tr["elapsed_s"] < budget_s + 10, tr["elapsed_s"]
    assert len(tr["history"]) - 1 < 100000 and wall < 120
    logs = _logs(d["flow_run_id"], lambda got: any("budget left" in m for m in got))
    assert any(EPOCH_LINE.search(m) and EPOCH_LINE.search(m).group(3) == "cpu" for m in logs), logs


def test_budget_is_a_parameter_of_the_deployment_and_the_trigger(monkeypatch):
    from flows.deployments import retrain_deployment
    from flows.retrain import DEFAULT_BUDGET_CLOCK, DEFAULT_MAX_MINUTES, retrain_triggers

    for var in ("SS2D_RETRAIN_MINUTES", "SS2D_RETRAIN_CLOCK", "SS2D_RETRAIN_TRIGGER_MINUTES",
                "SS2D_RETRAIN_TRIGGER_CLOCK"):
        monkeypatch.delenv(var, raising=False)
    d = retrain_deployment()
    assert (d.parameters["max_minutes"], d.parameters["budget_clock"]) == (DEFAULT_MAX_MINUTES, DEFAULT_BUDGET_CLOCK)
    assert "max_minutes" not in d.triggers[0].parameters  # unset: the triggered run takes the deployment's

    monkeypatch.setenv("SS2D_RETRAIN_MINUTES", "12")
    monkeypatch.setenv("SS2D_RETRAIN_TRIGGER_MINUTES", "2.5")
    monkeypatch.setenv("SS2D_RETRAIN_TRIGGER_CLOCK", "cpu")
    d = retrain_deployment()
    assert d.parameters["max_minutes"] == 12.0
    assert (d.triggers[0].parameters["max_minutes"], d.triggers[0].parameters["budget_clock"]) == (2.5, "cpu")
    assert d.triggers[0].parameters["warehouse_root"] == "{{ event.payload.warehouse_root }}"
    assert retrain_triggers(max_minutes=1.0)[0].parameters["max_minutes"] == 1.0

    from pipeline.errors import UsageError

    monkeypatch.setenv("SS2D_RETRAIN_TRIGGER_CLOCK", "sundial")
    with pytest.raises(UsageError, match="SS2D_RETRAIN_TRIGGER_CLOCK"):
        retrain_deployment()


def test_a_failed_challenger_is_marked_and_never_latest(prefect_harness, ingested):
    from flows.retrain import retrain

    root, split = ingested
    reg = Registry(Warehouse(root))
    before = set(r["run_id"] for r in reg.runs())
    latest = reg.resolve("latest")
    state = retrain(warehouse_root=str(root), model="dnn1", lookback=5, epochs=1, split=split,
                    train_overrides={"eval_batches": 2, "num_threads": 1, "device": "cuda:99"}, export_onnx=False,
                    return_state=True)
    assert state.is_failed()
    new = [r for r in reg.runs() if r["run_id"] not in before]
    assert len(new) == 1 and new[0]["status"] == "failed" and not new[0]["candidate"], new
    assert reg.resolve("latest") == latest


def test_an_interrupted_challenger_is_marked_cancelled(ingested):
    """Prefect cancels a served run with SIGTERM, which its engine raises in the run as
    ``TerminationSignal``: the trainer marks its run ``cancelled`` (Ctrl-C the same)."""
    import signal

    from prefect.exceptions import TerminationSignal

    from training.train import TrainConfig, train

    from pipeline.snapshot.build import build_snapshot

    root, split = ingested
    snap = build_snapshot(Warehouse(root), lookbacks=(5,), split=split, workers=1).path
    reg = Registry(Warehouse(root))
    latest = reg.resolve("latest") if reg.runs(candidates_only=True) else None

    def stop(rec: dict) -> None:
        raise TerminationSignal(signal=signal.SIGTERM)

    run_id = "20991231T000000-dnn1-cancel"
    with pytest.raises(TerminationSignal):
        train(TrainConfig(snapshot=str(snap), warehouse=str(root), model="dnn1", lookback=5, epochs=5, eval_batches=2,
                          num_threads=1, progress=False, run_id=run_id), on_epoch=stop)
    st = reg.run_status(run_id)
    assert st["status"] == "cancelled" and st["error"] == "TerminationSignal"
    assert run_id not in [r["run_id"] for r in reg.runs(candidates_only=True)]
    if latest is not None:
        assert reg.resolve("latest") == latest
