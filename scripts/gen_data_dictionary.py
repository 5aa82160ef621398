"""Write docs/data-dictionary.md: every table, view and file of the warehouse, every column, units.

Generated from ``pipeline.schema`` (the frame columns, the feature order), ``pipeline.warehouse.tables``
(every table Python writes, and which module writes it), the SQL files' header comments and ``describe`` of every object in a
freshly refreshed empty warehouse (so the types are the ones DuckDB really has), plus the column
notes below for the columns that are not frame columns.

    python scripts/gen_data_dictionary.py            # write
    python scripts/gen_data_dictionary.py --check    # exit 1 when the file is out of date
"""

from __future__ import annotations

import re
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline import paths, schema  # noqa: E402
from pipeline.ingest import manifest  # noqa: E402
from pipeline.warehouse import sqlfiles, tables  # noqa: E402
from pipeline import warehouse as W  # noqa: E402
from pipeline.snapshot import FILES, rows_schema, window_schema  # noqa: E402

OUT = paths.REPO_ROOT / "docs" / "data-dictionary.md"

FIELD_UNITS = {"x": "m", "y": "m", "vx": "m/cycle", "vy": "m/cycle", "body": "deg", "pos_count": "cycles",
               "vel_count": "cycles", "body_count": "cycles"}
FIELD_NOTES = {
    "x": "position along the pitch, observer's team attacks +x",
    "y": "position across the pitch",
    "pos_count": "cycles since the position was last seen (0 = this cycle); a player is forgotten at 30",
    "vx": "velocity along x", "vy": "velocity along y",
    "vel_count": "cycles since the velocity was last seen; 1000 = never known",
    "body": "body direction in [-180, 180]",
    "body_count": "cycles since the body direction was last seen; 1000 = never known",
}

