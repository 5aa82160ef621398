"""A small, in-process writer of training snapshots that follows ``pipeline.snapshot``'s contract.

The warehouse's snapshot builder (``pipeline.snapshot_build``) is the real writer; this one
exists so that tests, benchmarks and ``ss2d evaluate --batch`` can make a snapshot straight from
canonical tables (a few games) without the warehouse. It writes exactly the files and columns
``pipeline/snapshot.py`` declares, so everything in ``training/`` reads both alike.

Examples
--------
>>> from pipeline.gamefile import read_game                              # doctest: +SKIP
>>> g = read_game("tests/data/golden/2026-12-12-10-30-15_9_E6000.csv")   # doctest: +SKIP
>>> write_snapshot([GameInput.from_gamefile(g, split="train")], "/tmp/s", lookbacks=(5,))  # doctest: +SKIP
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline import paths, schema
from pipeline.features import make_features
from pipeline.snapshot import SPLITS, SnapshotGame, SnapshotManifest


@dataclass
class GameInput:
    """One game to put in a snapshot: its canonical table and where it goes."""

    game_id: str
    table: pa.Table
    split: str
    observer_unum: int
    batch_id: str = "adhoc"
    sha256: str = ""
    source_name: str = ""

    @classmethod
    def from_gamefile(cls, gf, *, split: str, batch_id: str = "adhoc") -> "GameInput":
        if gf.table is None:
            raise ValueError(f"{gf.source}: no table ({gf.report.summary()})")
        return cls(gf.game_id, gf.table, split, int(gf.observer_unum or 9), batch_id, gf.sha256,
                   Path(gf.source).name)


def split_of(game_id: str, *, validation: float = 0.15, test: float = 0.15) -> str:
    """Deterministic split of a game from the hash of its id (same rule for every snapshot)."""
    h = int(hashlib.sha256(game_id.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF
    return "test" if h < test else ("validation" if h < test + validation else "train")


def sequence_ids(cycles: np.ndarray) -> np.ndarray:
    """0-based PlayOn sequence number of every row (a cycle gap starts a new sequence)."""
    if len(cycles) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate([[0], np.cumsum(np.diff(cycles) != 1)]).astype(np.int64)


def window_end_rows(seq: np.ndarray, lookback: int) -> np.ndarray:
    """Rows that end a window of ``lookback`` rows inside one sequence."""
    rows = np.arange(lookback - 1, len(seq))
    return rows[seq[rows - lookback + 1] == seq[rows]]


def _col(table: pa.Table, name: str) -> np.ndarray:
    c = table.column(name)
    return c.cast(pa.float64()).fill_null(np.nan).to_numpy(zero_copy_only=False)


def write_snapshot(games: list[GameInput], out: str | Path, *, lookbacks=(5, 10, 15), unknown: str = "paper",
                   snapshot_id: str | None = None) -> Path:
    """Write a snapshot directory for ``games`` (rows in (game, cycle) order); return its path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for g in games:
        if g.split not in SPLITS:
            raise ValueError(f"game {g.game_id}: unknown split {g.split!r}")
    if snapshot_id is None:
        h = hashlib.sha256(json.dumps([[g.game_id, g.split] for g in games] + [list(lookbacks), unknown]).encode())
        snapshot_id = "s" + h.hexdigest()[:12]
    feats, row_tabs, win_tabs, metas = [], [], [], []
    row_start = 0
    wcount: dict[str, dict[str, int]] = {str(L): {s: 0 for s in SPLITS} for L in lookbacks}
    for g in games:
        t = g.table.sort_by("cycle")
        n = t.num_rows
        f = make_features(t, unknown=unknown)
        feats.append(f)
        cycles = t.column("cycle").to_numpy().astype(np.int64)
        seq = sequence_ids(cycles)
        seq_ids = seq.astype(np.int32)
        targets = {c: _col(t, c).astype(np.float32) for c in schema.TARGET_COLUMNS}
        ox = _col(t, f"a_tm{g.observer_unum}_x").astype(np.float32)
        oy = _col(t, f"a_tm{g.observer_unum}_y").astype(np.float32)
        rows = {"row": np.arange(row_start, row_start + n, dtype=np.int64), "game_id": [g.game_id] * n,
                "batch_id": [g.batch_id] * n, "cycle": cycles.astype(np.int32), "sequence_id": seq_ids,
                "a_obs_x": ox, "a_obs_y": oy}
        row_tabs.append(pa.table(rows))
        pcs = {u: t.column(f"n_opp{u}_pos_count").cast(pa.int16()) for u in range(1, schema.N_PLAYERS + 1)}
        known = {u: ~(np.isnan(_col(t, f"n_opp{u}_x")) | np.isnan(_col(t, f"n_opp{u}_y")))
                 for u in range(1, schema.N_PLAYERS + 1)}
        for L in lookbacks:
            ends = window_end_rows(seq, L)
            m = len(ends)
            cols = {"snapshot_id": [snapshot_id] * m, "game_id": [g.game_id] * m, "batch_id": [g.batch_id] * m,
                    "sequence_id": seq_ids[ends], "lookback": np.full(m, L, dtype=np.int16), "end_cycle": cycles[ends],
                    "end_row": (ends + row_start).astype(np.int64), "split": [g.split] * m}
            for c in schema.TARGET_COLUMNS:
                cols[c] = targets[c][ends]
            for u in range(1, schema.N_PLAYERS + 1):
                pc_arr = pcs[u].take(pa.array(ends))
                mask = ~known[u][ends]
                cols[f"n_opp{u}_pos_count"] = pa.array(np.where(mask, 0, pc_arr.fill_null(0).to_numpy()).astype(np.int16),
                                                        mask=mask | np.asarray(pc_arr.is_null()))
            for u in range(1, schema.N_PLAYERS + 1):
                cols[f"dist_opp{u}"] = np.hypot(targets[f"a_opp{u}_x"][ends] - ox[ends],
                                                targets[f"a_opp{u}_y"][ends] - oy[ends]).astype(np.float32)
            win_tabs.append(pa.table(cols))
            wcount[str(L)][g.split] += m
        metas.append(SnapshotGame(g.game_id, g.batch_id, g.sha256, g.source_name, g.split, n, row_start))
        row_start += n
    arr = np.concatenate(feats) if feats else np.zeros((0, len(schema.FEATURE_COLUMNS)), np.float32)
    mm = np.memmap(out / paths.SNAPSHOT_FEATURES, dtype=np.float32, mode="w+", shape=arr.shape)
    mm[:] = arr
    mm.flush()
    del mm
    pq.write_table(pa.concat_tables(row_tabs), out / paths.SNAPSHOT_ROWS)
    pq.write_table(pa.concat_tables(win_tabs), out / paths.SNAPSHOT_WINDOWS)
    manifest = SnapshotManifest(snapshot_id, dt.datetime.now(dt.timezone.utc).isoformat(), int(arr.shape[0]),
                                len(schema.FEATURE_COLUMNS), list(schema.FEATURE_COLUMNS), list(lookbacks),
                                {"lookbacks": list(lookbacks), "unknown": unknown, "row_targets": False,
                                 "builder": "training.adhoc_snapshot"}, metas, wcount,
                                sources=[{"game_id": g.game_id, "batch_id": g.batch_id, "sha256": g.sha256,
                                          "source_name": g.source_name, "observer_unum": g.observer_unum,
                                          "rows": g.table.num_rows} for g in games])
    (out / paths.SNAPSHOT_MANIFEST).write_text(manifest.to_json())
    return out


