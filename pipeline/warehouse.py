"""The embedded DuckDB warehouse: open the file, (re)create the SQL layers, run the assertions.

``warehouse/ss2d.duckdb`` holds the ingest ``manifest`` (pipeline.manifest), the staging views
over the Parquet lake, the intermediate tables, the snapshot dimension tables and the
``fct_windows`` view over every snapshot's ``windows.parquet``. The SQL lives in ``sql/``:

- ``sql/staging/stg_*.sql``       views, rename and cast only
- ``sql/intermediate/int_*.sql``  logic; a file whose first lines say ``-- materialized: table``
  becomes a table, the others views
- ``sql/marts/fct_windows.sql``   rendered per snapshot by ``pipeline.snapshot_build``
- ``sql/analysis/*.sql``          plain queries, runnable by ``ss2d sql <name>``
- ``sql/tests/*.sql``             assertions: each must return zero rows

A view over the lake names the lake's glob as an absolute path (DuckDB resolves relative paths
against the process's working directory, not the database file). ``refresh`` re-creates every
view, so a moved warehouse is right again after one refresh (``ss2d sql`` refreshes by default,
so does every snapshot build; ``python -m pipeline.warehouse refresh ROOT`` does only that).

``int_observation_cells`` (what the analyses read) is kept per game: a refresh adds the games new
to the lake and drops those gone (the first one over a 1000-game lake takes about a minute).

Files with ``{{ name }}`` placeholders are templates; ``render`` fills them. Files that would
list the 369 columns (staging, the long observations view, the window mart) are generated from
``pipeline.schema`` by ``python -m pipeline.warehouse generate``; a test keeps them in sync.

Examples
--------
>>> render("select {{ x }} as x", x=1)
'select 1 as x'
>>> sql_type(schema.COLUMN_BY_NAME["n_opp5_pos_count"].type)
'smallint'
"""

from __future__ import annotations

import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import duckdb
import pyarrow as pa

from pipeline import db, manifest, schema, snapshot
from pipeline.errors import UsageError
from pipeline.paths import SQL_DIR, SNAPSHOT_WINDOWS, Warehouse
from pipeline.sqlfiles import PLACEHOLDER, render  # noqa: F401  (re-exported: W.render)

LAYERS = ("staging", "intermediate")
MATERIALIZED = re.compile(r"^--\s*materialized:\s*(\w+)", re.M)
GENERATED_NOTE = "-- Generated from pipeline/schema.py by `python -m pipeline.warehouse generate`; do not edit."

#: DuckDB memory cap for the big statements (window mart copies); spills to temp files beyond.
DEFAULT_MEMORY_LIMIT = "2GB"

#: Observer distance bands (metres): 3 m is the sense-anything radius, 20 m and 40 m the
#: distances beyond which a player may lose its number and then its team (FORMATS.md 6).
DISTANCE_BANDS = (0.0, 3.0, 20.0, 40.0)
#: Window strata: distances are rounded to this step (metres) so that the column compresses.
DIST_STEP = 1.0 / 128
#: Games per statement when ``int_observation_cells`` catches up with the lake (bounds memory).
CELLS_GAMES_PER_QUERY = 100


def sql_type(t: pa.DataType) -> str:
    return {pa.int16(): "smallint", pa.int32(): "integer", pa.float32(): "float", pa.int8(): "tinyint",
            pa.int64(): "bigint", pa.string(): "varchar", pa.float64(): "double"}[t]


def quote_path(p: str | Path) -> str:
    return "'" + str(p).replace("'", "''") + "'"


# -------------------------------------------------------------------------------------------
# Generated SQL


def _cte(name: str, body: str) -> str:
    body = "\n".join(("    " + line) if line else line for line in body.strip("\n").split("\n"))
    return f"{name} as (\n\n{body}\n\n)"


def _model(header: str, ctes: list[tuple[str, str]]) -> str:
    parts = ",\n\n".join(_cte(n, b) for n, b in ctes)
    return f"{header.rstrip()}\nwith\n\n{parts}\n\nselect * from final\n"


def frame_columns_sql() -> list[tuple[str, str]]:
    """(name, DuckDB type) of ``stg_frames``: partition keys, then the canonical columns."""
    return [("batch_id", "varchar"), ("game_id", "varchar")] + [(c.name, sql_type(c.type)) for c in schema.COLUMNS]


