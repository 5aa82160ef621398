"""The ingest manifest: one row per input file, in the embedded DuckDB warehouse.

Only the flow process writes here (workers return small dicts). Columns are declared once
in ``MANIFEST_COLUMNS``; the DDL derives from them.
"""

from __future__ import annotations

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
    ("status", "varchar not null"),  # ingested | unchanged | replaced | quarantined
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
