"""The plan of a snapshot build: every decision made before a file is written (the first step of
``pipeline.snapshot_build``: plan -> write -> publish).

``plan_build`` reads the games from the refreshed warehouse (``sql/snapshot/games.sql``: current
manifest rows whose partition is in the lake, with the PlayOn sequences ``int_playon_sequences``
cut them into), keeps the batches or games asked for, orders them by game id, gives each its
split (``pipeline.splits``) and its first row in the feature array, and names the snapshot. The
result is a frozen ``BuildPlan`` of ``GamePlan`` rows; the writers only follow it.

The warehouse decides row order and sequences: the window mart's ``end_row`` is a game's
``row_start`` plus the row's number in cycle order, and ``sequence_id`` is the SQL's.
``GamePlan.check_rows`` holds the feature writer to that: a game whose rows (read from its
partition, put in cycle order, cut by ``pipeline.snapshot.sequence_ids``) differ from its plan
fails the build, naming the game and the first sequence that differs.

Examples
--------
>>> default_snapshot_id({"lookbacks": [5]}, ["abc"])
's72b2bfcae6ad'
>>> g = GamePlan("g1", "b1", None, "f.csv", 9, "train", row_start=0, rows=5,
...              sequence_starts=(10, 20), sequence_lengths=(3, 2))
>>> g.check_rows(np.array([10, 11, 12, 20, 21])).tolist()
[0, 0, 0, 1, 1]
>>> g.check_rows(np.array([10, 11, 12, 13, 20]))  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
ValueError: game g1 (batch b1): PlayOn sequence 0 is cycle 10, 4 rows in the lake partition but cycle 10, 3 rows ...
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from pipeline import options, schema
from pipeline.errors import UsageError
from pipeline.features import UNKNOWN_VARIANTS
from pipeline.paths import Warehouse
from pipeline.snapshot import N_FEATURES, SPLITS, SnapshotGame, SnapshotManifest, sequence_ids
from pipeline.splits import SplitSpec, assign_splits
from pipeline.sqlfiles import statement

DEFAULT_LOOKBACKS = (5, 10, 15)
#: the builder's name in a snapshot's ``parameters`` (part of the content id: keep it)
BUILDER = "pipeline.snapshot_build"
#: the ingest manifest columns a snapshot keeps per game (``SnapshotManifest.sources``)
SOURCE_COLUMNS = ("batch_id", "source_name", "game_id", "sha256", "layout", "rows", "cycle_min", "cycle_max",
                  "observer_unum", "kickoff_time", "server_port", "status", "parquet_path", "flow_run_id",
                  "updated_at")


def default_snapshot_id(parameters: dict, sha256s: list[str], splits: dict[str, str] | None = None) -> str:
    """Content id: the same parameters over the same files, split the same way, give the same
    snapshot id (a changed split rule can never rebuild a snapshot in place under its old id)."""
    key = [parameters, sorted(sha256s)] + ([sorted(splits.items())] if splits else [])
    h = hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode())
    return "s" + h.hexdigest()[:12]


@dataclass(frozen=True)
class GamePlan:
    """One game of a snapshot as planned from the warehouse: its split, its first row in the
    feature array, and its PlayOn sequences as ``int_playon_sequences`` cut them (start cycle
    and length of each, in ``sequence_id`` order). Sent to the feature workers as it is."""

    game_id: str
    batch_id: str
    sha256: str | None
    source_name: str | None
    observer_unum: int | None
    split: str
    row_start: int
    rows: int
    sequence_starts: tuple[int, ...]
    sequence_lengths: tuple[int, ...]

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise ValueError(f"game {self.game_id}: unknown split {self.split!r}")
        if sum(self.sequence_lengths) != self.rows or len(self.sequence_starts) != len(self.sequence_lengths):
            raise ValueError(f"game {self.game_id}: its sequences cover {sum(self.sequence_lengths)} rows, "
                             f"not {self.rows}")

    def check_rows(self, cycles: np.ndarray) -> np.ndarray:
        """The cycles of the game's rows as the writer holds them (cycle order) against the plan
        (the SQL's): the same count and the same sequences (start cycle, length), so that the
        feature rows sit where the window mart's ``end_row`` points. Returns their
        ``sequence_id``; raises naming the game and the first difference."""
        where = f"game {self.game_id} (batch {self.batch_id})"
        if len(cycles) != self.rows:
            raise ValueError(f"{where}: the lake partition changed while the snapshot was built "
                             f"({len(cycles)} rows, expected {self.rows})")
        seq = sequence_ids(cycles)
        starts = np.flatnonzero(np.r_[True, np.diff(seq) != 0]) if len(seq) else np.zeros(0, np.int64)
        got = list(zip(cycles[starts].tolist(), np.diff(np.r_[starts, len(seq)]).tolist()))
        want = list(zip(self.sequence_starts, self.sequence_lengths))
        if got != want:
            k = next((i for i, (a, b) in enumerate(zip(got, want)) if a != b), min(len(got), len(want)))
            say = lambda s, i: f"cycle {s[i][0]}, {s[i][1]} rows" if i < len(s) else "none"  # noqa: E731
            raise ValueError(f"{where}: PlayOn sequence {k} is {say(got, k)} in the lake partition but "
                             f"{say(want, k)} in int_playon_sequences ({len(got)} vs {len(want)} sequences); "
                             "refresh the warehouse (`ss2d sql --tests`) and build again")
        return seq

    def entry(self) -> SnapshotGame:
        return SnapshotGame(self.game_id, self.batch_id, self.sha256, self.source_name, self.split, self.rows,
                            self.row_start)


@dataclass(frozen=True)
class BuildPlan:
    """Everything a build writes, decided before any file is written."""

    snapshot_id: str
    lookbacks: tuple[int, ...]
    unknown: str
    row_targets: bool
    parameters: dict
    games: tuple[GamePlan, ...]
    sources: tuple[dict, ...]  # the ingest manifest row of every game (lineage)

    @property
    def n_rows(self) -> int:
        return sum(g.rows for g in self.games)

    def games_table(self) -> pa.Table:
        """The games as ``dim_snapshot_games`` rows."""
        games = self.games
        return pa.table({
            "snapshot_id": [self.snapshot_id] * len(games),
            "game_id": [g.game_id for g in games], "batch_id": [g.batch_id for g in games],
            "sha256": [g.sha256 for g in games], "source_name": [g.source_name for g in games],
            "observer_unum": pa.array([g.observer_unum for g in games], pa.int8()),
            "split": [g.split for g in games],
            "rows": pa.array([g.rows for g in games], pa.int64()),
            "row_start": pa.array([g.row_start for g in games], pa.int64())})

    def manifest(self, windows: dict) -> SnapshotManifest:
        return SnapshotManifest(
            snapshot_id=self.snapshot_id, created_at=dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            n_rows=self.n_rows, n_features=N_FEATURES, feature_columns=list(schema.FEATURE_COLUMNS),
            lookbacks=list(self.lookbacks), parameters=self.parameters, games=[g.entry() for g in self.games],
            windows=windows, sources=list(self.sources))


def check_options(lookbacks, unknown, split) -> tuple[tuple[int, ...], SplitSpec]:
    """The sorted, distinct lookbacks and a ``SplitSpec``, or a ``ValueError`` (before any IO)."""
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
    ordered by game id, with their sequences (``sql/snapshot/games.sql``). Raises when the
    manifest's row count disagrees with the lake's."""
    rel = con.execute(statement("snapshot/games"))
    cols = [d[0] for d in rel.description]
    rows = sorted((dict(zip(cols, r)) for r in rel.fetchall()), key=lambda r: (r["game_id"], r["batch_id"]))
    if batches is not None:
        bs = set(batches)
        rows = [r for r in rows if r["batch_id"] in bs]
    if games is not None:
        gs = set(games)
        rows = [r for r in rows if r["game_id"] in gs]
        missing = gs - {r["game_id"] for r in rows}
        if missing:
            raise UsageError(f"games not in the warehouse (manifest + lake): {sorted(missing)[:10]}",
                             fix="give game ids of stored games (the ingest report lists them)")
    seen, out = set(), []
    for r in rows:
        if r["game_id"] in seen:
            continue
        seen.add(r["game_id"])
        if r["rows"] is not None and int(r["rows"]) != int(r["lake_rows"]):
            raise UsageError(f"game {r['game_id']} (batch {r['batch_id']}, {r['source_name']}): the manifest "
                             f"says {r['rows']} rows, the lake partition holds {r['lake_rows']}",
                             fix=f"`ss2d doctor` checks the warehouse; a re-ingest of batch {r['batch_id']} repairs it")
        out.append(r)
    return out


def source_row(g: dict) -> dict:
    """The lineage kept of a game's manifest row (dates as ISO text)."""
    return {k: (g[k].isoformat() if isinstance(g.get(k), (dt.datetime, dt.date)) else g.get(k))
            for k in SOURCE_COLUMNS}


def plan_build(con, wh: Warehouse, *, lookbacks: tuple[int, ...], split: SplitSpec, unknown: str,
               batches=None, games=None, snapshot_id: str | None = None, row_targets: bool = False) -> BuildPlan:
    """The games of the snapshot in file order, their splits, rows and sequences, and its id (on a
    refreshed connection; options already checked)."""
    chosen = select_games(con, batches=batches, games=games)
    if not chosen:
        if batches is None and games is None:
            raise UsageError(f"no stored games to put in a snapshot in {wh.root}",
                             fix="ingest a batch first (ss2d ingest DIR), or pass --warehouse")
        raise UsageError(f"no stored games to put in a snapshot in {wh.root} among batches={batches}, games={games}",
                         fix="check the ids (`ss2d ingest --show-last --batch-id B` lists a batch's games), or leave "
                             "--batches/--games out")
    split_of = assign_splits(((g["game_id"], g["batch_id"]) for g in chosen), split)
    parameters = {"lookbacks": list(lookbacks), "unknown": unknown, "split": split.to_dict(),
                  "batches": sorted(batches) if batches is not None else None,
                  "games": sorted(games) if games is not None else None, "row_targets": row_targets,
                  "builder": BUILDER, "pipeline_version": schema.PIPELINE_VERSION}
    sid = snapshot_id or default_snapshot_id(parameters, [g["sha256"] or g["game_id"] for g in chosen], split_of)
    planned, row = [], 0
    for g in chosen:
        planned.append(GamePlan(g["game_id"], g["batch_id"], g["sha256"], g["source_name"], g["observer_unum"],
                                split_of[g["game_id"]], row, int(g["lake_rows"]),
                                tuple(int(c) for c in g["sequence_starts"]),
                                tuple(int(n) for n in g["sequence_lengths"])))
        row += planned[-1].rows
    return BuildPlan(sid, tuple(lookbacks), unknown, row_targets, parameters, tuple(planned),
                     tuple(source_row(g) for g in chosen))


