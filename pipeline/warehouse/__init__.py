"""The warehouse's SQL runner (dbt-like, without dbt): (re)create the model layers, run the
assertions (the analyses and every read-only query: ``pipeline.warehouse.queries``).

``warehouse/ss2d.duckdb`` (opened by ``pipeline.warehouse.db.connect``, which also creates the tables
declared in ``pipeline.warehouse.tables``) holds the staging views over the Parquet lake, the intermediate
objects and the ``fct_windows`` view over every snapshot's ``windows.parquet`` (the snapshot
wing's: ``pipeline.snapshot.view``; this runner declares it empty where no snapshot made it yet,
``declare_windows``). The SQL lives in ``sql/``:

- ``sql/staging/stg_*.sql``       views, rename and cast only
- ``sql/intermediate/int_*.sql``  logic; a file whose first lines say ``-- materialized: table``
  becomes a table, ``incremental`` a view over a table kept per game (``<name>__kept``) and the
  games not in it yet (``refresh_incremental``), the others views
- ``sql/marts/fct_windows.sql``   rendered per snapshot by ``pipeline.snapshot.build`` (and over no
  snapshot by ``declare_windows``, for its columns)
- ``sql/analysis/*.sql``          plain queries, runnable by ``ss2d sql <name>``
- ``sql/tests/*.sql``             assertions: each must return zero rows
- ``sql/<module>/*.sql``          statements a module runs (``pipeline.warehouse.sqlfiles.statement``)

A view over the lake or the snapshots names its files relative to the warehouse root, as
patterns (``pipeline.paths.FRAMES_PATTERN``, ``file_pattern``): every connection sets DuckDB's
``file_search_path`` to the root (``pipeline.warehouse.db.connect``), under which DuckDB looks for a
pattern, and only there - so a copied, moved or restored warehouse reads its own files, and
never the original's. ``refresh`` re-creates every view of the model layers (``ss2d sql``
refreshes by default, so do every ingest and every snapshot build; ``python -m pipeline.warehouse refresh ROOT``
does only that).

``int_observation_cells`` (what the analyses read) and ``int_playon_sequences`` are kept per game:
a refresh adds the games new to the lake and drops those gone (the first one over a 1000-game lake
takes the longest). Every ingest that stores or removes games refreshes on its writer connection
before it closes (``flows.ingest.publish_report``): the database is current for the plain DuckDB
CLI straight after it.

Every file is a Jinja template (``pipeline.warehouse.sqlfiles.render``): ``{{ name }}`` is a value
the runner gives, and the files over the 369 frame columns or the 23 objects loop over the schema
themselves (``{% for %}``, the macros of ``sql/macros/``, DuckDB's ``columns(...)``); nothing is
generated. ``python -m pipeline.warehouse check`` renders and parses every file.

Examples
--------
>>> games_filter([("b1", "g1"), ("b1", "g2")])
"((batch_id = 'b1' and game_id in ('g1', 'g2')))"
"""

from __future__ import annotations

import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import duckdb
import pyarrow as pa

from pipeline.warehouse import db, sqlfiles, tables
from pipeline.warehouse.db import quote_path
from pipeline.errors import DamagedLake, UsageError
from pipeline.paths import FRAMES_PATTERN, SQL_DIR, Warehouse
from pipeline.warehouse.sqlfiles import render, statement

LAYERS = ("staging", "intermediate")
MATERIALIZED = re.compile(r"^--\s*materialized:\s*(\w+)", re.M)

#: incremental models only the analyses read: ``refresh(analysis=False)`` (the
#: snapshot builder) leaves their new games pending (the view computes them at query time)
ANALYSIS_ONLY = ("int_observation_cells",)
#: the table of an incremental model's computed rows is its name with this suffix
KEPT_SUFFIX = "__kept"

#: Games per statement when ``int_observation_cells`` catches up with the lake (bounds memory).
CELLS_GAMES_PER_QUERY = 100


