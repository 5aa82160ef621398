"""The ingest manifest: one row per input file, in the embedded DuckDB warehouse.

Only the flow process writes here (workers return their rows). The tables (``manifest``,
``ingest_runs``, ``batches``) are declared in ``pipeline.warehouse.tables`` and created by
``pipeline.warehouse.db.connect``; this module holds the record of one row (``ManifestRow``, its
``Status``, the named groups of its fields) and what is written to the tables and read back,
each statement a file under ``sql/manifest/``. (Over 400 lines because the record, the checks
of its values and the statements over its tables are one contract: ``pipeline.warehouse.tables``'
declaration of the three tables is its only other half.)

Examples
--------
>>> row = ManifestRow(batch_id="b", source_name="x.csv", status=Status.INGESTED)
>>> row.status in STORED_STATUSES, row["source_name"], str(row.status)
(True, 'x.csv', 'ingested')
"""

from __future__ import annotations

import datetime as dt
import enum
import json
from collections.abc import Mapping
from dataclasses import dataclass

from pipeline.warehouse import tables
from pipeline.errors import UsageError
from pipeline.warehouse.sqlfiles import statement

#: (name, DuckDB type) in table order (declared in ``pipeline.warehouse.tables``).
MANIFEST_COLUMNS = tables.MANIFEST.columns
MANIFEST_TABLE = tables.MANIFEST.name
MANIFEST_NAMES = tables.MANIFEST.names
RUNS_TABLE = tables.INGEST_RUNS.name
BATCHES_TABLE = tables.BATCHES.name


class Status(enum.StrEnum):
    """The status of a manifest row: the value stored in ``manifest.status`` (a ``str``, so the
    stored text is the member's value), a key of the report's counts and an ``ingest_runs``
    count column. In the order of the report's counts."""

    INGESTED = "ingested"
    UNCHANGED = "unchanged"
    REPLACED = "replaced"
    #: same bytes as before, but an output was missing or damaged and was rewritten
    REPAIRED = "repaired"
    #: the file's new version failed validation, so the stored version stays (its sha256, rows and
    #: outputs); the rejected bytes are quarantined beside it (``quarantine_path``, ``reason``,
    #: ``message``). A stored game is replaced only by a version that passes validation.
    KEPT = "kept"
    QUARANTINED = "quarantined"
    #: the same content (sha256) as a file stored before (``duplicate_of``); not stored again
    DUPLICATE = "duplicate"
    #: an IO error that persisted after retries; the row holds no sha256, so the next run tries
    #: the file again
    FAILED = "failed"


#: every status, in the report's order
ALL_STATUSES: tuple[Status, ...] = tuple(Status)
#: The statuses of a file whose game is in the lake (``sql/staging/stg_games.sql`` lists the
#: same; a test checks it).
STORED_STATUSES = (Status.INGESTED, Status.UNCHANGED, Status.REPLACED, Status.REPAIRED, Status.KEPT)
#: the stored statuses of a run that wrote the file's outputs (not ``unchanged``, not ``kept``)
WRITTEN_STATUSES = (Status.INGESTED, Status.REPLACED, Status.REPAIRED)
#: statuses of a file whose bytes (this version) were rejected: counted by reason, listed in the
#: report (``kept``: a new version of a stored game failed validation; the stored one stays)
REJECTED_STATUSES = (Status.QUARANTINED, Status.FAILED, Status.KEPT)
#: the statuses of a row that stands for content in the lake: its own copy, or a duplicate's
LIVE_STATUSES = (Status.DUPLICATE, *STORED_STATUSES)

# Named groups of the row's fields (a test checks each is made of the table's columns).
#: what a file's parse says of its game
GAME_FIELDS = ("game_id", "layout", "rows", "cycle_min", "cycle_max", "observer_unum", "kickoff_time", "server_port")
#: the file's bytes
CONTENT_FIELDS = ("sha256", "bytes")
#: why a file was rejected (or, for a duplicate, what it duplicates)
VERDICT_FIELDS = ("reason", "message")
PARQUET_FIELDS = ("parquet_path", "parquet_bytes", "parquet_crc32")
MCAP_FIELDS = ("mcap_path", "mcap_bytes", "mcap_crc32", "mcap_messages")
#: a stored game's outputs in the lake and the archive
OUTPUT_FIELDS = PARQUET_FIELDS + MCAP_FIELDS
#: what a row keeps of a stored version it does not change (with its content fields)
STORED_FIELDS = GAME_FIELDS + OUTPUT_FIELDS
#: the columns that name a file of the warehouse (relative to its root)
PATH_FIELDS = tables.MANIFEST.paths


