"""Benchmark: build a training snapshot of a 1000-game batch (L = 5, 10, 15 together).

Goal: under 2 minutes and 4 GB of memory, output under 1.2x the feature array. Also
prints the wide-table alternative (L x 184 floats copied per window) on a small sample, and the
time of every ``sql/analysis`` query on the same warehouse.

The lake is synthesized from the real games in ``--real DIR`` (perturbed copies:
a per-game shift of every position, a few dropped rows so the gaps differ) written through
``pipeline.lake.write_frames`` into a temporary warehouse, with manifest rows. It is kept
between runs (``--lake``) since writing 1000 partitions takes a while.

    python bench/windows.py --games 1000 --real DIR [--lake /tmp/ss2d-bench-1000]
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

from pipeline import schema  # noqa: E402
from pipeline.warehouse import db  # noqa: E402
from pipeline.ingest.gamefile import read_game  # noqa: E402
from pipeline.lake import write_frames  # noqa: E402
from pipeline.paths import Warehouse  # noqa: E402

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


def synthesize_lake(root: Path, n_games: int, *, sources: str, batches: int = 1, seed: int = 0) -> Warehouse:
    """A warehouse with ``n_games`` perturbed copies of the real games, spread over ``batches``."""
    wh = Warehouse(Path(root))
    games = [read_game(f) for f in sorted(glob.glob(sources))]
    if not games:
        raise FileNotFoundError(f"no real games at {sources}")
    rng = np.random.default_rng(seed)
    con = db.connect(wh)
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


def ensure_lake(root: Path, n_games: int, batches: int, real: Path) -> tuple[Warehouse, float]:
    marker = root / "bench-lake.json"
    want = {"games": n_games, "batches": batches}
    if marker.exists() and json.loads(marker.read_text()) == want:
        return Warehouse(root), 0.0
    shutil.rmtree(root, ignore_errors=True)
    t0 = time.perf_counter()
    wh = synthesize_lake(root, n_games, batches=batches, sources=str(real / "*.csv"))
    marker.write_text(json.dumps(want))
    return wh, time.perf_counter() - t0


class TreeMemory:
    """Peak resident memory of this process and its children together, sampled every 50 ms."""

    def __init__(self) -> None:
        import threading

        import psutil

        self.proc = psutil.Process()
        self.peak = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        import psutil

        while not self._stop.is_set():
            total = 0
            try:
                for p in [self.proc, *self.proc.children(recursive=True)]:
                    try:
                        total += p.memory_info().rss
                    except psutil.Error:
                        pass
            except psutil.Error:
                pass
            self.peak = max(self.peak, total)
            self._stop.wait(0.05)

    def __enter__(self) -> "TreeMemory":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def build_once(root: Path, lookbacks=(5, 10, 15)) -> dict:
    """One snapshot build of the whole lake, with its CPU time and peak memory (parent process
    and the largest worker process; workers run two at a time)."""
    from pipeline.snapshot.build import build_snapshot

    for d in Warehouse(root).snapshots.glob("*"):
        shutil.rmtree(d, ignore_errors=True)
    r0s, r0c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    with TreeMemory() as mem:
        res = build_snapshot(Warehouse(root), lookbacks=lookbacks)
    wall = time.perf_counter() - t0
    r1s, r1c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1s.ru_utime + r1s.ru_stime - r0s.ru_utime - r0s.ru_stime) + \
        (r1c.ru_utime + r1c.ru_stime - r0c.ru_utime - r0c.ru_stime)
    return {"result": res, "wall": wall, "cpu": cpu, "rss_tree_mb": mem.peak / 2 ** 20,
            "load": os.getloadavg()[0]}


def wide_alternative(res, n_games: int = 10, lookback: int = 15) -> dict:
    """The wide table (L x 184 floats copied per window) for a few games, and its extrapolation."""
    from pipeline.snapshot import open_snapshot

    snap = open_snapshot(res.path)
    games = {g.game_id for g in snap.manifest.games[:n_games]}
    w = snap.windows(None, lookback)
    ends = w.filter(pc.is_in(w.column("game_id"), pa.array(sorted(games)))).column("end_row").to_numpy()
    t0 = time.perf_counter()
    rows = ends[:, None] + np.arange(-lookback + 1, 1)[None, :]
    wide = np.asarray(snap.features[rows]).reshape(len(ends), lookback * snap.features.shape[1])
    out = res.path.parent / f".wide-sample-{lookback}.npy"
    np.save(out, wide)
    sec = time.perf_counter() - t0
    nbytes = out.stat().st_size
    out.unlink()
    all_windows = {int(L): sum(v.values()) for L, v in snap.manifest.windows.items()}
    full = sum(n * int(L) * snap.features.shape[1] * 4 for L, n in all_windows.items())
    return {"games": n_games, "lookback": lookback, "windows": len(ends), "seconds": sec, "bytes": nbytes,
            "bytes_per_window": nbytes / max(1, len(ends)), "full_bytes_all_L": full,
            "full_seconds_all_L": sec * full / max(1, nbytes)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--games", type=int, default=1000)
    ap.add_argument("--batches", type=int, default=4)
    ap.add_argument("--lake", type=Path, help="lake root to (re)use (default /tmp/ss2d-bench-<games>)")
    ap.add_argument("--no-analysis", action="store_true", help="skip the analysis query timings")
    ap.add_argument("--real", type=Path, default=os.environ.get("SS2D_REAL_DATA"),
                    help="folder of real match CSV files the lake is synthesized from (default $SS2D_REAL_DATA)")
    args = ap.parse_args(argv)
    if args.real is None:
        ap.error("the lake is made from real games: --real DIR (or $SS2D_REAL_DATA)")
    root = args.lake or Path(f"/tmp/ss2d-bench-{args.games}")
    wh, synth = ensure_lake(root, args.games, args.batches, Path(args.real))
    lake_bytes = sum(p.stat().st_size for p in wh.frames.rglob("*.parquet"))
    print(f"lake: {args.games} games in {args.batches} batches, {lake_bytes / 1e9:.2f} GB Parquet "
          f"({'synthesized in %.0f s' % synth if synth else 'reused'}) at {root}")
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at start")

    b = build_once(root)
    res = b["result"]
    m = res.manifest
    feat = res.bytes["features.f32"]
    total = sum(res.bytes.values())
    print(f"\nsnapshot {m.snapshot_id}: {m.n_rows} rows, "
          + ", ".join(f"L={L}: {sum(c.values())} windows" for L, c in m.windows.items()))
    print(f"  wall {b['wall']:.1f} s (goal < 120 s), CPU {b['cpu']:.1f} s (parent + workers)")
    print("  phases: " + ", ".join(f"{k} {v:.1f} s" for k, v in res.seconds.items()))
    print(f"  peak resident memory, builder and its worker processes together: {b['rss_tree_mb'] / 1024:.2f} GB "
          f"(goal < 4 GB; sampled every 50 ms; includes page-cache pages of the memory-mapped output it touched)")
    print(f"  load average at the end: {b['load']:.1f} (other work shares these {os.cpu_count()} CPUs)")
    print("  files: " + ", ".join(f"{k} {v / 1e6:.1f} MB" for k, v in sorted(res.bytes.items())))
    print(f"  output / feature array: {total / feat:.3f} (goal < 1.2)")

    w = wide_alternative(res)
    print(f"\nwide-table alternative (L x 184 float32 copied per window), sample of {w['games']} games, "
          f"L={w['lookback']}: {w['windows']} windows, {w['bytes'] / 1e6:.0f} MB in {w['seconds']:.2f} s "
          f"({w['bytes_per_window'] / 1e3:.1f} KB per window)")
    print(f"  extrapolated to this lake, L = 5, 10, 15: {w['full_bytes_all_L'] / 1e9:.1f} GB "
          f"(~{w['full_seconds_all_L']:.0f} s at the sample's rate) vs {total / 1e9:.2f} GB for the snapshot")

    if not args.no_analysis:
        # in a fresh process: this one holds the snapshot's window table (~2 GB of Arrow) by now
        print(flush=True)
        subprocess.run([sys.executable, "-W", "ignore", str(Path(__file__).with_name("analysis.py")),
                        "--lake", str(root)], check=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
