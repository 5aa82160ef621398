"""Issue 17: an empty batch directory ingested "0 files" with exit code 0 and no word; ``ss2d
doctor`` during a running ingest reported the run's fresh outputs as orphaned and advised a
re-ingest. Now an empty batch is a warning (the flow logs it, the CLI prints it, the report holds
it; exit code 0: nothing failed), and an ingest holds its batch's lock file for the whole run
(``pipeline.ingest.runlock``), so doctor says that an ingest runs instead of judging its outputs."""

from __future__ import annotations

import subprocess
import sys

import flows.ingest
from pipeline.ingest import runlock
from pipeline.ingest.doctor import check_warehouse, problems_of
from pipeline.paths import REPO_ROOT, Warehouse
from tests.test_ingest_batches import good_name, good_variant, make_mixed_batch


def test_an_empty_batch_directory_is_a_warning(prefect_harness, tmp_path, capsys):
    from cli.main import main

    batch = tmp_path / "empty"
    batch.mkdir()
    (batch / ".hidden").write_bytes(b"x")
    rc = main(["ingest", str(batch), "--warehouse", str(tmp_path / "wh"), "--no-progress", "--json"])
    captured = capsys.readouterr()
    assert rc == 0
    warnings = [line for line in captured.err.splitlines() if line.startswith("ss2d ingest: warning:")]
    assert len(warnings) == 1 and str(batch) in warnings[0] and "no files to ingest" in warnings[0]
    assert ".hidden (hidden)" in warnings[0]
    import json

    report = json.loads(captured.out)
    assert report["files_seen"] == 0 and len(report["warnings"]) == 1


def test_doctor_during_an_ingest_says_it_runs(ingest, tmp_path, monkeypatch):
    batch, root = tmp_path / "b", tmp_path / "wh"
    make_mixed_batch(batch, 2, bad=False)
    ingest(batch, root)
    wh = Warehouse.at(root)
    # a new version of a file: its fresh outputs sit beside the old ones until the run's sweep
    (batch / good_name(0)).write_bytes(good_variant(5))
    seen = {}
    real_sweep = flows.ingest.sweep_batch

    def sweep(wh_, batch_id, referenced):
        seen["running"] = runlock.running_batches(wh)
        seen["findings"] = check_warehouse(wh)
        seen["cli"] = subprocess.run([sys.executable, "-m", "cli.main", "doctor", "--warehouse", str(root)],
                                     cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
        return real_sweep(wh_, batch_id, referenced)

    monkeypatch.setattr(flows.ingest, "sweep_batch", sweep)
    report = ingest(batch, root)
    assert report["counts"]["replaced"] == 1
    assert seen["running"] == ["b"]
    assert [f.kind for f in seen["findings"]] == ["running"], seen["findings"]
    assert not problems_of(seen["findings"])
    cli = seen["cli"]
    assert cli.returncode == 0, cli.stderr
    assert "running: batch b: an ingest is writing this batch now" in cli.stdout
    assert not [line for line in cli.stdout.splitlines() if line.startswith("orphaned")]
    assert "an ingest is running (batch b)" in cli.stderr
    # after the run: nothing running, nothing orphaned
    assert runlock.running_batches(wh) == [] and check_warehouse(wh) == []


def test_a_killed_run_leaves_no_lock(tmp_path):
    """The kernel lets go of the lock with the process: a SIGKILLed ingest is not 'running'."""
    wh = Warehouse.at(tmp_path / "wh")
    code = ("import sys, time; from pipeline.ingest import runlock; from pipeline.paths import Warehouse\n"
            "with runlock.holding(Warehouse.at(sys.argv[1]), 'b'):\n    print('held', flush=True); time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", code, str(wh.root)], cwd=REPO_ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        assert runlock.running_batches(wh) == ["b"] and runlock.is_running(wh, "b")
    finally:
        p.kill()
        p.wait()
    assert runlock.running_batches(wh) == []
