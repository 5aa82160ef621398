"""The SQL generated from ``pipeline.schema``: the model files that would otherwise list the 369
frame columns or the 23 objects by hand (``sql/staging/stg_frames.sql``, the per-object
``sql/intermediate/int_observations.sql`` and its summary ``int_observation_cells.sql``, the
window mart ``sql/marts/fct_windows.sql``) and the column lists of the relations they read.

``python -m pipeline.warehouse generate`` writes them (``check`` lists those out of sync); the
files are checked in, and a test keeps them equal to what this module writes. Everything else
in ``sql/`` is written by hand; ``pipeline.warehouse`` runs both alike.

Examples
--------
>>> sql_type(schema.COLUMN_BY_NAME["n_opp5_pos_count"].type)
'smallint'
>>> "intermediate/int_observation_cells.sql" in GENERATED
True
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa

from pipeline import schema
from pipeline.paths import SQL_DIR

GENERATED_NOTE = "-- Generated from pipeline/schema.py by `python -m pipeline.warehouse generate`; do not edit."

#: Observer distance bands (metres): 3 m is the sense-anything radius, 20 m and 40 m the
#: distances beyond which a player may lose its number and then its team (FORMATS.md 6).
DISTANCE_BANDS = (0.0, 3.0, 20.0, 40.0)


def sql_type(t: pa.DataType) -> str:
    return {pa.int16(): "smallint", pa.int32(): "integer", pa.float32(): "float", pa.int8(): "tinyint",
            pa.int64(): "bigint", pa.string(): "varchar", pa.float64(): "double"}[t]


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


def _observer_case(field: str, prefix: str = "frames.") -> str:
    whens = " ".join(f"when {u} then {prefix}a_tm{u}_{field}" for u in range(1, schema.N_PLAYERS + 1))
    return f"case observer_unum {whens} end"


def _band_case(expr: str) -> str:
    b = DISTANCE_BANDS
    whens = []
    for lo, hi in zip(b, b[1:]):
        whens.append(f"when {expr} < {hi:g} then '{lo:g}-{hi:g} m'")
    return "case " + " ".join(whens) + f" when {expr} >= {b[-1]:g} then '{b[-1]:g}+ m' end"


def _observed_unnest() -> str:
    """One row per (frame, object) from the wide frames: ``unnest`` zips the 23-element lists
    (twice as fast as ``unpivot`` here, and it needs no slot-name parsing)."""
    lst = lambda w, f: "[" + ", ".join(f"frames.{w}_{o}_{f}" for o in schema.OBJECTS) + "]"
    return ("select\n    frames.batch_id,\n    frames.game_id,\n    frames.cycle,\n    games.observer_unum,\n"
            f"    {_observer_case('x')} as obs_x,\n    {_observer_case('y')} as obs_y,\n"
            "    -- one row per object: unnest zips the lists; slot 0 ball, 1-11 teammates, 12-22 opponents\n"
            f"    unnest(range({schema.N_OBJECTS})) as slot,\n"
            f"    unnest({lst('n', 'x')}) as n_x,\n    unnest({lst('n', 'y')}) as n_y,\n"
            f"    unnest({lst('n', 'pos_count')}) as n_pos_count,\n"
            f"    unnest({lst('a', 'x')}) as a_x,\n    unnest({lst('a', 'y')}) as a_y\n"
            "from frames\nleft join games using (batch_id, game_id)")


def _object_columns() -> str:
    """The object of a ``slot`` (0 ball, 1-11 teammates, 12-22 opponents): its names and class."""
    p = schema.N_PLAYERS
    return (f"    case when slot = 0 then 'ball' when slot <= {p} then 'tm' else 'opp' end as object,\n"
            f"    (case when slot = 0 then null when slot <= {p} then slot else slot - {p} end)::tinyint as unum,\n"
            "    case when slot = 0 then 'ball' else 'player' end as object_class,\n"
            f"    case when slot = 0 then null when slot <= {p} then 'teammate' else 'opponent' end as team,\n")


def gen_int_observations() -> str:
    header = ("-- int_observations: one row per (batch, game, cycle, object): the noisy estimate beside the\n"
              "-- accurate position, the accurate distance to the observer (metres, band) and the noisy error.\n"
              + GENERATED_NOTE)
    measured = ("select\n    *,\n    sqrt((a_x - obs_x) ** 2 + (a_y - obs_y) ** 2) as distance,\n"
                "    sqrt((n_x - a_x) ** 2 + (n_y - a_y) ** 2) as error\nfrom observed")
    final = ("select\n    batch_id,\n    game_id,\n    cycle,\n"
             "    -- 0 ball, 1-11 teammates, 12-22 opponents (what summaries group by; the names follow)\n"
             "    slot,\n" + _object_columns()
             + f"    coalesce(slot between 1 and {schema.N_PLAYERS} and slot = observer_unum, false) as is_observer,\n"
             "    n_x is null as is_unknown,\n"
             "    n_x,\n    n_y,\n    n_pos_count,\n    a_x,\n    a_y,\n    distance,\n"
             f"    {_band_case('distance')} as distance_band,\n"
             "    error\nfrom measured")
    return _model(header, [("frames", "select * from stg_frames"),
                           ("games", "select batch_id, game_id, observer_unum from stg_games"),
                           ("observed", _observed_unnest()), ("measured", measured), ("final", final)])


def gen_int_observation_cells() -> str:
    header = ("-- int_observation_cells: the observations of int_observations counted per (batch, game, object,\n"
              "-- noisy pos_count, 1 m observer distance bin): samples and error sums (metres), so that the\n"
              "-- analyses over a 1000-game lake answer in seconds. Built per game, incrementally: refresh\n"
              "-- adds the games new to the lake and drops those that left it.\n"
              "-- materialized: incremental\n" + GENERATED_NOTE)
    observations = ("-- the refresh renders constant game filters here (DuckDB then opens only those partitions)\n"
                    "select * from int_observations\nwhere {{ games_filter }}")
    cells = ("-- grouped by the integer slot: the object's names are made once per cell (final)\n"
             "select\n    batch_id,\n    game_id,\n    slot,\n    is_observer,\n    is_unknown,\n    n_pos_count,\n"
             "    floor(distance)::smallint as distance_m,\n    count(*) as samples,\n"
             "    sum(error) as sum_error,\n    sum((n_x - a_x) ** 2 + (n_y - a_y) ** 2) as sum_error_sq\n"
             "from observations\ngroup by all")
    final = ("select\n    batch_id,\n    game_id,\n" + _object_columns()
             + "    is_observer,\n    is_unknown,\n    n_pos_count::smallint as pos_count,\n"
             "    -- accurate observer distance, whole metres (floor)\n    distance_m,\n"
             "    samples::bigint as samples,\n    sum_error,\n    sum_error_sq\nfrom cells")
    return _model(header, [("observations", observations), ("cells", cells), ("final", final)])


def gen_fct_windows() -> str:
    header = ("-- fct_windows: one row per (lookback, window) of one snapshot: an index into the snapshot's\n"
              "-- feature array (inputs are rows end_row - lookback + 1 .. end_row), not a copy.\n"
              "-- materialized: snapshot (rendered by pipeline.snapshot.build, copied to windows.parquet;\n"
              "-- the fct_windows view in ss2d.duckdb unions every snapshot's file)\n"
              "-- Targets: accurate x, y of the opponents at the last step (metres). Strata: the noisy\n"
              "-- pos_count at the last step (NULL = unknown) and the accurate observer distance (metres,\n"
              "-- rounded to the snapshot contract's pipeline.snapshot.DIST_STEP: dist_steps_per_m is its inverse).\n"
              + GENERATED_NOTE)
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
    step = "{{ dist_steps_per_m }}"  # the builder renders the contract's 1 / DIST_STEP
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
