"""Benchmark: ``ss2d simulate`` CPU per game by stage, a batch with worker processes, the
extrapolation to a 1000-game batch, and peak memory per worker.

    python bench/simulate.py [--games 30] [--workers 2] [--single 3] [--out DIR] [--json FILE]

1. *stages*: ``--single`` full games in this process, CPU seconds of the match engine, the
   observer's world model, the canonical table + Layout A formatting (``LayoutA().write``), and
   the file write, next to the Layout A formatting alone (the floor any writer pays).
2. *batch*: ``--games`` games with ``--workers`` processes (as ``ss2d simulate`` runs them): wall
   time, worker CPU per game, peak RSS per worker, extrapolated to 1000 games.

Goal: a 1000-game batch in at most 30 minutes on this 2-core machine, i.e. about
3.5 CPU-s per game including ~10 MB of text; memory per worker flat in the number of games.
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from pipeline.atomic import write_bytes_atomic  # noqa: E402
from pipeline.formats import LayoutA, from_columns  # noqa: E402
from pipeline.simulate.batch import iter_batch  # noqa: E402
from pipeline.simulate.game import frame_columns  # noqa: E402
from pipeline.simulate.match import simulate_match  # noqa: E402
from pipeline.simulate.observer import observe  # noqa: E402

GOAL_MINUTES_1000 = 30.0
CORES = 2


def stages(n: int, seed: int, out: Path) -> dict:
    rows = {"match": [], "observer": [], "table": [], "layout_a_write": [], "file_write": [], "total": [], "bytes": [],
            "rows": []}
    for g in range(n):
        t0 = time.process_time()
        tr = simulate_match(np.random.default_rng([seed, g]))
        t1 = time.process_time()
        noisy = observe(tr, 8, np.random.default_rng([seed, g, 9]))
        t2 = time.process_time()
        cols, nrows = frame_columns(tr, noisy)
        table = from_columns(cols, nrows)
        t3 = time.process_time()
        data = LayoutA().write(table)
        t4 = time.process_time()
        write_bytes_atomic(out / f"stage-{g}.csv", data)
        t5 = time.process_time()
        for k, v in zip(("match", "observer", "table", "layout_a_write", "file_write", "total"),
                        (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t5 - t0)):
            rows[k].append(v)
        rows["bytes"].append(len(data))
        rows["rows"].append(nrows)
    return {k: float(np.mean(v)) for k, v in rows.items()}


def batch(n: int, workers: int, seed: int, out: Path) -> dict:
    t0 = time.perf_counter()
    summaries = list(iter_batch(n, out, seed=seed, workers=workers))
    wall = time.perf_counter() - t0
    cpu = [s["cpu_s"] for s in summaries]
    rss = [s.get("max_rss_mb", 0.0) for s in summaries]
    by_pid: dict[int, list[float]] = {}
    for s in summaries:
        by_pid.setdefault(s["pid"], []).append(s.get("max_rss_mb", 0.0))
    return {"games": n, "workers": workers, "wall_s": wall, "wall_per_game_s": wall / n,
            "cpu_per_game_s": float(np.mean(cpu)), "cpu_per_game_max_s": float(np.max(cpu)),
            "bytes": sum(f["bytes"] for s in summaries for f in s["files"]),
            "peak_rss_mb": float(np.max(rss)),
            "rss_first_last_game_mb": [round(v[0], 1) for v in by_pid.values()] and
            [[round(v[0], 1), round(v[-1], 1)] for v in by_pid.values()],
            "extrapolated_1000_games_min": wall / n * 1000 / 60.0,
            "extrapolated_1000_games_min_from_cpu": float(np.mean(cpu)) * 1000 / CORES / 60.0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--games", type=int, default=30)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--single", type=int, default=3, help="games timed stage by stage in this process")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--out", help="batch directory (default: a temporary one, removed)")
    ap.add_argument("--json", help="write the figures to this JSON file")
    args = ap.parse_args(argv)
    tmp = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="ss2d-sim-bench-"))
    try:
        (tmp / "stages").mkdir(parents=True, exist_ok=True)
        st = stages(args.single, args.seed, tmp / "stages")
        print(f"stages (CPU s per game, mean of {args.single} full games, {st['rows']:.0f} rows, "
              f"{st['bytes'] / 1e6:.1f} MB):")
        for k in ("match", "observer", "table", "layout_a_write", "file_write", "total"):
            print(f"  {k:15s} {st[k]:6.2f}")
        ratio = st["total"] / st["layout_a_write"]
        print(f"  total / Layout A write alone = {ratio:.1f}x")
        b = batch(args.games, args.workers, args.seed + 1, tmp / "batch")
        print(f"batch: {b['games']} games, {b['workers']} workers: {b['wall_s']:.1f} s wall "
              f"({b['wall_per_game_s']:.2f} s/game), worker CPU {b['cpu_per_game_s']:.2f} s/game "
              f"(max {b['cpu_per_game_max_s']:.2f}), {b['bytes'] / 1e9:.2f} GB")
        print(f"  peak RSS per worker {b['peak_rss_mb']:.0f} MB; per worker [first game, last game] MB: "
              f"{b['rss_first_last_game_mb']}")
        print(f"  1000 games: {b['extrapolated_1000_games_min']:.1f} min from wall, "
              f"{b['extrapolated_1000_games_min_from_cpu']:.1f} min from CPU on {CORES} cores "
              f"(goal <= {GOAL_MINUTES_1000:.0f} min)")
        print(f"  this process: max RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
        if args.json:
            Path(args.json).write_text(json.dumps({"stages": st, "batch": b, "ratio_vs_layout_a_write": ratio},
                                                  indent=2))
    finally:
        if not args.out:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
