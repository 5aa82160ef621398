"""The served model: never worse than last-seen where the network is not better.

For every pos_count bin of the evaluation (``training.evaluate.POS_COUNT_BINS``), a blend weight
``w`` in ``BLEND_GRID`` is chosen on the validation games so that the held opponents' estimate
``noisy + w * (model - noisy)`` has the lowest mean error there: ``w = 0`` is last-seen itself,
``w = 1`` the network. The weights travel in the checkpoint (``best.pt`` key ``blend``), are
applied by ``Denoiser.forward`` and are part of the ONNX export. Forgotten opponents (no noisy
position) always get the network's estimate.

Examples
--------
>>> import numpy as np
>>> truth = np.zeros((2, 2)); noisy = np.ones((2, 2)); model = -np.ones((2, 2))
>>> choose_weight(noisy, model, truth)[0]
0.5
>>> choose_weight(np.zeros((2, 2)), model, truth)[0]   # the noisy position is exact: last-seen
0.0
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from pipeline import schema
from training.data import Windows, WindowDataset
from training.evaluate import POS_COUNT_BINS, PC_LABELS
from training.models import N_BLEND, Denoiser
from training.registry import load_checkpoint, write_checkpoint

#: candidate weights of the network's correction (0: last-seen, 1: the network)
BLEND_GRID = tuple(np.round(np.linspace(0.0, 1.0, 11), 2))
N_OPP = schema.N_PLAYERS


def choose_weight(noisy: np.ndarray, model: np.ndarray, truth: np.ndarray, grid=BLEND_GRID) -> tuple[float, dict]:
    """(weight, {weight: mean error}) of the blend ``noisy + w * (model - noisy)`` with the lowest
    mean distance to ``truth`` (all (n, 2) in metres); ties go to the smaller weight."""
    errs = {float(w): float(np.hypot(*(noisy + w * (model - noisy) - truth).T).mean()) for w in grid}
    return min(errs, key=lambda k: (round(errs[k], 9), k)), errs


@torch.no_grad()
def fit_blend(model: Denoiser, features: np.ndarray, windows: Windows, *, device: str = "cpu",
              batch_size: int = 2048) -> dict:
    """Per pos_count bin weights fitted on ``windows`` (the validation games) for ``model``
    (served without a blend while fitting). Returns ``{"weights": [N_BLEND floats], "bins":
    [{bin, n, weight, model, last_seen, served}]}`` with the mean errors in metres."""
    from training.evaluate import predict_baseline, predict_model

    model.set_blend(None)
    pred = predict_model(model, features, windows, device=device, batch_size=batch_size).reshape(-1, N_OPP, 2)
    noisy = predict_baseline("last_seen", features, windows).reshape(-1, N_OPP, 2)
    truth = windows.targets.reshape(-1, N_OPP, 2).astype(np.float64)
    pc = windows.pos_count
    weights, bins = np.ones(N_BLEND), []
    for (lo, hi), label in zip(POS_COUNT_BINS, PC_LABELS):
        m = ~np.isnan(pc) & (np.nan_to_num(pc, nan=-1) >= lo) & (np.nan_to_num(pc, nan=-1) < hi)
        n = int(m.sum())
        if n == 0:
            w = 1.0 if lo == 0 else weights[lo - 1]  # no validation evidence: as the bin below
            weights[lo:min(hi, N_BLEND)] = w
            bins.append({"bin": label, "n": 0, "weight": w, "model": None, "last_seen": None, "served": None})
            continue
        w, errs = choose_weight(noisy[m], pred[m], truth[m])
        weights[lo:min(hi, N_BLEND)] = w
        bins.append({"bin": label, "n": n, "weight": float(w), "model": errs[1.0], "last_seen": errs[0.0],
                     "served": errs[w]})
    weights[POS_COUNT_BINS[-1][1]:] = weights[POS_COUNT_BINS[-1][1] - 1]
    return {"weights": [float(v) for v in weights], "bins": bins}


def fit_served_blend(best: Path, model: Denoiser, val_ds: WindowDataset, device: torch.device) -> dict:
    """Fit the per-pos_count blend of the best checkpoint (``best``, the trainer's ``best.pt``) on
    every validation window and store it in the checkpoint; returns the fitted weights with their
    validation errors (``fit_blend``)."""
    ck = load_checkpoint(best, device)
    model.net.load_state_dict(ck["model"])
    model.set_blend(None)
    fit = fit_blend(model, val_ds.features, val_ds.windows, device=str(device))
    model.set_blend(fit["weights"])
    write_checkpoint(best, {**ck, "blend": model.blend_weights()})
    return fit