def sql_files(layer: str, sql_dir: Path = SQL_DIR) -> list[Path]:
    return sorted((sql_dir / layer).glob("*.sql"))


def materialization(text: str, layer: str) -> str:
    m = MATERIALIZED.search(text)
    if m:
        return m.group(1)
    return "view" if layer in ("staging", "intermediate") else "table"


def lake_has_files(wh: Warehouse) -> bool:
    return wh.frames.exists() and next(wh.frames.glob("*/*/*.parquet"), None) is not None


def frames_source(wh: Warehouse, *, absolute: bool = False) -> str:
    """The lake's frames as a relation: the pattern relative to the root (what a stored view
    names), or ``absolute``: under this root's absolute path (a confined connection's)."""
    if not lake_has_files(wh):
        return sqlfiles.empty_relation(sqlfiles.frame_columns_sql())
    pattern = str(Path(wh.root).absolute() / FRAMES_PATTERN) if absolute else FRAMES_PATTERN
    return (f"read_parquet({quote_path(pattern)}, hive_partitioning = true, "
            "hive_types = {'batch_id': varchar, 'game_id': varchar})")


#: the window mart rendered over no snapshot (``declare_windows``): its columns and types, no row
EMPTY_MART = {"snapshot_games": "dim_snapshot_games", "snapshot_id": "", "lookbacks": "[]",
              "games_filter": "false", "dist_steps_per_m": 1}


def declare_windows(con: duckdb.DuckDBPyConnection) -> bool:
    """``fct_windows`` where no snapshot has made it yet (a new warehouse; one whose view an old
    copy's migration dropped): an empty relation with the columns and types of the window mart
    (``sql/marts/fct_windows.sql``, its declaration), so that the ``sql/tests`` assertions over it
    answer. A view that is there is the snapshot wing's (``pipeline.snapshot.view``) and stays as
    it is. Returns whether it made one."""
    if object_kind(con, "fct_windows") is not None:
        return False
    cols = con.execute("describe " + statement("marts/fct_windows", **EMPTY_MART)).fetchall()
    con.execute("create view fct_windows as select * from "
                + sqlfiles.empty_relation([(r[0], r[1].lower()) for r in cols]))
    return True


def confined_views(con: duckdb.DuckDBPyConnection, wh: Warehouse) -> None:
    """On a confined connection (``pipeline.warehouse.db.confine``) DuckDB checks a relative pattern
    against ``allowed_directories`` before ``file_search_path`` resolves it, so the stored views
    that read files (``tables.FILE_VIEWS``: they name them relative to the root) are shadowed, on
    this connection only, by temporary views naming this root's files absolutely (a copied or
    moved warehouse still reads only its own files). Every view over them resolves to these.
    ``stg_frames`` is its SQL file rendered over this lake; the others are their stored SQL with
    each relative file pattern under the root made absolute (one whose file is gone: a view that
    says to refresh, as ``tables.portable_views`` does)."""
    path = SQL_DIR / "staging" / "stg_frames.sql"
    con.execute("create or replace temp view stg_frames as\n"
                + render(path.read_text(), frames_source=frames_source(wh, absolute=True)))
    for name in tables.FILE_VIEWS:
        if name != "stg_frames":
            tables.absolute_view(con, name, wh.root)


def object_kind(con: duckdb.DuckDBPyConnection, name: str) -> str | None:
    """'view', 'table' or None for a name in the main schema."""
    row = con.execute(statement("warehouse/object_kind"), [name]).fetchone()
    return row[0] if row else None


def lake_games(wh: Warehouse) -> list[tuple[str, str]]:
    """(batch_id, game_id) of every partition of the lake, from the directory names."""
    out = []
    if wh.frames.exists():
        for p in sorted(wh.frames.glob("batch_id=*/game_id=*")):
            if (p / "part-0.parquet").exists():
                out.append((p.parent.name.split("=", 1)[1], p.name.split("=", 1)[1]))
    return out