@dataclass(slots=True, kw_only=True)
class ManifestRow(Mapping):
    """One row of the ``manifest`` table: its columns in table order (``pipeline.warehouse.tables.MANIFEST``;
    a test checks the two agree). ``first_seen_at`` and ``updated_at`` are set by ``upsert``.

    The code reads and sets the fields as attributes; the row is also a read-only mapping of its
    fields by name (``row["status"]``, ``row.items()``), for code that takes the columns as data
    (reports, benches, tests)."""

    batch_id: str
    source_name: str
    game_id: str | None = None
    sha256: str | None = None
    bytes: int | None = None
    layout: str | None = None
    rows: int | None = None
    cycle_min: int | None = None
    cycle_max: int | None = None
    observer_unum: int | None = None
    kickoff_time: dt.datetime | str | None = None
    server_port: int | None = None
    status: Status
    reason: str | None = None
    message: str | None = None
    parquet_path: str | None = None
    parquet_bytes: int | None = None
    parquet_crc32: int | None = None
    mcap_path: str | None = None
    mcap_bytes: int | None = None
    mcap_crc32: int | None = None
    mcap_messages: int | None = None
    quarantine_path: str | None = None
    #: status duplicate: ``'<batch_id>/<source_name>'`` of the stored copy
    duplicate_of: str | None = None
    flow_run_id: str | None = None
    first_seen_at: dt.datetime | None = None
    updated_at: dt.datetime | None = None

    def __getitem__(self, name: str):
        if name not in self.__dataclass_fields__:
            raise KeyError(name)
        return getattr(self, name)

    def __iter__(self):
        return iter(self.__dataclass_fields__)

    def __len__(self) -> int:
        return len(self.__dataclass_fields__)

    def __or__(self, other: Mapping) -> dict:
        """A dict of the fields, ``other``'s values over them (as ``dict | dict``)."""
        return {**self, **other}

    def __ror__(self, other: Mapping) -> dict:
        return {**other, **self}

    def update(self, **changes) -> None:
        """Set fields by name (a name that is not a field raises ``AttributeError``)."""
        for name, value in changes.items():
            if name not in self.__dataclass_fields__:
                raise AttributeError(f"{type(self).__name__} has no field {name!r}")
            setattr(self, name, value)

    def fields(self, names) -> dict:
        """``{name: value}`` of the fields ``names`` (a group of this module)."""
        return {n: getattr(self, n) for n in names}

    @property
    def key(self) -> str:
        """``'<batch_id>/<source_name>'``, as ``duplicate_of`` names a stored copy."""
        return f"{self.batch_id}/{self.source_name}"

    def paths(self) -> list[str]:
        """The warehouse files this row references (relative to the root)."""
        return [p for p in (getattr(self, n) for n in PATH_FIELDS) if p]

    def columns(self) -> dict:
        """The row's columns as stored: ``{column: value}`` in table order, the status as plain text."""
        out = {n: getattr(self, n) for n in MANIFEST_NAMES}
        if out["status"] is not None:
            out["status"] = str(out["status"])
        return out

    @classmethod
    def of(cls, row: ManifestRow | Mapping) -> ManifestRow:
        """``row`` as a ``ManifestRow``: itself, or the manifest columns of a mapping (a row read
        from SQL, a caller's dict; other keys are left out)."""
        if isinstance(row, ManifestRow):
            return row
        return cls(**{n: row.get(n) for n in MANIFEST_NAMES})

    def __post_init__(self):
        if isinstance(self.status, str) and not isinstance(self.status, Status) and self.status in _BY_VALUE:
            self.status = Status(self.status)


_BY_VALUE = {s.value for s in Status}


def _values(statuses) -> list[str]:
    """Statuses as query parameters (plain text)."""
    return [str(s) for s in statuses]


class BatchDirConflict(UsageError):
    """A batch id already bound to another directory, and no ``replace_batch`` (a user's mistake:
    one line, exit code 2, wherever it is raised)."""

    def __init__(self, batch_id: str, bound_dir: str, batch_dir: str):
        self.batch_id, self.bound_dir, self.batch_dir = batch_id, bound_dir, batch_dir
        super().__init__(
            f"batch id {batch_id!r} belongs to {bound_dir} (first ingested from there), not to {batch_dir}",
            fix=f"give this directory its own id with --batch-id NAME, or pass --replace-batch to move batch "
                f"{batch_id!r} to {batch_dir} (its games from {bound_dir} that {batch_dir} lacks are then removed)")


