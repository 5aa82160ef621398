"""Benchmark: ``ss2d sql``'s printing of a large result, streamed (what the command does now)
against the full fetch it did before (the whole result as an Arrow table, then every row as a
Python dict, then the first ``--limit`` printed), in the same run.

    python bench/sql_stream.py [--rows 20000000] [--limit 40] [--repeat 3]

Each side runs in its own child process (so that each peak RSS is its own: ``ru_maxrss`` of the
child) on the same query, ``select * from range(ROWS)``, over an empty warehouse's read-only,
confined connection as ``ss2d sql`` opens it. The sides alternate ``--repeat`` times.
"""

from __future__ import annotations

import argparse
import io
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))


def child(mode: str, root: str, rows: int, limit: int, count: bool) -> dict:
    import resource

    from cli.commands import sql as cmd
    from pipeline.warehouse import db
    from pipeline.warehouse import queries
    from pipeline.paths import Warehouse

    text = f"select * from range({rows});"
    con = db.connect(Warehouse(root), read_only=True, confined=True)
    t0, c0 = time.perf_counter(), time.process_time()
    out = io.StringIO()
    if mode == "stream":
        cmd.print_stream(queries.open_query(con, text), out, limit=limit, count=count)
    else:  # the code before: the whole result, every row as a dict, then the first rows printed
        table = queries.open_query(con, text).read_all()
        rows_ = table.to_pylist()
        shown = rows_[:limit]
        out.write("\n".join(str(r) for r in shown))
        out.write(f"\n... {len(rows_) - limit} more rows\n")
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    con.close()
    return {"mode": mode, "wall_s": wall, "cpu_s": cpu,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "lines": out.getvalue().count("\n")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=20_000_000)
    ap.add_argument("--limit", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--child", nargs=2, metavar=("MODE", "ROOT"), help=argparse.SUPPRESS)
    ap.add_argument("--count", action="store_true", help="the streamed side also counts the rest (--count)")
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child[0], args.child[1], args.rows, args.limit, args.count)))
        return 0
    from pipeline import warehouse as W
    from pipeline.paths import Warehouse

    root = Path(tempfile.mkdtemp(prefix="ss2d-bench-sql-")) / "wh"
    W.open_warehouse(Warehouse(root)).close()
    results: dict[str, list[dict]] = {"full fetch (before)": [], "stream (now)": [], "stream + --count": []}
    for _ in range(args.repeat):
        for label, mode, extra in (("full fetch (before)", "full", []), ("stream (now)", "stream", []),
                                   ("stream + --count", "stream", ["--count"])):
            r = subprocess.run([sys.executable, __file__, "--child", mode, str(root), "--rows", str(args.rows),
                                "--limit", str(args.limit), *extra], capture_output=True, text=True, check=True)
            results[label].append(json.loads(r.stdout.strip().splitlines()[-1]))
    print(f"select * from range({args.rows:,}), --limit {args.limit}; {args.repeat} alternating runs, "
          "each in its own process")
    print(f"{'':<22} {'wall s (min-max)':>20} {'CPU s (min)':>12} {'peak RSS MB (max)':>18}")
    for label, rs in results.items():
        w = [r["wall_s"] for r in rs]
        print(f"{label:<22} {min(w):>9.2f} - {max(w):<8.2f} {min(r['cpu_s'] for r in rs):>12.2f} "
              f"{max(r['peak_rss_mb'] for r in rs):>18.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
