"""Benchmark: build a training snapshot of a 1000-game batch (L = 5, 10, 15 together).

Goal (issue 5): under 2 minutes and 4 GB of memory, output under 1.2x the feature array. Also
prints the wide-table alternative (L x 184 floats copied per window) on a small sample, and the
time of every ``sql/analysis`` query on the same warehouse.

The lake is synthesized from the real games in ``/work/shared/data/real`` (perturbed copies:
a per-game shift of every position, a few dropped rows so the gaps differ) written through
``pipeline.lake.write_frames`` into a temporary warehouse, with manifest rows. It is kept
between runs (``--lake``) since writing 1000 partitions takes a while.

    python bench/windows.py --games 1000 [--lake /tmp/ss2d-bench-1000] [--keep]
"""

from __future__ import annotations

import argparse
import datetime as dt
import glob
import hashlib
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline import manifest, schema, warehouse as W  # noqa: E402
from pipeline.gamefile import read_game  # noqa: E402
from pipeline.lake import write_frames  # noqa: E402
from pipeline.paths import Warehouse  # noqa: E402

REAL = "/work/shared/data/real/*.csv"
POSITION_FIELDS = ("x", "y")


def perturbed(table: pa.Table, rng: np.random.Generator) -> pa.Table:
    """A copy of a game: every position shifted by one small per-game offset, 0-40 rows dropped."""
    dx, dy = rng.uniform(-1.0, 1.0, 2)
    cols = {}
    for name in table.column_names:
        c = schema.COLUMN_BY_NAME[name]
        col = table.column(name)
        if c.field in POSITION_FIELDS:
            d = dx if c.field == "x" else dy
            lo, hi = c.domain.lo, c.domain.hi
            col = pc.max_element_wise(pc.min_element_wise(pc.add(col, pa.scalar(d, pa.float32())), hi), lo)
            col = col.cast(pa.float32())
        cols[name] = col
    t = pa.table(cols, schema=schema.FRAME_SCHEMA)
    drop = rng.choice(t.num_rows, size=int(rng.integers(0, 40)), replace=False)
    keep = np.ones(t.num_rows, bool)
    keep[drop] = False
    return t.filter(pa.array(keep))


def synthesize_lake(root: Path, n_games: int, *, batches: int = 1, seed: int = 0, sources: str = REAL) -> Warehouse:
    """A warehouse with ``n_games`` perturbed copies of the real games, spread over ``batches``."""
    wh = Warehouse(Path(root))
    games = [read_game(f) for f in sorted(glob.glob(sources))]
    if not games:
        raise FileNotFoundError(f"no real games at {sources}")
    rng = np.random.default_rng(seed)
    con = W.connect(wh)
    con.execute(manifest.manifest_ddl())
    rows = []
    now = dt.datetime.now()
    for i in range(n_games):
        base = games[i % len(games)]
        t = perturbed(base.table, rng)
        sha = hashlib.sha256(f"synthetic:{seed}:{i}:{base.sha256}".encode()).hexdigest()
        gid = "g" + sha[:16]
        bid = f"bench{i * batches // n_games:02d}"
        name = f"synthetic-{i:04d}.csv"
        r = write_frames(t, wh, bid, gid, {"source_name": name, "sha256": sha, "layout": base.layout,
                                           "observer_unum": base.observer_unum})
        cyc = t.column("cycle")
        rows.append((bid, name, gid, sha, base.size, base.layout, t.num_rows, pc.min(cyc).as_py(), pc.max(cyc).as_py(),
                     base.observer_unum, "ingested", r["path"], r["bytes"], now, now))
    con.executemany("insert or replace into manifest (batch_id, source_name, game_id, sha256, bytes, layout, rows, "
                    "cycle_min, cycle_max, observer_unum, status, parquet_path, parquet_bytes, first_seen_at, "
                    "updated_at) values (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", rows)
    con.close()
    return wh


def ensure_lake(root: Path, n_games: int, batches: int) -> tuple[Warehouse, float]:
    marker = root / "bench-lake.json"
    want = {"games": n_games, "batches": batches}
    if marker.exists() and json.loads(marker.read_text()) == want:
        return Warehouse(root), 0.0
    shutil.rmtree(root, ignore_errors=True)
    t0 = time.perf_counter()
    wh = synthesize_lake(root, n_games, batches=batches)
    marker.write_text(json.dumps(want))
    return wh, time.perf_counter() - t0