def empty_relation(columns: list[tuple[str, str]]) -> str:
    cols = ", ".join(f"null::{t} as {n}" for n, t in columns)
    return f"(select {cols} limit 0)"


def gen_stg_frames() -> str:
    header = ("-- stg_frames: one row per (batch, game, cycle): the lake's frames, renamed and cast only.\n"
              "-- Units: metres, metres per cycle, degrees, counts in cycles (1000 = never known); NULL = unknown.\n"
              + GENERATED_NOTE)
    casts = ",\n".join(f"    {n}::{t} as {n}" for n, t in frame_columns_sql())
    return _model(header, [("source", "select * from {{ frames_source }}"),
                           ("final", f"select\n{casts}\nfrom source")])


def gen_stg_observations() -> str:
    header = ("-- stg_observations: the frames long, one row per (batch, game, cycle, world, object, unum).\n"
              "-- world: noisy | accurate; object: ball | tm | opp; unum NULL for the ball.\n" + GENERATED_NOTE)
    slots = []
    for w in schema.WORLDS:
        for o in schema.OBJECTS:
            kind, unum = ("ball", 0) if o == "ball" else (("tm", o[2:]) if o.startswith("tm") else ("opp", o[3:]))
            cols = ", ".join(schema.object_columns(w, o))
            slots.append(f'        ({cols}) as "{w}.{kind}.{unum}"')
    fields = ", ".join(schema.FIELDS)
    unpivot = (f"from frames unpivot include nulls (\n    ({fields}) for slot in (\n"
               + ",\n".join(slots) + "\n    )\n)")
    final = ("select\n    batch_id,\n    game_id,\n    cycle,\n"
             "    case split_part(slot, '.', 1) when 'n' then 'noisy' else 'accurate' end as world,\n"
             "    split_part(slot, '.', 2) as object,\n"
             "    nullif(split_part(slot, '.', 3)::tinyint, 0) as unum,\n"
             + ",\n".join(f"    {f}" for f in schema.FIELDS) + "\nfrom unpivoted")
    return _model(header, [("frames", "select * from stg_frames"), ("unpivoted", unpivot), ("final", final)])


def _observer_case(field: str, prefix: str = "frames.") -> str:
    whens = " ".join(f"when {u} then {prefix}a_tm{u}_{field}" for u in range(1, schema.N_PLAYERS + 1))
    return f"case observer_unum {whens} end"


def _band_case(expr: str) -> str:
    b = DISTANCE_BANDS
    whens = []
    for lo, hi in zip(b, b[1:]):
        whens.append(f"when {expr} < {hi:g} then '{lo:g}-{hi:g} m'")
    return "case " + " ".join(whens) + f" when {expr} >= {b[-1]:g} then '{b[-1]:g}+ m' end"


def _observed_unnest(cycle: bool) -> str:
    """One row per (frame, object) from the wide frames: ``unnest`` zips the 23-element lists
    (twice as fast as ``unpivot`` here, and it needs no slot-name parsing)."""
    lst = lambda w, f: "[" + ", ".join(f"frames.{w}_{o}_{f}" for o in schema.OBJECTS) + "]"
    return ("select\n    frames.batch_id,\n    frames.game_id,\n" + ("    frames.cycle,\n" if cycle else "")
            + "    games.observer_unum,\n"
            f"    {_observer_case('x')} as obs_x,\n    {_observer_case('y')} as obs_y,\n"
            "    -- one row per object: unnest zips the lists; slot 0 ball, 1-11 teammates, 12-22 opponents\n"
            f"    unnest(range({schema.N_OBJECTS})) as slot,\n"
            f"    unnest({lst('n', 'x')}) as n_x,\n    unnest({lst('n', 'y')}) as n_y,\n"
            f"    unnest({lst('n', 'pos_count')}) as n_pos_count,\n"
            f"    unnest({lst('a', 'x')}) as a_x,\n    unnest({lst('a', 'y')}) as a_y\n"
            "from frames\nleft join games using (batch_id, game_id)")


def _slot_columns() -> str:
    p = schema.N_PLAYERS
    return (f"    case when slot = 0 then 'ball' when slot <= {p} then 'tm' else 'opp' end as object,\n"
            f"    (case when slot = 0 then null when slot <= {p} then slot else slot - {p} end)::tinyint as unum,\n"
            "    case when slot = 0 then 'ball' else 'player' end as object_class,\n"
            f"    case when slot = 0 then null when slot <= {p} then 'teammate' else 'opponent' end as team,\n"
            f"    coalesce(slot between 1 and {p} and slot = observer_unum, false) as is_observer,\n")


