"""Opening the warehouse database (``ss2d.duckdb``): the one place that calls ``duckdb.connect``
on it, so that every command and flow meets another process's lock the same way.

DuckDB lets one process write a database file, and no other process open it meanwhile, not even
read-only. So:

- ``connect`` waits while another process holds the file's lock: a bounded back-off (``wait_s``,
  default ``LOCK_WAIT_S`` or ``$SS2D_LOCK_WAIT_S``), reported once through ``notify`` (stderr by
  default), then ``WarehouseBusy``: one line naming the process that holds it.
- ``connect(..., read_only=True, copy_when_busy=True)`` (readers such as ``ss2d sql``): when the
  wait (at most ``READER_WAIT_S``) runs out, the reader opens a private copy of the file and its write-ahead log, taken while
  neither changed (so a committed state: DuckDB writes the log at commit), and says so.
- Writers hold the lock briefly (the ingest flow opens a connection per manifest flush), so
  two ingests, or a query during an ingest, take turns.

- ``connect(..., read_only=True, confined=True)`` (``ss2d sql`` without ``--write``): a read-only
  connection still writes files (``COPY ... TO``, ``EXPORT DATABASE``, ``INSTALL``, a persistent
  secret, ``ATTACH`` of a new file), so ``confine`` closes them with DuckDB's own settings: no
  file access outside ``confined_dirs`` (the lake's frames and the snapshots, what the views
  read), no extension installed or loaded automatically, and the configuration locked so that no
  statement can ``SET`` any of it back. Statements that would write inside those directories
  (a ``COPY`` onto a lake file) are refused before they run by ``pipeline.warehouse.queries.check_reads_only``.

A missing database is created by a writer; a reader is told how to make one. Every connection
gets the same settings (``DEFAULT_MEMORY_LIMIT``, spill files under the root, ``file_search_path``
the root: the views name their files relative to it), and one that may write has every table of
``pipeline.warehouse.tables`` created and migrated (``tables.ensure``); a view an older version wrote with
absolute paths is re-created relative (on a reader, as a temporary view over it:
``tables.portable_views``). This is the one way to open the warehouse database, for every module,
flow, command and test.
"""

from __future__ import annotations

import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

import duckdb

from pipeline.warehouse import tables
from pipeline.errors import UsageError, WarehouseBusy
from pipeline.paths import DATABASE_FILE, Warehouse

#: DuckDB memory cap for the big statements (window mart copies); spills to temp files beyond.
DEFAULT_MEMORY_LIMIT = "2GB"

#: seconds a connection waits for another process's lock (``$SS2D_LOCK_WAIT_S`` overrides)
LOCK_WAIT_S = 120.0
ENV_LOCK_WAIT = "SS2D_LOCK_WAIT_S"
#: a reader that can fall back to a copy waits at most this long first (seconds)
READER_WAIT_S = 10.0
#: back-off between tries: first, factor, largest (seconds)
BACKOFF = (0.05, 1.5, 2.0)
#: tries at a consistent copy (the writer may change the file while it is copied)
COPY_TRIES = 20
_LOCK_TEXT = "Could not set lock on file"
_PID = re.compile(r"\(PID (\d+)\)")
#: DuckDB's words for a database file it cannot read (cut, overwritten, damaged)
_DAMAGED = ("not a valid DuckDB database file", "Corrupt database file", "Could not read enough bytes",
            "Failure while replaying WAL", "database file with version number")
#: DuckDB's words for a file it cannot open: the file, then the system's reason
_CANNOT_OPEN = re.compile(r'Cannot open file "([^"]+)": ([^\n]+)')
_QUOTED = re.compile(r'"([^"\n]+)"')
#: the reasons of a file system that refuses writes (text of ``_CANNOT_OPEN`` or of an OSError)
READ_ONLY_TEXT = ("Read-only file system", "Permission denied", "Operation not permitted")


def lock_wait_s() -> float:
    try:
        return float(os.environ.get(ENV_LOCK_WAIT, LOCK_WAIT_S))
    except ValueError:
        raise UsageError(f"{ENV_LOCK_WAIT}={os.environ[ENV_LOCK_WAIT]!r} is not a number of seconds",
                         fix=f"unset it or give seconds, e.g. {ENV_LOCK_WAIT}=60") from None


def is_lock_error(exc: BaseException) -> bool:
    return isinstance(exc, duckdb.IOException) and _LOCK_TEXT in str(exc)


