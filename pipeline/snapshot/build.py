"""Build a training snapshot from the warehouse (the writer of ``pipeline.snapshot``'s contract).

``build_snapshot(wh, spec)`` is the build's one front door (``spec``: a
``pipeline.snapshot.spec.SnapshotSpec``). After the checks that only read
(``pipeline.snapshot.plan.preflight``) it holds one connection (the database's lock) through
three steps: **plan** (``refresh``, ``fct_windows`` renewed (``pipeline.snapshot.view``), the
``sql/tests`` assertions unless ``spec.check`` is False,
``clean_dead_builds``, ``pipeline.snapshot.plan.plan_build``); **write**
(``write_snapshot`` into ``.tmp/snapshot-<id>-<pid>``: ``write_features``, each game checked
against its plan, beside ``write_windows``, then the manifest, which records the files and the
window schema it wrote); **publish** (``publish``: moved into place, recorded with its games in
one transaction, ``fct_windows`` renewed over its window file). Until then its
games are in a temporary table of the connection: a killed build leaves at most its folder, which
the next build's ``clean_dead_builds`` removes; the feature workers exit with the build
(``_exit_with_parent``: PR_SET_PDEATHSIG on Linux, a parent watch elsewhere).
"""

from __future__ import annotations

import itertools
import json
import multiprocessing
import os
import re
import shutil
import signal
import sys
import threading
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline import paths, schema, warehouse as wh_mod
from pipeline.warehouse import db, tables
from pipeline.snapshot.features import make_features_matrix
from pipeline.paths import Warehouse
from pipeline.snapshot import (FEATURE_DTYPE, FILES, SPLITS, WindowSchema, SnapshotManifest,
                               feature_offset, rows_schema)
from pipeline.snapshot.plan import BuildPlan, GamePlan, existing_snapshot, plan_build, preflight
from pipeline.snapshot.spec import SnapshotSpec
from pipeline.snapshot.view import renew_windows_view
from pipeline.warehouse.sqlfiles import statement

WINDOW_ROWS_PER_GROUP = 256 * 1024
WINDOW_GAMES_PER_QUERY = 50
#: the temporary table (of the builder's connection) that holds the games while a snapshot builds
BUILD_GAMES_TABLE = "_snapshot_games_build"
#: temporary folders of builds: ``<root>/.tmp/snapshot-<id>-<pid>``; replaced snapshots on their
#: way out: ``<root>/snapshots/.old-<id>-<pid>``
BUILD_TMP = "snapshot-{snapshot_id}-{pid}"
OLD_SNAPSHOT = ".old-{snapshot_id}-{pid}"
_LEFTOVER = re.compile(r"^(?:snapshot|\.old)-(?P<sid>.+)-(?P<pid>\d+)$")


@dataclass
class BuildResult:
    path: Path
    manifest: SnapshotManifest
    seconds: dict = field(default_factory=dict)
    bytes: dict = field(default_factory=dict)

    @property
    def snapshot_id(self) -> str:
        return self.manifest.snapshot_id

    def summary(self) -> dict:
        """What ``ss2d build-training`` and the flow report (JSON-able)."""
        m = self.manifest
        return {"snapshot_id": m.snapshot_id, "path": str(self.path), "n_rows": m.n_rows,
                "games": {s: len(m.games_in(s)) for s in SPLITS}, "windows": m.windows,
                "seconds": {k: round(v, 2) for k, v in self.seconds.items()}, "bytes": self.bytes}


def _game_arrays(wh: Warehouse, game: GamePlan, unknown: str, row_targets: bool) -> tuple[np.ndarray, pa.Table]:
    """Features and ``rows`` columns of one game, rows in cycle order, checked against its plan
    (polars reads a partition's 185 columns in ~40 % of pyarrow's CPU, NULL coming back as NaN)."""
    obs = game.observer_unum
    obs_cols = [f"a_tm{obs}_x", f"a_tm{obs}_y"] if obs else []
    extra = [*(schema.TARGET_COLUMNS if row_targets else ()), *obs_cols]
    cols = list(dict.fromkeys(["cycle", *schema.FEATURE_COLUMNS, *extra]))
    df = pl.read_parquet(wh.frames_file(game.batch_id, game.game_id), columns=cols)
    cycles = df.get_column("cycle").to_numpy()
    if len(cycles) > 1 and not np.all(np.diff(cycles) > 0):
        df = df.sort("cycle")
        cycles = df.get_column("cycle").to_numpy()
        if np.any(np.diff(cycles) == 0):
            dup = int(cycles[np.flatnonzero(np.diff(cycles) == 0)[0]])
            raise ValueError(f"game {game.game_id} (batch {game.batch_id}): cycle {dup} appears twice in the lake")
    seq = game.check_rows(cycles)
    n = df.height
    noisy = df.select(pl.col(list(schema.FEATURE_COLUMNS)).cast(pl.Float32)).to_numpy()
    feats = make_features_matrix(noisy, unknown=unknown)
    arrays = {"row": pa.array(np.arange(game.row_start, game.row_start + n, dtype=np.int64)),
              "game_id": pa.array([game.game_id] * n, pa.string()),
              "batch_id": pa.array([game.batch_id] * n, pa.string()),
              "cycle": pa.array(cycles.astype(np.int32)), "sequence_id": pa.array(seq)}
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


