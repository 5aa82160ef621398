"""Benchmark: every ``sql/analysis`` query on a warehouse, as ``ss2d sql NAME`` runs it.

    python bench/analysis.py [--lake /tmp/ss2d-bench-1000]

First the refresh (views, ``int_playon_sequences``, and the per-game rows of ``int_observation_cells``
built for the games new to the lake: all of them the first time), then each query, then the
same question asked of the per-row long view (``int_observations``) for comparison.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.warehouse import db  # noqa: E402
from pipeline import warehouse as W  # noqa: E402
from pipeline.warehouse import queries  # noqa: E402
from pipeline.paths import Warehouse  # noqa: E402

LONG_VIEW_QUESTION = ("select n_pos_count, count(*) as samples, avg(error) as mean_error "
                      "from int_observations where object = 'opp' and unum = 5 group by all")


def time_analyses(root: Path, *, cold: bool = True) -> dict:
    wh = Warehouse(root)
    con = db.connect(wh)
    out = {}
    if cold:
        con.execute(f"drop table if exists {W.kept_table('int_observation_cells')}")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from windows import TreeMemory

    t0 = time.perf_counter()
    with TreeMemory() as mem:
        W.refresh(con, wh)
    out["refresh (cold cells)" if cold else "refresh"] = time.perf_counter() - t0
    peak = mem.peak / 2 ** 30
    t0 = time.perf_counter()
    W.refresh(con, wh)
    out["refresh (nothing new)"] = time.perf_counter() - t0
    n_games = con.sql("select count(distinct game_id) from int_playon_sequences").fetchall()[0][0]
    n_cells = con.sql("select count(*) from int_observation_cells").fetchall()[0][0]
    for name in queries.analysis_names():
        t0 = time.perf_counter()
        t = queries.run_query(con, queries.analysis_path(name).read_text())
        out[name] = time.perf_counter() - t0
        out[name + " rows"] = t.num_rows
    t0 = time.perf_counter()
    con.sql(LONG_VIEW_QUESTION).fetchall()
    out["long view (int_observations), opponent 5"] = time.perf_counter() - t0
    con.close()
    print(f"analysis queries on {n_games} games ({n_cells} observation cells); first refresh peak memory "
          f"{peak:.2f} GB:")
    for k, v in out.items():
        if not k.endswith(" rows"):
            rows = out.get(k + " rows")
            print(f"  {k:<45} {v:7.2f} s" + (f"   ({rows} rows)" if rows is not None else ""))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--lake", type=Path, default=Path("/tmp/ss2d-bench-1000"))
    ap.add_argument("--warm", action="store_true", help="keep the observation cells (no cold rebuild)")
    args = ap.parse_args(argv)
    time_analyses(args.lake, cold=not args.warm)
    return 0


if __name__ == "__main__":
    sys.exit(main())