#: Notes for the columns that are not frame columns, by name (and by table where they differ).
NOTES = {
    "batch_id": ("", "AutoTest batch (Hive partition value of the lake)"),
    "game_id": ("", "game: 'g' + the first 16 hex digits of the CSV's sha256"),
    "source_name": ("", "CSV file name"),
    "sha256": ("", "sha256 of the CSV file"),
    "layout": ("", "file layout: A, B or C (FORMATS.md)"),
    "rows": ("rows", "PlayOn rows of the game"),
    "bytes": ("bytes", "size of the CSV file"),
    "cycle": ("cycle", "server cycle of a PlayOn row"),
    "cycle_min": ("cycle", "first cycle of the game"), "cycle_max": ("cycle", "last cycle of the game"),
    "observer_unum": ("", "uniform number of the writing player (its teammate slot is its self estimate)"),
    "kickoff_time": ("local time", "time of the first PlayOn cycle, from the file name"),
    "server_port": ("", "rcssserver port, from the file name"),
    "status": ("", " | ".join(manifest.ALL_STATUSES) + "; the lake holds the game for "
               + ", ".join(manifest.STORED_STATUSES) + " (repaired: an output was missing or damaged and was "
               "rewritten; kept: the file's new version failed validation and is quarantined, the stored version "
               "stays; duplicate: the same sha256 as a stored file, not stored again)"),
    "reason": ("", "why a file (for status kept: its rejected new version) was quarantined (`pipeline/problems.py` "
                   "reason codes, e.g. bad_name, too_large)"),
    "message": ("", "the validator's message"),
    "parquet_path": ("", "lake partition file, relative to the warehouse root"), "parquet_bytes": ("bytes", "size of the partition file"),
    "parquet_crc32": ("", "CRC-32 of the partition file (checked by `ss2d doctor`)"),
    "mcap_path": ("", "MCAP archive file, relative to the warehouse root"), "mcap_bytes": ("bytes", "size of the MCAP file"),
    "mcap_crc32": ("", "CRC-32 of the MCAP file (checked by `ss2d doctor`)"),
    "mcap_messages": ("messages", "messages in the MCAP file"),
    "quarantine_path": ("", f"byte-for-byte copy of a rejected file, `{paths.QUARANTINE_FILE}` (relative to the "
                            f"warehouse root); its reason is `{paths.QUARANTINE_REASON}{paths.REASON_SUFFIX}`"),
    "duplicate_of": ("", "status duplicate: `<batch_id>/<source_name>` of the stored file with the same content"),
    "batch_dir": ("", "the input directory a batch id is bound to (absolute: it lies outside the warehouse); "
                      "another one is refused without `--replace-batch`"),
    "bound_at": ("UTC", "when the batch id was bound (or moved) to batch_dir"),
    "flow_run_id": ("", "Prefect flow run that wrote the row"),
    "first_seen_at": ("UTC", "first ingest of the file"), "updated_at": ("UTC", "last change of the row"),
    "world": ("", "noisy (observer's world model) | accurate (server full state)"),
    "slot": ("", "object slot: 0 ball, 1-11 teammates, 12-22 opponents"),
    "object": ("", "ball | tm (teammate) | opp (opponent)"),
    "unum": ("", "uniform number 1-11; NULL for the ball"),
    "object_class": ("", "ball | player"),
    "team": ("", "teammate | opponent; NULL for the ball"),
    "is_observer": ("", "the observer's own teammate slot (its self estimate)"),
    "is_unknown": ("", "the world model does not hold the object (noisy x, y NULL)"),
    "n_x": ("m", "noisy x"), "n_y": ("m", "noisy y"), "n_pos_count": ("cycles", "noisy pos_count"),
    "a_x": ("m", "accurate x"), "a_y": ("m", "accurate y"),
    "distance": ("m", "accurate distance observer - object"),
    "distance_band": ("", "0-3 m (sensed in any direction) | 3-20 m | 20-40 m (may lose the number) | 40+ m "
                          "(may lose the team)"),
    "distance_m": ("m", "accurate distance observer - object, whole metres (floor)"),
    "error": ("m", "distance noisy - accurate position"),
    "samples": ("rows", "observations in the cell"),
    "sum_error": ("m", "sum of the noisy errors of the cell (NULL when unknown)"),
    "sum_error_sq": ("m^2", "sum of the squared noisy errors of the cell"),
    "sequence_id": ("", "0-based PlayOn sequence number within the game (unique with game_id)"),
    "start_cycle": ("cycle", "first cycle of the sequence"), "end_cycle": ("cycle", "last cycle"),
    "length": ("rows", "rows (= cycles) of the sequence"),
    "start_row": ("row", "row of the first cycle among the game's rows in cycle order (0-based)"),
    "gap_after": ("cycles", "cycles of other play modes before the next sequence; NULL for the last"),
    "ended_by": ("", "gap | end of game"),
    "snapshot_id": ("", "training snapshot"),
    "created_at": ("UTC", "when the snapshot was built"),
    "path": ("", "snapshot directory, relative to the warehouse root"),
    "n_rows": ("rows", "rows of the feature array"), "n_games": ("games", "games in the snapshot"),
    "parameters": ("json", "build parameters (lookbacks, unknown variant, split spec, filters)"),
    "split": ("", "train | validation | test, frozen per game"),
    "row_start": ("row", "first row of the game in features.f32"),
    "lookback": ("rows", "window length L"),
    "end_row": ("row", "row of the window's last step in features.f32; inputs are end_row-L+1 .. end_row"),
    "row": ("row", "row of features.f32"),
    "a_obs_x": ("m", "accurate x of the observer"), "a_obs_y": ("m", "accurate y of the observer"),
}


