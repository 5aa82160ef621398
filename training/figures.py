"""Figures of an evaluation (PNG, matplotlib Agg), after the paper's:

- ``heatmap_difference``: mean error of method A minus method B over pos_count x observer
  distance (negative = A better); cells with fewer than 100 samples are hidden;
- ``samples_per_pos_count``: how many (window, opponent) samples each pos_count bin holds;
- ``error_vs_distance`` / ``error_vs_pos_count``: mean error per bin, one line per method.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from training.evaluate import DIST_LABELS, MIN_CELL_SAMPLES, PC_LABELS, EvalResult  # noqa: E402


def _cells(result: EvalResult, method: str, scope: str, stat: str = "mean") -> tuple[np.ndarray, np.ndarray]:
    val = np.full((len(PC_LABELS), len(DIST_LABELS)), np.nan)
    n = np.zeros_like(val)
    pi = {l: i for i, l in enumerate(PC_LABELS)}
    di = {l: j for j, l in enumerate(DIST_LABELS)}
    for r in result.metrics:
        if r["method"] == method and r["scope"] == scope and r["slice"] == "cell":
            i, j = pi[r["pos_count_bin"]], di[r["distance_bin"]]
            n[i, j] = r["n"]
            val[i, j] = np.nan if r[stat] is None else r[stat]
    return val, n


def heatmap_difference(result: EvalResult, a: str, b: str, path: str | Path, *, scope: str = "all",
                       min_samples: int = MIN_CELL_SAMPLES) -> Path:
    va, na = _cells(result, a, scope)
    vb, nb = _cells(result, b, scope)
    diff = va - vb
    hidden = (np.minimum(na, nb) < min_samples) | np.isnan(diff)
    shown = np.ma.masked_array(diff, mask=hidden)
    lim = float(np.nanmax(np.abs(diff[~hidden]))) if (~hidden).any() else 1.0
    fig, ax = plt.subplots(figsize=(8, 6))
    im = ax.imshow(shown, cmap="RdBu_r", vmin=-lim, vmax=lim, origin="lower", aspect="auto")
    for i in range(diff.shape[0]):
        for j in range(diff.shape[1]):
            if not hidden[i, j]:
                ax.text(j, i, f"{diff[i, j]:.2f}", ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(DIST_LABELS)), DIST_LABELS, rotation=45)
    ax.set_yticks(range(len(PC_LABELS)), PC_LABELS)
    ax.set_xlabel("observer distance (m)")
    ax.set_ylabel("pos_count")
    ax.set_title(f"mean error {a} - {b} (m), {scope}; cells < {min_samples} samples hidden")
    fig.colorbar(im, ax=ax, label="m (negative: first better)")
    fig.tight_layout()
    return _save(fig, path)


def samples_per_pos_count(result: EvalResult, path: str | Path, *, scope: str = "all") -> Path:
    ref = next(iter(result.errors))
    counts = [result.metric(ref, "pos_count", scope=scope, stat="n", pos_count_bin=l) for l in PC_LABELS]
    pcs = result.windows.pos_count if scope == "all" else result.windows.pos_count[:, 4]
    unknown = int(np.isnan(pcs).sum())
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.bar(PC_LABELS + ["forgotten"], counts + [unknown], color=["tab:blue"] * len(counts) + ["tab:gray"])
    ax.set_yscale("log")
    ax.set_xlabel("pos_count at the window's last row")
    ax.set_ylabel("samples (window x opponent)")
    ax.set_title(f"samples per pos_count ({scope})")
    fig.tight_layout()
    return _save(fig, path)


def _lines(result: EvalResult, slice_: str, labels: list[str], key: str, path, xlabel: str, scope: str) -> Path:
    fig, ax = plt.subplots(figsize=(8, 4.5))
    x = np.arange(len(labels))
    for m in result.errors:
        ys = []
        for l in labels:
            kw = {key: l}
            n = result.metric(m, slice_, scope=scope, stat="n", **kw)
            v = result.metric(m, slice_, scope=scope, **kw)
            ys.append(np.nan if v is None or n < 20 else v)
        ax.plot(x, ys, marker="o", label=m)
    ax.set_xticks(x, labels, rotation=45)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("mean position error (m)")
    ax.set_title(f"error against {xlabel} ({scope}; bins with < 20 samples left out)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return _save(fig, path)


def error_vs_distance(result: EvalResult, path: str | Path, *, scope: str = "all") -> Path:
    return _lines(result, "distance", DIST_LABELS, "distance_bin", path, "observer distance (m)", scope)


def error_vs_pos_count(result: EvalResult, path: str | Path, *, scope: str = "all") -> Path:
    return _lines(result, "pos_count", PC_LABELS, "pos_count_bin", path, "pos_count", scope)


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
