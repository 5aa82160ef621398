"""Statistics of what the observer saw, over canonical tables: the figures a simulated batch
must share with real AutoTest files.

``table_stats`` reduces one game to mergeable sufficient statistics (counts, sums and error
histograms); ``profile_paths`` reads files with :func:`pipeline.ingest.gamefile.read_game` and merges
them; ``summary`` turns a profile into headline figures; ``comparison_markdown`` prints them
side by side.

Examples
--------
>>> from pipeline.simulate.profile import empty_profile, summary
>>> summary(empty_profile())["games"]
0
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa

from pipeline import schema
from pipeline.ingest.gamefile import read_game

N_PC = schema.FORGET_COUNT  # pos_count 0..29
ERR_BIN = 0.02  # m
ERR_BINS = 2000  # up to 40 m
PC_SHOWN = (0, 1, 2, 3, 5, 10)

#: Calibration statistics of 53 real games (shared/data/real/README.md), for the third column.
REFERENCE_53 = {
    "rows per game (mean)": 4788.0,
    "opp pos_count 0 share %": 31.5, "opp pos_count 1 share %": 31.5, "opp pos_count 2 share %": 16.2,
    "opp pos_count 3 share %": 4.8, "opp pos_count 5 share %": 2.3, "opp pos_count 10 share %": 0.6,
    "opp empty slot share %": 2.1,
    "opp error at pos_count 0 mean m": 0.84, "opp error at pos_count 1 mean m": 0.92,
    "opp error at pos_count 2 mean m": 1.18, "opp error at pos_count 3 mean m": 1.39,
    "opp error at pos_count 5 mean m": 1.98, "opp error at pos_count 10 mean m": 3.49,
    "opp error at pos_count 0 median m": 0.61, "opp error at pos_count 1 median m": 0.71,
    "opp error at pos_count 2 median m": 0.96, "opp error at pos_count 3 median m": 1.17,
    "opp error at pos_count 5 median m": 1.61, "opp error at pos_count 10 median m": 2.44,
    "last seen error at pos_count >= 3 mean m": 2.56,
    "ball error when seen mean m": 0.68,
    "self-localisation error mean m": 0.04,
}


def _col(t: pa.Table, name: str) -> np.ndarray:
    c = t.column(name)
    return c.cast(pa.float64()).fill_null(np.nan).to_numpy(zero_copy_only=False)


def empty_profile() -> dict:
    return {"games": 0, "rows": [], "seq_lengths": [], "opp_pc": np.zeros(N_PC + 1, dtype=np.int64),
            "err_hist": np.zeros((N_PC, ERR_BINS), dtype=np.int64), "err_sum": np.zeros(N_PC),
            "ball_err_sum": 0.0, "ball_err_n": 0, "self_err_sum": 0.0, "self_err_n": 0,
            "ball_pc": np.zeros(4, dtype=np.int64), "ghost_rows": 0}


def sequence_lengths(cycles: np.ndarray) -> np.ndarray:
    """Lengths of the maximal runs of consecutive cycles (PlayOn sequences)."""
    if len(cycles) == 0:
        return np.zeros(0, dtype=np.int64)
    cuts = np.flatnonzero(np.diff(cycles) != 1) + 1
    return np.diff(np.concatenate([[0], cuts, [len(cycles)]]))


def table_stats(table: pa.Table, observer_unum: int | None = None) -> dict:
    """Sufficient statistics of one game's canonical table (see ``empty_profile``)."""
    p = empty_profile()
    p["games"] = 1
    n = table.num_rows
    p["rows"] = [n]
    cycles = table.column("cycle").to_numpy(zero_copy_only=False)
    p["seq_lengths"] = sequence_lengths(cycles).tolist()
    opp = schema.OPPONENTS
    pc = np.stack([_col(table, f"n_{o}_pos_count") for o in opp], 1)
    err = np.hypot(np.stack([_col(table, f"n_{o}_x") - _col(table, f"a_{o}_x") for o in opp], 1),
                   np.stack([_col(table, f"n_{o}_y") - _col(table, f"a_{o}_y") for o in opp], 1))
    known = ~np.isnan(pc)
    k = pc[known].astype(np.int64)
    p["opp_pc"][:N_PC] = np.bincount(np.clip(k, 0, N_PC - 1), minlength=N_PC)
    p["opp_pc"][N_PC] = int((~known).sum())
    e = err[known]
    p["err_sum"] = np.bincount(np.clip(k, 0, N_PC - 1), weights=e, minlength=N_PC)
    eb = np.clip((e / ERR_BIN).astype(np.int64), 0, ERR_BINS - 1)
    np.add.at(p["err_hist"], (np.clip(k, 0, N_PC - 1), eb), 1)
    bpc = _col(table, "n_ball_pos_count")
    berr = np.hypot(_col(table, "n_ball_x") - _col(table, "a_ball_x"), _col(table, "n_ball_y") - _col(table, "a_ball_y"))
    seen = bpc == 0
    p["ball_err_sum"] = float(np.nansum(berr[seen]))
    p["ball_err_n"] = int(np.count_nonzero(seen & ~np.isnan(berr)))
    p["ball_pc"] = np.array([np.sum(bpc == 0), np.sum(bpc == 1), np.sum((bpc >= 2) & (bpc < schema.NEVER_KNOWN)),
                             np.sum(bpc >= schema.NEVER_KNOWN)], dtype=np.int64)
    players = np.stack([_col(table, f"n_{o}_x") for o in schema.TEAMMATES + opp], 1)
    p["ghost_rows"] = int(np.all(np.isnan(players), axis=1).sum())
    if observer_unum:
        o = f"tm{observer_unum}"
        se = np.hypot(_col(table, f"n_{o}_x") - _col(table, f"a_{o}_x"), _col(table, f"n_{o}_y") - _col(table, f"a_{o}_y"))
        p["self_err_sum"] = float(np.nansum(se))
        p["self_err_n"] = int(np.count_nonzero(~np.isnan(se)))
    return p