def stored_copies(con, shas: list[str], *, batch_id: str, exclude_names: list[str]) -> dict[str, str]:
    """For each of ``shas``, the first stored copy in the warehouse outside this run's files
    (``exclude_names`` of batch ``batch_id``): ``sha256 -> '<batch_id>/<source_name>'``, the
    earliest ``first_seen_at`` winning (then batch id, file name)."""
    if not shas:
        return {}
    rows = con.execute(statement("manifest/stored_copies"),
                       [shas, _values(STORED_STATUSES), batch_id, exclude_names]).fetchall()
    return {sha: f"{b}/{name}" for sha, b, name in rows}


def is_stored(con, key: str) -> bool:
    """Whether ``'<batch_id>/<source_name>'`` is a stored file of the manifest."""
    b, _, name = key.partition("/")
    return con.execute(statement("manifest/is_stored"), [b, name, _values(STORED_STATUSES)]).fetchone()[0] > 0


def bound_dir(con, batch_id: str) -> str | None:
    row = con.execute(statement("manifest/bound_dir"), [batch_id]).fetchone()
    return row[0] if row else None


def check_batch_dir(con, batch_id: str, batch_dir: str, *, replace: bool = False) -> str | None:
    """Raise ``BatchDirConflict`` when ``batch_id`` is bound to a directory other than
    ``batch_dir`` and ``replace`` is not set; returns the directory it is bound to (or None)."""
    bound = bound_dir(con, batch_id)
    if bound is not None and bound != str(batch_dir) and not replace:
        raise BatchDirConflict(batch_id, bound, str(batch_dir))
    return bound


def _now() -> dt.datetime:
    return dt.datetime.now(dt.timezone.utc).replace(tzinfo=None)


def bind_batch(con, batch_id: str, batch_dir: str, flow_run_id: str, *, replace: bool = False) -> str | None:
    """Bind ``batch_id`` to ``batch_dir`` (first ingest), or move it there (``replace``).
    Returns the directory it was bound to before when that differs (a move), else None."""
    bound = check_batch_dir(con, batch_id, batch_dir, replace=replace)
    if bound == str(batch_dir):
        return None
    con.execute(statement("manifest/bind_batch"), [batch_id, str(batch_dir), _now(), flow_run_id])
    return bound


def drop_missing(con, batch_id: str, names: list[str]) -> list[str]:
    """Delete the manifest rows of batch ``batch_id`` whose file is not in ``names`` (a batch
    moved to another directory); the flow's sweep then removes their outputs."""
    gone = [r[0] for r in con.execute(statement("manifest/missing_names"), [batch_id, names]).fetchall()]
    if gone:
        con.execute(statement("manifest/drop_names"), [batch_id, gone])
    return gone


def read_rows(con, batch_id: str | None = None) -> list[ManifestRow]:
    """The manifest rows of batch ``batch_id``, or of every batch, by batch and file name."""
    cur = con.execute(statement("manifest/rows"), [batch_id])
    names = [d[0] for d in cur.description]
    return [ManifestRow.of(dict(zip(names, r))) for r in cur.fetchall()]


def read_batch(con, batch_id: str) -> dict[str, ManifestRow]:
    """The manifest rows of one batch, by file name."""
    return {r.source_name: r for r in read_rows(con, batch_id)}


def unfinished_runs(con, batch_id: str, *, exclude: str | None = None) -> set[str]:
    """The flow run ids of batch ``batch_id``'s runs not marked finished (but ``exclude``)."""
    rows = con.execute(statement("manifest/unfinished_runs"), [batch_id]).fetchall()
    return {run for _, run, _ in rows if run != exclude}


def running_since(con) -> dict[str, tuple[str, dt.datetime]]:
    """``batch id -> (flow run id, started_at)`` of the latest unfinished run of each batch."""
    return {b: (run, t) for b, run, t in con.execute(statement("manifest/unfinished_runs"), [None]).fetchall()}


#: Value ranges of the manifest's integer types (DuckDB's).
INT_RANGES = {"tinyint": (-2 ** 7, 2 ** 7 - 1), "smallint": (-2 ** 15, 2 ** 15 - 1),
              "integer": (-2 ** 31, 2 ** 31 - 1), "bigint": (-2 ** 63, 2 ** 63 - 1)}


def row_problem(row: ManifestRow) -> str | None:
    """Why the manifest could not store ``row`` (a value outside its column's type), or None.
    Checked before every write, so that one file's values can never fail a flush."""
    for name, typ in MANIFEST_COLUMNS:
        v = getattr(row, name)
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
    from pipeline.ingest.batchdir import escaped

    return escaped(v) if isinstance(v, str) else v


