"""Every table of ``ss2d.duckdb`` that Python writes: its columns, types and key, declared once,
and the migrations that bring an older warehouse up to them.

This module owns the DDL; ``pipeline.warehouse.db.connect`` runs ``ensure`` on every connection that may
write, so a table exists (in its current shape) before any module reads or writes it. The
modules that write a table import its ``Table`` here and hold only the statements that fill it:

- ``manifest``, ``ingest_runs``, ``batches``: ``pipeline.ingest.manifest`` (the ingest flow)
- ``dim_snapshots``, ``dim_snapshot_games``: ``pipeline.snapshot.build``
- ``eval_metrics``: ``training.evaluate.store_metrics``
- ``model_decisions``: ``flows.retrain``

The SQL models (``sql/staging``, ``sql/intermediate``, the ``fct_windows`` view) are not declared
here: their SQL is their declaration, and ``pipeline.warehouse.refresh`` builds them (``fct_windows``
over the snapshots' files: ``pipeline.snapshot.view``).

Examples
--------
>>> print(BATCHES.ddl())
create table if not exists batches (
    batch_id varchar,
    batch_dir varchar not null,
    bound_at timestamp,
    flow_run_id varchar,
    primary key (batch_id)
);
>>> arrow_schema(EVAL_METRICS).field("lookback").type
DataType(int32)
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import duckdb
import pyarrow as pa

from pipeline.warehouse.sqlfiles import statement


@dataclass(frozen=True)
class Table:
    """A table: ``columns`` as (name, DuckDB type, ``not null`` where required) in table order,
    its primary ``key``, the module that ``writer`` writes it and what one row is (``doc``)."""

    name: str
    columns: tuple[tuple[str, str], ...]
    key: tuple[str, ...] = ()
    writer: str = ""
    doc: str = ""
    #: the columns that hold a path of a file inside the warehouse: stored relative to its root
    #: (``pipeline.paths.Warehouse.stored``), absolute ones of older versions migrated
    paths: tuple[str, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.columns)

    def ddl(self) -> str:
        cols = [f"{n} {t}" for n, t in self.columns]
        if self.key:
            cols.append(f"primary key ({', '.join(self.key)})")
        return f"create table if not exists {self.name} (\n    " + ",\n    ".join(cols) + "\n);"


MANIFEST = Table("manifest", (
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
    ("status", "varchar not null"),  # a pipeline.ingest.manifest.Status
    ("reason", "varchar"),
    ("message", "varchar"),
    ("parquet_path", "varchar"),
    ("parquet_bytes", "bigint"),
    ("parquet_crc32", "bigint"),
    ("mcap_path", "varchar"),
    ("mcap_bytes", "bigint"),
    ("mcap_crc32", "bigint"),
    ("mcap_messages", "bigint"),
    ("quarantine_path", "varchar"),
    ("duplicate_of", "varchar"),  # status duplicate: '<batch_id>/<source_name>' of the stored copy
    ("flow_run_id", "varchar"),
    ("first_seen_at", "timestamp"),
    ("updated_at", "timestamp"),
), key=("batch_id", "source_name"), writer="pipeline.ingest.manifest",
    doc="one row per input file and batch, written by the ingest flow",
    paths=("parquet_path", "mcap_path", "quarantine_path"))

#: one row per ingest flow run, so that a re-run knows which rows a killed run wrote
INGEST_RUNS = Table("ingest_runs", (
    ("flow_run_id", "varchar"),
    ("batch_id", "varchar not null"),
    ("batch_dir", "varchar"),  # the input directory (outside the warehouse): absolute, as resolved
    ("started_at", "timestamp"),
    ("finished_at", "timestamp"),  # NULL while running, or when the run was killed
    ("files_seen", "integer"),
    ("ingested", "integer"),
    ("unchanged", "integer"),
    ("replaced", "integer"),
    ("quarantined", "integer"),
    ("failed", "integer"),
    ("repaired", "integer"),
    ("duplicate", "integer"),
    ("skipped", "integer"),  # entries of the batch directory that are not read (see the report)
    ("rows", "bigint"),
    ("bytes_in", "bigint"),
    ("bytes_out", "bigint"),
    ("wall_s", "double"),
    ("report_json", "varchar"),
    ("kept", "integer"),  # stored games whose new version failed validation: the stored one kept
), key=("flow_run_id",), writer="pipeline.ingest.manifest",
    doc="one row per ingest flow run (finished_at NULL while it runs or when it was killed), its counts and report")

#: a batch id is bound to the directory it was first ingested from, so that another folder of
#: the same name (the default id) cannot replace the first folder's games
BATCHES = Table("batches", (
    ("batch_id", "varchar"),
    ("batch_dir", "varchar not null"),  # the input directory (outside the warehouse): absolute, resolved
    ("bound_at", "timestamp"),
    ("flow_run_id", "varchar"),  # the run that bound (or moved) it
), key=("batch_id",), writer="pipeline.ingest.manifest",
    doc="each batch id and the directory it is bound to: a batch id reused by another directory is refused")

DIM_SNAPSHOTS = Table("dim_snapshots", (
    ("snapshot_id", "varchar"),
    ("created_at", "timestamp"),
    ("path", "varchar"),  # relative to the root
    ("n_rows", "bigint"),
    ("n_games", "integer"),
    ("parameters", "json"),
), key=("snapshot_id",), writer="pipeline.snapshot.build", doc="one row per training snapshot built",
    paths=("path",))

DIM_SNAPSHOT_GAMES = Table("dim_snapshot_games", (
    ("snapshot_id", "varchar not null"),
    ("game_id", "varchar not null"),
    ("batch_id", "varchar not null"),
    ("sha256", "varchar"),
    ("source_name", "varchar"),
    ("observer_unum", "tinyint"),
    ("split", "varchar not null"),
    ("rows", "bigint not null"),
    ("row_start", "bigint not null"),
), key=("snapshot_id", "game_id"), writer="pipeline.snapshot.build",
    doc="the games of each snapshot with their frozen split and their first row in the feature array")

#: (the types an earlier version inferred from its Arrow table: old tables match them)
EVAL_METRICS = Table("eval_metrics", (
    ("eval_id", "varchar"),
    ("created_at", "varchar"),  # ISO 8601, UTC, seconds
    ("source_kind", "varchar"),
    ("source_id", "varchar"),
    ("snapshot_id", "varchar"),
    ("split", "varchar"),
    ("lookback", "integer"),
    ("method", "varchar"),
    ("method_kind", "varchar"),  # baseline | model
    ("run_id", "varchar"),
    ("scope", "varchar"),  # all | opp5
    ("slice", "varchar"),
    ("pos_count_bin", "varchar"),
    ("distance_bin", "varchar"),
    ("n", "bigint"),
    ("coverage", "double"),
    ("mean", "double"),  # metres
    ("median", "double"),
    ("p90", "double"),
), writer="training.evaluate",
    doc="one row per (evaluation, method, scope, slice, bin): position error statistics in metres, written by "
        "`ss2d evaluate` and the retrain flow")

MODEL_DECISIONS = Table("model_decisions", (
    ("decided_at", "timestamp"),
    ("flow_run_id", "varchar"),
    ("snapshot_id", "varchar"),
    ("challenger", "varchar"),
    ("champion_before", "varchar"),
    ("champion_after", "varchar"),
    ("promoted", "boolean"),
    ("reason", "varchar"),
    ("challenger_mean_pc_ge3", "double"),
    ("champion_mean_pc_ge3", "double"),
    ("eval_id", "varchar"),
    ("detail", "json"),
), writer="training.challenge", doc="one row per retrain decision: challenger against champion, promoted or not, why")

#: every table, in creation order
TABLES: tuple[Table, ...] = (MANIFEST, INGEST_RUNS, BATCHES, DIM_SNAPSHOTS, DIM_SNAPSHOT_GAMES, EVAL_METRICS,
                             MODEL_DECISIONS)
BY_NAME = {t.name: t for t in TABLES}

_ARROW = {"varchar": pa.string(), "integer": pa.int32(), "bigint": pa.int64(), "double": pa.float64(),
          "smallint": pa.int16(), "tinyint": pa.int8(), "boolean": pa.bool_(), "timestamp": pa.timestamp("us")}


def arrow_schema(table: Table) -> pa.Schema:
    """The Arrow schema of a table's rows (for writers that insert an Arrow table by name)."""
    return pa.schema([(n, _ARROW[t.split()[0]]) for n, t in table.columns])


