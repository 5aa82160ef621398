"""The slices an evaluation reports, and one metrics row per (method, scope, slice).

A slice is a mask over the (window, opponent) slots: ``overall``, ``known``, ``unknown``,
``pos_count_ge3`` (the headline and the promotion rule), ``pos_count`` by bin, ``distance`` by
bin and ``cell`` by (pos_count bin, distance bin), in two scopes: ``all`` opponents, or
``opp5``, the paper's case (opponent 5 seen by player 9).

Examples
--------
>>> PC_LABELS[:3], PC_LABELS[-1], DIST_LABELS[-1]
(['0', '1', '2'], '20-29', '60+')
"""

from __future__ import annotations

import numpy as np

from pipeline import schema
from training.data import Windows

N_OPP = schema.N_PLAYERS
PAPER_OPPONENT = 5
PAPER_OBSERVER = 9
#: pos_count bins (inclusive lower, exclusive upper) and distance bins (metres)
POS_COUNT_BINS = [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 8), (8, 10), (10, 15), (15, 20), (20, 30)]
DISTANCE_EDGES = [0.0, 1.5, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 60.0, float("inf")]
MIN_CELL_SAMPLES = 100
#: the headline slice and the promotion rule: held opponents with pos_count >= HEADLINE_POS_COUNT
HEADLINE_POS_COUNT = 3


def pc_label(lo: int, hi: int) -> str:
    return str(lo) if hi == lo + 1 else f"{lo}-{hi - 1}"


def dist_label(i: int) -> str:
    lo, hi = DISTANCE_EDGES[i], DISTANCE_EDGES[i + 1]
    return f"{lo:g}+" if hi == float("inf") else f"{lo:g}-{hi:g}"


PC_LABELS = [pc_label(*b) for b in POS_COUNT_BINS]
DIST_LABELS = [dist_label(i) for i in range(len(DISTANCE_EDGES) - 1)]


def _stats(e: np.ndarray) -> tuple[int, float | None, float | None, float | None]:
    e = e[~np.isnan(e)]
    if len(e) == 0:
        return 0, None, None, None
    return len(e), float(e.mean()), float(np.median(e)), float(np.percentile(e, 90))


def slice_masks(windows: Windows, scope: str, observer: np.ndarray | None = None
                ) -> list[tuple[str, str | None, str | None, np.ndarray]]:
    """(slice, pos_count bin, distance bin, mask over (n, 11)) for one scope: ``all`` opponents,
    or ``opp5``: opponent 5 in the windows whose observer is player 9 (``observer``: the observer
    unum per window, 0 where unknown: such windows count as the paper's observer)."""
    pc = windows.pos_count
    known = ~np.isnan(pc)
    scope_mask = np.ones_like(known)
    if scope == "opp5":
        scope_mask = np.zeros_like(known)
        scope_mask[:, PAPER_OPPONENT - 1] = True
        if observer is not None:
            scope_mask &= ((observer == PAPER_OBSERVER) | (observer == 0))[:, None]
    elif scope != "all":
        raise ValueError(f"scope must be 'all' or 'opp5', got {scope!r}")
    pcv = np.where(known, pc, -1)
    dbin = np.digitize(windows.dist, DISTANCE_EDGES[1:-1])  # 0 .. len-2
    out = [("overall", None, None, scope_mask), ("known", None, None, scope_mask & known),
           ("unknown", None, None, scope_mask & ~known), ("pos_count_ge3", None, None, scope_mask & known & (pcv >= HEADLINE_POS_COUNT))]
    pc_masks = [(PC_LABELS[i], known & (pcv >= lo) & (pcv < hi)) for i, (lo, hi) in enumerate(POS_COUNT_BINS)]
    d_masks = [(DIST_LABELS[j], dbin == j) for j in range(len(DIST_LABELS))]
    out += [("pos_count", lab, None, scope_mask & m) for lab, m in pc_masks]
    out += [("distance", None, lab, scope_mask & known & m) for lab, m in d_masks]
    out += [("cell", pl, dl, scope_mask & pm & dm) for pl, pm in pc_masks for dl, dm in d_masks]
    return out


def summarize(errors: dict[str, np.ndarray], windows: Windows, *, scopes=("all", "opp5"),
              observer: np.ndarray | None = None) -> list[dict]:
    """One metrics row per (method, scope, slice) from per-slot errors (NaN = no answer)."""
    rows = []
    for scope in scopes:
        for sl, pcb, db, mask in slice_masks(windows, scope, observer):
            total = int(mask.sum())
            for method, e in errors.items():
                n, mean, med, p90 = _stats(e[mask])
                rows.append({"method": method, "scope": scope, "slice": sl, "pos_count_bin": pcb, "distance_bin": db,
                             "n": n, "coverage": (n / total) if total else None, "mean": mean, "median": med, "p90": p90})
    return rows