def games_filter(games: list[tuple[str, str]], prefix: str = "") -> str:
    """A constant filter on the hive keys for (batch_id, game_id) pairs: DuckDB then opens only
    these partitions (a join or a sub-query would not prune files)."""
    if not games:
        return "false"
    by_batch: dict[str, list[str]] = {}
    for b, g in games:
        by_batch.setdefault(b, []).append(g)
    return "(" + " or ".join(f"({prefix}batch_id = {quote_path(b)} and {prefix}game_id in "
                             f"({', '.join(quote_path(g) for g in gs)}))" for b, gs in by_batch.items()) + ")"


def kept_table(name: str) -> str:
    """The table that holds the per-game rows computed so far of incremental model ``name``.

    >>> kept_table("int_observation_cells")
    'int_observation_cells__kept'
    """
    return name + KEPT_SUFFIX


def refresh_incremental(con: duckdb.DuckDBPyConnection, wh: Warehouse, name: str, text: str, params: dict,
                        *, compute: bool = True) -> str:
    """A model kept per game: its rows so far in ``kept_table(name)``, and ``name`` a view over
    them plus, for the games of the lake not in it yet, the model's query itself (so the view
    always answers for the whole lake). The games that left the lake are dropped; with
    ``compute`` the new games' rows are computed into the table (the view then reads only the
    table), without it they stay pending (computed by each query, until a refresh computes
    them). A game's partition never changes in place (a changed file is a new game id), so this
    is exact."""
    kept = kept_table(name)
    if object_kind(con, kept) != "table":
        if object_kind(con, name) == "table":  # a warehouse from before the view: its rows are kept
            tables.rename_table(con, name, kept)
        else:
            con.execute(f"create table {kept} as\n" + render(text, **params, games_filter="false"))
    if object_kind(con, name) == "table":
        con.execute(f"drop table {name}")
    have = set(con.execute(f"select distinct batch_id, game_id from {kept}").fetchall())
    lake = set(lake_games(wh))
    gone, new = have - lake, sorted(lake - have)
    for b, g in gone:
        con.execute(f"delete from {kept} where batch_id = ? and game_id = ?", [b, g])
    if compute:
        for i in range(0, len(new), CELLS_GAMES_PER_QUERY):
            chunk = new[i:i + CELLS_GAMES_PER_QUERY]
            con.execute(f"insert into {kept} by name\n" + render(text, **params, games_filter=games_filter(chunk)))
        new = []
    query = f"select * from {kept}"
    if new:
        query += "\nunion all by name\n(" + render(text, **params, games_filter=games_filter(new)) + ")"
    con.execute(f"create or replace view {name} as\n{query}")
    return "incremental" if compute else "incremental (pending)"


def pending_games(con: duckdb.DuckDBPyConnection, wh: Warehouse, name: str) -> int:
    """Games of the lake whose rows of incremental model ``name`` are not computed yet."""
    kept = kept_table(name)
    if object_kind(con, kept) != "table":
        return len(lake_games(wh))
    have = set(con.execute(f"select distinct batch_id, game_id from {kept}").fetchall())
    return len(set(lake_games(wh)) - have)


@dataclass
class RefreshResult:
    objects: dict  # name -> "view" | "table"
    seconds: float