def merge(a: dict, b: dict) -> dict:
    """Sum of two profiles (counts and sums add, lists concatenate)."""
    return {key: v + b[key] for key, v in a.items()}


def profile_paths(paths, *, on_error=None) -> dict:
    """Merged statistics of the files at ``paths`` (each read with ``read_game``)."""
    prof = empty_profile()
    for path in paths:
        gf = read_game(path)
        if gf.table is None:
            if on_error:
                on_error(path, gf.report.summary())
            continue
        prof = merge(prof, table_stats(gf.table, gf.observer_unum))
    return prof


def batch_files(path: str | Path) -> list[Path]:
    """The CSV files of a batch directory (or the one file given)."""
    path = Path(path)
    if path.is_file():
        return [path]
    return sorted(p for p in path.glob("*.csv") if p.is_file())


def _median_from_hist(h: np.ndarray) -> float:
    n = h.sum()
    if n == 0:
        return float("nan")
    i = int(np.searchsorted(np.cumsum(h), n / 2.0))
    return (i + 0.5) * ERR_BIN


def summary(p: dict) -> dict:
    """Headline figures of a profile (keys as in ``REFERENCE_53`` plus sequence figures)."""
    nan = float("nan")
    games = p["games"]
    rows = np.asarray(p["rows"], dtype=np.float64)
    seq = np.asarray(p["seq_lengths"], dtype=np.float64)
    out: dict = {"games": games}
    out["rows per game (mean)"] = rows.mean() if games else nan
    out["rows per game (min)"] = rows.min() if games else nan
    out["rows per game (max)"] = rows.max() if games else nan
    out["PlayOn sequences per game"] = len(seq) / games if games else nan
    for q in (10, 25, 50, 75, 90):
        out[f"sequence length p{q}"] = float(np.percentile(seq, q)) if len(seq) else nan
    out["sequence length mean"] = seq.mean() if len(seq) else nan
    slots = p["opp_pc"].sum()
    share = p["opp_pc"] / slots * 100.0 if slots else np.full(N_PC + 1, nan)
    for k in PC_SHOWN:
        out[f"opp pos_count {k} share %"] = share[k]
    out["opp pos_count >= 3 share %"] = share[3:N_PC].sum()
    out["opp empty slot share %"] = share[N_PC]
    hist = p["err_hist"]
    counts = hist.sum(1)
    for k in PC_SHOWN:
        out[f"opp error at pos_count {k} mean m"] = p["err_sum"][k] / counts[k] if counts[k] else nan
        out[f"opp error at pos_count {k} median m"] = _median_from_hist(hist[k])
    c3 = counts[3:].sum()
    out["last seen error at pos_count >= 3 mean m"] = p["err_sum"][3:].sum() / c3 if c3 else nan
    out["ball error when seen mean m"] = p["ball_err_sum"] / p["ball_err_n"] if p["ball_err_n"] else nan
    out["self-localisation error mean m"] = p["self_err_sum"] / p["self_err_n"] if p["self_err_n"] else nan
    tot = p["ball_pc"].sum()
    out["ball pos_count 0 share %"] = p["ball_pc"][0] / tot * 100 if tot else nan
    out["ball pos_count 1 share %"] = p["ball_pc"][1] / tot * 100 if tot else nan
    out["rows with empty player arrays %"] = p["ghost_rows"] / rows.sum() * 100 if games else nan
    return out


#: the figures the issue asks to be within about 25 % of the real ones
HEADLINE = ("rows per game (mean)", "PlayOn sequences per game", "sequence length p25", "sequence length p50",
            "sequence length p75", "opp pos_count 0 share %", "opp pos_count 1 share %", "opp pos_count 2 share %",
            "opp pos_count >= 3 share %", "opp empty slot share %", "opp error at pos_count 0 mean m",
            "opp error at pos_count 3 mean m", "opp error at pos_count 5 mean m", "opp error at pos_count 10 mean m",
            "ball error when seen mean m")


def comparison_rows(sim: dict, real: dict | None) -> list[tuple[str, float, float, float, float]]:
    """(statistic, simulated, real files, 53-game reference, sim / real) for every figure."""
    rows = []
    for key, v in sim.items():
        if key == "games":
            continue
        r = real.get(key, float("nan")) if real else float("nan")
        ref = REFERENCE_53.get(key, float("nan"))
        basis = r if np.isfinite(r) else ref
        ratio = v / basis if np.isfinite(basis) and basis else float("nan")
        rows.append((key, v, r, ref, ratio))
    return rows


def comparison_markdown(sim: dict, real: dict | None) -> str:
    """A Markdown table of the simulated figures next to the real ones."""
    g_real = real["games"] if real else 0
    lines = [f"| statistic | simulated ({sim['games']} files) | real files ({g_real}) | real, 53 games (README) "
             "| sim / real | within 25 % |", "|---|---:|---:|---:|---:|:---:|"]

    def f(x):
        return "-" if not np.isfinite(x) else (f"{x:.0f}" if abs(x) >= 100 else f"{x:.2f}")

    for key, v, r, ref, ratio in comparison_rows(sim, real):
        mark = ("yes" if abs(ratio - 1) <= 0.25 else "**no**") if key in HEADLINE and np.isfinite(ratio) else ""
        lines.append(f"| {key} | {f(v)} | {f(r)} | {f(ref)} | {f(ratio)} | {mark} |")
    return "\n".join(lines)