TABLE_NOTES = {
    ("int_observation_cells", "pos_count"): ("cycles", "noisy pos_count of the cell"),
    ("ingest_runs", "rows"): ("rows", "PlayOn rows stored by the run"),
    ("ingest_runs", "flow_run_id"): ("", "Prefect flow run of the ingest"),
    ("eval_metrics", "created_at"): ("UTC", "when the evaluation ran (ISO 8601 text)"),
    ("eval_metrics", "lookback"): ("rows", "window length L the methods were scored on"),
    ("eval_metrics", "split"): ("", "the snapshot split scored (test by default)"),
    ("eval_metrics", "run_id"): ("", "registry run of a model; NULL for a baseline"),
    ("eval_metrics", "n"): ("slots", "(window, opponent) slots the method answers in the slice"),
    ("model_decisions", "flow_run_id"): ("", "Prefect flow run of the retrain"),
}
#: columns of the tables in pipeline.warehouse.tables that no other table shares
NOTES.update({
    "batch_dir": NOTES["batch_dir"],
    "started_at": ("UTC", "when the run started"), "finished_at": ("UTC", "when the run finished; NULL while it "
                                                                   "runs or when it was killed"),
    "files_seen": ("files", "CSV files of the batch directory"),
    **{s: ("files", f"files whose status is {s}") for s in manifest.ALL_STATUSES},
    "skipped": ("entries", "entries of the batch directory that are not read"),
    "bytes_in": ("bytes", "CSV bytes read"), "bytes_out": ("bytes", "Parquet and MCAP bytes written"),
    "wall_s": ("s", "wall time of the run"), "report_json": ("json", "the run's report"),
    "eval_id": ("", "one evaluation (`ss2d evaluate` or a retrain's score)"),
    "source_kind": ("", "what was scored: snapshot | batch"), "source_id": ("", "its id"),
    "method": ("", "baseline name or model label"), "method_kind": ("", "baseline | model"),
    "scope": ("", "all (every opponent) | opp5 (the paper's case)"),
    "slice": ("", "overall | known | unknown | pos_count_ge3 | pos_count | distance | cell"),
    "pos_count_bin": ("", "pos_count bin of a pos_count or cell slice"),
    "distance_bin": ("m", "observer distance bin of a distance or cell slice"),
    "coverage": ("", "share of the slice's slots the method answers"),
    "mean": ("m", "mean position error"), "median": ("m", "median position error"),
    "p90": ("m", "90th percentile of the position error"),
    "decided_at": ("UTC", "when the decision was recorded"), "challenger": ("", "registry run of the challenger"),
    "champion_before": ("", "champion run before the decision"), "champion_after": ("", "champion run after it"),
    "promoted": ("", "whether the challenger became champion"), "reason": NOTES["reason"],
    "challenger_mean_pc_ge3": ("m", "challenger's mean error at pos_count >= 3 on the test games"),
    "champion_mean_pc_ge3": ("m", "champion's mean error at pos_count >= 3 on the test games"),
    "detail": ("json", "the whole decision record (intervals, rule, report)"),
})


def describe_column(name: str, table: str | None = None) -> tuple[str, str]:
    if (table, name) in TABLE_NOTES:
        return TABLE_NOTES[(table, name)]
    if name in NOTES:
        return NOTES[name]
    if name in FIELD_UNITS:
        return FIELD_UNITS[name], FIELD_NOTES[name] + " (of the row's world and object)"
    m = re.fullmatch(r"dist_(opp\d+)", name)
    if m:
        return "m", f"accurate distance observer - {m.group(1)} at the last step, rounded to 1/128 m"
    if name in schema.COLUMN_BY_NAME:
        c = schema.COLUMN_BY_NAME[name]
        target = " (target)" if name in schema.TARGET_COLUMNS else ""
        return FIELD_UNITS[c.field], f"{schema.WORLD_LABELS[c.world]} {c.obj} {c.field}{target}"
    return "", ""


def header_comment(path: Path) -> str:
    lines = []
    for line in path.read_text().splitlines():
        if not line.startswith("--"):
            break
        text = line[2:].strip()
        if text.startswith(("Generated from", "materialized:", "plot:")):
            continue
        lines.append(text)
    return " ".join(lines)