def clean_dead_builds(wh: Warehouse, con=None) -> dict:
    """Remove what killed builds left: their temporary folders and replaced snapshots on their way
    out (named with the pid of a process that is gone), and ``dim_snapshot_games`` rows of a
    snapshot that ``dim_snapshots`` does not record. Returns what was removed, by kind.

    A build holds the database's lock from before it makes its folder until after it is moved, so
    while ``con`` (a write connection) is open no other build is half-way; the pid check keeps the
    folders of a live process anyway."""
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
    con = con or db.connect(wh)
    try:
        tables.ensure(con)
        ids = sorted(r[0] for r in con.execute(statement("snapshot/unrecorded_snapshots")).fetchall())
        if ids:
            con.execute(statement("snapshot/drop_unrecorded_games"))
        removed["unrecorded_snapshot_games"] = ids
    finally:
        if own:
            con.close()
    return removed


class _RowGroups:
    """Tables appended to a Parquet writer in row groups of ``WINDOW_ROWS_PER_GROUP`` rows."""

    def __init__(self, writer: pq.ParquetWriter) -> None:
        self.writer, self.pending, self.rows = writer, [], 0

    def add(self, table: pa.Table) -> None:
        self.pending.append(table)
        self.rows += table.num_rows
        if self.rows >= WINDOW_ROWS_PER_GROUP:
            self.flush()

    def flush(self) -> None:
        if self.pending:
            self.writer.write_table(pa.concat_tables(self.pending), row_group_size=WINDOW_ROWS_PER_GROUP)
            self.pending, self.rows = [], 0


def _game_to_file(wh: Warehouse, game: GamePlan, unknown: str, row_targets: bool, feat_path: str) -> pa.Table:
    """Worker: one game's features written in place (at its row_start) into the feature file;
    returns its ``rows`` table (small)."""
    feats, rows = _game_arrays(wh, game, unknown, row_targets)
    data = np.ascontiguousarray(feats, dtype=FEATURE_DTYPE).tobytes()
    fd = os.open(feat_path, os.O_WRONLY)
    try:
        offset = feature_offset(game.row_start)
        done = 0
        while done < len(data):
            done += os.pwrite(fd, data[done:], offset + done)
    finally:
        os.close(fd)
    return rows


def write_features(wh: Warehouse, plan: BuildPlan, out: Path, *, workers: int = 2) -> dict:
    """Every game's features into ``features.f32`` (pre-sized; each worker process writes its
    games in place, so no array crosses a process and memory stays at a few games per worker)
    and its rows into ``rows.parquet`` (in game order). ``workers=1`` runs in this process."""
    feat_path, rows_path = out / FILES["features"], out / FILES["rows"]
    with open(feat_path, "wb") as f:
        f.truncate(feature_offset(plan.n_rows))
    args = (wh, plan.unknown, plan.row_targets, str(feat_path))
    with pq.ParquetWriter(rows_path, rows_schema(plan.row_targets), compression="zstd",
                          use_dictionary=["game_id", "batch_id"],
                          use_byte_stream_split=["a_obs_x", "a_obs_y",
                                                 *(schema.TARGET_COLUMNS if plan.row_targets else ())]) as writer:
        take = _RowGroups(writer)
        if workers <= 1 or len(plan.games) < 4:
            for g in plan.games:
                take.add(_game_to_file(args[0], g, *args[1:]))
        else:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_exit_with_parent,
                                     initargs=(os.getpid(),)) as pool:
                futs: deque = deque()
                it = iter(plan.games)
                for g in itertools.islice(it, 4 * workers):
                    futs.append(pool.submit(_game_to_file, args[0], g, *args[1:]))
                while futs:
                    rows = futs.popleft().result()
                    g = next(it, None)
                    if g is not None:
                        futs.append(pool.submit(_game_to_file, args[0], g, *args[1:]))
                    take.add(rows)
        take.flush()
    with open(feat_path, "rb+") as f:
        os.fsync(f.fileno())
    return {"n_rows": plan.n_rows}