def gen_int_observations() -> str:
    header = ("-- int_observations: one row per (batch, game, cycle, object): the noisy estimate beside the\n"
              "-- accurate position, the accurate distance to the observer (metres, band) and the noisy error.\n"
              + GENERATED_NOTE)
    measured = ("select\n    *,\n    sqrt((a_x - obs_x) ** 2 + (a_y - obs_y) ** 2) as distance,\n"
                "    sqrt((n_x - a_x) ** 2 + (n_y - a_y) ** 2) as error\nfrom observed")
    final = ("select\n    batch_id,\n    game_id,\n    cycle,\n" + _slot_columns()
             + "    n_x is null as is_unknown,\n"
             "    n_x,\n    n_y,\n    n_pos_count,\n    a_x,\n    a_y,\n    distance,\n"
             f"    {_band_case('distance')} as distance_band,\n"
             "    error\nfrom measured")
    return _model(header, [("frames", "select * from stg_frames"),
                           ("games", "select batch_id, game_id, observer_unum from stg_games"),
                           ("observed", _observed_unnest(True)), ("measured", measured), ("final", final)])


def gen_int_observation_cells() -> str:
    header = ("-- int_observation_cells: the observations of int_observations counted per (batch, game, object,\n"
              "-- noisy pos_count, 1 m observer distance bin): samples and error sums (metres), so that the\n"
              "-- analyses over a 1000-game lake answer in seconds. Built per game, incrementally: refresh\n"
              "-- adds the games new to the lake and drops those that left it.\n"
              "-- materialized: incremental\n" + GENERATED_NOTE)
    observed = _observed_unnest(False)
    cells = ("select\n    batch_id,\n    game_id,\n    observer_unum,\n    slot,\n    n_x is null as is_unknown,\n"
             "    n_pos_count,\n    floor(sqrt((a_x - obs_x) ** 2 + (a_y - obs_y) ** 2))::smallint as distance_m,\n"
             "    count(*) as samples,\n    sum(sqrt((n_x - a_x) ** 2 + (n_y - a_y) ** 2)) as sum_error,\n"
             "    sum((n_x - a_x) ** 2 + (n_y - a_y) ** 2) as sum_error_sq\n"
             "from observed\ngroup by all")
    final = ("select\n    batch_id,\n    game_id,\n" + _slot_columns()
             + "    is_unknown,\n    n_pos_count::smallint as pos_count,\n"
             "    -- accurate observer distance, whole metres (floor)\n    distance_m,\n"
             "    samples::bigint as samples,\n    sum_error,\n    sum_error_sq\nfrom cells")
    return _model(header, [("frames", "select * from stg_frames\nwhere {{ games_filter }}"),
                           ("games", "select batch_id, game_id, observer_unum from stg_games"),
                           ("observed", observed), ("cells", cells), ("final", final)])


def window_columns_sql() -> list[tuple[str, str]]:
    """(name, DuckDB type) of a snapshot's ``windows.parquet`` (the ``fct_windows`` rows), declared
    by the snapshot's contract (``pipeline.snapshot.WINDOW_COLUMNS``)."""
    return list(snapshot.WINDOW_COLUMNS)


