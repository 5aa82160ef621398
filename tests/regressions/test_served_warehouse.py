"""Issue 18: the served deployments had no warehouse of their own. ``retrain/nightly``'s cron and
a manual ``prefect deployment run`` ran with no ``warehouse_root``, so they used
``<repo>/warehouse`` whatever the ingests filled, and a retrain on a warehouse with no games
failed with ``ValueError: no games to put in a snapshot`` and a traceback in serve.log.

Now ``ss2d server serve --warehouse W`` makes W (absolute) every served deployment's default
``warehouse_root`` and records it for ``ss2d server status``; a run refused for a user's
mistake (no games, a missing batch directory) ends ``Failed`` with that one line. The served
process end to end (the cron's runs, manual runs, ``server status``) is in
``tests/test_deployment.py``."""

from __future__ import annotations

import os
import socket

import pytest

from cli.main import main

pytestmark = pytest.mark.timeout(300)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_every_served_deployment_defaults_to_the_served_warehouse(tmp_path):
    from flows.deployments import DEPLOYMENTS, all_deployments

    root = str(tmp_path / "wh")
    deps = all_deployments(root)
    assert len(deps) == len(DEPLOYMENTS) >= 2
    assert {d.name: d.parameters.get("warehouse_root") for d in deps} == {d.name: root for d in deps}
    # the trigger still passes its event's warehouse, which wins over the default
    nightly = next(d for d in deps if d.name == "nightly")
    assert nightly.triggers[0].parameters == {"warehouse_root": "{{ event.payload.warehouse_root }}"}


def test_the_serve_process_serves_its_environments_warehouse_made_absolute(tmp_path, monkeypatch):
    from flows.serving import served_warehouse

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("SS2D_WAREHOUSE", "rel/wh")
    assert served_warehouse() == str(tmp_path / "rel" / "wh")


def test_serve_refuses_a_warehouse_that_is_a_file_in_one_line(tmp_path, capsys):
    f = tmp_path / "not-a-dir"
    f.write_text("x")
    assert main(["server", "serve", "--warehouse", str(f), "--port", str(_free_port())]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is not a directory" in err and str(f) in err, err


def test_status_prints_the_served_warehouse_and_a_second_serve_of_another_is_refused(tmp_path, monkeypatch,
                                                                                      capsys):
    import json

    home = tmp_path / "prefect"
    home.mkdir()
    monkeypatch.setenv("PREFECT_HOME", str(home))
    monkeypatch.delenv("PREFECT_API_URL", raising=False)
    served = tmp_path / "served"
    # a serve process that runs (this one's pid: alive) and the warehouse it recorded
    (home / "serve.pid").write_text(str(os.getpid()))
    (home / "serve.warehouse").write_text(f"{served}\n")
    port = str(_free_port())
    assert main(["server", "status", "--port", port]) == 1  # no server answers
    info = json.loads(capsys.readouterr().out)
    assert info["serve_pid"] == os.getpid() and info["served_warehouse"] == str(served)

    other = tmp_path / "other"
    assert main(["server", "serve", "--detach", "--warehouse", str(other), "--port", port]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(served) in err and "ss2d server stop" in err, err
    assert (home / "serve.pid").read_text() == str(os.getpid())  # nothing started, nothing replaced


def test_runs_refused_for_a_mistake_end_failed_in_one_line(prefect_harness, tmp_path):
    from flows.build_training import build_training
    from flows.ingest import ingest
    from flows.retrain import retrain
    from pipeline.errors import UsageError

    empty = tmp_path / "empty"
    for flow in (retrain, build_training):
        state = flow(warehouse_root=str(empty), return_state=True)
        assert state.is_failed() and state.message == f"no games stored in {empty}: ingest a batch first"
    state = retrain(warehouse_root=str(empty), batches=["b1", "b2"], return_state=True)
    assert state.is_failed() and state.message.startswith(f"no games of batches b1, b2 stored in {empty}: ")
    with pytest.raises(UsageError, match="no games stored"):  # a direct caller gets the error itself
        retrain(warehouse_root=str(empty))
    state = ingest(batch_dir=str(tmp_path / "missing"), warehouse_root=str(empty), return_state=True)
    assert state.is_failed() and state.message.startswith(f"batch directory {tmp_path / 'missing'} does not exist")
    assert "\n" not in state.message
    assert not empty.exists()  # refused before anything was written


def test_the_runners_top_level_logs_a_refusal_without_its_traceback(prefect_harness, tmp_path):
    """A served run goes through ``prefect.flow_engine.run_flow`` with the run's logger as its
    ``error_logger``, which logs a failed run's exception with ``exc_info``: not a refusal's."""
    import logging

    from prefect.flow_engine import run_flow

    from flows.retrain import retrain
    from pipeline.errors import UsageError

    records: list[logging.LogRecord] = []
    handler = logging.Handler()
    handler.emit = records.append
    logger = logging.getLogger("prefect.flow_runs")
    logger.addHandler(handler)
    try:
        with pytest.raises(UsageError, match="no games stored"):
            run_flow(retrain, parameters={"warehouse_root": str(tmp_path / "empty")}, error_logger=logger)
    finally:
        logger.removeHandler(handler)
    assert any("Finished in state Failed('no games stored in" in r.getMessage() for r in records), records
    assert [r.getMessage() for r in records if r.exc_info] == []

