"""Issue 17, "Wrong or missing results, silently": the training side gave wrong or missing results
without a word. Each case on a real warehouse (the golden file cut into games, ingested), the
real snapshot builder, trainer, registry and ``ss2d`` command line:

- ``build-training --test-batches nosuchbatch`` built a snapshot with 0 test games (and the
  trainer then validated on its training windows): an unknown batch id of a split option is one
  line naming it and the known ids, exit 2, before anything is written (the flow: a failed run
  with that line);
- ``evaluate --model A --model B`` labelled both ``model:<last 6 of the run id>``: two runs with
  the same suffix overwrote each other's rows in ``eval_metrics``;
- ``evaluate --no-baselines`` always crashed in the report (``KeyError: ('last_seen', ...)``);
- an explicit ``--snapshot-id`` rebuilt after more games arrived replaced the snapshot in place
  under the runs that reference it: a different content under an existing id is refused, the
  same content is a no-op;
- a failed or killed ``ss2d train`` left a run that ``models list`` showed and ``--model latest``
  resolved to (then ``evaluate`` crashed on the missing ``best.pt``); a truncated ``best.pt`` gave
  ``OSError`` naming no file; ``train`` on a lookback the snapshot lacks was a traceback.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import duckdb
import pytest
import torch

from cli.main import main
from pipeline.paths import REPO_ROOT, Warehouse
from tests.helpers_snapshot import golden_pieces, ingest_files

torch.set_num_threads(1)

LOOKBACKS = "1,5"


def _ss2d(capsys, *argv) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def _one_line(rc: int, err: str, *words: str) -> None:
    assert rc == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.fixture(scope="module")
def wh(tmp_path_factory):
    """A warehouse of 4 games in batch b1, a snapshot s1 (games split 2/1/1) and one finished run."""
    from pipeline.snapshot.build import build_snapshot
    from pipeline.snapshot.splits import SplitSpec
    from training.train import TrainConfig, train

    root = tmp_path_factory.mktemp("wh")
    rows = ingest_files(golden_pieces(tmp_path_factory.mktemp("csv"), 4), root, "b1")
    ids = [r["game_id"] for r in rows]
    build_snapshot(Warehouse(root), lookbacks=(1, 5), snapshot_id="s1", workers=1, overlap=False,
                   split=SplitSpec(method="games", validation_games=(ids[2],), test_games=(ids[3],)))
    train(TrainConfig(snapshot="s1", warehouse=str(root), model="dnn1", lookback=5, epochs=1, eval_batches=2,
                      num_threads=1, progress=False, run_id="20260101T000000-dnn1-aaaaaa"))
    return root


def _snapshot_files(root):
    snaps = root / "snapshots"
    return sorted(p.relative_to(root).as_posix() for p in snaps.rglob("*")) if snaps.exists() else []


def _database_bytes(root) -> bytes:
    return (root / "ss2d.duckdb").read_bytes()


@pytest.mark.parametrize("option", ["--test-batches", "--validation-batches", "--batches"])
def test_unknown_batch_of_a_split_option_is_one_line_before_any_write(wh, capsys, option):
    before, db_before = _snapshot_files(wh), _database_bytes(wh)
    rc, _, err = _ss2d(capsys, "build-training", "--warehouse", wh, "--no-flow", "--lookbacks", LOOKBACKS,
                       option, "b1,nosuchbatch" if option != "--batches" else "nosuchbatch")
    _one_line(rc, err, option, "'nosuchbatch'", "known batches: b1")
    assert _snapshot_files(wh) == before and _database_bytes(wh) == db_before  # nothing written


def test_unknown_batch_fails_the_flow_in_one_line(wh, prefect_harness):
    from prefect.client.orchestration import get_client

    from flows.build_training import build_training

    before = _snapshot_files(wh)
    state = build_training(warehouse_root=str(wh), lookbacks=[1], split_method="batch",
                           test_batches=["nosuchbatch"], return_state=True)
    assert state.is_failed()
    with get_client(sync_client=True) as client:
        run = client.read_flow_run(state.state_details.flow_run_id)
    assert run.state.is_failed() and "unknown batch id 'nosuchbatch'" in (run.state.message or ""), run.state.message
    assert "known batches: b1" in run.state.message and _snapshot_files(wh) == before


def test_labels_are_unique_when_run_ids_share_their_last_six(wh, capsys):
    from training.train import TrainConfig, train

    other = "20260102T000000-dnn1-aaaaaa"  # the same last six characters as the fixture's run
    train(TrainConfig(snapshot="s1", warehouse=str(wh), model="dnn1", lookback=5, epochs=1, eval_batches=2,
                      num_threads=1, progress=False, run_id=other, seed=7))
    rc, out, err = _ss2d(capsys, "evaluate", "--warehouse", wh, "--snapshot", "s1", "--json", "--no-baselines",
                         "--model", "20260101T000000-dnn1-aaaaaa", "--model", other)
    assert rc == 0, err
    res = json.loads(out)
    labels = [h["method"] for h in res["headline"]]
    assert len(labels) == 2 and len(set(labels)) == 2, labels
    con = duckdb.connect(str(wh / "ss2d.duckdb"), read_only=True)
    try:
        per_run = dict(con.execute("select run_id, count(distinct method) from eval_metrics where eval_id = ? "
                                   "group by all", [res["eval_id"]]).fetchall())
        rows = con.execute("select count(*), count(distinct (method, scope, slice, pos_count_bin, distance_bin)) "
                           "from eval_metrics where eval_id = ?", [res["eval_id"]]).fetchone()
    finally:
        con.close()
    assert per_run == {"20260101T000000-dnn1-aaaaaa": 1, other: 1}
    assert rows[0] == rows[1]  # no two rows of one evaluation share a key

    rc, _, err = _ss2d(capsys, "evaluate", "--warehouse", wh, "--snapshot", "s1", "--model", other, "--model", "latest")
    _one_line(rc, err, "same run")


def test_no_baselines_report(wh, capsys):
    rc, out, err = _ss2d(capsys, "evaluate", "--warehouse", wh, "--snapshot", "s1", "--no-baselines", "--json",
                         "--model", "20260101T000000-dnn1-aaaaaa")
    assert rc == 0, err
    res = json.loads(out)
    assert [h["method"] for h in res["headline"]] == ["dnn1:aaaaaa"]
    report = (wh / "reports" / res["eval_id"] / "report.md").read_text()
    assert "| dnn1:aaaaaa |" in report and "last_seen" not in report


def test_snapshot_id_names_one_content(tmp_path, capsys):
    root = tmp_path / "wh"
    ingest_files(golden_pieces(tmp_path / "csv1", 4), root, "b1")
    argv = ["build-training", "--warehouse", root, "--no-flow", "--lookbacks", "1", "--snapshot-id", "fixed", "--json"]
    rc, out, err = _ss2d(capsys, *argv)
    assert rc == 0, err
    first = json.loads(out)
    manifest = (root / "snapshots" / "fixed" / "manifest.json").read_bytes()
    features = (root / "snapshots" / "fixed" / "features.f32").stat()

    rc, out, err = _ss2d(capsys, *argv)  # the same content again: a no-op, nothing rewritten
    assert rc == 0, err
    assert json.loads(out)["games"] == first["games"]
    assert (root / "snapshots" / "fixed" / "manifest.json").read_bytes() == manifest
    assert (root / "snapshots" / "fixed" / "features.f32").stat().st_mtime_ns == features.st_mtime_ns

    ingest_files(golden_pieces(tmp_path / "csv2", 5), root, "b2")  # more games arrive
    rc, _, err = _ss2d(capsys, *argv)
    _one_line(rc, err, "'fixed'", "4 games", "9 games", "immutable")
    assert (root / "snapshots" / "fixed" / "manifest.json").read_bytes() == manifest
    con = duckdb.connect(str(root / "ss2d.duckdb"), read_only=True)
    try:
        n = con.execute("select count(*) from dim_snapshot_games where snapshot_id = 'fixed'").fetchone()[0]
    finally:
        con.close()
    assert n == 4

    rc, out, err = _ss2d(capsys, "build-training", "--warehouse", root, "--no-flow", "--lookbacks", "1", "--json")
    assert rc == 0 and sum(json.loads(out)["games"].values()) == 9, err  # the content's own id still builds


def test_train_on_a_lookback_the_snapshot_lacks(wh, capsys):
    runs = sorted(p.name for p in (wh / "models" / "runs").iterdir())
    rc, _, err = _ss2d(capsys, "train", "--warehouse", wh, "--snapshot", "s1", "--lookback", "10", "--quiet")
    _one_line(rc, err, "lookback 10", "1, 5")
    assert sorted(p.name for p in (wh / "models" / "runs").iterdir()) == runs  # no run created


def test_killed_run_is_never_latest(wh, capsys):
    from training.registry import Registry

    reg = Registry(Warehouse(wh))
    run_dir = reg.run_dir("20991231T000000-dnn1-killed")
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "train", "--warehouse", str(wh), "--snapshot", "s1",
                             "--model", "dnn1", "--lookback", "5", "--epochs", "100000", "--threads", "1", "--quiet",
                             "--run-id", run_dir.name], cwd=REPO_ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not (run_dir / "config.json").exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
        assert (run_dir / "config.json").exists() and proc.poll() is None
        assert reg.run_status(run_dir.name)["status"] == "running"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert reg.run_status(run_dir.name)["status"] == "killed"
    assert reg.resolve("latest") != run_dir.name  # the newest run by id, but killed
    rc, out, _ = _ss2d(capsys, "models", "list", "--warehouse", wh)
    assert rc == 0 and run_dir.name not in out and "1 killed" in out
    rc, out, _ = _ss2d(capsys, "models", "list", "--warehouse", wh, "--all")
    assert rc == 0 and any(run_dir.name in ln and "killed" in ln for ln in out.splitlines()), out
    if not (run_dir / "best.pt").exists():  # killed before its first checkpoint
        rc, _, err = _ss2d(capsys, "evaluate", "--warehouse", wh, "--snapshot", "s1", "--model", run_dir.name)
        _one_line(rc, err, run_dir.name, "killed", "best")
    rc, _, err = _ss2d(capsys, "models", "promote", run_dir.name, "--warehouse", wh)
    _one_line(rc, err, "killed")


def test_failed_run_is_marked_and_never_latest(wh):
    from training.registry import Registry
    from training.train import TrainConfig, train

    reg = Registry(Warehouse(wh))
    run_id = "20991231T000001-dnn1-failed"
    with pytest.raises(Exception):  # a device this machine does not have: fails after the run is created
        train(TrainConfig(snapshot="s1", warehouse=str(wh), model="dnn1", lookback=5, epochs=1, eval_batches=2,
                          num_threads=1, progress=False, run_id=run_id, device="cuda:99"))
    st = reg.run_status(run_id)
    assert st["status"] == "failed" and st["error"]
    assert reg.resolve("latest") != run_id
    assert run_id not in [r["run_id"] for r in reg.runs(candidates_only=True)]


def test_damaged_checkpoint_is_one_line_naming_the_file(wh, capsys, tmp_path):
    from training.train import TrainConfig, train

    run_id = "20260103T000000-dnn1-damage"
    train(TrainConfig(snapshot="s1", warehouse=str(wh), model="dnn1", lookback=5, epochs=1, eval_batches=2,
                      num_threads=1, progress=False, run_id=run_id))
    best = wh / "models" / "runs" / run_id / "best.pt"
    good = best.read_bytes()
    try:
        for cut in (b"", good[: len(good) // 2], good[:1000]):
            best.write_bytes(cut)
            rc, _, err = _ss2d(capsys, "evaluate", "--warehouse", wh, "--snapshot", "s1", "--model", run_id)
            _one_line(rc, err, str(best))
    finally:
        best.write_bytes(good)
