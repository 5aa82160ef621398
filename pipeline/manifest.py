"""The ingest manifest: one row per input file, in the embedded DuckDB warehouse.

Only the flow process writes here (workers return small dicts). Columns are declared once
in ``MANIFEST_COLUMNS``; the DDL derives from them.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

#: (name, DuckDB type) in table order.
MANIFEST_COLUMNS: tuple[tuple[str, str], ...] = (
    ("batch_id", "varchar not null"),
    ("source_name", "varchar not null"),
    ("game_id", "varchar"),
    ("sha256", "varchar"),
    ("bytes", "bigint"),
    ("layout", "varchar"),
    ("rows", "bigint"),
    ("cycle_min", "integer"),
    ("cycle_max", "integer"),
    ("observer_unum", "tinyint"),
    ("kickoff_time", "timestamp"),
    ("server_port", "integer"),
    ("status", "varchar not null"),  # ingested | unchanged | replaced | quarantined | failed
    ("reason", "varchar"),
    ("message", "varchar"),
    ("parquet_path", "varchar"),
    ("parquet_bytes", "bigint"),
    ("mcap_path", "varchar"),
    ("mcap_bytes", "bigint"),
    ("mcap_messages", "bigint"),
    ("quarantine_path", "varchar"),
    ("flow_run_id", "varchar"),
    ("first_seen_at", "timestamp"),
    ("updated_at", "timestamp"),
)
MANIFEST_TABLE = "manifest"
STATUSES = ("ingested", "unchanged", "replaced", "quarantined")
MANIFEST_KEY = ("batch_id", "source_name")


def manifest_ddl() -> str:
    cols = ",\n    ".join(f"{n} {t}" for n, t in MANIFEST_COLUMNS)
    key = ", ".join(MANIFEST_KEY)
    return f"create table if not exists {MANIFEST_TABLE} (\n    {cols},\n    primary key ({key})\n);"


# ----------------------------------------------------------------------------------------
# Runs: one row per ingest flow run, so that a re-run knows which rows a killed run wrote.

RUNS_TABLE = "ingest_runs"
RUNS_COLUMNS: tuple[tuple[str, str], ...] = (
    ("flow_run_id", "varchar primary key"),
    ("batch_id", "varchar not null"),
    ("batch_dir", "varchar"),
    ("started_at", "timestamp"),
    ("finished_at", "timestamp"),  # NULL while running, or when the run was killed
    ("files_seen", "integer"),
    ("ingested", "integer"),
    ("unchanged", "integer"),
    ("replaced", "integer"),
    ("quarantined", "integer"),
    ("failed", "integer"),
    ("rows", "bigint"),
    ("bytes_in", "bigint"),
    ("bytes_out", "bigint"),
    ("wall_s", "double"),
    ("report_json", "varchar"),
)
#: ``failed``: an IO error that persisted after retries; the row holds no sha256, so the next
#: run tries the file again.
ALL_STATUSES = STATUSES + ("failed",)
MANIFEST_NAMES = tuple(n for n, _ in MANIFEST_COLUMNS)


def runs_ddl() -> str:
    cols = ",\n    ".join(f"{n} {t}" for n, t in RUNS_COLUMNS)
    return f"create table if not exists {RUNS_TABLE} (\n    {cols}\n);"


def connect(database: str | Path):
    """Open the warehouse database (creating the manifest tables). Only the flow process calls this."""
    from pipeline import db

    con = db.connect(database)
    con.execute(manifest_ddl())
    con.execute(runs_ddl())
    return con


def read_batch(con, batch_id: str) -> dict[str, dict]:
    """The manifest rows of one batch, by file name."""
    cur = con.execute(f"select * from {MANIFEST_TABLE} where batch_id = ?", [batch_id])
    names = [d[0] for d in cur.description]
    return {r[names.index("source_name")]: dict(zip(names, r)) for r in cur.fetchall()}


def unfinished_runs(con, batch_id: str, *, exclude: str | None = None) -> set[str]:
    rows = con.execute(f"select flow_run_id from {RUNS_TABLE} where batch_id = ? and finished_at is null",
                       [batch_id]).fetchall()
    return {r[0] for r in rows if r[0] != exclude}


def upsert(con, rows: list[dict], *, now: dt.datetime | None = None) -> None:
    """Insert or replace manifest rows (key: batch_id, source_name), keeping ``first_seen_at``."""
    if not rows:
        return
    now = now or dt.datetime.now(dt.timezone.utc).replace(tzinfo=None)
    keys = [(r["batch_id"], r["source_name"]) for r in rows]
    first = {}
    for b in {k[0] for k in keys}:
        names = [k[1] for k in keys if k[0] == b]
        for name, seen in con.execute(f"select source_name, first_seen_at from {MANIFEST_TABLE} "
                                      f"where batch_id = ? and list_contains(?, source_name)", [b, names]).fetchall():
            first[(b, name)] = seen
    values = []
    for r, k in zip(rows, keys):
        row = {n: r.get(n) for n in MANIFEST_NAMES}
        row["first_seen_at"] = first.get(k) or now
        row["updated_at"] = now
        if isinstance(row.get("kickoff_time"), str):
            row["kickoff_time"] = dt.datetime.fromisoformat(row["kickoff_time"])
        values.append(row)
    # one set-based statement over an Arrow table: executemany costs ~5 ms of CPU per row
    import pyarrow as pa

    batch = pa.Table.from_pylist(values)
    cols = ", ".join(MANIFEST_NAMES)
    con.register("_manifest_upsert", batch)
    con.execute("begin")
    try:
        con.execute(f"insert or replace into {MANIFEST_TABLE} ({cols}) select {cols} from _manifest_upsert")
        con.execute("commit")
    except Exception:
        con.execute("rollback")
        raise
    finally:
        con.unregister("_manifest_upsert")


def start_run(con, flow_run_id: str, batch_id: str, batch_dir: str) -> None:
    now = dt.datetime.now(dt.timezone.utc).replace(tzinfo=None)
    con.execute(f"insert or replace into {RUNS_TABLE} (flow_run_id, batch_id, batch_dir, started_at) "
                f"values (?, ?, ?, ?)", [flow_run_id, batch_id, batch_dir, now])


def finish_run(con, flow_run_id: str, report: dict) -> None:
    """Mark a run complete with its counts (``report`` as built by the ingest flow)."""
    import json

    now = dt.datetime.now(dt.timezone.utc).replace(tzinfo=None)
    c = report["counts"]
    con.execute(f"update {RUNS_TABLE} set finished_at = ?, files_seen = ?, ingested = ?, unchanged = ?, "
                f"replaced = ?, quarantined = ?, failed = ?, rows = ?, bytes_in = ?, bytes_out = ?, wall_s = ?, "
                f"report_json = ? where flow_run_id = ?",
                [now, report["files_seen"], c.get("ingested", 0), c.get("unchanged", 0), c.get("replaced", 0),
                 c.get("quarantined", 0), c.get("failed", 0), report["rows"], report["bytes_in"],
                 report["bytes_out"], report["wall_s"], json.dumps(report, default=str), flow_run_id])
