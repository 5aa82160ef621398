"""Per-game predictions files from an evaluation: the positions ``evaluate_snapshot`` scored,
cut by game and laid out by ``pipeline.viewing.predictions`` (one MCAP file per model and game), and the
Foxglove layouts that go with them (``write_layouts``: one per model beside its files, and one
comparing the two models when two are scored).

Nothing is predicted a second time: the estimates are ``EvalResult.predictions[method]``, the
errors ``EvalResult.errors[method]``, the noisy/last-seen positions the ``last_seen``
baseline's (computed with the same function when the evaluation left the baselines out).
"""

from __future__ import annotations

import numpy as np

from pipeline.viewing import predictions as layout
from pipeline.paths import Warehouse, check_id
from pipeline.snapshot import Snapshot
from training.evaluate import HEADLINE_POS_COUNT, N_OPP, EvalResult, Method, predict_baseline

REFERENCE = "last_seen"


def game_predictions(result: EvalResult, method: Method, game_id: str, batch_id: str, *,
                     noisy: np.ndarray) -> layout.GamePredictions:
    """``method``'s scored windows of one game, in cycle order. ``noisy``: the (n, 22) last-seen
    positions of all the result's windows."""
    w = result.windows
    idx = np.flatnonzero(w.game_id == game_id)
    idx = idx[np.argsort(w.end_cycle[idx], kind="stable")]
    pc = w.pos_count[idx].astype(np.float64)
    err = result.errors[method.name][idx]
    head = ~np.isnan(pc) & (np.nan_to_num(pc, nan=-1.0) >= HEADLINE_POS_COUNT) & ~np.isnan(err)
    n_head = head.sum(axis=1)
    mean = np.where(n_head > 0, np.where(head, err, 0.0).sum(axis=1) / np.maximum(n_head, 1), np.nan)
    pairs = lambda a: np.asarray(a, dtype=np.float64)[idx].reshape(len(idx), N_OPP, 2)  # noqa: E731
    return layout.GamePredictions(
        model=method.run_id, game_id=game_id, batch_id=batch_id, cycles=w.end_cycle[idx].astype(np.int64),
        estimate=pairs(result.predictions[method.name]), truth=pairs(w.targets), noisy=pairs(noisy),
        errors=err, pos_count=pc, headline_mean=mean, headline_n=n_head, headline_pos_count=HEADLINE_POS_COUNT,
        provenance={"method": method.name, "snapshot_id": result.snapshot_id, "eval_id": result.eval_id,
                    "split": result.split, "lookback": result.lookback, "model_lookback": method.lookback})


def write_game_predictions(result: EvalResult, snapshot: Snapshot, wh: Warehouse,
                           methods: list[Method] | None = None) -> list[dict]:
    """Write the predictions file of every (model, scored game) of ``result`` to
    ``wh.predictions_file(run id, batch, game)``; returns one summary per file."""
    models = [m for m in (methods or result.methods) if m.kind == "model"]
    if not models:
        return []
    for m in models:
        check_id("model id", m.run_id or "", fix=f"model {m.name!r} needs the run id of its registry entry")
    noisy = result.predictions.get(REFERENCE)
    if noisy is None:
        noisy = predict_baseline(REFERENCE, snapshot.features, result.windows)
    batch_of = {g.game_id: g.batch_id for g in snapshot.manifest.games}
    out = []
    for game_id in sorted(set(result.windows.game_id.tolist())):
        batch_id = batch_of[game_id]
        base = layout.game_time_base(wh, batch_id, game_id)
        for m in models:
            preds = game_predictions(result, m, game_id, batch_id, noisy=noisy)
            res = layout.write_predictions(preds, wh.predictions_file(m.run_id, batch_id, game_id),
                                           time_base_ns=base)
            out.append({"model_id": m.run_id, "game_id": game_id, "batch_id": batch_id, **res})
    return out


def write_layouts(wh: Warehouse, model_ids: list[str]) -> list[dict]:
    """The filled-in Foxglove layout of each model (``Warehouse.predictions_layout``) and, when
    there are exactly two, the layout comparing them (``Warehouse.comparison_layout``); returns
    ``{"kind": "model" | "comparison", "models": [...], "path": str}`` per layout written. With
    three or more models, only each model's: a comparison of two is asked for by scoring two."""
    models = list(dict.fromkeys(model_ids))
    out = [{"kind": "model", "models": [m], "path": str(layout.write_layout(wh.predictions_layout(m), m))}
           for m in models]
    if len(models) == 2:
        out.append({"kind": "comparison", "models": models,
                    "path": str(layout.write_layout(wh.comparison_layout(*models), models))})
    return out
