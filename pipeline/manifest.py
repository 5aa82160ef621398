"""The ingest manifest: one row per input file, in the embedded DuckDB warehouse.

Only the flow process writes here (workers return small dicts). The tables (``manifest``,
``ingest_runs``, ``batches``) are declared in ``pipeline.tables`` and created by
``pipeline.db.connect``; this module holds what is written to them and read back.
"""

from __future__ import annotations

import datetime as dt

from pipeline import tables
from pipeline.errors import UsageError
from pipeline.sqlfiles import statement

#: (name, DuckDB type) in table order (declared in ``pipeline.tables``).
MANIFEST_COLUMNS = tables.MANIFEST.columns
MANIFEST_TABLE = tables.MANIFEST.name
#: ``repaired``: same bytes as before, but an output was missing or damaged and was rewritten.
#: ``duplicate``: the same content (sha256) as a file stored before (``duplicate_of``); not stored again.
#: ``kept``: the file's new version failed validation, so the stored version stays (its sha256, rows
#: and outputs); the rejected bytes are quarantined beside it (``quarantine_path``, ``reason``,
#: ``message``). A stored game is replaced only by a version that passes validation.
STATUSES = ("ingested", "unchanged", "replaced", "repaired", "kept", "quarantined", "duplicate")
#: The statuses of a file whose game is in the lake (``sql/staging/stg_games.sql`` lists the same).
STORED_STATUSES = ("ingested", "unchanged", "replaced", "repaired", "kept")
#: the stored statuses of a run that wrote the file's outputs (not ``unchanged``, not ``kept``)
WRITTEN_STATUSES = tuple(s for s in STORED_STATUSES if s not in ("unchanged", "kept"))
MANIFEST_KEY = tables.MANIFEST.key


# ----------------------------------------------------------------------------------------
# Runs: one row per ingest flow run, so that a re-run knows which rows a killed run wrote.

RUNS_TABLE = tables.INGEST_RUNS.name
RUNS_COLUMNS = tables.INGEST_RUNS.columns
#: ``failed``: an IO error that persisted after retries; the row holds no sha256, so the next
#: run tries the file again.
ALL_STATUSES = STATUSES + ("failed",)
MANIFEST_NAMES = tables.MANIFEST.names


# ----------------------------------------------------------------------------------------
# Batches: a batch id is bound to the directory it was first ingested from, so that another
# folder of the same name (the default id) cannot replace the first folder's games.

BATCHES_TABLE = tables.BATCHES.name


class BatchDirConflict(UsageError):
    """A batch id already bound to another directory, and no ``replace_batch`` (a user's mistake:
    one line, exit code 2, wherever it is raised)."""

    def __init__(self, batch_id: str, bound_dir: str, batch_dir: str):
        self.batch_id, self.bound_dir, self.batch_dir = batch_id, bound_dir, batch_dir
        super().__init__(
            f"batch id {batch_id!r} belongs to {bound_dir} (first ingested from there), not to {batch_dir}",
            fix=f"give this directory its own id with --batch-id NAME, or pass --replace-batch to move batch "
                f"{batch_id!r} to {batch_dir} (its games from {bound_dir} that {batch_dir} lacks are then removed)")


def stored_copies(con, shas: list[str], *, batch_id: str, exclude_names: list[str]) -> dict[str, dict]:
    """For each of ``shas``, the first stored copy in the warehouse outside this run's files
    (``exclude_names`` of batch ``batch_id``): ``sha256 -> {"key", "parquet_path", "mcap_path"}``,
    the earliest ``first_seen_at`` winning (then batch id, file name)."""
    if not shas:
        return {}
    rows = con.execute(statement("manifest/stored_copies"),
                       [shas, list(STORED_STATUSES), batch_id, exclude_names]).fetchall()
    out: dict[str, dict] = {}
    for sha, b, name in rows:
        out.setdefault(sha, {"key": f"{b}/{name}"})
    return out


