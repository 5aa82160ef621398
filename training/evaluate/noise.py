"""Noise: confidence intervals by resampling whole test games (the errors of one game are
correlated, so games, not slots, are the unit), and the plain-data summary the report and
``ss2d evaluate`` give of it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from training.evaluate.headlines import never_worse
from training.evaluate.scoring import EvalResult
from training.evaluate.slices import slice_masks

BOOTSTRAP_SAMPLES = 2000
CONFIDENCE = 0.95


@dataclass
class Interval:
    """A statistic and its bootstrap confidence interval."""

    value: float
    lo: float
    hi: float

    def as_dict(self) -> dict:
        return {"value": self.value, "lo": self.lo, "hi": self.hi}

    def __str__(self) -> str:
        return f"{self.value:.3f} [{self.lo:.3f}, {self.hi:.3f}]"


def game_sums(result: EvalResult, methods: list[str], slice_: str = "pos_count_ge3", *,
              pos_count_bin: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(game ids, slot counts (G,), error sums (M, G)) of ``slice_`` (scope ``all``; with
    ``slice_="pos_count"`` the bin ``pos_count_bin``) per test game; the slots are those every
    method answers, so the methods are compared on the same slots. Every test game is listed,
    with count 0 where it has no such slot."""
    mask = next(m for sl, pcb, db, m in slice_masks(result.windows, "all")
                if sl == slice_ and pcb == pos_count_bin and db is None)
    for m in methods:
        mask = mask & ~np.isnan(result.errors[m])
    games, inverse = np.unique(result.windows.game_id.astype(str), return_inverse=True)
    per_slot_game = np.broadcast_to(inverse[:, None], mask.shape)[mask]
    counts = np.bincount(per_slot_game, minlength=len(games)).astype(np.float64)
    sums = np.stack([np.bincount(per_slot_game, weights=result.errors[m][mask], minlength=len(games)) for m in methods])
    return games, counts, sums


def bootstrap(result: EvalResult, methods: list[str], *, slice_: str = "pos_count_ge3",
              n_samples: int = BOOTSTRAP_SAMPLES, confidence: float = CONFIDENCE, seed: int = 0) -> dict:
    """Paired bootstrap over whole test games: the test games are drawn with replacement
    ``n_samples`` times, the same draws for every method, and each draw's mean error of
    ``slice_`` is computed per method (the errors of one game are correlated, so games, not
    slots, are the unit). Returns ``{"games": G, "mean": {m: Interval}, "gain": {(a, b): Interval}}``
    where the gain of ``a`` over ``b`` is ``1 - mean_a / mean_b`` (positive: ``a`` is better)."""
    games, counts, sums = game_sums(result, methods, slice_)
    if len(games) == 0 or counts.sum() == 0:
        raise ValueError(f"no slots of {slice_} that every method answers")
    rng = np.random.default_rng(seed)
    draws = rng.multinomial(len(games), np.full(len(games), 1.0 / len(games)), size=n_samples).astype(np.float64)
    n = draws @ counts
    ok = n > 0
    means = (draws @ sums.T)[ok] / n[ok, None]  # (samples, M)
    point = sums.sum(1) / counts.sum()
    q = [(1 - confidence) / 2 * 100, (1 + confidence) / 2 * 100]
    out = {"games": int(len(games)), "slots": int(counts.sum()), "samples": int(ok.sum()), "confidence": confidence,
           "slice": slice_, "mean": {}, "gain": {}}
    for i, m in enumerate(methods):
        lo, hi = np.percentile(means[:, i], q)
        out["mean"][m] = Interval(float(point[i]), float(lo), float(hi))
    for i, a in enumerate(methods):
        for j, b in enumerate(methods):
            if i != j:
                g = 1.0 - means[:, i] / means[:, j]
                lo, hi = np.percentile(g, q)
                out["gain"][(a, b)] = Interval(float(1.0 - point[i] / point[j]), float(lo), float(hi))
    return out


def noise_summary(result: EvalResult, models: list[str], reference: str = "last_seen") -> dict | None:
    """What the report and ``ss2d evaluate`` say about noise, as plain data: each method's mean
    error at pos_count >= 3 with its interval, each model's gain over ``reference`` with its
    interval (and the first model's over the second) and with the promotion rule's t interval
    over games (``training.promotion.paired_gain``: it keeps its coverage with few games), and
    per model the pos_count bins where it is worse than ``reference``. None without models, without ``reference`` or without shared slots."""
    from training.promotion import paired_gain

    if not models or reference not in result.errors:
        return None
    try:
        boot = bootstrap(result, models + [reference])
    except ValueError:
        return None
    _, counts, sums = game_sums(result, models + [reference])
    t_gain = {m: paired_gain(counts, sums[i], sums[-1], confidence=boot["confidence"]) for i, m in enumerate(models)}
    return {"games": boot["games"], "confidence": boot["confidence"], "reference": reference,
            "mean_pc_ge3": {m: boot["mean"][m].as_dict() for m in models + [reference]},
            "gain_over_reference": {m: boot["gain"][(m, reference)].as_dict() for m in models},
            "gain_t_over_reference": {m: None if g is None else g.as_dict() for m, g in t_gain.items()},
            "first_over_second": boot["gain"][(models[0], models[1])].as_dict() if len(models) >= 2 else None,
            "worse_bins": {m: [r for r in never_worse(result, m, reference) if r["ok"] is False] for m in models}}