def table_md(cols: list[tuple[str, str]], *, frame_summary: bool = False, table: str | None = None) -> list[str]:
    out = ["| column | type | unit | meaning |", "|---|---|---|---|"]
    frame = [c for c in cols if c[0] in schema.COLUMN_BY_NAME and c[0] != "cycle"]
    for name, typ in cols:
        if frame_summary and name in schema.COLUMN_BY_NAME and name != "cycle":
            continue
        unit, note = describe_column(name, table)
        note = note.replace("|", "\\|")
        out.append(f"| `{name}` | {typ.lower()} | {unit} | {note} |")
    if frame_summary and frame:
        out.append(f"| `n_*`, `a_*` ({len(frame)} columns) | float / smallint | | the frame columns, see "
                   "[Frame columns](#frame-columns) |")
    return out


def objects_of_empty_warehouse() -> tuple[dict[str, list[tuple[str, str]]], dict[str, str]]:
    """(columns by object, 'table' | 'view' by object) of a freshly refreshed empty warehouse."""
    with tempfile.TemporaryDirectory() as d:
        con = W.open_warehouse(paths.Warehouse(Path(d) / "wh"))
        names = [r[0] for r in con.sql("select table_name from duckdb_tables() where schema_name = 'main' "
                                       "union all select view_name from duckdb_views() where schema_name = 'main' "
                                       "and not internal order by 1").fetchall()]
        out = {n: [(r[0], r[1]) for r in con.execute(f"describe {n}").fetchall()] for n in names}
        kinds = {n: W.object_kind(con, n) for n in names}
        con.close()
    return out, kinds


def writer_of(name: str, kind: str) -> str:
    """The module that writes an object: its ``pipeline.warehouse.tables`` declaration's, else the runner's."""
    if name in tables.BY_NAME:
        return f"`{tables.BY_NAME[name].writer}`"
    if name == "fct_windows":
        return "`pipeline.snapshot.view.renew_windows_view` (view; empty before any snapshot: `pipeline.warehouse.declare_windows`); its files: `pipeline.snapshot.build`"
    f = sql_file_of(name)
    how = W.materialization(f.read_text(), f.parent.name) if f else kind
    return "`pipeline.warehouse.refresh`" + (" (per game)" if how == "incremental" else "")


def sql_file_of(name: str) -> Path | None:
    hits = list(paths.SQL_DIR.glob(f"*/{name}.sql"))
    return hits[0] if hits else None