def windows_query(snapshot_id: str, lookbacks: tuple[int, ...], games: list[tuple[str, str]] | None = None, *,
                  games_table: str = "dim_snapshot_games", window_schema: WindowSchema = WindowSchema()) -> str:
    """The window mart of one snapshot (optionally of some of its games), in file order
    (``window_schema.order``), its distances rounded to ``window_schema.dist_step``; its games
    from ``games_table`` (the builder's temporary table while it builds)."""
    q = statement("marts/fct_windows", snapshot_id=snapshot_id.replace("'", "''"), lookbacks=list(lookbacks),
                  snapshot_games=games_table, dist_steps_per_m=round(1 / window_schema.dist_step),
                  games_filter="true" if games is None else wh_mod.games_filter(games, prefix="frames."))
    # Grouped by sequence then lookback: the targets of the L = 10 windows of a sequence repeat those
    # of its L = 5 windows a few pages earlier, which zstd then stores once (~40 % smaller).
    return f"select * from (\n{q}\n) order by {', '.join(window_schema.order)}"


def write_windows(con, plan: BuildPlan, out: Path, *, games_per_query: int = WINDOW_GAMES_PER_QUERY) -> dict:
    """Stream the window mart of one snapshot into ``windows.parquet``, a few dozen games per
    query (a sort of the whole mart would cost ~5x more); counts per (L, split)."""
    ws = WindowSchema()
    sch = ws.arrow()
    counts = {str(L): {s: 0 for s in SPLITS} for L in plan.lookbacks}
    path = out / FILES["windows"]
    keys = [(g.batch_id, g.game_id) for g in plan.games]
    with pq.ParquetWriter(path, sch, compression="zstd",
                          use_dictionary=["snapshot_id", "game_id", "batch_id", "split", "lookback"],
                          use_byte_stream_split=[n for n, t in ws.columns if t == "float"]) as writer:
        take = _RowGroups(writer)
        for i in range(0, len(keys), games_per_query):
            q = windows_query(plan.snapshot_id, plan.lookbacks, keys[i:i + games_per_query],
                              games_table=BUILD_GAMES_TABLE, window_schema=ws)
            for b in con.sql(q).to_arrow_reader(WINDOW_ROWS_PER_GROUP):
                take.add(pa.Table.from_batches([b]).cast(sch))
        take.flush()
    summary = con.execute(statement("snapshot/window_counts", windows_file=db.quote_path(path))).fetchall()
    for L, s, n in summary:
        counts[str(L)][s] = int(n)
    return counts


def _register_games(con, plan: BuildPlan) -> None:
    """The games being built into the connection's temporary table (the window mart reads it)."""
    con.register("_snapshot_games_in", plan.games_table())
    try:
        con.execute(f"create or replace temp table {BUILD_GAMES_TABLE} as "
                    "select * from dim_snapshot_games limit 0")
        con.execute(statement("snapshot/fill_build_games", games_table=BUILD_GAMES_TABLE,
                              plan_games="_snapshot_games_in"))
    finally:
        con.unregister("_snapshot_games_in")


def write_snapshot(con, wh: Warehouse, plan: BuildPlan, out: Path, *, workers: int, overlap: bool,
                   seconds: dict) -> SnapshotManifest:
    """The snapshot's files into the empty folder ``out``: features and rows, windows (beside the
    features when ``overlap``), then the manifest. Adds the phases' times to ``seconds``."""
    _register_games(con, plan)
    t1 = time.perf_counter()

    def windows_job() -> tuple[dict, float]:
        counts = write_windows(con, plan, out)
        return counts, time.perf_counter() - t1

    # The window mart (DuckDB threads) runs beside the feature workers: each phase waits on
    # disk part of the time, so together they take less than one after the other.
    with ThreadPoolExecutor(max_workers=1) as side:
        wfut = side.submit(windows_job) if overlap else None
        write_features(wh, plan, out, workers=workers)
        seconds["features"] = time.perf_counter() - t1
        counts, seconds["windows"] = wfut.result() if overlap else windows_job()
    if not overlap:
        seconds["windows"] -= seconds["features"]
    manifest = plan.manifest(counts)
    (out / paths.SNAPSHOT_MANIFEST).write_text(manifest.to_json())
    return manifest