def snapshot_from_files(files, out, *, splits: dict[str, str] | None = None, lookbacks=(5, 10, 15),
                        halves: bool = False, unknown: str = "paper") -> Path:
    """Snapshot from CSV files. ``splits`` maps file name (or ``name#h1``/``name#h2`` with
    ``halves``) to a split; default: the hash rule of ``split_of``. ``halves`` makes each
    half of a match (cycle <= 3000, > 3000) its own pseudo-game, for tiny real-data checks."""
    import pyarrow.compute as pc

    from pipeline.gamefile import read_game

    games = []
    for f in files:
        gf = read_game(f)
        base = GameInput.from_gamefile(gf, split="train")
        parts = [(base.source_name, base.game_id, gf.table)]
        if halves:
            c = gf.table.column("cycle")
            parts = [(f"{base.source_name}#h1", f"{base.game_id}-h1", gf.table.filter(pc.less_equal(c, schema.CYCLES_PER_HALF))),
                     (f"{base.source_name}#h2", f"{base.game_id}-h2", gf.table.filter(pc.greater(c, schema.CYCLES_PER_HALF)))]
        for key, gid, t in parts:
            split = (splits or {}).get(key) or split_of(gid)
            games.append(GameInput(gid, t, split, base.observer_unum, base.batch_id, base.sha256, key))
    return write_snapshot(games, out, lookbacks=lookbacks, unknown=unknown)
