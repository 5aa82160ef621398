"""Torch datasets over a training snapshot: windows are gathered from the memory-mapped
feature array by the window index, one batch at a time (nothing is copied per window ahead).

A window with end row ``e`` and lookback ``L`` is the rows ``e-L+1 .. e`` of ``features.f32``.
Shapes:

- ``"sequence"``: (L, 184), for LSTM / Transformer models;
- ``"flat"``: (L * 184,), a flattened window for row models;
- ``"row"``: (184,), the window's last step only.

The order of an epoch is a pure function of (seed, epoch) (``epoch_order``).

Examples
--------
>>> import numpy as np
>>> feats = np.arange(10 * 184, dtype=np.float32).reshape(10, 184)
>>> w = Windows(end_rows=np.array([4, 9]), lookback=3, targets=np.zeros((2, 22), np.float32),
...             pos_count=np.zeros((2, 11), np.float32), dist=np.zeros((2, 11), np.float32),
...             game_id=np.array(["g", "g"]), end_cycle=np.array([4, 9]))
>>> gather(feats, w.end_rows, 3).shape
(2, 3, 184)
>>> float(gather(feats, w.end_rows, 3)[1, -1, 0]) == 9 * 184
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from pipeline import schema
from pipeline.snapshot.features import _HELD_MARGIN, UNKNOWN_SCALED, feature_index, held
from pipeline.snapshot import Snapshot, column_array

SHAPES = ("sequence", "flat", "row")
N_OPP = schema.N_PLAYERS


@dataclass
class Windows:
    """The part of the window index the trainer and the evaluation need, as numpy arrays.

    ``pos_count`` is NaN where the opponent is unknown (forgotten) at the window's last row.
    """

    end_rows: np.ndarray  # int64 (n,)
    lookback: int
    targets: np.ndarray  # float32 (n, 22) metres, a_opp<u>_x/y
    pos_count: np.ndarray  # float32 (n, 11), NaN = unknown
    dist: np.ndarray  # float32 (n, 11) metres observer - opponent (accurate)
    game_id: np.ndarray
    end_cycle: np.ndarray

    def __len__(self) -> int:
        return len(self.end_rows)

    def subset(self, idx: np.ndarray) -> "Windows":
        return Windows(self.end_rows[idx], self.lookback, self.targets[idx], self.pos_count[idx], self.dist[idx],
                       self.game_id[idx], self.end_cycle[idx])


def load_windows(snapshot: Snapshot, split: str | None, lookback: int, *, index_lookback: int | None = None) -> Windows:
    """Windows of one split (None: all) read with ``lookback``, taken from the index rows of
    ``index_lookback`` (default: ``lookback``; a larger one gives the same windows to models
    of different lookbacks): ``Snapshot.windows``, its column groups as the manifest's
    ``window_schema`` names them."""
    index_lookback = index_lookback or lookback
    if lookback > index_lookback:
        raise ValueError(f"lookback {lookback} exceeds index lookback {index_lookback}")
    t = snapshot.windows(split, index_lookback)
    ws = snapshot.window_schema
    return Windows(column_array(t, ["end_row"], np.int64)[:, 0], lookback, column_array(t, ws.targets),
                   column_array(t, ws.pos_counts), column_array(t, ws.distances),
                   np.asarray(t.column("game_id").to_pylist(), dtype=object),
                   column_array(t, ["end_cycle"], np.int64)[:, 0])


def gather(features: np.ndarray, end_rows: np.ndarray, lookback: int) -> np.ndarray:
    """(n, L, 184) float32 inputs of the windows ending at ``end_rows``: one fancy-index read of
    a sliding-window view (each window a contiguous block of rows, copied whole)."""
    ends = np.asarray(end_rows, dtype=np.int64)
    if len(ends) and (ends.min() < lookback - 1 or ends.max() >= len(features)):
        raise IndexError(f"window end rows must lie in [{lookback - 1}, {len(features) - 1}]")
    view = np.lib.stride_tricks.sliding_window_view(np.asarray(features), (lookback, features.shape[1]))[:, 0]
    return np.ascontiguousarray(view[ends - lookback + 1], dtype=np.float32)


def prefetch(features: np.ndarray, end_rows: np.ndarray, lookback: int) -> int:
    """Ask the kernel to read the windows' rows ahead (``madvise(MADV_WILLNEED)``, asynchronous),
    so that the next batch's gather does not wait on the disk when the snapshot is not in the page
    cache. A no-op for arrays that are not memory-mapped files; returns the ranges advised."""
    import mmap as _mmap

    mm = getattr(features, "_mmap", None)
    if mm is None or not hasattr(mm, "madvise") or not hasattr(_mmap, "MADV_WILLNEED"):
        return 0
    row_bytes = features.shape[1] * features.itemsize
    page = _mmap.PAGESIZE
    offset = getattr(features, "offset", 0) or 0
    n = 0
    for e in np.unique(np.asarray(end_rows, dtype=np.int64)):
        lo = offset + (int(e) - lookback + 1) * row_bytes
        hi = offset + (int(e) + 1) * row_bytes
        start = lo - lo % page
        try:
            mm.madvise(_mmap.MADV_WILLNEED, start, hi - start)
            n += 1
        except (OSError, ValueError):
            return n
    return n


def shape_inputs(x: np.ndarray, shape: str) -> np.ndarray:
    if shape == "sequence":
        return x
    if shape == "flat":
        return x.reshape(x.shape[0], -1)
    if shape == "row":
        return x[:, -1, :]
    raise ValueError(f"shape must be one of {SHAPES}, got {shape!r}")


def epoch_order(n: int, seed: int, epoch: int) -> np.ndarray:
    """The permutation of ``n`` windows for one epoch: a pure function of (seed, epoch)."""
    return np.random.default_rng([int(seed), int(epoch)]).permutation(n)


class WindowDataset(torch.utils.data.Dataset):
    """Windows of a snapshot as (inputs, targets in metres). ``__getitems__`` gathers a whole
    batch with one read, so a ``DataLoader`` with a batch sampler does not collate items."""

    def __init__(self, features: np.ndarray, windows: Windows, *, shape: str = "sequence"):
        if shape not in SHAPES:
            raise ValueError(f"shape must be one of {SHAPES}, got {shape!r}")
        self.features, self.windows, self.shape = features, windows, shape

    @classmethod
    def from_snapshot(cls, snapshot: Snapshot, split: str, lookback: int, *, shape: str = "sequence",
                      index_lookback: int | None = None) -> "WindowDataset":
        return cls(snapshot.features, load_windows(snapshot, split, lookback, index_lookback=index_lookback), shape=shape)

    def __len__(self) -> int:
        return len(self.windows)

    def batch(self, idx) -> tuple[torch.Tensor, torch.Tensor]:
        idx = np.asarray(idx, dtype=np.int64)
        x = shape_inputs(gather(self.features, self.windows.end_rows[idx], self.windows.lookback), self.shape)
        return torch.from_numpy(x), torch.from_numpy(self.windows.targets[idx])

    def prefetch(self, idx) -> int:
        """Read-ahead hint for the windows ``idx`` (see ``prefetch``)."""
        return prefetch(self.features, self.windows.end_rows[np.asarray(idx, dtype=np.int64)], self.windows.lookback)

    def __getitems__(self, idx):
        return self.batch(idx)

    def __getitem__(self, i):
        x, y = self.batch([i])
        return x[0], y[0]


#: feature positions of every object's x, y, vx, vy and body (x and vx tell whether they are known)
_X, _Y, _VX, _VY, _BODY = ([feature_index(o, f) for o in schema.OBJECTS] for f in ("x", "y", "vx", "vy", "body"))


#: the feature columns the mirror negates (y, vy, body of every object), the column whose held test
#: says whether each one is held (x, vx, body), and that test's threshold (``held``)
_NEG = np.array(_Y + _VY + _BODY)
_GOV = np.array(_X + _VX + _BODY)
_THR = np.array([UNKNOWN_SCALED[f] + _HELD_MARGIN for f, cols in (("x", _Y), ("vx", _VY), ("body", _BODY)) for _ in cols],
                dtype=np.float32)
#: the fewest training windows the mirror pairs are derived from (about half a game)
MIN_PAIR_WINDOWS = 2000
#: the unums of a team a mirror may swap (1 .. 11)
UNUMS = tuple(range(1, N_OPP + 1))


def pair_unums(mean_y, *, min_abs_m: float = 2.0, rel_tol: float = 0.35) -> list[tuple[int, int]]:
    """Pairs (u, v) of unums that are each other's mirror image, from the mean y (metres) of each
    unum 1..11 (NaN: never seen): u with mean y > ``min_abs_m`` and v with mean y < -``min_abs_m``,
    each the other's closest mirror (``|y_u + y_v|`` smallest both ways), matched within ``rel_tol``
    of their mean |y|. Unums near the middle (the goalie, a centre back) and any without a clear
    partner stay themselves; no clear pair at all gives ``[]`` (the mirror swaps no roles).

    >>> pair_unums([0, 5.7, -6.0, 15.9, -16.3, 0.3, 10.5, -10.1, 21.2, -20.8, 0.1])
    [(2, 3), (4, 5), (7, 8), (9, 10)]
    >>> pair_unums([0, 5, -12, 20, -40, 0, 0, 0, 0, 0, 0])   # no unum mirrors another
    []
    """
    y = np.asarray(mean_y, dtype=np.float64)
    pos = [u for u in UNUMS if np.isfinite(y[u - 1]) and y[u - 1] > min_abs_m]
    neg = [u for u in UNUMS if np.isfinite(y[u - 1]) and y[u - 1] < -min_abs_m]
    if not pos or not neg:
        return []
    miss = lambda a, b: abs(y[a - 1] + y[b - 1])  # noqa: E731
    best_neg = {p: min(neg, key=lambda n: miss(p, n)) for p in pos}
    best_pos = {n: min(pos, key=lambda p: miss(p, n)) for n in neg}
    pairs = [(min(p, n), max(p, n)) for p, n in best_neg.items()
             if best_pos[n] == p and miss(p, n) <= rel_tol * 0.5 * (abs(y[p - 1]) + abs(y[n - 1]))]
    return sorted(pairs)


def mean_y_per_unum(features: np.ndarray, windows: Windows, *, max_windows: int = 200_000, seed: int = 0) -> dict:
    """Mean y (metres) of every unum 1..11 over (a fixed sample of) ``windows``: the opponents' true
    y (the targets), the teammates' y as the observer holds it at the window's last row (held only;
    NaN for a unum never held)."""
    n = len(windows)
    idx = np.arange(n) if n <= max_windows else np.sort(np.random.default_rng([seed, 3 * 10**6]).choice(n, max_windows, replace=False))
    opp = np.nanmean(windows.targets[idx][:, 1::2], axis=0) if len(idx) else np.full(N_OPP, np.nan)
    cols = [feature_index(f"tm{u}", f) for u in UNUMS for f in ("x", "y")]
    xy = np.asarray(features[np.ix_(np.sort(windows.end_rows[idx]), cols)]) if len(idx) else np.zeros((0, len(cols)), np.float32)
    tm = []
    for k, u in enumerate(UNUMS):
        xs, ys = xy[:, 2 * k], xy[:, 2 * k + 1]
        h = held(xs)
        tm.append(float(ys[h].mean()) * schema.SCALE["y"] if h.any() else float("nan"))
    return {"tm": [round(float(v), 3) for v in tm], "opp": [round(float(v), 3) for v in opp]}


@dataclass(frozen=True)
class MirrorPlan:
    """The mirror across the long axis as fixed index arrays: ``perm`` (184,) puts each unum pair's
    feature blocks in each other's place (teammates and opponents), ``target_perm`` (22,) does the
    same for the targets; then one multiply negates y, vy and body where held."""

    tm_pairs: tuple = ()
    opp_pairs: tuple = ()

    @property
    def perm(self) -> np.ndarray:
        width = len(schema.FIELDS)
        objs = list(range(len(schema.OBJECTS)))
        for team, pairs in (("tm", self.tm_pairs), ("opp", self.opp_pairs)):
            for a, b in pairs:
                i, j = schema.OBJECTS.index(f"{team}{a}"), schema.OBJECTS.index(f"{team}{b}")
                objs[i], objs[j] = j, i
        return np.concatenate([np.arange(o * width, (o + 1) * width) for o in objs])

    @property
    def target_perm(self) -> np.ndarray:
        slots = list(range(N_OPP))
        for a, b in self.opp_pairs:
            slots[a - 1], slots[b - 1] = b - 1, a - 1
        return np.array([2 * s + k for s in slots for k in (0, 1)])

    def as_dict(self) -> dict:
        return {"tm_pairs": [list(p) for p in self.tm_pairs], "opp_pairs": [list(p) for p in self.opp_pairs]}

    @classmethod
    def from_dict(cls, d: dict | None) -> "MirrorPlan":
        d = d or {}
        return cls(tuple(tuple(p) for p in d.get("tm_pairs", ())), tuple(tuple(p) for p in d.get("opp_pairs", ())))

    @classmethod
    def from_data(cls, features: np.ndarray, windows: Windows, *, min_windows: int = MIN_PAIR_WINDOWS,
                  **kw) -> tuple["MirrorPlan", dict]:
        """The plan whose pairs ``pair_unums`` derives from the mean y per unum of ``windows``; no
        swap from fewer than ``min_windows`` (a few minutes of play show no formation)."""
        my = mean_y_per_unum(features, windows, **kw)
        if len(windows) < min_windows:
            return cls(), {**my, "note": f"{len(windows)} training windows (< {min_windows}): no swap"}
        return cls(tuple(pair_unums(my["tm"])), tuple(pair_unums(my["opp"]))), my


NO_SWAP = MirrorPlan()


def mirror_plan(cfg, train_ds: WindowDataset) -> dict:
    """A run's mirror pairs (``MirrorPlan.as_dict`` with the mean y per unum they came from), for
    a ``TrainConfig`` ``cfg``: derived from the training windows for ``mirror_swap="data"``, none
    for ``"none"``."""
    if not cfg.mirror or cfg.mirror_swap == "none":
        return {**NO_SWAP.as_dict(), "swap": cfg.mirror_swap if cfg.mirror else None}
    plan, mean_y = MirrorPlan.from_data(train_ds.features, train_ds.windows, seed=cfg.seed)
    return {**plan.as_dict(), "swap": "data", "mean_y_m": mean_y}


def mirror_pitch(x: torch.Tensor, y: torch.Tensor, flip: torch.Tensor,
                 plan: MirrorPlan = NO_SWAP) -> tuple[torch.Tensor, torch.Tensor]:
    """The windows ``flip`` (bool, (B,)) mirrored across the pitch's long axis: y -> -y, vy -> -vy
    and body angle -> -body for every object the world model holds (sentinels stay as they are),
    and the targets' y -> -y; ``plan`` swaps the unum pairs that are each other's mirror image
    (both teams, inputs and targets alike). The game is symmetric under this mirror, so it
    doubles the data; applied twice it is the identity.

    >>> from pipeline.snapshot.features import make_features_matrix, feature_index
    >>> raw = np.full((1, 184), np.nan); i = feature_index("opp1", "x")
    >>> raw[0, i:i + 8] = [10.0, 5.0, 0, 0.5, 0.25, 0, 90.0, 0]
    >>> x = torch.from_numpy(make_features_matrix(raw))[None]
    >>> m, t = mirror_pitch(x, torch.ones(1, 22), torch.tensor([True]))
    >>> [round(float(v), 4) for v in (m[0, 0, i + 1] * 34, m[0, 0, i + 4] * 3, m[0, 0, i + 6] * 180, t[0, 1])]
    [-5.0, -0.25, -90.0, -1.0]
    >>> float(m[0, 0, feature_index("opp2", "y")]) == float(x[0, 0, feature_index("opp2", "y")])  # unknown: kept
    True
    >>> m, t = mirror_pitch(x, torch.arange(22.0)[None], torch.tensor([True]), MirrorPlan(opp_pairs=((1, 2),)))
    >>> round(float(m[0, 0, feature_index("opp2", "y")] * 34), 4), t[0, :4].tolist()   # opp1 is opp2 now
    (-5.0, [2.0, -3.0, 0.0, -1.0])
    """
    if not bool(flip.any()):
        return x, y
    key = (plan, x.device)
    if key not in _INDEX:
        _INDEX[key] = tuple(torch.as_tensor(a, device=x.device) for a in (plan.perm, plan.target_perm, _NEG, _GOV, _THR))
    perm, tperm, neg, gov, thr = _INDEX[key]
    xf = x[flip].index_select(-1, perm)  # roles swapped (a copy)
    xf[..., neg] *= torch.where(xf[..., gov] > thr, -1.0, 1.0).to(xf.dtype)  # the sign mask, held fields only
    yf = y[flip].index_select(1, tperm)
    yf[:, 1::2] *= -1.0
    x, y = x.clone(), y.clone()
    x[flip], y[flip] = xf, yf
    return x, y


_INDEX: dict = {}