def gen_fct_windows() -> str:
    header = ("-- fct_windows: one row per (lookback, window) of one snapshot: an index into the snapshot's\n"
              "-- feature array (inputs are rows end_row - lookback + 1 .. end_row), not a copy.\n"
              "-- materialized: snapshot (rendered by pipeline.snapshot_build, copied to windows.parquet;\n"
              "-- the fct_windows view in ss2d.duckdb unions every snapshot's file)\n"
              "-- Targets: accurate x, y of the opponents at the last step (metres). Strata: the noisy\n"
              f"-- pos_count at the last step (NULL = unknown) and the accurate observer distance (metres,\n"
              f"-- rounded to 1/{round(1 / DIST_STEP)} m).\n" + GENERATED_NOTE)
    opp_t = [f"frames.{c}" for c in schema.TARGET_COLUMNS]
    opp_pc = [f"frames.n_{o}_pos_count" for o in schema.OPPONENTS]
    frames = ("select\n    frames.batch_id,\n    frames.game_id,\n    frames.cycle,\n"
              "    (row_number() over (partition by frames.batch_id, frames.game_id order by frames.cycle) - 1)"
              " as game_row,\n"
              f"    {_observer_case('x')} as obs_x,\n    {_observer_case('y')} as obs_y,\n"
              + ",\n".join(f"    {c}" for c in opp_t + opp_pc)
              + "\nfrom stg_frames as frames\njoin snapshot_games using (batch_id, game_id)"
              "\n-- the builder renders constant game filters here (DuckDB then opens only those partitions)"
              "\nwhere {{ games_filter }}")
    step = round(1 / DIST_STEP)
    dx = lambda o: f"(frames.a_{o}_x - frames.obs_x)"
    dy = lambda o: f"(frames.a_{o}_y - frames.obs_y)"
    dists = [f"    (round(sqrt({dx(o)} * {dx(o)} + {dy(o)} * {dy(o)}) * {step}) / {step})::float as dist_{o}"
             for o in schema.OPPONENTS]
    steps = ("select\n    frames.*,\n    sequences.sequence_id,\n    frames.cycle - sequences.start_cycle as step,\n"
             + ",\n".join(dists) + "\n"
             "from frames\njoin sequences\n    on frames.batch_id = sequences.batch_id\n"
             "    and frames.game_id = sequences.game_id\n"
             "    -- cycle - row is constant along a sequence (the gap grouping)\n"
             "    and frames.cycle - frames.game_row = sequences.start_cycle - sequences.start_row")
    windows = ("select\n    snapshot_games.snapshot_id,\n    steps.game_id,\n    steps.batch_id,\n"
               "    steps.sequence_id::integer as sequence_id,\n    lookbacks.lookback,\n"
               "    steps.cycle as end_cycle,\n    (snapshot_games.row_start + steps.game_row)::bigint as end_row,\n"
               "    snapshot_games.split,\n"
               + ",\n".join(f"    steps.{c}" for c in schema.TARGET_COLUMNS) + ",\n"
               + ",\n".join(f"    steps.n_{o}_pos_count" for o in schema.OPPONENTS) + ",\n"
               + ",\n".join(f"    steps.dist_{o}" for o in schema.OPPONENTS)
               + "\nfrom steps\njoin snapshot_games using (batch_id, game_id)\ncross join lookbacks\n"
               "-- a window of L rows ends at step L - 1 of its sequence or later: none crosses a gap\n"
               "where steps.step >= lookbacks.lookback - 1")
    return _model(header, [
        # the builder's games: a temporary table of its connection while it builds (so that a
        # killed build leaves no rows in dim_snapshot_games), dim_snapshot_games once recorded
        ("snapshot_games", "select * from {{ snapshot_games }}\nwhere snapshot_id = '{{ snapshot_id }}'"),
        ("sequences", "select * from int_playon_sequences"),
        ("lookbacks", "select unnest({{ lookbacks }})::smallint as lookback"),
        ("frames", frames), ("steps", steps), ("windows", windows),
        ("final", "select * from windows")])


GENERATED = {
    "staging/stg_frames.sql": gen_stg_frames,
    "staging/stg_observations.sql": gen_stg_observations,
    "intermediate/int_observations.sql": gen_int_observations,
    "intermediate/int_observation_cells.sql": gen_int_observation_cells,
    "marts/fct_windows.sql": gen_fct_windows,
}


def generate(sql_dir: Path = SQL_DIR, *, check: bool = False) -> list[str]:
    """Write the generated SQL files (or, with ``check``, list those that are out of sync)."""
    stale = []
    for rel, fn in GENERATED.items():
        path = sql_dir / rel
        text = fn()
        if path.exists() and path.read_text() == text:
            continue
        stale.append(rel)
        if not check:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
    return stale


# -------------------------------------------------------------------------------------------
# Connecting and refreshing

SNAPSHOT_DDL = """
create table if not exists dim_snapshots (
    snapshot_id varchar primary key,
    created_at timestamp,
    path varchar,
    n_rows bigint,
    n_games integer,
    parameters json
);
create table if not exists dim_snapshot_games (
    snapshot_id varchar not null,
    game_id varchar not null,
    batch_id varchar not null,
    sha256 varchar,
    source_name varchar,
    observer_unum tinyint,
    split varchar not null,
    rows bigint not null,
    row_start bigint not null,
    primary key (snapshot_id, game_id)
);
"""


def as_warehouse(warehouse: Warehouse | str | Path | None) -> Warehouse:
    if isinstance(warehouse, Warehouse):
        return warehouse if isinstance(warehouse.root, Path) else Warehouse(Path(warehouse.root))
    return Warehouse.at(warehouse)