def database_problem(exc: BaseException, database: str | Path | None = None) -> UsageError | None:
    """A DuckDB error that says the warehouse database (``database``, or the file the message
    names) cannot be used - damaged, cut, on a read-only file system, immutable, not permitted -
    as a one-line ``UsageError`` naming the file, the problem and the fix; None for any other
    error (a lock is ``WarehouseBusy``'s, a bad query the caller's).

    >>> str(database_problem(duckdb.IOException('IO Error: Cannot open file "w/ss2d.duckdb": Read-only file system')))
    'cannot open w/ss2d.duckdb: Read-only file system: give a writable --warehouse (a copy: cp -a); `ss2d sql --no-refresh` and `ss2d doctor` only read it'
    """
    if not isinstance(exc, duckdb.Error) or is_lock_error(exc):
        return None
    text = str(exc)
    first = text.strip().splitlines()[0] if text.strip() else type(exc).__name__
    m = _CANNOT_OPEN.search(text)
    if m:
        path, reason = m.group(1), m.group(2).strip()
        fix = write_fix(reason) if any(r in reason for r in READ_ONLY_TEXT) else \
            "check that the file and its folder exist and can be read and written, or give another --warehouse"
        return UsageError(f"cannot open {path}: {reason}", fix=fix)
    if any(d in text for d in _DAMAGED):
        q = _QUOTED.search(text)
        path = q.group(1) if q else database
        what = f"the warehouse database {path}" if path else "the warehouse database"
        return UsageError(f"{what} is damaged ({first.removeprefix('IO Error: ')})", fix=DAMAGED_FIX)
    return None


def write_fix(reason: str) -> str:
    """What to do when the system refuses to write a warehouse file for ``reason`` (one of
    ``READ_ONLY_TEXT``, as DuckDB or an ``OSError`` says it)."""
    why = ("" if "Read-only" in reason else
           "check its permissions (ls -l) and attributes (lsattr: an immutable file needs chattr -i), or ")
    return f"{why}give a writable --warehouse (a copy: cp -a); `ss2d sql --no-refresh` and `ss2d doctor` only read it"


#: what to do about a damaged warehouse database
DAMAGED_FIX = (f"restore {DATABASE_FILE} from a backup, or move it aside and re-ingest the batches "
               "(ss2d ingest DIR) to rebuild it; `ss2d doctor` then checks the warehouse")


def holder(exc: BaseException) -> str:
    m = _PID.search(str(exc))
    return f"process {m.group(1)}" if m else "another process"


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def quote_path(p: str | Path) -> str:
    return "'" + str(p).replace("'", "''") + "'"


def search_path(root: Path) -> str:
    """The ``file_search_path`` of a connection to the warehouse at ``root``: its absolute root
    (DuckDB splits the setting on commas, so a root with one is refused in one line)."""
    text = os.path.abspath(root)
    if "," in text:
        raise UsageError(f"the warehouse root {text} has a comma in its path, which DuckDB's file_search_path "
                         "cannot name", fix="rename or move the warehouse folder to a path without a comma")
    return text


def connect(wh: Warehouse, *, read_only: bool = False, wait_s: float | None = None,
            copy_when_busy: bool = False, notify: Callable[[str], None] | None = _stderr,
            memory_limit: str | None = DEFAULT_MEMORY_LIMIT, threads: int | None = None,
            confined: bool = False) -> duckdb.DuckDBPyConnection:
    """A connection to the warehouse database (``<root>/ss2d.duckdb``), waiting for another
    process's lock; a writer's has every table of ``pipeline.warehouse.tables`` (created, migrated).

    Parameters
    ----------
    wh : the warehouse (its database is ``wh.database``; the edges - the command line, the flows
        - make it from a root with ``Warehouse.at``).
    read_only : open read-only (the file must exist).
    wait_s : the longest wait for the lock (default ``lock_wait_s()``, for a reader that may read
        a copy at most ``READER_WAIT_S``); 0 tries once.
    copy_when_busy : (read-only only) after the wait, read a consistent copy instead of failing.
    notify : called once with a line when the wait starts (None: silent).
    memory_limit, threads : DuckDB settings (None: DuckDB's default); spill files go to
        ``<root>/.duckdb_tmp``.
    confined : (read-only only) no statement may write or delete a file (``confine``).
    """
    if confined and not read_only:
        raise ValueError("a confined connection is a read-only one")
    database = wh.check_root().database
    con = _open(database, read_only=read_only, wait_s=wait_s, copy_when_busy=copy_when_busy,
                notify=notify)
    try:
        con.execute("set enable_progress_bar = false")
        if memory_limit:
            con.execute(f"set memory_limit = '{memory_limit}'")
        if threads:
            con.execute(f"set threads = {int(threads)}")
        con.execute(f"set temp_directory = {quote_path(database.parent / '.duckdb_tmp')}")
        # the views name the lake's and the snapshots' files relative to the root:
        # DuckDB finds them under this root, wherever the warehouse was copied or moved
        con.execute(f"set file_search_path = {quote_path(search_path(database.parent))}")
        if not read_only:
            tables.ensure(con)
        tables.portable_views(con, temporary=read_only)
        if confined:
            confine(con, confined_dirs(wh))
            from pipeline import warehouse  # (it imports this module)

            warehouse.confined_views(con, wh)
    except BaseException:
        con.close()
        raise
    return con