def refresh(con: duckdb.DuckDBPyConnection, wh: Warehouse, *, sql_dir: Path = SQL_DIR,
            analysis: bool = True, store: bool = True) -> RefreshResult:
    """(Re)create every staging and intermediate object in layer order (the incremental tables
    last: they read the views), and ``fct_windows`` where no snapshot made it yet
    (``declare_windows``; the snapshot wing renews it over the window files,
    ``pipeline.snapshot.view``). The tables they read are ``db.connect``'s.
    ``analysis=False`` leaves the new games of the incremental models only the analyses read
    (``ANALYSIS_ONLY``) pending: their views compute those games' rows at query time, so they
    answer for the whole lake at once, and the next full refresh (``ss2d sql``) stores them.
    ``store=False`` stores no new game's rows of any incremental model (every ingest's refresh:
    its cost is then that of re-creating the views, whatever the batch).

    A DuckDB error on the way with a damaged lake partition is a ``DamagedLake`` naming it.
    Every ingest that stores or removes games runs this on its writer connection
    (``flows.ingest.publish_report``), so the database is current for the plain ``duckdb`` CLI."""
    t0 = time.perf_counter()
    try:
        objects = _refresh(con, wh, sql_dir, analysis, store)
    except duckdb.Error:
        raise_if_damaged(wh)
        raise
    return RefreshResult(objects, time.perf_counter() - t0)


def raise_if_damaged(wh: Warehouse) -> None:
    """A ``DamagedLake`` naming the first lake partition that is not a frames file (what a DuckDB
    error over the lake most often means), else nothing."""
    from pipeline.lake import damaged_partitions

    bad = damaged_partitions(wh)
    if bad:
        (path, why), more = bad[0], len(bad) - 1
        raise DamagedLake(f"lake file {path} is damaged ({why})" + (f", and {more} more" if more else "")
                          + "; the views over the lake cannot read it",
                          fix="`ss2d doctor` lists the damaged outputs; re-ingest their batch (ss2d ingest DIR) "
                              "to rewrite them")


def _refresh(con: duckdb.DuckDBPyConnection, wh: Warehouse, sql_dir: Path, analysis: bool,
             store: bool) -> dict:
    params = {"frames_source": frames_source(wh)}
    objects = {}
    incremental = []
    for layer in LAYERS:
        for path in sql_files(layer, sql_dir):
            text = path.read_text()
            kind = materialization(text, layer)
            name = path.stem
            if kind == "incremental":
                incremental.append((name, text))
                continue
            query = render(text, **params)
            existing = object_kind(con, name)
            if kind not in ("view", "table"):
                raise ValueError(f"{path}: unknown materialization {kind!r}")
            if existing and existing != kind:
                con.execute(f"drop {existing} {name}")
            if kind == "view":
                con.execute(f"create or replace view {name} as\n{query}")
            else:
                con.execute(f"create or replace table {name} as\n{query}")
            objects[name] = kind
    for name, text in incremental:
        objects[name] = refresh_incremental(con, wh, name, text, params,
                                            compute=store and (analysis or name not in ANALYSIS_ONLY))
    if declare_windows(con):
        objects["fct_windows"] = "view (empty: no snapshot yet)"
    return objects


def keep_fresh(con: duckdb.DuckDBPyConnection, wh: Warehouse, *, changed: bool) -> RefreshResult | None:
    """What every ingest runs on its writer connection before it closes: the views re-created
    over the lake as it is now (``refresh(store=False)``) when it stored or removed games
    (``changed``) or when a derived object is missing (a warehouse from before this rule), so
    that ``duckdb ss2d.duckdb < sql/analysis/X.sql`` answers with the new games straight after
    it; None when there was nothing to do. No per-game row is computed here: the incremental
    models' views compute the new games' rows at query time until the next full refresh
    (``ss2d sql``, a snapshot build) stores them, so the ingest's cost does not grow with its
    batch (docs/performance.md)."""
    missing = any(object_kind(con, n) != "view" or object_kind(con, kept_table(n)) != "table"
                  for n in incremental_names())
    if not changed and not missing:
        return None
    return refresh(con, wh, store=False)


def incremental_names(sql_dir: Path = SQL_DIR) -> list[str]:
    """The tables ``refresh`` keeps per game (``-- materialized: incremental``)."""
    return [p.stem for layer in LAYERS for p in sql_files(layer, sql_dir)
            if materialization(p.read_text(), layer) == "incremental"]