def connect(warehouse: Warehouse | str | Path | None = None, *, read_only: bool = False,
            memory_limit: str | None = DEFAULT_MEMORY_LIMIT, threads: int | None = None,
            copy_when_busy: bool = False, wait_s: float | None = None) -> duckdb.DuckDBPyConnection:
    """Open ``ss2d.duckdb`` of a warehouse (created if missing, unless ``read_only``), waiting for
    another process's lock (``pipeline.db.connect``)."""
    wh = as_warehouse(warehouse)
    con = db.connect(wh.database, read_only=read_only, copy_when_busy=copy_when_busy, wait_s=wait_s)
    con.execute("set enable_progress_bar = false")
    if memory_limit:
        con.execute(f"set memory_limit = '{memory_limit}'")
    if threads:
        con.execute(f"set threads = {int(threads)}")
    tmp = wh.root / ".duckdb_tmp"
    con.execute(f"set temp_directory = {quote_path(tmp)}")
    return con


def sql_files(layer: str, sql_dir: Path = SQL_DIR) -> list[Path]:
    return sorted((sql_dir / layer).glob("*.sql"))


def materialization(text: str, layer: str) -> str:
    m = MATERIALIZED.search(text)
    if m:
        return m.group(1)
    return "view" if layer in ("staging", "intermediate") else "table"


def lake_has_files(wh: Warehouse) -> bool:
    return wh.frames.exists() and next(wh.frames.glob("*/*/*.parquet"), None) is not None


def frames_source(wh: Warehouse) -> str:
    if not lake_has_files(wh):
        return empty_relation(frame_columns_sql())
    glob = str(Path(wh.frames_glob).absolute())
    return (f"read_parquet({quote_path(glob)}, hive_partitioning = true, "
            "hive_types = {'batch_id': varchar, 'game_id': varchar})")


def windows_source(wh: Warehouse, con: duckdb.DuckDBPyConnection | None = None) -> str:
    """The window files of the snapshots this warehouse built (``dim_snapshots``) that are on disk,
    found under this root (a moved warehouse still finds them). Other directories under
    ``snapshots/`` (e.g. ad-hoc snapshots of the trainer) are not part of ``fct_windows``."""
    ids = []
    if con is not None and object_kind(con, "dim_snapshots") == "table":
        ids = [r[0] for r in con.execute("select snapshot_id from dim_snapshots order by snapshot_id").fetchall()]
    files = [wh.snapshot_dir(i) / SNAPSHOT_WINDOWS for i in ids]
    files = [str(f.absolute()) for f in files if f.exists()]
    if not files:
        return empty_relation(window_columns_sql())
    return f"read_parquet([{', '.join(quote_path(f) for f in files)}], union_by_name = true)"


def create_windows_view(con: duckdb.DuckDBPyConnection, wh: Warehouse) -> None:
    """(Re)create the ``fct_windows`` view over the recorded snapshots' window files (the one
    place it is made: by ``refresh``, and by the snapshot builder once it records a snapshot)."""
    con.execute(f"create or replace view fct_windows as select * from {windows_source(wh, con)}")


def object_kind(con: duckdb.DuckDBPyConnection, name: str) -> str | None:
    """'view', 'table' or None for a name in the main schema."""
    row = con.execute("select 'view' from duckdb_views() where view_name = ? and schema_name = 'main' "
                      "and not internal union all select 'table' from duckdb_tables() where table_name = ? "
                      "and schema_name = 'main'", [name, name]).fetchone()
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


def refresh_incremental(con: duckdb.DuckDBPyConnection, wh: Warehouse, name: str, text: str, params: dict) -> str:
    """A table kept per game: drop the games that left the lake, add those new to it. A game's
    partition never changes in place (a changed file is a new game id), so this is exact."""
    if object_kind(con, name) != "table":
        if object_kind(con, name) == "view":
            con.execute(f"drop view {name}")
        con.execute(f"create table {name} as\n" + render(text, **params, games_filter="false"))
    have = set(con.execute(f"select distinct batch_id, game_id from {name}").fetchall())
    lake = set(lake_games(wh))
    gone, new = have - lake, sorted(lake - have)
    for b, g in gone:
        con.execute(f"delete from {name} where batch_id = ? and game_id = ?", [b, g])
    for i in range(0, len(new), CELLS_GAMES_PER_QUERY):
        chunk = new[i:i + CELLS_GAMES_PER_QUERY]
        con.execute(f"insert into {name} by name\n" + render(text, **params, games_filter=games_filter(chunk)))
    return "incremental"


