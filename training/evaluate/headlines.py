"""The tables people read first: per method its headline figures (``headline``), and per
pos_count bin whether a method is never worse than a reference (``never_worse``)."""

from __future__ import annotations

from training.evaluate.scoring import EvalResult
from training.evaluate.slices import PC_LABELS


def headline(result: EvalResult) -> list[dict]:
    """The table people read first: per method, mean error at pos_count >= 3, known, unknown, opp5."""
    rows = []
    for m in result.errors:
        g = lambda *a, **k: result.metric(m, *a, **k)  # noqa: E731
        rows.append({"method": m, "mean_pc_ge3": g("pos_count_ge3"), "median_pc_ge3": g("pos_count_ge3", stat="median"),
                     "p90_pc_ge3": g("pos_count_ge3", stat="p90"), "n_pc_ge3": g("pos_count_ge3", stat="n"),
                     "mean_known": g("known"), "mean_unknown": g("unknown"), "coverage_unknown": g("unknown", stat="coverage"),
                     "opp5_mean_pc_ge3": g("pos_count_ge3", scope="opp5"), "opp5_mean_known": g("known", scope="opp5")})
    return rows


def never_worse(result: EvalResult, method: str, reference: str = "last_seen", *, tolerance: float = 0.0) -> list[dict]:
    """Per pos_count bin (known opponents, scope ``all``): ``method``'s and ``reference``'s mean
    error and whether ``method`` is not worse (within ``tolerance`` metres)."""
    rows = []
    for label in PC_LABELS:
        a = result.metric(method, "pos_count", pos_count_bin=label)
        b = result.metric(reference, "pos_count", pos_count_bin=label)
        n = result.metric(reference, "pos_count", stat="n", pos_count_bin=label)
        rows.append({"pos_count_bin": label, "n": n, method: a, reference: b,
                     "ok": None if a is None or b is None else bool(a <= b + tolerance)})
    return rows