def ddl(*tables: Table) -> str:
    return "\n".join(t.ddl() for t in tables)


def ensure(con) -> None:
    """Create the tables that are missing and migrate those an older version wrote (idempotent,
    cheap: run on every connection that may write)."""
    con.execute(ddl(*TABLES))
    migrate(con)


def rename_table(con, old: str, new: str) -> None:
    """Rename a table (the model runner keeps an old warehouse's derived rows under a new name:
    ``pipeline.warehouse``); DDL is written only here."""
    con.execute(f"alter table {old} rename to {new}")


def migrate(con) -> None:
    """Columns added since a table was created are added (NULL in old rows); batches ingested
    before batch ids were bound are bound to the directory of their latest run; absolute paths
    of files inside the warehouse become relative to its root (``migrate_paths``)."""
    have: dict[str, set[str]] = {}
    for table, column in con.execute("select table_name, column_name from information_schema.columns "
                                     "where table_schema = current_schema()").fetchall():
        have.setdefault(table, set()).add(column)
    for t in TABLES:
        for name, typ in t.columns:
            if t.name in have and name not in have[t.name]:
                con.execute(f"alter table {t.name} add column if not exists {name} {typ.replace(' not null', '')}")
    con.execute(statement("migrations/bind_batches_from_runs"))
    migrate_paths(con)


