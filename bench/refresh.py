"""Benchmark: what keeping the warehouse fresh after every ingest costs: the refresh an
ingest runs on its writer connection (``pipeline.warehouse.keep_fresh``), on lakes of 300 and
1000 games, against the ingest of the same new games measured in the same run.

    ss2d simulate --games 12 --out /tmp/sim12 --seed 1 --workers 2
    python bench/refresh.py --sim /tmp/sim12 --games 300 1000 [--lakes /tmp/ss2d-bench-refresh]

For each lake size N: a lake of N games made from the simulated games (``bench/windows.py``'s
``synthesize_lake``: perturbed copies, 4 batches, with manifest rows), then

1. the first refresh over the N games (every per-game row computed: the one-time cost on a
   warehouse from before this rule),
2. a refresh with nothing new (the fixed cost: the views re-created, the lake listed),
3. the full rebuild of ``int_playon_sequences`` that every refresh ran before it was kept per
   game (what the fixed cost would be without that change),
4. the simulated files ingested for real as a new batch (``ingest_file`` in this process, one
   after the other, then ``manifest.upsert``: what the flow's workers and process do), then the
   refresh the flow now runs after it (``keep_fresh``): its wall and CPU time against the
   ingest's CPU time,
5. ``pos_count_distribution`` right after it (the new games' cells computed by the view at
   query time), the next full refresh (``ss2d sql``'s: it stores them), and the same query then,
6. for comparison, a refresh that computes the new games' cells at once (what the ingest would
   cost if it stored them itself), on the same new games.

CPU seconds are this process's (DuckDB's threads included, ``getrusage``). The new batch is
removed afterwards, so a rerun finds the lake as it made it.
"""

from __future__ import annotations

import argparse
import resource
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from pipeline.warehouse import db  # noqa: E402
from pipeline.ingest import manifest  # noqa: E402
from pipeline import warehouse as W  # noqa: E402
from pipeline.warehouse import queries  # noqa: E402
from pipeline.warehouse.sqlfiles import render  # noqa: E402

NEW_BATCH = "bench-new"


def cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def timed(fn) -> tuple[float, float, object]:
    t0, c0 = time.perf_counter(), cpu()
    out = fn()
    return time.perf_counter() - t0, cpu() - c0, out


def drop_batch(con, wh, batch_id: str) -> None:
    shutil.rmtree(wh.root / "lake" / "frames" / f"batch_id={batch_id}", ignore_errors=True)
    shutil.rmtree(wh.root / "archive" / f"batch_id={batch_id}", ignore_errors=True)
    con.execute("delete from manifest where batch_id = ?", [batch_id])


def one_lake(root: Path, n_games: int, sim: Path, *, first: bool = True) -> dict:
    from pipeline.ingest.worker import ingest_file
    from windows import ensure_lake

    wh, made_s = ensure_lake(root, n_games, 4, sim)
    con = db.connect(wh)
    out = {"games": n_games, "lake made s": made_s}
    try:
        drop_batch(con, wh, NEW_BATCH)
        if first:
            for name in W.incremental_names():
                con.execute(f"drop view if exists {name}")
                con.execute(f"drop table if exists {W.kept_table(name)}")
        out["first refresh" if first else "refresh (rows stored before: not timed)"] = timed(
            lambda: W.refresh(con, wh))[:2]
        out["nothing new"] = timed(lambda: W.keep_fresh(con, wh, changed=True))[:2]
        seq = render((W.SQL_DIR / "intermediate" / "int_playon_sequences.sql").read_text(),
                     frames_source=W.frames_source(wh), games_filter="true")
        out["full int_playon_sequences rebuild (before)"] = timed(
            lambda: con.execute(f"create or replace temp table seq_rebuild as\n{seq}"))[:2]
        con.execute("drop table seq_rebuild")
        files = sorted(str(p) for p in sim.glob("*.csv"))
        con.close()  # the workers write no database; this process upserts afterwards, as the flow
        rows = []
        ingest_wall, ingest_cpu, _ = timed(lambda: rows.extend(
            ingest_file(f, NEW_BATCH, wh, None, flow_run_id="bench-refresh") for f in files))
        con = db.connect(wh)
        manifest.upsert(con, rows)
        stored = sum(r["status"] in manifest.STORED_STATUSES for r in rows)
        out["ingest"] = (ingest_wall, ingest_cpu, stored)
        out["refresh after ingest"] = timed(lambda: W.keep_fresh(con, wh, changed=True))[:2]
        query = queries.analysis_path("pos_count_distribution").read_text()
        out["query, new games pending"] = timed(lambda: queries.run_query(con, query))[:2]
        out["next full refresh (stores them)"] = timed(lambda: W.refresh(con, wh))[:2]
        out["query, all stored"] = timed(lambda: queries.run_query(con, query))[:2]
        n_cells = con.execute("select count(distinct game_id) from int_observation_cells").fetchone()[0]
        assert n_cells == n_games + stored, (n_cells, n_games, stored)
        # the alternative: the ingest's refresh computes the new games' cells itself
        cells = W.kept_table("int_observation_cells")
        con.execute(f"delete from {cells} where batch_id = ?", [NEW_BATCH])
        out["refresh computing the new cells (alternative)"] = timed(lambda: W.refresh(con, wh))[:2]
    finally:
        drop_batch(con, wh, NEW_BATCH)
        W.refresh(con, wh)
        con.close()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim", type=Path, required=True, help="a batch from `ss2d simulate` (its games make the lakes)")
    ap.add_argument("--games", type=int, nargs="+", default=[300, 1000])
    ap.add_argument("--lakes", type=Path, default=Path("/tmp/ss2d-bench-refresh"))
    ap.add_argument("--no-first", action="store_true",
                    help="keep the rows a previous run stored (skip the first, all-games refresh)")
    args = ap.parse_args(argv)
    for n in args.games:
        r = one_lake(args.lakes / f"lake-{n}", n, args.sim, first=not args.no_first)
        wall, cpu_s, stored = r["ingest"]
        print(f"\nlake of {n} games (made in {r['lake made s']:.0f} s; 0 = reused):")
        print(f"  {'step':<50} {'wall s':>8} {'CPU s':>8}")
        for k in ("first refresh" if not args.no_first else "refresh (rows stored before: not timed)", "nothing new", "full int_playon_sequences rebuild (before)",
                  "refresh after ingest", "query, new games pending", "next full refresh (stores them)",
                  "query, all stored", "refresh computing the new cells (alternative)"):
            print(f"  {k:<50} {r[k][0]:>8.2f} {r[k][1]:>8.2f}")
        print(f"  {f'ingest of {stored} new games (serial, this process)':<50} {wall:>8.2f} {cpu_s:>8.2f}")
        per_game = r["refresh after ingest"][1] / max(stored, 1)
        print(f"  refresh after ingest: {per_game:.3f} CPU-s a new game, "
              f"{100 * r['refresh after ingest'][1] / cpu_s:.1f} % of the ingest's CPU")
    return 0


if __name__ == "__main__":
    sys.exit(main())
