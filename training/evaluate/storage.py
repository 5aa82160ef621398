"""The ``eval_metrics`` rows of an evaluation in the warehouse database: one row per (evaluation,
method, scope, slice, bin), the table declared in ``pipeline.warehouse.tables``."""

from __future__ import annotations

import datetime as dt

import pyarrow as pa

from pipeline.paths import Warehouse
from pipeline.warehouse import tables
from training.evaluate.scoring import EvalResult

#: the warehouse table of the metrics, and its rows' schema (declared in ``pipeline.warehouse.tables``)
TABLE = tables.EVAL_METRICS.name
METRICS_SCHEMA = tables.arrow_schema(tables.EVAL_METRICS)


def metrics_table(result: EvalResult) -> pa.Table:
    """The evaluation's metrics as ``eval_metrics`` rows (stamped now)."""
    created = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    kinds = {m.name: (m.kind, m.run_id) for m in result.methods}
    recs = [{"eval_id": result.eval_id, "created_at": created, "source_kind": result.source_kind,
             "source_id": result.source_id, "snapshot_id": result.snapshot_id, "split": result.split,
             "lookback": result.lookback, "method_kind": kinds.get(r["method"], ("baseline", None))[0],
             "run_id": kinds.get(r["method"], (None, None))[1], **r} for r in result.metrics]
    return pa.Table.from_pylist(recs, schema=METRICS_SCHEMA)


def store_metrics(result: EvalResult, wh: Warehouse) -> int:
    """Append the metrics to ``eval_metrics`` in the warehouse database (created if missing); returns rows.
    A busy database (another process writing) is waited for (``pipeline.warehouse.db.connect``)."""
    from pipeline.warehouse import db

    t = metrics_table(result)
    con = db.connect(wh)  # creates the table (pipeline.warehouse.tables.EVAL_METRICS)
    try:
        con.register("new_metrics", t)
        con.execute(f"insert into {TABLE} by name select * from new_metrics")
        return t.num_rows
    finally:
        con.close()


def read_metrics(wh: Warehouse, eval_id: str | None = None) -> pa.Table:
    from pipeline.warehouse import db

    con = db.connect(wh, read_only=True, copy_when_busy=True)
    try:
        q = f"select * from {TABLE}" + (" where eval_id = ?" if eval_id else "")
        return con.execute(q, [eval_id] if eval_id else []).to_arrow_table()
    finally:
        con.close()