def failed_row(row: ManifestRow, problem: str) -> ManifestRow:
    """The row stored for a file whose own row could not be: ``failed``, no sha256 (the next
    run tries the file again), the problem in the message (names escaped where not UTF-8)."""
    name = _escaped(row.source_name)
    return ManifestRow(batch_id=_escaped(row.batch_id), source_name=name, status=Status.FAILED, reason=None,
                       flow_run_id=row.flow_run_id if isinstance(row.flow_run_id, str) else None,
                       message=f"{name}: manifest row rejected: {problem}")


def upsert(con, rows: list[ManifestRow | Mapping], *, now: dt.datetime | None = None) -> list[ManifestRow]:
    """Insert or replace manifest rows (key: batch_id, source_name), keeping ``first_seen_at``;
    ``rows``: ``ManifestRow``s (an ingest worker's results are), or mappings of column names.

    A row whose values its columns cannot hold (``row_problem``) is stored as ``failed_row``
    instead, and should the set-based write fail anyway each row is written alone, so that one
    row never rolls back the others. Returns the rows stored as failed that way."""
    if not rows:
        return []
    rejected = []
    checked = []
    for r in map(ManifestRow.of, rows):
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


#: the name ``sql/manifest/upsert.sql`` reads the new rows under
UPSERT_VIEW = "_manifest_upsert"


def _upsert(con, rows: list[ManifestRow], *, now: dt.datetime | None = None) -> None:
    now = now or _now()
    first = {}
    for b in {r.batch_id for r in rows}:
        names = [r.source_name for r in rows if r.batch_id == b]
        for name, seen in con.execute(statement("manifest/first_seen"), [b, names]).fetchall():
            first[(b, name)] = seen
    values = []
    for r in rows:
        row = r.columns()
        row["first_seen_at"] = first.get((r.batch_id, r.source_name)) or now
        row["updated_at"] = now
        if isinstance(row["kickoff_time"], str):
            row["kickoff_time"] = dt.datetime.fromisoformat(row["kickoff_time"])
        values.append(row)
    # one set-based statement over an Arrow table: executemany costs ~5 ms of CPU per row
    import pyarrow as pa

    con.register(UPSERT_VIEW, pa.Table.from_pylist(values))
    con.execute("begin")
    try:
        con.execute(statement("manifest/upsert"))
        con.execute("commit")
    except Exception:
        con.execute("rollback")
        raise
    finally:
        con.unregister(UPSERT_VIEW)


def start_run(con, flow_run_id: str, batch_id: str, batch_dir: str) -> None:
    con.execute(statement("manifest/start_run"), [flow_run_id, batch_id, batch_dir, _now()])


def finish_run(con, flow_run_id: str, report: dict) -> None:
    """Mark a run complete with its counts (``report`` as built by the ingest flow)."""
    c = report["counts"]
    con.execute(statement("manifest/finish_run"), {
        "finished_at": _now(), "files_seen": report["files_seen"], **{str(s): c.get(s, 0) for s in Status},
        "skipped": len(report.get("skipped") or []), "rows": report["rows"], "bytes_in": report["bytes_in"],
        "bytes_out": report["bytes_out"], "wall_s": report["wall_s"],
        "report_json": json.dumps(report, default=str), "flow_run_id": flow_run_id})


def last_report(con, batch_id: str | None = None) -> dict | None:
    """The report of the last finished ingest run (of ``batch_id``, or of any batch), or None."""
    row = con.execute(statement("manifest/last_report"), [batch_id]).fetchone()
    return None if row is None else json.loads(row[0])


def stored_game(con, game_id: str) -> list[dict]:
    """The stored files of game ``game_id`` (usually one; a game in several batches, one per
    batch): ``{"batch_id", "source_name", "mcap_path"}``, by batch id."""
    rows = con.execute(statement("manifest/stored_game"), [game_id, _values(STORED_STATUSES)]).fetchall()
    return [{"batch_id": b, "source_name": s, "mcap_path": m} for b, s, m in rows]


def stored_game_count(con, batches: list[str] | None = None) -> int:
    """Distinct games stored (``STORED_STATUSES``) in the warehouse, or in ``batches``; 0 for a
    database no ingest has written to yet."""
    import duckdb

    args = [_values(STORED_STATUSES), None if batches is None else list(batches)]
    try:
        row = con.execute(statement("manifest/stored_game_count"), args).fetchone()
    except duckdb.CatalogException:
        return 0
    return int(row[0])