def migrate_paths(con) -> int:
    """Rewrite every absolute path of a ``Table.paths`` column (written by an older version) as the
    layout path it ends in (``pipeline.paths.layout_suffix``): relative to the root it was
    stored under - this warehouse's, or the original's when this one is a copy - so that it
    resolves under this root. Only the strings are read; never the files they name. A path
    that ends in no layout path is left as it is (readers then treat it as missing). Returns
    the number of values rewritten."""
    from pipeline.paths import layout_suffix

    changed = 0
    for t in TABLES:
        if not t.paths or not con.execute(f"select count(*) from {t.name} where " + " or ".join(
                f"starts_with({c}, '/')" for c in t.paths)).fetchone()[0]:
            continue  # the usual case: one cheap query per table on every writer's connection
        for column in t.paths:
            olds = [r[0] for r in con.execute(f"select distinct {column} from {t.name} "
                                              f"where starts_with({column}, '/')").fetchall()]
            pairs = [(old, new) for old in olds if (new := layout_suffix(old)) is not None]
            if not pairs:
                continue
            con.register("_relative_paths", pa.table({"old": [o for o, _ in pairs], "new": [n for _, n in pairs]}))
            try:
                changed += con.execute(f"update {t.name} set {column} = m.new from _relative_paths m "
                                       f"where {t.name}.{column} = m.old").fetchone()[0]
            finally:
                con.unregister("_relative_paths")
    return changed


#: a SQL string literal (``''`` escapes a quote)
_LITERAL = re.compile(r"'((?:[^']|'')*)'")
#: the views made over files (the lake's by ``pipeline.warehouse``, the snapshots' windows by
#: ``pipeline.snapshot.view``): the only ones whose stored SQL names paths (a test keeps this in
#: step with a refresh); a user's own view is never rewritten
FILE_VIEWS = ("stg_frames", "fct_windows")


