"""Scoring: every method's positions on the same windows, the distance to the accurate ones per
(window, opponent), and the ``EvalResult`` that carries both with the metrics rows.

Error = distance (metres) between a method's predicted position and the accurate one; NaN where
the method gives no answer (last-seen for a forgotten opponent).

Examples
--------
>>> import numpy as np
>>> pred = np.zeros((2, 22)); truth = np.zeros((2, 22)); truth[:, 0] = [3.0, 4.0]
>>> position_errors(pred, truth)[:, 0].tolist()
[3.0, 4.0]
"""

from __future__ import annotations

import time
import uuid
from dataclasses import dataclass, field

import numpy as np
import torch

from pipeline.snapshot import Snapshot
from training.baselines import BASELINES
from training.data import Windows, gather, load_windows
from training.evaluate.slices import N_OPP, summarize


def position_errors(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(n, 11) distances between predicted and true (x, y) pairs; NaN where no prediction."""
    p = np.asarray(pred, dtype=np.float64).reshape(len(pred), N_OPP, 2)
    t = np.asarray(truth, dtype=np.float64).reshape(len(truth), N_OPP, 2)
    return np.hypot(p[..., 0] - t[..., 0], p[..., 1] - t[..., 1])


@torch.no_grad()
def predict_model(model, features: np.ndarray, windows: Windows, *, lookback: int | None = None,
                  batch_size: int = 2048, device: str = "cpu") -> np.ndarray:
    """(n, 22) positions in metres from a ``Denoiser`` reading the last ``lookback`` rows."""
    lookback = lookback or windows.lookback
    model = model.to(device).eval()
    out = np.empty((len(windows), 2 * N_OPP), dtype=np.float64)
    for i in range(0, len(windows), batch_size):
        x = torch.from_numpy(gather(features, windows.end_rows[i:i + batch_size], lookback)).to(device)
        out[i:i + batch_size] = model(x).cpu().numpy()
    return out


def predict_baseline(name: str, features: np.ndarray, windows: Windows, *, batch_size: int = 8192) -> np.ndarray:
    fn = BASELINES[name]
    out = np.empty((len(windows), 2 * N_OPP), dtype=np.float64)
    for i in range(0, len(windows), batch_size):
        out[i:i + batch_size] = fn(gather(features, windows.end_rows[i:i + batch_size], windows.lookback))
    return out


@dataclass
class Method:
    """Something to score: a baseline by name or a model (``Denoiser``) with its lookback."""

    name: str
    kind: str  # "baseline" or "model"
    model: object = None
    lookback: int | None = None
    run_id: str | None = None


@dataclass
class EvalResult:
    eval_id: str
    source_kind: str
    source_id: str
    snapshot_id: str
    split: str
    lookback: int
    windows: Windows
    errors: dict[str, np.ndarray]
    metrics: list[dict]
    methods: list[Method] = field(default_factory=list)
    seconds: float = 0.0
    #: per method, the (n, 22) positions the errors were computed from (NaN = no answer)
    predictions: dict[str, np.ndarray] = field(default_factory=dict)

    def metric(self, method: str, slice_: str = "pos_count_ge3", scope: str = "all", stat: str = "mean",
               pos_count_bin: str | None = None, distance_bin: str | None = None):
        for r in self.metrics:
            if (r["method"], r["scope"], r["slice"], r["pos_count_bin"], r["distance_bin"]) == \
                    (method, scope, slice_, pos_count_bin, distance_bin):
                return r[stat]
        raise KeyError((method, scope, slice_, pos_count_bin, distance_bin))


def predict_windows(features: np.ndarray, windows: Windows, methods: list[Method], *, device: str = "cpu") -> dict[str, np.ndarray]:
    """Per method, its (n, 22) positions on the windows."""
    preds = {}
    for m in methods:
        if m.kind == "baseline":
            preds[m.name] = predict_baseline(m.name, features, windows)
        else:
            preds[m.name] = predict_model(m.model, features, windows, lookback=m.lookback, device=device)
    return preds


def evaluate_snapshot(snapshot: Snapshot, methods: list[Method], *, split: str = "test", lookback: int | None = None,
                      source_kind: str = "snapshot", source_id: str | None = None, device: str = "cpu") -> EvalResult:
    """Score ``methods`` on the windows of ``split``. The windows are those of ``lookback``
    (default: the largest lookback any model needs, at least 5 if the snapshot has it), and every
    model reads its own last L rows of them, so all methods see the same (window, opponent) slots."""
    t0 = time.perf_counter()
    have = snapshot.lookbacks
    need = max([m.lookback or 1 for m in methods] + [1])
    if lookback is None:
        cands = [L for L in have if L >= max(need, 5)] or [L for L in have if L >= need]
        if not cands:
            raise ValueError(f"snapshot {snapshot.snapshot_id}: no windows of lookback >= {need} (has {have})")
        lookback = cands[0]
    windows = load_windows(snapshot, split, lookback)
    if len(windows) == 0:
        raise ValueError(f"snapshot {snapshot.snapshot_id}: no {split} windows of lookback {lookback}")
    preds = predict_windows(snapshot.features, windows, methods, device=device)
    errors = {name: position_errors(p, windows.targets) for name, p in preds.items()}
    observer = window_observers(snapshot, windows)
    return EvalResult("e" + uuid.uuid4().hex[:12], source_kind, source_id or snapshot.snapshot_id, snapshot.snapshot_id,
                      split, lookback, windows, errors, summarize(errors, windows, observer=observer), methods,
                      time.perf_counter() - t0, preds)


def window_observers(snapshot: Snapshot, windows: Windows) -> np.ndarray:
    """The observer unum of every window's game, from the manifest's sources (0 = unknown)."""
    obs = {}
    for s in snapshot.manifest.sources or []:
        try:
            obs[s.get("game_id")] = int(s.get("observer_unum") or 0)
        except (TypeError, ValueError):
            obs[s.get("game_id")] = 0
    return np.array([obs.get(g, 0) for g in windows.game_id], dtype=np.int64)