@dataclass
class RefreshResult:
    objects: dict  # name -> "view" | "table"
    seconds: float


def refresh(con: duckdb.DuckDBPyConnection, warehouse: Warehouse, *, sql_dir: Path = SQL_DIR,
            analysis: bool = True) -> RefreshResult:
    """(Re)create the manifest and snapshot tables if missing, every staging and intermediate
    object in layer order, and the ``fct_windows`` view over the snapshots' window files.
    ``analysis=False`` leaves the incremental tables the analyses read (``int_observation_cells``)
    as they are (the snapshot builder does not need them)."""
    t0 = time.perf_counter()
    warehouse = as_warehouse(warehouse)
    con.execute(manifest.manifest_ddl())
    con.execute(manifest.batches_ddl())
    con.execute(SNAPSHOT_DDL)
    params = {"frames_source": frames_source(warehouse)}
    objects = {}
    for layer in LAYERS:
        for path in sql_files(layer, sql_dir):
            text = path.read_text()
            kind = materialization(text, layer)
            name = path.stem
            if kind == "incremental":
                if analysis:
                    objects[name] = refresh_incremental(con, warehouse, name, text, params)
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
    create_windows_view(con, warehouse)
    objects["fct_windows"] = "view"
    return RefreshResult(objects, time.perf_counter() - t0)


def open_warehouse(warehouse: Warehouse | str | Path | None = None, **kw) -> duckdb.DuckDBPyConnection:
    """``connect`` then ``refresh``: a connection on which every layer is current."""
    wh = as_warehouse(warehouse)
    con = connect(wh, **kw)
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


def analysis_path(name: str, sql_dir: Path = SQL_DIR) -> Path:
    """The file of analysis ``name``, one of ``analysis_names()`` (a name, never a path)."""
    names = analysis_names(sql_dir)
    if name not in names:
        raise UsageError(f"no analysis named {name!r}",
                         fix=f"use one of `ss2d sql --list` ({', '.join(names)}), or --file PATH for another file")
    return sql_dir / "analysis" / f"{name}.sql"


def analysis_names(sql_dir: Path = SQL_DIR) -> list[str]:
    return [p.stem for p in sql_files("analysis", sql_dir)]


def run_query(con: duckdb.DuckDBPyConnection, text: str) -> pa.Table:
    """Run a SQL text (several statements allowed; the last one's result is returned)."""
    statements = [s for s in split_statements(text) if s.strip()]
    if not statements:
        return pa.table({})
    for s in statements[:-1]:
        con.execute(s)
    rel = con.sql(statements[-1])
    return rel.to_arrow_table() if rel is not None else pa.table({})


def split_statements(text: str) -> list[str]:
    """Split on ``;`` outside quotes and comments (enough for the project's SQL files)."""
    out, buf, i, n = [], [], 0, len(text)
    quote = None
    while i < n:
        ch = text[i]
        if quote:
            buf.append(ch)
            if ch == quote:
                quote = None
        elif ch in ("'", '"'):
            quote = ch
            buf.append(ch)
        elif text.startswith("--", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            buf.append(text[i:j])
            i = j
            continue
        elif ch == ";":
            out.append("".join(buf))
            buf = []
        else:
            buf.append(ch)
        i += 1
    out.append("".join(buf))
    return [s for s in out if s.strip() and not all(l.strip().startswith("--") or not l.strip()
                                                     for l in s.splitlines())]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    cmd = argv[0] if argv else "generate"
    if cmd == "generate":
        for rel in generate():
            print(f"wrote sql/{rel}")
        return 0
    if cmd == "check":
        stale = generate(check=True)
        for rel in stale:
            print(f"out of sync: sql/{rel}")
        return 1 if stale else 0
    if cmd in ("refresh", "test"):
        wh = Warehouse.at(argv[1] if len(argv) > 1 else None)
        con = open_warehouse(wh)
        if cmd == "test":
            results = run_sql_tests(con)
            for r in results:
                print(f"{'ok  ' if r.ok else 'FAIL'} {r.name} ({r.failures} rows, {r.seconds:.2f} s)")
            return 0 if all(r.ok for r in results) else 1
        return 0
    print(f"usage: python -m pipeline.warehouse generate|check|refresh [ROOT]|test [ROOT]", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
