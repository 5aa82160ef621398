"""Build a training snapshot from the warehouse (the writer of ``pipeline.snapshot``'s contract).

1. refresh the SQL layers (staging views over the lake, ``int_playon_sequences``);
2. choose the games (current manifest rows whose partition is in the lake; optionally some
   batches or games only), order them by game id and give each its split (``pipeline.splits``);
3. stream the features game by game into one contiguous float32 file (bounded memory), with
   ``rows.parquet`` beside it;
4. render ``sql/marts/fct_windows.sql`` for the snapshot and stream its rows into
   ``windows.parquet``;
5. write ``manifest.json`` (games per split, parameters, the source manifest rows, so that a
   model traces back to CSV checksums), move the directory into place atomically and record the
   snapshot in ``dim_snapshots`` / ``dim_snapshot_games`` (one transaction; while it builds, the
   games are in a temporary table of the builder's connection).

A build killed at any point leaves at most a temporary folder (``.tmp/snapshot-<id>-<pid>``) and,
from builds before this rule, games without a snapshot; ``clean_dead_builds`` (run first by every
build, callable by a repair command) removes what dead builds left. The feature workers exit
with the build (``_exit_with_parent``: PR_SET_PDEATHSIG on Linux, a parent watch elsewhere).

Examples
--------
>>> default_snapshot_id({"lookbacks": [5]}, ["abc"])
's72b2bfcae6ad'
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import re
import shutil
import signal
import sys
import threading
import time
from collections import deque
import itertools
import multiprocessing
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline import options, paths, schema, warehouse as wh_mod
from pipeline.features import UNKNOWN_VARIANTS, make_features_matrix
from pipeline.paths import Warehouse, check_id
from pipeline.snapshot import (SPLITS, WINDOW_COLUMNS, SnapshotGame, SnapshotManifest, rows_schema,
                               window_schema)
from pipeline.splits import SplitSpec, assign_splits

DEFAULT_LOOKBACKS = (5, 10, 15)
BUILDER = "pipeline.snapshot_build"
WINDOW_ROWS_PER_GROUP = 256 * 1024
WINDOW_GAMES_PER_QUERY = 50
#: the temporary table (of the builder's connection) that holds the games while a snapshot builds
BUILD_GAMES_TABLE = "_snapshot_games_build"
#: temporary folders of builds: ``<root>/.tmp/snapshot-<id>-<pid>``; replaced snapshots on their
#: way out: ``<root>/snapshots/.old-<id>-<pid>``
BUILD_TMP = "snapshot-{snapshot_id}-{pid}"
OLD_SNAPSHOT = ".old-{snapshot_id}-{pid}"
_LEFTOVER = re.compile(r"^(?:snapshot|\.old)-(?P<sid>.+)-(?P<pid>\d+)$")
FLOAT_WINDOW_COLUMNS = [n for n, t in WINDOW_COLUMNS if t == "float"]


def default_snapshot_id(parameters: dict, sha256s: list[str], splits: dict[str, str] | None = None) -> str:
    """Content id: the same parameters over the same files, split the same way, give the same
    snapshot id (a changed split rule can never rebuild a snapshot in place under its old id)."""
    key = [parameters, sorted(sha256s)] + ([sorted(splits.items())] if splits else [])
    h = hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode())
    return "s" + h.hexdigest()[:12]


@dataclass
class BuildResult:
    path: Path
    manifest: SnapshotManifest
    seconds: dict = field(default_factory=dict)
    bytes: dict = field(default_factory=dict)

    @property
    def snapshot_id(self) -> str:
        return self.manifest.snapshot_id


def _check_options(lookbacks, unknown, split) -> tuple[tuple[int, ...], SplitSpec]:
    lbs = tuple(sorted({options.LOOKBACK.check(L, label="lookbacks") for L in lookbacks}))
    if not lbs:
        raise ValueError(f"lookbacks needs at least one window length, got {lookbacks!r}")
    if unknown not in UNKNOWN_VARIANTS:
        raise ValueError(f"unknown must be one of {UNKNOWN_VARIANTS}, got {unknown!r}")
    if split is None:
        split = SplitSpec()
    elif isinstance(split, dict):
        split = SplitSpec.from_dict(split)
    return lbs, split


def select_games(con, *, batches=None, games=None) -> list[dict]:
    """Current manifest rows of the games in the lake, one per game id (first batch wins),
    ordered by game id. Raises when the manifest's row count disagrees with the lake's."""
    q = """
        select g.*, lake.lake_rows
        from stg_games as g
        join (select batch_id, game_id, sum(length) as lake_rows
              from int_playon_sequences group by batch_id, game_id) as lake
            using (batch_id, game_id)
        order by g.game_id, g.batch_id
    """
    rel = con.execute(q)
    cols = [d[0] for d in rel.description]
    rows = [dict(zip(cols, r)) for r in rel.fetchall()]
    if batches is not None:
        bs = set(batches)
        rows = [r for r in rows if r["batch_id"] in bs]
    if games is not None:
        gs = set(games)
        rows = [r for r in rows if r["game_id"] in gs]
        missing = gs - {r["game_id"] for r in rows}
        if missing:
            raise ValueError(f"games not in the warehouse (manifest + lake): {sorted(missing)[:10]}")
    seen, out = set(), []
    for r in rows:
        if r["game_id"] in seen:
            continue
        seen.add(r["game_id"])
        if r["rows"] is not None and int(r["rows"]) != int(r["lake_rows"]):
            raise ValueError(f"game {r['game_id']} (batch {r['batch_id']}, {r['source_name']}): the manifest "
                             f"says {r['rows']} rows, the lake partition holds {r['lake_rows']}")
        out.append(r)
    return out


def _game_arrays(wh: Warehouse, g: dict, unknown: str, row_targets: bool) -> tuple[np.ndarray, pa.Table]:
    """Features and ``rows`` columns of one game, rows in cycle order. (polars reads the 185
    columns of a partition in ~40 % of the CPU pyarrow takes, NULL coming back as NaN.)"""
    obs = g["observer_unum"]
    obs_cols = [f"a_tm{obs}_x", f"a_tm{obs}_y"] if obs else []
    extra = [*(schema.TARGET_COLUMNS if row_targets else ()), *obs_cols]
    cols = list(dict.fromkeys(["cycle", *schema.FEATURE_COLUMNS, *extra]))
    df = pl.read_parquet(wh.frames_file(g["batch_id"], g["game_id"]), columns=cols)
    cycles = df.get_column("cycle").to_numpy()
    if len(cycles) > 1 and not np.all(np.diff(cycles) > 0):
        df = df.sort("cycle")
        cycles = df.get_column("cycle").to_numpy()
        if np.any(np.diff(cycles) == 0):
            dup = int(cycles[np.flatnonzero(np.diff(cycles) == 0)[0]])
            raise ValueError(f"game {g['game_id']} (batch {g['batch_id']}): cycle {dup} appears twice in the lake")
    n = df.height
    noisy = df.select(pl.col(list(schema.FEATURE_COLUMNS)).cast(pl.Float32)).to_numpy()
    feats = make_features_matrix(noisy, unknown=unknown)
    seq = np.concatenate([[0], np.cumsum(np.diff(cycles) != 1)]) if n else np.zeros(0)
    arrays = {"row": pa.array(np.arange(g["row_start"], g["row_start"] + n, dtype=np.int64)),
              "game_id": pa.array([g["game_id"]] * n, pa.string()),
              "batch_id": pa.array([g["batch_id"]] * n, pa.string()),
              "cycle": pa.array(cycles.astype(np.int32)), "sequence_id": pa.array(seq.astype(np.int32))}
    if row_targets:
        for c in schema.TARGET_COLUMNS:
            arrays[c] = df.get_column(c).to_arrow().cast(pa.float32())
    for k, c in zip(("a_obs_x", "a_obs_y"), obs_cols or (None, None)):
        arrays[k] = df.get_column(c).to_arrow().cast(pa.float32()) if c else pa.nulls(n, pa.float32())
    return feats, pa.table(arrays, schema=rows_schema(row_targets))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _exit_with_parent(parent_pid: int) -> None:
    """Pool initializer: the worker dies with the process that started it. On Linux the kernel
    sends it SIGKILL (PR_SET_PDEATHSIG); elsewhere a thread watches the parent id. A parent that
    died before this ran is seen at once."""
    armed = False
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            pr_set_pdeathsig = 1
            armed = ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent_pid:
        os._exit(1)
    if not armed:
        def watch() -> None:
            while os.getppid() == parent_pid:
                time.sleep(1.0)
            os._exit(1)
        threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def clean_dead_builds(warehouse: Warehouse | str | Path | None = None, con=None) -> dict:
    """Remove what killed builds left: their temporary folders and replaced snapshots on their way
    out (named with the pid of a process that is gone), and ``dim_snapshot_games`` rows of a
    snapshot that ``dim_snapshots`` does not record. Returns what was removed, by kind.

    A build holds the database's lock from before it makes its folder until after it is moved, so
    while ``con`` (a write connection) is open no other build is half-way; the pid check keeps the
    folders of a live process anyway."""
    wh = wh_mod.as_warehouse(warehouse)
    removed: dict[str, list[str]] = {"temporary_folders": [], "old_snapshots": [], "unrecorded_snapshot_games": []}
    for parent, kind in ((wh.root / ".tmp", "temporary_folders"), (wh.snapshots, "old_snapshots")):
        if not parent.is_dir():
            continue
        for p in sorted(parent.iterdir()):
            m = _LEFTOVER.match(p.name)
            if not m or (kind == "old_snapshots") != p.name.startswith(".old-"):
                continue
            pid = int(m.group("pid"))
            if pid == os.getpid() or _alive(pid):
                continue
            shutil.rmtree(p, ignore_errors=True)
            removed[kind].append(p.name)
    own = con is None
    con = con or wh_mod.connect(wh)
    try:
        con.execute(wh_mod.SNAPSHOT_DDL)
        ids = [r[0] for r in con.execute(
            "select distinct snapshot_id from dim_snapshot_games "
            "where snapshot_id not in (select snapshot_id from dim_snapshots) order by 1").fetchall()]
        if ids:
            con.execute("delete from dim_snapshot_games where snapshot_id not in "
                        "(select snapshot_id from dim_snapshots)")
        removed["unrecorded_snapshot_games"] = ids
    finally:
        if own:
            con.close()
    return removed


def _game_to_file(wh_root: str, g: dict, unknown: str, row_targets: bool, feat_path: str) -> pa.Table:
    """Worker: one game's features written in place (at its row_start) into the feature file;
    returns its ``rows`` table (small)."""
    feats, rows = _game_arrays(Warehouse(Path(wh_root)), g, unknown, row_targets)
    if feats.shape[0] != g["rows_in_snapshot"]:
        raise ValueError(f"game {g['game_id']}: the lake partition changed while the snapshot was built "
                         f"({feats.shape[0]} rows, expected {g['rows_in_snapshot']})")
    data = np.ascontiguousarray(feats, dtype=np.float32).tobytes()
    fd = os.open(feat_path, os.O_WRONLY)
    try:
        offset = g["row_start"] * len(schema.FEATURE_COLUMNS) * 4
        done = 0
        while done < len(data):
            done += os.pwrite(fd, data[done:], offset + done)
    finally:
        os.close(fd)
    return rows


def write_features(wh: Warehouse, games: list[dict], out: Path, *, unknown: str, row_targets: bool,
                   workers: int = 2) -> dict:
    """Every game's features into ``features.f32`` (pre-sized; each worker process writes its
    games in place, so no array crosses a process and memory stays at a few games per worker)
    and its rows into ``rows.parquet`` (in game order). ``workers=1`` runs in this process."""
    feat_path, rows_path = out / paths.SNAPSHOT_FEATURES, out / paths.SNAPSHOT_ROWS
    n_rows = sum(g["rows_in_snapshot"] for g in games)
    with open(feat_path, "wb") as f:
        f.truncate(n_rows * len(schema.FEATURE_COLUMNS) * 4)
    small = [{k: g[k] for k in ("game_id", "batch_id", "observer_unum", "row_start", "rows_in_snapshot")}
             for g in games]
    args = (str(wh.root), unknown, row_targets, str(feat_path))
    with pq.ParquetWriter(rows_path, rows_schema(row_targets), compression="zstd",
                          use_dictionary=["game_id", "batch_id"],
                          use_byte_stream_split=["a_obs_x", "a_obs_y",
                                                 *(schema.TARGET_COLUMNS if row_targets else ())]) as writer:
        batch: list[pa.Table] = []
        batch_rows = 0

        def take(rows: pa.Table) -> None:
            nonlocal batch, batch_rows
            batch.append(rows)
            batch_rows += rows.num_rows
            if batch_rows >= WINDOW_ROWS_PER_GROUP:
                writer.write_table(pa.concat_tables(batch), row_group_size=WINDOW_ROWS_PER_GROUP)
                batch, batch_rows = [], 0

        if workers <= 1 or len(games) < 4:
            for g in small:
                take(_game_to_file(args[0], g, *args[1:]))
        else:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_exit_with_parent,
                                     initargs=(os.getpid(),)) as pool:
                futs: deque = deque()
                it = iter(small)
                for g in itertools.islice(it, 4 * workers):
                    futs.append(pool.submit(_game_to_file, args[0], g, *args[1:]))
                while futs:
                    rows = futs.popleft().result()
                    g = next(it, None)
                    if g is not None:
                        futs.append(pool.submit(_game_to_file, args[0], g, *args[1:]))
                    take(rows)
        if batch:
            writer.write_table(pa.concat_tables(batch), row_group_size=WINDOW_ROWS_PER_GROUP)
    with open(feat_path, "rb+") as f:
        os.fsync(f.fileno())
    return {"n_rows": n_rows}


def windows_query(snapshot_id: str, lookbacks: tuple[int, ...], games: list[tuple[str, str]] | None = None, *,
                  games_table: str = "dim_snapshot_games") -> str:
    """The window mart of one snapshot (optionally of some of its games), in file order; its
    games from ``games_table`` (the builder's temporary table while it builds)."""
    text = (paths.SQL_DIR / "marts" / "fct_windows.sql").read_text()
    q = wh_mod.render(text, snapshot_id=snapshot_id.replace("'", "''"), lookbacks=list(lookbacks),
                      snapshot_games=games_table,
                      games_filter="true" if games is None else wh_mod.games_filter(games, prefix="frames."))
    # Grouped by sequence then lookback: the targets of the L = 10 windows of a sequence repeat those
    # of its L = 5 windows a few pages earlier, which zstd then stores once (~40 % smaller).
    return f"select * from (\n{q}\n) order by game_id, sequence_id, lookback, end_row"


def write_windows(con, snapshot_id: str, lookbacks: tuple[int, ...], out: Path, games: list[dict], *,
                  games_per_query: int = WINDOW_GAMES_PER_QUERY) -> dict:
    """Stream the window mart of one snapshot into ``windows.parquet``, a few dozen games per
    query (a sort of the whole mart would cost ~5x more); counts per (L, split)."""
    sch = window_schema()
    counts = {str(L): {s: 0 for s in SPLITS} for L in lookbacks}
    path = out / paths.SNAPSHOT_WINDOWS
    keys = [(g["batch_id"], g["game_id"]) for g in games]
    with pq.ParquetWriter(path, sch, compression="zstd",
                          use_dictionary=["snapshot_id", "game_id", "batch_id", "split", "lookback"],
                          use_byte_stream_split=FLOAT_WINDOW_COLUMNS) as writer:
        pending: list[pa.Table] = []
        pending_rows = 0
        for i in range(0, len(keys), games_per_query):
            reader = con.sql(windows_query(snapshot_id, lookbacks, keys[i:i + games_per_query],
                                           games_table=BUILD_GAMES_TABLE)).to_arrow_reader(
                WINDOW_ROWS_PER_GROUP)
            for b in reader:
                pending.append(pa.Table.from_batches([b]).cast(sch))
                pending_rows += b.num_rows
                if pending_rows >= WINDOW_ROWS_PER_GROUP:
                    writer.write_table(pa.concat_tables(pending), row_group_size=WINDOW_ROWS_PER_GROUP)
                    pending, pending_rows = [], 0
        if pending:
            writer.write_table(pa.concat_tables(pending), row_group_size=WINDOW_ROWS_PER_GROUP)
    summary = con.execute(f"select lookback, split, count(*) from read_parquet({wh_mod.quote_path(path)}) "
                          "group by all").fetchall()
    for L, s, n in summary:
        counts[str(L)][s] = int(n)
    return counts


def _record(con, manifest: SnapshotManifest, path: Path, games: list[dict]) -> None:
    """The snapshot and its games into ``dim_snapshots`` / ``dim_snapshot_games``, in one transaction."""
    sid = manifest.snapshot_id
    con.execute("begin")
    try:
        con.execute("delete from dim_snapshots where snapshot_id = ?", [sid])
        con.execute("insert into dim_snapshots values (?, ?, ?, ?, ?, ?)",
                    [sid, manifest.created_at, str(path), manifest.n_rows, len(games),
                     json.dumps(manifest.parameters, default=str)])
        con.execute("delete from dim_snapshot_games where snapshot_id = ?", [sid])
        con.execute(f"insert into dim_snapshot_games by name select * from {BUILD_GAMES_TABLE}")
        con.execute("commit")
    except Exception:
        con.execute("rollback")
        raise
    con.execute(f"drop table if exists {BUILD_GAMES_TABLE}")


def _register_games(con, snapshot_id: str, games: list[dict]) -> None:
    """The games of the snapshot being built into the connection's temporary table (the window
    mart reads it); ``_record`` copies them into ``dim_snapshot_games`` when the build is done."""
    t = pa.table({
        "snapshot_id": [snapshot_id] * len(games),
        "game_id": [g["game_id"] for g in games], "batch_id": [g["batch_id"] for g in games],
        "sha256": [g["sha256"] for g in games], "source_name": [g["source_name"] for g in games],
        "observer_unum": pa.array([g["observer_unum"] for g in games], pa.int8()),
        "split": [g["split"] for g in games],
        "rows": pa.array([g["rows_in_snapshot"] for g in games], pa.int64()),
        "row_start": pa.array([g["row_start"] for g in games], pa.int64())})
    con.register("_snapshot_games_in", t)
    try:
        con.execute(f"create or replace temp table {BUILD_GAMES_TABLE} as "
                    "select * from dim_snapshot_games limit 0")
        con.execute(f"insert into {BUILD_GAMES_TABLE} by name select * from _snapshot_games_in")
    finally:
        con.unregister("_snapshot_games_in")


def _source_row(g: dict) -> dict:
    keep = ("batch_id", "source_name", "game_id", "sha256", "layout", "rows", "cycle_min", "cycle_max",
            "observer_unum", "kickoff_time", "server_port", "status", "parquet_path", "flow_run_id", "updated_at")
    return {k: (g[k].isoformat() if isinstance(g.get(k), (dt.datetime, dt.date)) else g.get(k)) for k in keep}


def build_snapshot(warehouse: Warehouse | str | Path | None = None, *,
                   lookbacks=DEFAULT_LOOKBACKS, split: SplitSpec | dict | None = None, unknown: str = "paper",
                   batches=None, games=None, snapshot_id: str | None = None, row_targets: bool = False,
                   workers: int = min(2, os.cpu_count() or 1), memory_limit: str | None = wh_mod.DEFAULT_MEMORY_LIMIT,
                   overlap: bool = True, con=None) -> BuildResult:
    """Materialize a training snapshot of the warehouse under ``snapshots/<snapshot_id>``.

    Parameters
    ----------
    warehouse : the warehouse root (default ``SS2D_WAREHOUSE`` or ``<repo>/warehouse``).
    lookbacks : window lengths L; one ``windows.parquet`` row per (L, window).
    split : ``SplitSpec`` (hash 80/10/10 by default; by batch; by explicit game lists).
    unknown : "paper" (-105, -68) or "code" (-105, -105) for unknown positions.
    batches, games : restrict to these batch ids / game ids (default: every game).
    snapshot_id : default a content hash of the parameters and the games' sha256.
    row_targets : also write the 22 targets per row into ``rows.parquet``.
    workers : processes that compute and write the features (1: in this process).
    overlap : build the window index while the features are written (timings then overlap).

    Returns a ``BuildResult`` (path, manifest, timings in seconds, file sizes in bytes).
    """
    lbs, spec = _check_options(lookbacks, unknown, split)
    if snapshot_id is not None:
        check_id("snapshot id", snapshot_id, fix="pass a --snapshot-id (snapshot_id=) that matches it")
    options.WORKERS.check(workers, label="workers")
    wh = wh_mod.as_warehouse(warehouse)
    own = con is None
    con = con or wh_mod.connect(wh, memory_limit=memory_limit)
    t = {}
    try:
        t0 = time.perf_counter()
        wh_mod.refresh(con, wh, analysis=False)
        clean_dead_builds(wh, con)
        t["refresh"] = time.perf_counter() - t0
        chosen = select_games(con, batches=batches, games=games)
        if not chosen:
            raise ValueError(f"no games to put in a snapshot in {wh.root} (batches={batches}, games={games})")
        split_of = assign_splits(((g["game_id"], g["batch_id"]) for g in chosen), spec)
        row = 0
        for g in chosen:
            g["split"] = split_of[g["game_id"]]
            g["row_start"] = row
            g["rows_in_snapshot"] = int(g["lake_rows"])
            row += g["rows_in_snapshot"]
        parameters = {"lookbacks": list(lbs), "unknown": unknown, "split": spec.to_dict(),
                      "batches": sorted(batches) if batches is not None else None,
                      "games": sorted(games) if games is not None else None, "row_targets": row_targets,
                      "builder": BUILDER, "pipeline_version": schema.PIPELINE_VERSION}
        sid = snapshot_id or default_snapshot_id(parameters, [g["sha256"] or g["game_id"] for g in chosen], split_of)
        tmp = wh.root / ".tmp" / BUILD_TMP.format(snapshot_id=sid, pid=os.getpid())
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        try:
            _register_games(con, sid, chosen)
            t1 = time.perf_counter()

            def windows_job() -> tuple[dict, float]:
                counts = write_windows(con, sid, lbs, tmp, chosen)
                return counts, time.perf_counter() - t1

            # The window mart (DuckDB threads) runs beside the feature workers: each phase waits on
            # disk part of the time, so together they take less than one after the other.
            with ThreadPoolExecutor(max_workers=1) as side:
                wfut = side.submit(windows_job) if overlap else None
                n_rows = write_features(wh, chosen, tmp, unknown=unknown, row_targets=row_targets,
                                        workers=workers)["n_rows"]
                t["features"] = time.perf_counter() - t1
                counts, t["windows"] = wfut.result() if overlap else windows_job()
            if not overlap:
                t["windows"] -= t["features"]
            manifest = SnapshotManifest(
                snapshot_id=sid, created_at=dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
                n_rows=n_rows, n_features=len(schema.FEATURE_COLUMNS), feature_columns=list(schema.FEATURE_COLUMNS),
                lookbacks=list(lbs), parameters=parameters,
                games=[SnapshotGame(g["game_id"], g["batch_id"], g["sha256"], g["source_name"], g["split"],
                                    g["rows_in_snapshot"], g["row_start"]) for g in chosen],
                windows=counts, sources=[_source_row(g) for g in chosen])
            (tmp / paths.SNAPSHOT_MANIFEST).write_text(manifest.to_json())
            dest = wh.snapshot_dir(sid)
            dest.parent.mkdir(parents=True, exist_ok=True)
            if dest.exists():
                old = dest.with_name(OLD_SNAPSHOT.format(snapshot_id=sid, pid=os.getpid()))
                os.replace(dest, old)
                os.replace(tmp, dest)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, dest)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        _record(con, manifest, dest, chosen)
        con.execute(f"create or replace view fct_windows as select * from {wh_mod.windows_source(wh, con)}")
        t["total"] = time.perf_counter() - t0
        sizes = {p.name: p.stat().st_size for p in dest.iterdir()}
        return BuildResult(dest, manifest, t, sizes)
    finally:
        if own:
            con.close()
