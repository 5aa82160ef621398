"""Evaluation: every model and every baseline scored by the same code on the same windows.

Error = distance (metres) between a method's predicted position and the accurate one, per
(window, opponent). Metrics (n, coverage, mean, median, p90) are given for all 11 opponents and
for the paper's case (opponent 5; the observer is the file's writer, player 9 in the real
data), over these slices:

- ``overall``: every slot the method answers; ``coverage`` says which share that is;
- ``known``: slots the observer holds at the window's last row;
- ``unknown``: slots it has forgotten (last-seen has no answer; a model and the kinematic
  baseline may have);
- ``pos_count_ge3``: known slots with pos_count >= 3 (the paper's best use, the promotion rule);
- ``pos_count``: known slots by pos_count bin; ``distance``: known slots by observer distance;
- ``cell``: known slots by (pos_count bin, distance bin), for the heatmaps.

Metrics land in the warehouse table ``eval_metrics`` (``store_metrics``).

Examples
--------
>>> import numpy as np
>>> pred = np.zeros((2, 22)); truth = np.zeros((2, 22)); truth[:, 0] = [3.0, 4.0]
>>> position_errors(pred, truth)[:, 0].tolist()
[3.0, 4.0]
"""

from __future__ import annotations

import datetime as dt
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import torch

from pipeline import schema
from pipeline.warehouse import tables
from pipeline.paths import Warehouse
from pipeline.snapshot import Snapshot
from training.baselines import BASELINES
from training.data import Windows, gather, load_windows

N_OPP = schema.N_PLAYERS
PAPER_OPPONENT = 5
PAPER_OBSERVER = 9
#: pos_count bins (inclusive lower, exclusive upper) and distance bins (metres)
POS_COUNT_BINS = [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 8), (8, 10), (10, 15), (15, 20), (20, 30)]
DISTANCE_EDGES = [0.0, 1.5, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 60.0, float("inf")]
MIN_CELL_SAMPLES = 100
#: the headline slice and the promotion rule: held opponents with pos_count >= HEADLINE_POS_COUNT
HEADLINE_POS_COUNT = 3
#: the warehouse table of the metrics, and its rows' schema (declared in ``pipeline.warehouse.tables``)
TABLE = tables.EVAL_METRICS.name
METRICS_SCHEMA = tables.arrow_schema(tables.EVAL_METRICS)


def pc_label(lo: int, hi: int) -> str:
    return str(lo) if hi == lo + 1 else f"{lo}-{hi - 1}"


def dist_label(i: int) -> str:
    lo, hi = DISTANCE_EDGES[i], DISTANCE_EDGES[i + 1]
    return f"{lo:g}+" if hi == float("inf") else f"{lo:g}-{hi:g}"


PC_LABELS = [pc_label(*b) for b in POS_COUNT_BINS]
DIST_LABELS = [dist_label(i) for i in range(len(DISTANCE_EDGES) - 1)]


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

    def table(self) -> pa.Table:
        created = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
        kinds = {m.name: (m.kind, m.run_id) for m in self.methods}
        recs = [{"eval_id": self.eval_id, "created_at": created, "source_kind": self.source_kind,
                 "source_id": self.source_id, "snapshot_id": self.snapshot_id, "split": self.split,
                 "lookback": self.lookback, "method_kind": kinds.get(r["method"], ("baseline", None))[0],
                 "run_id": kinds.get(r["method"], (None, None))[1], **r} for r in self.metrics]
        return pa.Table.from_pylist(recs, schema=METRICS_SCHEMA)


def predict_windows(features: np.ndarray, windows: Windows, methods: list[Method], *, device: str = "cpu") -> dict[str, np.ndarray]:
    """Per method, its (n, 22) positions on the windows."""
    preds = {}
    for m in methods:
        if m.kind == "baseline":
            preds[m.name] = predict_baseline(m.name, features, windows)
        else:
            preds[m.name] = predict_model(m.model, features, windows, lookback=m.lookback, device=device)
    return preds


def evaluate_windows(features: np.ndarray, windows: Windows, methods: list[Method], *, device: str = "cpu") -> dict[str, np.ndarray]:
    """Per method, its (n, 11) errors on the windows."""
    preds = predict_windows(features, windows, methods, device=device)
    return {name: position_errors(p, windows.targets) for name, p in preds.items()}


def evaluate_snapshot(snapshot: Snapshot, methods: list[Method], *, split: str = "test", lookback: int | None = None,
                      source_kind: str = "snapshot", source_id: str | None = None, device: str = "cpu") -> EvalResult:
    """Score ``methods`` on the windows of ``split``. The windows are those of ``lookback``
    (default: the largest lookback any model needs, at least 5 if the snapshot has it), and every
    model reads its own last L rows of them, so all methods see the same (window, opponent) slots."""
    t0 = time.perf_counter()
    have = sorted(snapshot.manifest.lookbacks) or sorted(set(snapshot.windows.column("lookback").to_pylist()))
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


# ---------------------------------------------------------------------------------------------
# warehouse

def store_metrics(result: EvalResult, wh: Warehouse) -> int:
    """Append the metrics to ``eval_metrics`` in the warehouse database (created if missing); returns rows.
    A busy database (another process writing) is waited for (``pipeline.warehouse.db.connect``)."""
    from pipeline.warehouse import db

    t = result.table()
    con = db.connect(wh)  # creates the table (pipeline.warehouse.tables.EVAL_METRICS)
    try:
        con.register("new_metrics", t)
        con.execute(f"insert into {TABLE} by name select * from new_metrics")
        return t.num_rows
    finally:
        con.close()


def read_metrics(wh: Warehouse, eval_id: str | None = None) -> pa.Table:
    from pipeline.warehouse import db

    con = db.connect(wh, read_only=True, copy_when_busy=True)
    try:
        q = f"select * from {TABLE}" + (" where eval_id = ?" if eval_id else "")
        return con.execute(q, [eval_id] if eval_id else []).to_arrow_table()
    finally:
        con.close()


def batch_snapshot(wh: Warehouse, batch_id: str) -> Path:
    """An evaluation snapshot of one ingested batch (every game of it in ``test``; the default
    lookbacks), built through the build's front door, checked and recorded like any other."""
    from pipeline.snapshot.build import build_snapshot
    from pipeline.snapshot.plan import check_batch_ids
    from pipeline.snapshot.spec import SnapshotSpec
    from pipeline.snapshot.splits import SplitSpec

    spec = SnapshotSpec(batches=(batch_id,), split=SplitSpec(method="batch", test_batches=(batch_id,)))
    check_batch_ids(wh, spec.split, spec.batches, names={"batches": "--batch"})
    return build_snapshot(wh, spec).path


def game_snapshot(wh: Warehouse, game_id: str) -> Path:
    """An evaluation snapshot of one ingested game (in ``test``), built like ``batch_snapshot``."""
    from pipeline.snapshot.build import build_snapshot
    from pipeline.snapshot.spec import SnapshotSpec
    from pipeline.snapshot.splits import SplitSpec

    spec = SnapshotSpec(games=(game_id,), split=SplitSpec(method="games", test_games=(game_id,)))
    return build_snapshot(wh, spec).path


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


# ---------------------------------------------------------------------------------------------
# noise: confidence intervals by resampling whole games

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