def portable_views(con, *, temporary: bool = False) -> list[str]:
    """Views an older version created over absolute paths (``stg_frames``' lake glob,
    ``fct_windows``' window files) re-created over the same files relative to the root
    (``pipeline.warehouse.db`` sets ``file_search_path`` to it), so that a copy of the warehouse reads its
    own files, never the original's. ``temporary`` (a read-only connection): as temporary views
    of the same names, which shadow the stored ones for this connection. Returns their names."""
    from pipeline.paths import FRAMES_PATTERN, file_pattern, layout_suffix

    frames_glob = re.compile(r"^/(?:.*/)?(" + re.escape(FRAMES_PATTERN) + ")$")

    def relative(m: re.Match) -> str:
        value = m.group(1).replace("''", "'")
        if not value.startswith("/"):
            return m.group(0)
        if frames_glob.match(value):
            return f"'{FRAMES_PATTERN}'"
        suffix = layout_suffix(value)
        return m.group(0) if suffix is None else "'" + file_pattern(suffix).replace("'", "''") + "'"

    done = []
    for name, sql in con.execute("select view_name, sql from duckdb_views() where not internal and not temporary "
                                 "and schema_name = 'main'").fetchall():
        if name not in FILE_VIEWS:
            continue
        new = _LITERAL.sub(relative, sql)
        if new == sql or not new.startswith("CREATE VIEW "):
            continue
        kind = "CREATE OR REPLACE TEMP VIEW " if temporary else "CREATE OR REPLACE VIEW "
        try:
            con.execute(kind + new[len("CREATE VIEW "):])
        except duckdb.Error:
            # its files are not under this root (none left, say): never the old paths; the
            # next refresh (``ss2d sql``, a snapshot build) makes the view again
            if temporary:
                # (a filter, so that no query of it, count(*) included, skips the error)
                con.execute(f"create or replace temp view {name} as select * from range(1) where error("
                            f"'view {name} is out of date: refresh it with ss2d sql (without --no-refresh)') is null")
            else:
                con.execute(f"drop view {name}")
        done.append(name)
    return done


def absolute_view(con, name: str, root) -> bool:
    """A temporary view ``name`` (it shadows the stored one on this connection) that is the view
    (the connection's temporary one if any, else the stored one) with each relative file pattern
    under ``root`` made absolute: what a confined
    connection reads (``pipeline.warehouse.confined_views``). A pattern that matches no file (a
    snapshot deleted by hand, say) gives a view that says to refresh. False when the stored view
    names no file (it needs no shadow) or is not there."""
    from pathlib import Path

    # the connection's own view first (``portable_views``' relative one over an older stored view)
    row = con.execute("select sql from duckdb_views() where not internal and schema_name = 'main' "
                      "and view_name = ? order by temporary desc limit 1", [name]).fetchone()
    head = next((h for h in ("CREATE TEMP VIEW ", "CREATE VIEW ") if row and row[0].startswith(h)), None)
    if head is None:
        return False
    root = Path(root).absolute()
    found, gone = [], []

    def absolute(m: re.Match) -> str:
        value = m.group(1).replace("''", "'")
        if value.startswith("/") or "/" not in value:
            return m.group(0)
        found.append(value)
        if next(root.glob(value), None) is None:
            gone.append(value)
        return "'" + str(root / value).replace("'", "''") + "'"

    new = _LITERAL.sub(absolute, row[0])
    if not found:
        return False
    if gone:
        con.execute(f"create or replace temp view {name} as select * from range(1) where error("
                    f"'view {name} is out of date ({gone[0]} is gone): refresh it with ss2d sql "
                    "(without --no-refresh)') is null")
    else:
        con.execute("CREATE OR REPLACE TEMP VIEW " + new[len(head):])
    return True
