"""Datasets over snapshot windows, the trainer (loss goes down, determinism, resume) and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from pipeline.paths import Warehouse
from pipeline.snapshot import open_snapshot
from tests.helpers_snapshot import golden_snapshot
from training.data import WindowDataset, epoch_order, gather, load_windows
from training.registry import Registry
from training.train import TrainConfig, train

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def snap(tmp_path_factory):
    return open_snapshot(golden_snapshot(tmp_path_factory.mktemp("snap")))


def test_windows_gather_the_right_rows_inside_one_sequence(snap):
    w = load_windows(snap, "train", 5)
    x = gather(snap.features, w.end_rows, 5)
    assert x.shape == (len(w), 5, 184)
    assert np.array_equal(x[7, -1], snap.features[w.end_rows[7]]) and np.array_equal(x[7, 0], snap.features[w.end_rows[7] - 4])
    rows = pq.read_table(snap.path / "rows.parquet")
    seq = [f"{g}:{s}" for g, s in zip(rows.column("game_id").to_pylist(), rows.column("sequence_id").to_pylist())]
    for e in w.end_rows:
        assert seq[e - 4] == seq[e]


def test_dataset_shapes(snap):
    for shape, want in (("sequence", (5, 184)), ("flat", (5 * 184,)), ("row", (184,))):
        ds = WindowDataset.from_snapshot(snap, "train", 5, shape=shape)
        x, y = ds[3]
        assert tuple(x.shape) == want and tuple(y.shape) == (22,)
    ds = WindowDataset.from_snapshot(snap, "train", 5)
    # the features stay memory-mapped: the dataset holds the snapshot's memmap itself
    assert isinstance(ds.features, np.memmap)


def test_epoch_order_is_a_pure_function_of_seed_and_epoch():
    assert np.array_equal(epoch_order(100, 3, 2), epoch_order(100, 3, 2))
    assert not np.array_equal(epoch_order(100, 3, 2), epoch_order(100, 3, 3))
    assert not np.array_equal(epoch_order(100, 3, 2), epoch_order(100, 4, 2))
    assert sorted(epoch_order(100, 3, 2).tolist()) == list(range(100))


def _cfg(snap, tmp_path, **kw):
    # the loss thresholds below are MSE's (the default Huber loss trains in tests/test_perop.py)
    base = dict(snapshot=str(snap.path), model="dnn1", lookback=5, epochs=4, patience=100, eval_batches=4, batch_size=64,
                warehouse=str(tmp_path / "wh"), progress=False, seed=0, residual_scale=None, unknown_weight=1.0, loss="mse")
    base.update(kw)
    return TrainConfig(**base)


def test_tiny_training_lowers_the_loss_and_checkpoints_the_config(snap, tmp_path):
    r = train(_cfg(snap, tmp_path, epochs=6))
    h = r.history
    assert h[-1]["train_loss"] < 0.7 * h[0]["train_loss"]
    # selection on the quantity reported: the kept epoch has the lowest validation error at pos_count >= 3
    assert r.best_val_metrics["pc_ge3"] == min(e["val_pc_ge3"] for e in h[1:])
    assert r.best_val_metrics["pc_ge3"] < h[0]["val_pc_ge3"]
    ck = torch.load(r.run_dir / "best.pt", weights_only=False)
    assert ck["snapshot_id"] == snap.snapshot_id and ck["config"]["model"] == "dnn1" and ck["config"]["lookback"] == 5
    reg = Registry(Warehouse(tmp_path / "wh"))
    assert [x["run_id"] for x in reg.runs()] == [r.run_id]
    model, cfg = reg.load(r.run_id)
    assert cfg["snapshot_id"] == snap.snapshot_id and model(torch.zeros(1, 5, 184)).shape == (1, 22)


def test_default_objective_lowers_the_training_loss(snap, tmp_path):
    r = train(_cfg(snap, tmp_path, epochs=6, residual_scale=1.0, unknown_weight=30.0))
    assert r.history[-1]["train_loss"] < 0.85 * r.history[0]["train_loss"]


def test_deterministic_and_resumable(snap, tmp_path):
    # constant learning rate: a cosine schedule over the epochs would differ between a 1-epoch run
    # and its 3-epoch continuation by design (the schedule's horizon is the run's epochs)
    a = train(_cfg(snap, tmp_path, run_id="a", model="lstm8", epochs=3, schedule="constant"))
    b = train(_cfg(snap, tmp_path, run_id="b", model="lstm8", epochs=3, schedule="constant"))
    sa = torch.load(a.run_dir / "last.pt", weights_only=False)["model"]
    sb = torch.load(b.run_dir / "last.pt", weights_only=False)["model"]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    train(_cfg(snap, tmp_path, run_id="c", model="lstm8", epochs=1, schedule="constant"))
    c = train(_cfg(snap, tmp_path, run_id="c", model="lstm8", epochs=3, schedule="constant"), resume=True)
    sc = torch.load(c.run_dir / "last.pt", weights_only=False)["model"]
    assert all(torch.allclose(sa[k], sc[k], atol=1e-6) for k in sa)
    assert [h["epoch"] for h in c.history] == [-1, 0, 1, 2]


def test_cosine_learning_rate_over_the_budget_or_the_epochs(snap, tmp_path):
    from training.train import lr_at

    cfg = _cfg(snap, tmp_path)
    assert lr_at(cfg, 0.0) == pytest.approx(cfg.lr) and lr_at(cfg, 1.0) == pytest.approx(0.02 * cfg.lr)
    assert lr_at(cfg, 0.5) == pytest.approx(0.51 * cfg.lr) and lr_at(cfg, 0.3) > lr_at(cfg, 0.6)
    r = train(_cfg(snap, tmp_path, epochs=4))
    lrs = [e["lr"] for e in r.history[1:]]
    assert lrs == sorted(lrs, reverse=True) and lrs[-1] < 0.1 * cfg.lr


def test_default_threads_leave_the_machine_room():
    import os

    from training.host import check_load, default_threads

    n = default_threads()
    assert 1 <= n <= max(1, (os.cpu_count() or 1) // 2)
    assert check_load(10 * (os.cpu_count() or 1)) is not None  # more threads than cores: warned


def test_budget_on_the_cpu_clock_and_its_record_fields():
    import time

    from training.host import Budget

    b = Budget("cpu", 1.0, spent=59.0)
    assert not b.out() and 0.98 < b.fraction() < 1.0
    t = time.process_time()
    while time.process_time() - t < 1.1:  # burn a little more than the second left
        pass
    assert b.out() and b.left() == 0.0
    f = b.fields(30.0)
    assert f == {"elapsed_s": 30.0, "budget_s": 60.0, "budget_left_s": 30.0, "clock": "cpu"}
    assert Budget("wall", None).fields(5.0)["budget_left_s"] is None


def test_loop_state_round_trips_through_a_checkpoint_and_every_history_row_has_one_shape(snap, tmp_path):
    from training.registry import load_checkpoint
    from training.train import LoopState, history_row

    r = train(_cfg(snap, tmp_path, epochs=2))
    assert len({tuple(h) for h in r.history}) == 1  # the initial model's row and the epochs' rows: one shape
    assert tuple(r.history[0]) == tuple(history_row(0, 1.0, 1.0, {"pc_ge3": 1.0, "forgotten": 1.0, "known": 1.0}))
    assert r.history[0]["steps"] is None and r.history[1]["steps"] >= 1
    saved = load_checkpoint(r.run_dir / "last.pt")["state"]
    state = LoopState.from_dict(saved)
    assert state.as_dict() == saved and state.epoch == 1 and state.history == r.history
    assert state.best_epoch == r.best_epoch and state.best_val == pytest.approx(r.best_val_loss)
    # a state written before a field existed (a last.pt without the mirror pairs) keeps its default
    old = LoopState.from_dict({k: v for k, v in saved.items() if k != "mirror"})
    assert old.mirror is None and old.step == state.step


def test_mirror_keeps_sentinels_and_doubles_nothing_else(snap):
    from training.data import mirror_pitch

    ds = WindowDataset.from_snapshot(snap, "train", 5)
    x, y = ds.batch(np.arange(32))
    flip = torch.zeros(32, dtype=torch.bool)
    flip[::2] = True
    mx, my = mirror_pitch(x, y, flip)
    assert torch.equal(mx[1::2], x[1::2]) and torch.equal(my[1::2], y[1::2])  # not flipped: untouched
    back, yb = mirror_pitch(mx, my, flip)
    assert torch.equal(back, x) and torch.equal(yb, y)  # an involution
    assert torch.equal(my[::2, 0::2], y[::2, 0::2]) and torch.equal(my[::2, 1::2], -y[::2, 1::2])
    assert (mx < -1.99).sum() == (x < -1.99).sum()  # every sentinel (-2 scaled) stays


def test_served_blend_is_fitted_and_travels_with_the_checkpoint(snap, tmp_path):
    r = train(_cfg(snap, tmp_path, epochs=2))
    m = json.loads((r.run_dir / "metrics.json").read_text())["training"]["serve"]
    assert len(m["weights"]) == 31 and all(0.0 <= w <= 1.0 for w in m["weights"])
    for b in m["bins"]:
        if b["n"]:
            assert b["served"] <= min(b["model"], b["last_seen"]) + 1e-9  # the grid holds both ends
    reg = Registry(Warehouse(tmp_path / "wh"))
    served, _ = reg.load(r.run_id)
    bare, _ = reg.load(r.run_id, served=False)
    assert served.blend_weights() == pytest.approx(m["weights"]) and bare.blend_weights() is None


def test_early_stopping(snap, tmp_path):
    r = train(_cfg(snap, tmp_path, epochs=50, patience=1, lr=0.05))
    assert r.stopped == "early_stopping" and r.epochs_run < 50


def test_cli_train_evaluate_models(snap, tmp_path, capsys):
    from cli.main import main

    wh = str(tmp_path / "wh")
    assert main(["train", "--snapshot", str(snap.path), "--model", "dnn1", "--epochs", "1", "--eval-batches", "2",
                 "--quiet", "--promote", "--warehouse", wh]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["promoted"]
    assert main(["evaluate", "--snapshot", str(snap.path), "--warehouse", wh, "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert {h["method"] for h in ev["headline"]} >= {"last_seen", "kinematic"} and len(ev["headline"]) == 3
    assert main(["models", "list", "--warehouse", wh]) == 0
    assert out["run_id"] in capsys.readouterr().out


def test_evaluate_prints_a_table_by_default(snap, tmp_path, capsys):
    from cli.main import main

    wh = str(tmp_path / "wh")
    assert main(["evaluate", "--snapshot", str(snap.path), "--warehouse", wh]) == 0
    text = capsys.readouterr().out
    lines = [line for line in text.splitlines() if line.startswith(("last_seen", "kinematic"))]
    assert len(lines) == 2 and "mean pc>=3" in text and "report" in text
    assert lines[0].split()[1] != "-"  # last-seen has a figure at pos_count >= 3