def open_warehouse(wh: Warehouse, **kw) -> duckdb.DuckDBPyConnection:
    """``db.connect`` then ``refresh``: a connection on which every layer is current."""
    con = db.connect(wh, **kw)
    refresh(con, wh)
    return con


# -------------------------------------------------------------------------------------------
# Assertions and ad-hoc queries


@dataclass
class SqlTestResult:
    name: str
    failures: int
    sample: list
    seconds: float

    @property
    def ok(self) -> bool:
        return self.failures == 0


def run_sql_tests(con: duckdb.DuckDBPyConnection, *, sql_dir: Path = SQL_DIR,
                  names: list[str] | None = None) -> list[SqlTestResult]:
    """Run every ``sql/tests/*.sql``; each returns the rows that break its rule."""
    out = []
    for path in sql_files("tests", sql_dir):
        if names and path.stem not in names:
            continue
        t0 = time.perf_counter()
        rel = con.sql(path.read_text())
        rows = rel.fetchall()
        out.append(SqlTestResult(path.stem, len(rows), rows[:5], time.perf_counter() - t0))
    return out



class AssertionsFailed(UsageError):
    """The ``sql/tests`` assertions fail on the warehouse: no snapshot is built over it (one
    line naming each failed assertion, exit code 2 on the command line)."""


def assert_sql_tests(con, wh: Warehouse) -> list[dict]:
    """Run the ``sql/tests`` assertions on ``con`` (refreshed): their names and times, or an
    ``AssertionsFailed`` (a ``UsageError``, so a ``ValueError``) naming each failed one with a
    sample of its rows. The snapshot build calls it on its own connection
    (``pipeline.snapshot.build.build_snapshot``): no snapshot is built over a lake that breaks them."""
    results = run_sql_tests(con)
    failed = [r for r in results if not r.ok]
    if failed:
        raise AssertionsFailed(f"{wh.root}: warehouse assertions failed: " + "; ".join(
            f"{r.name} ({r.failures} rows, e.g. {' | '.join(map(str, r.sample[:2]))})" for r in failed).replace("\n", " "),
            fix="`ss2d sql --tests` shows them and `ss2d doctor` the damaged files; a re-ingest of the batch "
                "repairs its outputs (--no-check builds anyway)")
    return [{"test": r.name, "seconds": round(r.seconds, 3)} for r in results]


def check_templates(sql_dir: Path = SQL_DIR) -> list[str]:
    """Every ``.sql`` file under ``sql_dir`` rendered (each value a caller gives replaced by a
    name) and parsed by DuckDB: ``'<file>: <error>'`` for each that fails (none: all good)."""
    from pipeline.warehouse import queries  # (it imports this module)

    bad = []
    for path in sorted(sql_dir.rglob("*.sql")):
        rel = path.relative_to(sql_dir)
        try:
            text = sqlfiles.render(path.read_text(), **dict.fromkeys(sqlfiles.parameters(path.read_text()), "x"))
            if rel.parts[0] != "macros":
                queries.statements(text)
        except Exception as exc:  # noqa: BLE001 - reported, file by file
            bad.append(f"{rel}: {type(exc).__name__}: {exc}".splitlines()[0])
    return bad


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    cmd = argv[0] if argv else "check"
    if cmd == "check":
        bad = check_templates()
        for line in bad:
            print(f"broken: sql/{line}")
        return 1 if bad else 0
    if cmd in ("refresh", "test"):
        wh = Warehouse.at(argv[1] if len(argv) > 1 else None)
        con = open_warehouse(wh)
        if cmd == "test":
            results = run_sql_tests(con)
            for r in results:
                print(f"{'ok  ' if r.ok else 'FAIL'} {r.name} ({r.failures} rows, {r.seconds:.2f} s)")
            return 0 if all(r.ok for r in results) else 1
        return 0
    print("usage: python -m pipeline.warehouse check|refresh [ROOT]|test [ROOT]", file=sys.stderr)
    return 2
