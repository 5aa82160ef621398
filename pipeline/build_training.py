"""The build-training job as plain Python: check the warehouse, build a snapshot, summarize it.

The ``build-training`` Prefect flow (``flows/build_training.py``) runs each step as a task and
``ss2d build-training --no-flow`` calls them in a row, so that both refuse a lake that breaks
the ``sql/tests`` assertions and both print the same summary.
"""

from __future__ import annotations

from pathlib import Path

from pipeline import warehouse as W
from pipeline.paths import Warehouse
from pipeline.snapshot import SPLITS
from pipeline.snapshot_build import BuildResult


def check_warehouse(warehouse_root: Warehouse | str | Path | None) -> list[dict]:
    """Refresh the SQL layers and run the ``sql/tests`` assertions; their names and times, or
    a ``ValueError`` naming each failed one with a sample of its rows."""
    wh = W.as_warehouse(warehouse_root)
    con = W.connect(wh)
    try:
        W.refresh(con, wh, analysis=False)
        results = W.run_sql_tests(con)
    finally:
        con.close()
    failed = [r for r in results if not r.ok]
    if failed:
        raise ValueError("warehouse assertions failed: " + "; ".join(
            f"{r.name}: {r.failures} rows, e.g. {r.sample[:2]}" for r in failed))
    return [{"test": r.name, "seconds": round(r.seconds, 3)} for r in results]


def summary(res: BuildResult) -> dict:
    """What a build made: the snapshot's id and path, rows, games and windows per split, times, sizes."""
    m = res.manifest
    return {"snapshot_id": m.snapshot_id, "path": str(res.path), "n_rows": m.n_rows,
            "games": {s: len(m.games_in(s)) for s in SPLITS},
            "windows": m.windows, "seconds": {k: round(v, 2) for k, v in res.seconds.items()}, "bytes": res.bytes}