def render() -> str:
    objs, kinds = objects_of_empty_warehouse()
    L = ["# Data dictionary", "",
         "Generated by `python scripts/gen_data_dictionary.py` from `pipeline/schema.py`, `pipeline/warehouse/tables.py`,",
         "the `sql/` files and the objects of a refreshed warehouse; do not edit by hand.", "",
         "Units: metres (m), metres per cycle, degrees (deg), counts in cycles. Coordinates are in the observer's",
         "team frame (the observer's team attacks +x). Unknown values are NULL in storage (never sentinels);",
         "the paper's sentinels appear only in the training features.", "",
         "Querying: `ss2d sql NAME` runs `sql/analysis/NAME.sql` (`--plot out.png`, `--csv`, `--list`, `--tests`),",
         "`ss2d sql --file any.sql` any query (read-only: SELECT statements over the lake and the snapshots, no",
         "file written, unless `--write`). The plain DuckDB CLI opens the same file: the venv has it",
         "(`.venv/bin/duckdb`, from the `duckdb-cli` package, pinned with the library). The views name their files",
         "relative to the warehouse root, so run it there (`cd warehouse && ../.venv/bin/duckdb ss2d.duckdb <",
         "../sql/analysis/NAME.sql`), or `SET file_search_path = 'ROOT'` first, as `ss2d` does on every connection.",
         "The warehouse is fresh for it after every ingest (flow, `ss2d ingest`, deployment): an ingest that stores",
         "or removes games re-creates the views on its own connection before it ends (the per-game models compute",
         "the games not stored yet at query time, until the next `ss2d sql` stores them).", "",
         "## Contents", "",
         "- [Lake: frames partitions](#lake-frames-partitions)",
         "- [Frame columns](#frame-columns)",
         "- [DuckDB objects (warehouse/ss2d.duckdb)](#duckdb-objects-warehousess2dduckdb)",
         "- [Training snapshot files](#training-snapshot-files)", "",
         "## Lake: frames partitions", "",
         f"`warehouse/{paths.FRAMES_PARTITION}/{paths.FRAMES_FILE}`: one file per (batch, game), the game's",
         f"canonical frames (one row per PlayOn cycle, {len(schema.FRAME_COLUMNS)} columns below, zstd Parquet),",
         "with provenance in the key-value metadata (`ss2d.source_name`, `ss2d.sha256`, `ss2d.layout`,",
         "`ss2d.pipeline_version`, `ss2d.flow_run_id`, ...). `batch_id` and `game_id` are Hive partition keys.", "",
         f"Rejected files: `warehouse/{paths.QUARANTINE_FILE}` (byte-for-byte copy) and",
         f"`warehouse/{paths.QUARANTINE_REASON}{paths.REASON_SUFFIX}` (JSON: reason code, message, problems),",
         "apart so that no input name can clash with a reason file.", "",
         "## Frame columns", "",
         "`cycle` (integer), then for each world (`n` noisy = the observer's world model, `a` accurate = the",
         "server's full state) and each object (`ball`, teammates `tm1`..`tm11`, opponents `opp1`..`opp11`)",
         "eight fields, named `<world>_<object>_<field>`:", "",
         "| field | type | unit | meaning | noisy domain | accurate domain |", "|---|---|---|---|---|---|"]
    for f in schema.FIELDS:
        cn, ca = schema.COLUMN_BY_NAME[f"n_opp1_{f}"], schema.COLUMN_BY_NAME[f"a_opp1_{f}"]
        L.append(f"| `{f}` | {sqlfiles.sql_type(cn.type)} | {FIELD_UNITS[f]} | {FIELD_NOTES[f]} | "
                 f"[{cn.domain.lo:g}, {cn.domain.hi:g}] | [{ca.domain.lo:g}, {ca.domain.hi:g}] |")
    L += ["", "The ball's noisy pos_count is never capped (0-1000); its `body`, `body_count` are 0. Accurate counts",
          "are always 0. Noisy values are NULL where the world model does not hold the object; the accurate block",
          "is complete.", "", "Every column, in storage order:", ""]
    L.append("- `cycle`")
    for w in schema.WORLDS:
        for o in schema.OBJECTS:
            L.append(f"- {schema.WORLD_LABELS[w]} {o}: " + ", ".join(f"`{c}`" for c in schema.object_columns(w, o)))
    L += ["", "## DuckDB objects (warehouse/ss2d.duckdb)", "",
          "The tables Python writes are declared in `pipeline/warehouse/tables.py` (columns, types, keys) and created and",
          "migrated by `pipeline.warehouse.db.connect`, the one way to open the file. The SQL models are created by",
          "`pipeline.warehouse.refresh` (run by every ingest that stores or removes games, `ss2d sql`, `ss2d build-training`,",
          "`python -m pipeline.warehouse refresh`). Staging objects are views over the lake; `fct_windows` is a",
          "view over every recorded snapshot's `windows.parquet`, made by the snapshot build when it publishes one",
          "and by `ss2d sql`'s refresh (`pipeline.snapshot.view`; an empty relation with the mart's columns before",
          "the first snapshot).", ""]
    extra = {t.name: t.doc[0].upper() + t.doc[1:] + (f", key ({', '.join(t.key)})" if t.key else "") + "."
             for t in tables.TABLES}
    extra["fct_windows"] = ("View over `snapshots/*/windows.parquet`: "
                            + header_comment(paths.SQL_DIR / "marts" / "fct_windows.sql"))
    order = [t.name for t in tables.TABLES[:3]] + ["stg_frames", "stg_games", "int_playon_sequences",
                                                   "int_observations", "int_observation_cells"] + \
        [t.name for t in tables.TABLES[3:5]] + ["fct_windows"] + [t.name for t in tables.TABLES[5:]]
    # an incremental model's kept table has the model's columns: described with the model
    kept = {W.kept_table(n): n for n in W.incremental_names()}
    names = [n for n in order if n in objs] + sorted(set(objs) - set(order) - set(kept))
    for table_name, model in kept.items():
        extra[model] = (header_comment(sql_file_of(model)) + f" A view over the table `{table_name}` (the rows "
                        "computed so far, per game, same columns) and, for the lake's games not in it yet, the "
                        "model's query itself: it always answers for the whole lake.")
    L += ["| object | kind | declared in | written by |", "|---|---|---|---|"]
    for n in names:
        f = sql_file_of(n) if n not in tables.BY_NAME else None
        where = "`pipeline/warehouse/tables.py`" if n in tables.BY_NAME else f"`sql/{f.relative_to(paths.SQL_DIR)}`" if f else ""
        L.append(f"| [{n}](#{n}) | {kinds[n]} | {where} | {writer_of(n, kinds[n])} |")
    L.append("")
    for n in names:
        f = sql_file_of(n) if n not in tables.BY_NAME else None
        desc = extra.get(n) or (header_comment(f) if f else "")
        L += [f"### {n}", "", f"*{kinds[n]}*" + (f", `sql/{f.relative_to(paths.SQL_DIR)}`" if f else "")
              + f", written by {writer_of(n, kinds[n])}. " + desc, ""]
        L += table_md(objs[n], frame_summary=(n == "stg_frames"), table=n)
        L.append("")
    L += ["## Training snapshot files", "",
          f"`warehouse/{paths.SNAPSHOT_DIR}/` (contract: `pipeline/snapshot/__init__.py`; writer: "
          "`pipeline.snapshot.build.build_snapshot`).", "",
          f"### {FILES['features']}", "",
          f"C-order float32 array, shape (n_rows, {len(schema.FEATURE_COLUMNS)}): the noisy columns in storage "
          "order, scaled and imputed (FORMATS.md 5): x / 52.5, y / 34, velocity / 3, body / 180, counts / 30.",
          "An unknown object's position is (-105, -68) (`unknown=\"paper\"`, i.e. (-2, -2) scaled) or (-105, -105)",
          "(`\"code\"`), its pos_count 30; an unknown velocity (-6, -6) with count 30, an unknown body -360 with",
          "count 30. Rows in (game, cycle) order, games in the order of `manifest.games`.", "",
          f"### {FILES['rows']}", ""]
    L += table_md([(f.name, str(f.type)) for f in rows_schema(True)])
    L += ["", "The 22 targets `a_opp<u>_x/y` are in this file only when built with `row_targets=True`.", "",
          f"### {FILES['windows']}", ""]
    L += table_md([(f.name, str(f.type)) for f in window_schema()])
    L += ["", f"### {paths.SNAPSHOT_MANIFEST}", "",
          "`SnapshotManifest`: `snapshot_id`, `created_at`, `n_rows`, `n_features`, `feature_columns`, `lookbacks`,",
          "`parameters` (lookbacks, unknown, split spec, batches, games, row_targets, builder, pipeline_version),",
          "`games` (game_id, batch_id, sha256, source_name, split, rows, row_start), `windows` (count per lookback",
          "and split), `files` (the other files by role: features, rows, windows), `window_schema` (the columns",
          "of the window index with their types, its groups `targets`, `pos_counts`, `distances`, the file's row",
          "`order` and the distance step `dist_step`, metres) and `sources` (each game's ingest manifest row: the",
          "CSV's name and sha256, layout, rows, flow run), so that a model traces back to its CSV files. A",
          "manifest without `files` or `window_schema` (an older build) reads as the contract's defaults.", ""]
    return "\n".join(L)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    text = render()
    if "--check" in argv:
        if not OUT.exists() or OUT.read_text() != text:
            print(f"{OUT} is out of date: run python scripts/gen_data_dictionary.py", file=sys.stderr)
            return 1
        return 0
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(text)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