def confined_dirs(wh: Warehouse) -> list[Path]:
    """What a confined connection may read: the lake's frames and the snapshots of the warehouse
    (the directories the views name)."""
    return [wh.frames, wh.snapshots]


def confine(con: duckdb.DuckDBPyConnection, read_dirs: list[Path]) -> None:
    """After this, no statement on ``con`` reaches a file outside ``read_dirs`` (DuckDB's
    ``enable_external_access = false`` with ``allowed_directories``; spill files still go to the
    ``temp_directory`` set before), installs or loads an extension on its own, or changes a
    setting (``lock_configuration``: a ``SET``/``RESET`` of any option fails)."""
    dirs = []
    for d in read_dirs:
        for form in (Path(d).absolute(), Path(d).resolve()):  # the views name the absolute form
            text = str(form).rstrip("/") + "/"
            if text not in dirs:
                dirs.append(text)
    con.execute("set autoinstall_known_extensions = false")
    con.execute("set autoload_known_extensions = false")
    con.execute(f"set allowed_directories = [{', '.join(quote_path(d) for d in dirs)}]")
    con.execute("set enable_external_access = false")
    con.execute("set lock_configuration = true")


def _open(database: Path, *, read_only: bool, wait_s: float | None, copy_when_busy: bool,
          notify: Callable[[str], None] | None) -> duckdb.DuckDBPyConnection:
    """``duckdb.connect`` with the lock wait (and, for a reader, the copy) described above."""
    if read_only and not database.exists():
        raise UsageError(f"no warehouse database at {database}",
                         fix="ingest a batch first (ss2d ingest DIR), or pass --warehouse")
    if not read_only:
        database.parent.mkdir(parents=True, exist_ok=True)
    if wait_s is None:
        wait_s = min(lock_wait_s(), READER_WAIT_S) if read_only and copy_when_busy else lock_wait_s()
    wait = float(wait_s)
    deadline = time.monotonic() + wait
    delay, factor, largest = BACKOFF
    told = False
    while True:
        try:
            return duckdb.connect(str(database), read_only=read_only)
        except duckdb.IOException as exc:
            if not is_lock_error(exc):
                raise
            left = deadline - time.monotonic()
            if left <= 0:
                if read_only and copy_when_busy:
                    return _connect_copy(database, exc, notify)
                raise WarehouseBusy(f"{database} is still locked by {holder(exc)} after {wait:.0f} s",
                                    fix=f"run again when it has finished, or wait longer with {ENV_LOCK_WAIT}=SECONDS"
                                    ) from None
            if not told and notify is not None:
                notify(f"{database} is locked by {holder(exc)} (an ingest, a build or a query): "
                       f"waiting up to {wait:.0f} s")
                told = True
            time.sleep(min(delay, left))
            delay = min(delay * factor, largest)


def _state(paths: list[Path]) -> tuple:
    out = []
    for p in paths:
        try:
            st = p.stat()
            out.append((st.st_ino, st.st_size, st.st_mtime_ns))
        except FileNotFoundError:
            out.append(None)
    return tuple(out)


def _connect_copy(database: Path, exc: BaseException, notify) -> duckdb.DuckDBPyConnection:
    """Read-only connection to a copy of the database and its WAL taken while neither changed."""
    wal = database.with_name(database.name + ".wal")
    tmp = Path(tempfile.mkdtemp(prefix="ss2d-db-copy-"))
    try:
        for _ in range(COPY_TRIES):
            before = _state([database, wal])
            copy = tmp / database.name
            shutil.copyfile(database, copy)
            if wal.exists():
                try:
                    shutil.copyfile(wal, tmp / wal.name)
                except FileNotFoundError:
                    pass  # checkpointed meanwhile: the states differ, try again
            if _state([database, wal]) == before:
                con = duckdb.connect(str(copy), read_only=True)
                if notify is not None:
                    notify(f"{database} is in use by {holder(exc)}: reading a copy of its last committed state")
                return con  # the files are removed below; the open connection keeps them readable
            for p in tmp.iterdir():
                p.unlink()
            time.sleep(0.2)
        raise WarehouseBusy(f"{database} kept changing while it was copied ({holder(exc)} writes to it)",
                            fix="run again when it has finished")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