def is_stored(con, key: str) -> bool:
    """Whether ``'<batch_id>/<source_name>'`` is a stored file of the manifest."""
    b, _, name = key.partition("/")
    return con.execute(f"select count(*) from {MANIFEST_TABLE} where batch_id = ? and source_name = ? and "
                       f"list_contains(?, status)", [b, name, list(STORED_STATUSES)]).fetchone()[0] > 0


def bound_dir(con, batch_id: str) -> str | None:
    row = con.execute(f"select batch_dir from {BATCHES_TABLE} where batch_id = ?", [batch_id]).fetchone()
    return row[0] if row else None


def check_batch_dir(con, batch_id: str, batch_dir: str, *, replace: bool = False) -> str | None:
    """Raise ``BatchDirConflict`` when ``batch_id`` is bound to a directory other than
    ``batch_dir`` and ``replace`` is not set; returns the directory it is bound to (or None)."""
    bound = bound_dir(con, batch_id)
    if bound is not None and bound != str(batch_dir) and not replace:
        raise BatchDirConflict(batch_id, bound, str(batch_dir))
    return bound


def bind_batch(con, batch_id: str, batch_dir: str, flow_run_id: str, *, replace: bool = False) -> str | None:
    """Bind ``batch_id`` to ``batch_dir`` (first ingest), or move it there (``replace``).
    Returns the directory it was bound to before when that differs (a move), else None."""
    bound = check_batch_dir(con, batch_id, batch_dir, replace=replace)
    if bound == str(batch_dir):
        return None
    now = dt.datetime.now(dt.timezone.utc).replace(tzinfo=None)
    con.execute(f"insert or replace into {BATCHES_TABLE} values (?, ?, ?, ?)",
                [batch_id, str(batch_dir), now, flow_run_id])
    return bound


def drop_missing(con, batch_id: str, names: list[str]) -> list[str]:
    """Delete the manifest rows of batch ``batch_id`` whose file is not in ``names`` (a batch
    moved to another directory); the flow's sweep then removes their outputs."""
    gone = [r[0] for r in con.execute(f"select source_name from {MANIFEST_TABLE} where batch_id = ? and "
                                      f"not list_contains(?, source_name) order by source_name",
                                      [batch_id, names]).fetchall()]
    if gone:
        con.execute(f"delete from {MANIFEST_TABLE} where batch_id = ? and list_contains(?, source_name)",
                    [batch_id, gone])
    return gone


def read_batch(con, batch_id: str) -> dict[str, dict]:
    """The manifest rows of one batch, by file name."""
    cur = con.execute(f"select * from {MANIFEST_TABLE} where batch_id = ?", [batch_id])
    names = [d[0] for d in cur.description]
    return {r[names.index("source_name")]: dict(zip(names, r)) for r in cur.fetchall()}


def unfinished_runs(con, batch_id: str, *, exclude: str | None = None) -> set[str]:
    rows = con.execute(f"select flow_run_id from {RUNS_TABLE} where batch_id = ? and finished_at is null",
                       [batch_id]).fetchall()
    return {r[0] for r in rows if r[0] != exclude}


#: Value ranges of the manifest's integer types (DuckDB's).
INT_RANGES = {"tinyint": (-2 ** 7, 2 ** 7 - 1), "smallint": (-2 ** 15, 2 ** 15 - 1),
              "integer": (-2 ** 31, 2 ** 31 - 1), "bigint": (-2 ** 63, 2 ** 63 - 1)}


def row_problem(row: dict) -> str | None:
    """Why the manifest could not store ``row`` (a value outside its column's type), or None.
    Checked before every write, so that one file's values can never fail a flush."""
    for name, typ in MANIFEST_COLUMNS:
        v = row.get(name)
        base = typ.split()[0]
        if v is None:
            if "not null" in typ:
                return f"column {name} is required"
            continue
        if base in INT_RANGES:
            lo, hi = INT_RANGES[base]
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                return f"column {name} ({base}, {lo}..{hi}) cannot hold {v!r}"
        elif base == "varchar" and not isinstance(v, str):
            return f"column {name} (varchar) cannot hold {type(v).__name__} {v!r}"
        elif base == "varchar" and not _utf8(v):
            return f"column {name} (varchar) cannot hold text that is not UTF-8: {_escaped(v)!r}"
        elif base == "timestamp" and not isinstance(v, dt.datetime):
            try:
                dt.datetime.fromisoformat(str(v))
            except ValueError:
                return f"column {name} (timestamp) cannot hold {v!r}"
    return None


