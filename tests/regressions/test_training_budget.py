"""Issue 21, "Use the budget for training":

- every epoch ran ``estimate_loss`` over 50 training and 50 validation batches only for the
  history (~14 % of an epoch's CPU): the history's losses now come from the steps' own losses
  and from the validation pass that selects the model; only the initial model's training loss is
  estimated, once;
- the mirror negated y but kept every unum in its slot, though unums are side-specific (2/3,
  4/5, 7/8, 9/10 hold mirror-image places): half of each batch showed a formation that
  contradicts the unums. It now swaps the pairs the training windows give (both teams, inputs
  and targets alike), derived once per run and recorded in the metrics.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from pipeline import schema
from pipeline.paths import Warehouse
from pipeline.snapshot.features import feature_index, make_features_matrix
from pipeline.snapshot import open_snapshot
from tests.helpers_snapshot import golden_snapshot
from training import train as trainer
from training.data import MirrorPlan, Windows, WindowDataset, mirror_pitch, pair_unums
from training.train import TrainConfig, train

torch.set_num_threads(1)

#: mean y (m) of a real game's opponents (issue 21): unums 2/3, 4/5, 7/8, 9/10 are mirror images
REAL_MEAN_Y = [0.2, 5.7, -6.0, 15.9, -16.3, -0.4, 10.5, -10.1, 21.2, -20.8, 0.9]


@pytest.fixture(scope="module")
def snap(tmp_path_factory):
    return open_snapshot(golden_snapshot(tmp_path_factory.mktemp("snap")))


def _synthetic(n: int, mean_y: list[float], seed: int = 0) -> tuple[np.ndarray, Windows]:
    """Feature rows and windows (lookback 1) whose teammates and opponents stand around ``mean_y``."""
    rng = np.random.default_rng(seed)
    raw = np.full((n, len(schema.FEATURE_COLUMNS)), np.nan)
    ys = np.asarray(mean_y) + rng.normal(0, 3.0, (n, 11))
    for u in range(1, 12):
        for team in ("tm", "opp"):
            i = feature_index(f"{team}{u}", "x")
            raw[:, i] = rng.uniform(-40, 40, n)
            raw[:, i + 1] = ys[:, u - 1]
            raw[:, i + 3:i + 5] = rng.normal(0, 0.5, (n, 2))
            raw[:, i + 6] = rng.uniform(-180, 180, n)
            raw[rng.random(n) < 0.3, i:i + 8] = np.nan  # forgotten in some rows
    feats = make_features_matrix(raw)
    targets = np.stack([rng.uniform(-40, 40, (n, 11)), ys], axis=2).reshape(n, 22).astype(np.float32)
    w = Windows(np.arange(n), 1, targets, np.zeros((n, 11), np.float32), np.zeros((n, 11), np.float32),
                np.array(["g"] * n, dtype=object), np.arange(n))
    return feats, w


def test_pairs_are_derived_from_the_mean_y_per_unum():
    assert pair_unums(REAL_MEAN_Y) == [(2, 3), (4, 5), (7, 8), (9, 10)]
    feats, w = _synthetic(4000, REAL_MEAN_Y)
    plan, mean_y = MirrorPlan.from_data(feats, w)
    assert plan.opp_pairs == plan.tm_pairs == ((2, 3), (4, 5), (7, 8), (9, 10))
    assert abs(mean_y["opp"][8] - 21.2) < 0.5 and abs(mean_y["tm"][1] - 5.7) < 0.5
    # no clear pairs (everyone on one side, or mirror images missing): no swap
    assert pair_unums([3, 8, 12, 20, 25, 30, 4, 9, 14, 18, 22]) == []
    assert pair_unums([0, 5, -14, 20, -40, 0, 1, -1, 0, 0, float("nan")]) == []


def test_the_permutation_is_an_involution_and_a_double_mirror_the_identity():
    plan = MirrorPlan(tm_pairs=((2, 3), (9, 10)), opp_pairs=((2, 3), (4, 5), (7, 8), (9, 10)))
    p, t = plan.perm, plan.target_perm
    assert np.array_equal(p[p], np.arange(184)) and np.array_equal(t[t], np.arange(22))
    assert not np.array_equal(p, np.arange(184)) and sorted(p.tolist()) == list(range(184))
    feats, w = _synthetic(64, REAL_MEAN_Y, seed=1)
    x, y = torch.from_numpy(feats)[:, None], torch.from_numpy(w.targets)
    flip = torch.arange(64) % 3 == 0
    mx, my = mirror_pitch(x, y, flip, plan)
    back, yb = mirror_pitch(mx, my, flip, plan)
    assert torch.equal(back, x) and torch.equal(yb, y)
    assert torch.equal(mx[~flip], x[~flip]) and torch.equal(my[~flip], y[~flip])
    # opponent 2 of a mirrored window is opponent 3 of the original, at -y; the ball is not swapped
    i2, i3 = feature_index("opp2", "x"), feature_index("opp3", "x")
    f = flip.nonzero()[0, 0]
    assert torch.equal(mx[f, 0, i2], x[f, 0, i3]) and torch.equal(my[f, 2:4], y[f, 4:6] * torch.tensor([1.0, -1.0]))
    held = x[f, 0, i3] > -1.99
    assert held.item() is False or torch.equal(mx[f, 0, i2 + 1], -x[f, 0, i3 + 1])
    assert (mx < -1.99).sum() == (x < -1.99).sum()  # every sentinel stays a sentinel


def test_the_history_comes_from_the_steps_and_the_validation_pass(snap, tmp_path, monkeypatch):
    calls = []
    real = trainer.estimate_loss
    monkeypatch.setattr(trainer, "estimate_loss", lambda *a, **k: calls.append(1) or real(*a, **k))
    cfg = TrainConfig(snapshot=str(snap.path), model="dnn1", lookback=5, epochs=3, patience=100, eval_batches=4,
                      batch_size=64, warehouse=str(tmp_path / "wh"), progress=False, seed=0, mirror_swap="data")
    r = train(cfg)
    assert len(calls) == 1  # the initial model's training loss only, not two per epoch
    h = r.history
    assert [e["epoch"] for e in h] == [-1, 0, 1, 2]
    assert all(e["train_loss"] > 0 and e["val_loss"] > 0 for e in h)
    # the validation loss is the selection pass's own: it matches a fresh pass over the best checkpoint
    from training.registry import Registry, load_checkpoint

    val = WindowDataset.from_snapshot(snap, "validation", 5)
    model, _ = Registry(Warehouse(tmp_path / "wh")).load(r.run_id, served=False)
    idx = trainer.validation_subset(len(val), 20000, 0)
    _, vl = trainer.validation_pass(model, val, idx, torch.device("cpu"), **trainer.loss_options(cfg))
    best = next(e for e in h if e["epoch"] == r.best_epoch)
    assert vl == pytest.approx(best["val_loss"], rel=1e-5) == pytest.approx(r.best_val_loss, rel=1e-5)
    assert load_checkpoint(r.run_dir / "best.pt", "cpu")["val_loss"] == pytest.approx(vl, rel=1e-5)
    # the run records its pairs: the golden fixture's 2 x 96 cycles show no formation, so no swap
    m = json.loads((r.run_dir / "metrics.json").read_text())["training"]["mirror"]
    assert m["swap"] == "data" and len(m["mean_y_m"]["opp"]) == 11
    assert m["opp_pairs"] == m["tm_pairs"] == [] and "no swap" in m["mean_y_m"]["note"]


def test_the_run_derives_its_pairs_from_its_training_windows(tmp_path):
    feats, w = _synthetic(3000, REAL_MEAN_Y)
    ds = WindowDataset(feats, w)
    cfg = TrainConfig(snapshot="unused", model="dnn1", lookback=1, mirror_swap="data")
    d = trainer.mirror_plan(cfg, ds)
    assert d["opp_pairs"] == [[2, 3], [4, 5], [7, 8], [9, 10]] and MirrorPlan.from_dict(d) == MirrorPlan.from_data(feats, w)[0]
    assert trainer.mirror_plan(TrainConfig(snapshot="unused", mirror_swap="none"), ds)["opp_pairs"] == []