def publish(con, wh: Warehouse, manifest: SnapshotManifest, built: Path) -> Path:
    """Move the finished folder ``built`` into place (replacing an older build of the same id),
    record it and its games in ``dim_snapshots`` / ``dim_snapshot_games`` in one transaction, and
    re-create the ``fct_windows`` view. Returns the snapshot's directory."""
    sid = manifest.snapshot_id
    dest = wh.snapshot_dir(sid)
    dest.parent.mkdir(parents=True, exist_ok=True)
    if dest.exists():
        old = dest.with_name(OLD_SNAPSHOT.format(snapshot_id=sid, pid=os.getpid()))
        os.replace(dest, old)
        os.replace(built, dest)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(built, dest)
    con.execute("begin")
    try:
        con.execute(statement("snapshot/forget_snapshot"), [sid])
        con.execute(statement("snapshot/record_snapshot"),
                    [sid, manifest.created_at, wh.stored(dest), manifest.n_rows, len(manifest.games),
                     json.dumps(manifest.parameters, default=str)])
        con.execute(statement("snapshot/forget_snapshot_games"), [sid])
        con.execute(statement("snapshot/record_snapshot_games", games_table=BUILD_GAMES_TABLE))
        con.execute("commit")
    except Exception:
        con.execute("rollback")
        raise
    con.execute(f"drop table if exists {BUILD_GAMES_TABLE}")
    renew_windows_view(con, wh)
    return dest


def build_snapshot(wh: Warehouse, spec: SnapshotSpec | None = None, /,
                   **fields) -> BuildResult:
    """Materialize a training snapshot of the warehouse under ``snapshots/<snapshot_id>``: the
    one front door of the build (the flow, the command line, retraining and the evaluation
    snapshots all call it).

    ``wh`` is the warehouse (the edges make it from a root: ``Warehouse.at``); ``spec`` a
    ``pipeline.snapshot.spec.SnapshotSpec`` (default its defaults), ``fields`` changes to it by
    name (``build_snapshot(wh, lookbacks=(5,), workers=1)``). In order, on the one connection
    it holds: ``preflight`` (reads only: batch ids, stored games, the split's floors), the
    refresh of the SQL layers, the ``sql/tests`` assertions (``assert_sql_tests``, unless
    ``spec.check`` is False), then plan -> write -> publish (the module's docstring).

    Returns a ``BuildResult`` (path, manifest, timings in seconds, file sizes in bytes).
    """
    spec = (spec or SnapshotSpec()).replace(**fields) if fields else spec or SnapshotSpec()
    preflight(wh, spec)  # before the first write (the refresh below)
    con = db.connect(wh, memory_limit=spec.memory_limit)
    t = {}
    try:
        t0 = time.perf_counter()
        wh_mod.refresh(con, wh, analysis=False)
        renew_windows_view(con, wh)  # a snapshot deleted by hand leaves the assertions' view
        t["refresh"] = time.perf_counter() - t0
        if spec.check:
            wh_mod.assert_sql_tests(con, wh)
            t["checks"] = time.perf_counter() - t0 - t["refresh"]
        clean_dead_builds(wh, con)
        plan = plan_build(con, wh, lookbacks=spec.lookbacks, split=spec.split, unknown=spec.unknown,
                          batches=spec.batches, games=spec.games, snapshot_id=spec.snapshot_id,
                          row_targets=spec.row_targets, asserted=spec.check)
        same = existing_snapshot(con, wh, plan)
        if same is not None:  # this content is already published under this id: nothing to do
            t["total"] = time.perf_counter() - t0
            return BuildResult(same.path, same.manifest, t, {p.name: p.stat().st_size for p in same.path.iterdir()})
        tmp = wh.root / ".tmp" / BUILD_TMP.format(snapshot_id=plan.snapshot_id, pid=os.getpid())
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        try:
            manifest = write_snapshot(con, wh, plan, tmp, workers=spec.workers, overlap=spec.overlap, seconds=t)
            dest = publish(con, wh, manifest, tmp)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        t["total"] = time.perf_counter() - t0
        sizes = {p.name: p.stat().st_size for p in dest.iterdir()}
        return BuildResult(dest, manifest, t, sizes)
    finally:
        con.close()