def _utf8(v: str) -> bool:
    try:
        v.encode("utf-8")
        return True
    except UnicodeEncodeError:
        return False


def _escaped(v):
    from pipeline.batchdir import escaped

    return escaped(v) if isinstance(v, str) else v


def failed_row(row: dict, problem: str) -> dict:
    """The row stored for a file whose own row could not be: ``failed``, no sha256 (the next
    run tries the file again), the problem in the message (names escaped where not UTF-8)."""
    name = _escaped(row.get("source_name"))
    return {"batch_id": _escaped(row.get("batch_id")), "source_name": name, "status": "failed",
            "reason": None, "flow_run_id": row.get("flow_run_id") if isinstance(row.get("flow_run_id"), str) else None,
            "message": f"{name}: manifest row rejected: {problem}"}


def upsert(con, rows: list[dict], *, now: dt.datetime | None = None) -> list[dict]:
    """Insert or replace manifest rows (key: batch_id, source_name), keeping ``first_seen_at``.

    A row whose values its columns cannot hold (``row_problem``) is stored as ``failed_row``
    instead, and should the set-based write fail anyway each row is written alone, so that one
    row never rolls back the others. Returns the rows stored as failed that way."""
    if not rows:
        return []
    rejected = []
    checked = []
    for r in rows:
        problem = row_problem(r)
        if problem is not None:
            r = failed_row(r, problem)
            rejected.append(r)
        checked.append(r)
    try:
        _upsert(con, checked, now=now)
    except Exception:  # noqa: BLE001 - isolate the row: one at a time
        for r in checked:
            try:
                _upsert(con, [r], now=now)
            except Exception as exc:  # noqa: BLE001
                bad = failed_row(r, f"{type(exc).__name__}: {exc}")
                _upsert(con, [bad], now=now)
                rejected.append(bad)
    return rejected


def _upsert(con, rows: list[dict], *, now: dt.datetime | None = None) -> None:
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
    values = {"finished_at": now, "files_seen": report["files_seen"],
              **{s: c.get(s, 0) for s in ("ingested", "unchanged", "replaced", "quarantined", "failed", "repaired",
                                          "duplicate", "kept")},
              "skipped": len(report.get("skipped") or []), "rows": report["rows"], "bytes_in": report["bytes_in"],
              "bytes_out": report["bytes_out"], "wall_s": report["wall_s"],
              "report_json": json.dumps(report, default=str)}
    sets = ", ".join(f"{n} = ?" for n in values)
    con.execute(f"update {RUNS_TABLE} set {sets} where flow_run_id = ?", [*values.values(), flow_run_id])


def stored_game(con, game_id: str) -> list[dict]:
    """The stored files of game ``game_id`` (usually one; a game in several batches, one per
    batch): ``{"batch_id", "source_name", "mcap_path"}``, by batch id."""
    rows = con.execute(f"select batch_id, source_name, mcap_path from {MANIFEST_TABLE} where game_id = ? and "
                       f"list_contains(?, status) order by batch_id", [game_id, list(STORED_STATUSES)]).fetchall()
    return [{"batch_id": b, "source_name": s, "mcap_path": m} for b, s, m in rows]


def stored_game_count(con, batches: list[str] | None = None) -> int:
    """Distinct games stored (``STORED_STATUSES``) in the warehouse, or in ``batches``; 0 for a
    database no ingest has written to yet."""
    import duckdb

    where = "list_contains(?, status)" + (" and list_contains(?, batch_id)" if batches is not None else "")
    args = [list(STORED_STATUSES)] + ([list(batches)] if batches is not None else [])
    try:
        row = con.execute(f"select count(distinct game_id) from {MANIFEST_TABLE} where {where}", args).fetchone()
    except duckdb.CatalogException:
        return 0
    return int(row[0])
