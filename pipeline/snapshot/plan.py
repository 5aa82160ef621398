"""The plan of a snapshot build: every decision made before a file is written (the first step of
``pipeline.snapshot.build``: plan -> write -> publish).

``plan_build`` reads the games from the refreshed warehouse as ``sql/snapshot/games.sql`` chooses
and orders them (current manifest rows whose partition is in the lake, of the batches or games
asked for, one per game id - the first batch wins - by game id, with the PlayOn sequences
``int_playon_sequences`` cut them into), gives each its split (``pipeline.snapshot.splits``) and
its first row in the feature array, and names the snapshot. The result is a frozen ``BuildPlan``
of ``GamePlan`` rows; the writers only follow it.

Checks of the plan step: ``check_batch_ids`` (a pure read, before the build writes anything:
every batch id of ``validation_batches``, ``test_batches`` or ``batches`` is one the manifest
knows), ``check_held_out`` (a held-out batch or game has a stored game in the selection),
``check_rows_match`` (where the build skipped the ``sql/tests`` assertions: the chosen games pass
the one that compares the manifest's rows with the lake's) and ``existing_snapshot`` (a snapshot id names one content: the same content again is a no-op,
another content under a recorded id is refused; ``content_id``).

The warehouse decides row order and sequences: the window mart's ``end_row`` is a game's
``row_start`` plus the row's number in cycle order, and ``sequence_id`` is the SQL's.
``GamePlan.check_rows`` holds the feature writer to that: a game whose rows (read from its
partition, put in cycle order, cut by ``pipeline.schema.sequence_ids``) differ from its plan
fails the build, naming the game and the first sequence that differs.

Over 400 lines on purpose: every decision a build makes before it writes a byte (the games, the
split, the ids, the checks that refuse it) is here, so that ``pipeline.snapshot.build`` only
carries a plan out.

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
import pyarrow.parquet as pq

from pipeline import schema
from pipeline.errors import UsageError
from pipeline.paths import Warehouse
from pipeline.schema import sequence_ids
from pipeline.snapshot import N_FEATURES, SPLITS, SnapshotGame, SnapshotManifest
from pipeline.snapshot.spec import SnapshotSpec
from pipeline.snapshot.splits import NO_MIN_GAMES, SplitSpec, assign_splits
from pipeline.warehouse.sqlfiles import statement

#: the builder's name in a snapshot's ``parameters``: part of the content id, so it stays the name
#: the first snapshots recorded (the module has moved since) and the same content keeps its id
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


def content_id(parameters: dict, games) -> str:
    """The content id of a snapshot's ``parameters`` and games (``GamePlan`` or ``SnapshotGame``:
    their sha256, game id and split): equal exactly when two snapshots hold the same content.
    A plan's default snapshot id is this id (``plan_build``)."""
    games = list(games)
    return default_snapshot_id(parameters, [g.sha256 or g.game_id for g in games], {g.game_id: g.split for g in games})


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

    @property
    def content_id(self) -> str:
        return content_id(self.parameters, self.games)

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


def known_batches(wh: Warehouse, con=None) -> list[str]:
    """The batch ids the warehouse's manifest records (sorted; none without a database). Read
    through ``con`` or a read-only connection, so that a check made with it writes nothing."""
    from pipeline.warehouse import db, object_kind

    if con is None and not wh.database.exists():
        return []
    own = con is None
    con = con or db.connect(wh, read_only=True, copy_when_busy=True)
    try:
        if object_kind(con, "manifest") is None:
            return []
        return [r[0] for r in con.execute(statement("snapshot/known_batches")).fetchall()]
    finally:
        if own:
            con.close()


def _say_known(known) -> str:
    known = sorted(known)
    return ", ".join(known[:20]) + (f" ... ({len(known)} in all)" if len(known) > 20 else "") if known else "none"


#: the names ``check_batch_ids`` gives the lists it checks (the parameters; the CLI passes its options')
BATCH_LISTS = {"batches": "batches", "validation_batches": "validation_batches", "test_batches": "test_batches"}


def check_batch_ids(wh: Warehouse, split: SplitSpec, batches=None, con=None, *, names: dict | None = None) -> None:
    """Every batch id a split option (``validation_batches``, ``test_batches``) or ``batches``
    names is one the warehouse knows; else a ``UsageError`` naming the unknown ids and the known
    ones. A pure read: callers run it before anything is written (a typo must not give a
    snapshot with no test games)."""
    names = {**BATCH_LISTS, **(names or {})}
    asked = {names["batches"]: list(batches or ()), names["validation_batches"]: list(split.validation_batches),
             names["test_batches"]: list(split.test_batches)}
    if not any(asked.values()):
        return
    known = set(known_batches(wh, con))
    for option, ids in asked.items():
        unknown = sorted(set(ids) - known)
        if unknown:
            raise UsageError(f"{option}: unknown batch id{'s' if len(unknown) > 1 else ''} "
                             f"{', '.join(map(repr, unknown))} in {wh.root} (known batches: {_say_known(known)})",
                             fix="pass batch ids of ingested batches")


def check_held_out(split: SplitSpec, chosen: list[dict]) -> None:
    """A held-out batch or game (of the batch or games method) that has no game among those the
    snapshot takes would leave its split silently empty: refused, naming it and the known ones."""
    if split.method == "batch":
        have, pairs = {g["batch_id"] for g in chosen}, (("--validation-batches", split.validation_batches),
                                                        ("--test-batches", split.test_batches))
        what = "batch"
    elif split.method == "games":
        have, pairs = {g["game_id"] for g in chosen}, (("--validation-games", split.validation_games),
                                                       ("--test-games", split.test_games))
        what = "game"
    else:
        return
    for option, ids in pairs:
        missing = sorted(set(ids) - have)
        if missing:
            raise UsageError(f"{option}: {what} id{'s' if len(missing) > 1 else ''} {', '.join(map(repr, missing))} "
                             f"ha{'ve' if len(missing) > 1 else 's'} no stored game in the snapshot's selection "
                             f"(known {what}s: {_say_known(have)})",
                             fix=f"pass {what} ids with stored games")


def select_games(con, *, batches=None, games=None) -> list[dict]:
    """Current manifest rows of the games in the lake (of ``batches`` and ``games``), one per game
    id, in the snapshot's order, with their sequences: the choice and the order are the SQL's
    (``sql/snapshot/games.sql``: the first batch wins, by game id). A game asked for that is not
    stored is refused."""
    rel = con.execute(statement("snapshot/games"), [None if batches is None else list(batches),
                                                    None if games is None else list(games)])
    cols = [d[0] for d in rel.description]
    rows = [dict(zip(cols, r)) for r in rel.fetchall()]
    if games is not None:
        missing = set(games) - {r["game_id"] for r in rows}
        if missing:
            raise UsageError(f"games not in the warehouse (manifest + lake): {sorted(missing)[:10]}",
                             fix="give game ids of stored games (the ingest report lists them)")
    return rows


#: the assertion a game's rows are checked by: a snapshot never takes a game whose manifest row
#: and lake partition disagree, even when the build skips the assertions (``spec.check`` False)
ROWS_ASSERTION = "tests/manifest_rows_equal_lake_rows"


def check_rows_match(con, chosen: list[dict]) -> None:
    """The ``ROWS_ASSERTION``'s rows of the ``chosen`` games: a ``UsageError`` naming the first
    (by game id), none when it holds for all of them."""
    rel = con.execute(statement(ROWS_ASSERTION))
    cols = [d[0] for d in rel.description]
    keys = {(g["batch_id"], g["game_id"]) for g in chosen}
    bad = [r for r in (dict(zip(cols, row)) for row in rel.fetchall()) if (r["batch_id"], r["game_id"]) in keys]
    if bad:
        r = min(bad, key=lambda r: (r["game_id"], r["batch_id"]))
        raise UsageError(f"game {r['game_id']} (batch {r['batch_id']}, {r['source_name']}): the manifest "
                         f"says {r['manifest_rows']} rows, the lake partition holds {r['lake_rows']}",
                         fix=f"`ss2d doctor` checks the warehouse; a re-ingest of batch {r['batch_id']} repairs it")


def no_games(root, batches=None, games=None) -> UsageError:
    """The one-line error of a snapshot with no games to put in it (the warehouse holds none, or
    none of the batches or games asked for)."""
    if batches is None and games is None:
        return UsageError(f"no games stored in {root}", fix="ingest a batch first")
    which = " and ".join(f"{kind} {', '.join(sorted(ids)) or '(none)'}"
                         for kind, ids in (("batches", batches), ("games", games)) if ids is not None)
    return UsageError(f"no games of {which} stored in {root}",
                      fix="ingest them first, or leave the batches and games unset (every stored game)")


def check_games_stored(wh: Warehouse, batches=None, split: SplitSpec | None = None, *, con=None) -> int:
    """The number of games the manifest stores (of ``batches``), or ``no_games``; with a ``split``
    that has floors (``min_games``), also the split of those games checked against them
    (``pipeline.snapshot.splits.check_split_counts``): the cheap check a run makes before it builds a
    snapshot (read-only; nothing is created where no warehouse is). The build checks its own
    selection again (``plan_build``)."""
    from pipeline.warehouse import db
    from pipeline.ingest.manifest import stored_game_count

    n, pairs = 0, []
    own = con is None and wh.database.is_file()
    if own:
        con = db.connect(wh, read_only=True, copy_when_busy=True)
    if con is not None:
        try:
            n = stored_game_count(con, batches)
            if n and split is not None and split.min_games != NO_MIN_GAMES:
                pairs = stored_games(con, batches)
        finally:
            if own:
                con.close()
    if n == 0:
        raise no_games(wh.root, batches)
    if pairs:
        assign_splits(pairs, split, where=where_games(wh.root, batches))
    return n


def stored_games(con, batches=None) -> list[tuple[str, str]]:
    """``(game_id, batch_id)`` of every stored game (of ``batches``), one per game id, the first
    batch winning as in ``select_games`` (``sql/snapshot/stored_games.sql``)."""
    from pipeline.ingest.manifest import STORED_STATUSES

    args = [[str(s) for s in STORED_STATUSES], None if batches is None else list(batches)]
    return [tuple(r) for r in con.execute(statement("snapshot/stored_games"), args).fetchall()]


def where_games(root, batches=None, games=None) -> str:
    """How a refusal names the games a snapshot would take: the warehouse, and the batches or
    games asked for."""
    which = [f"{kind} {', '.join(sorted(ids))}" for kind, ids in (("batches", batches), ("games", games))
             if ids is not None]
    return f"{root}" + (f" ({'; '.join(which)})" if which else "")


def preflight(wh: Warehouse, spec: SnapshotSpec, *, names: dict | None = None) -> int:
    """The checks of a build that only read, made before anything is written (the build makes
    them first; a flow makes them before its tasks, to end ``Failed`` in one line): the batch ids
    named are known (``check_batch_ids``), and games are stored, enough for the split's floors
    (``check_games_stored``). A warehouse with no games at all says that first. Returns the
    number of stored games. Both read through one read-only connection that waits silently
    (a copy when the database is busy): the build's own writer connection says it waits."""
    from pipeline.warehouse import db

    con = db.connect(wh, read_only=True, copy_when_busy=True, notify=None) \
        if wh.database.is_file() else None
    try:
        try:
            check_batch_ids(wh, spec.split, spec.batches, con, names=names)
        except UsageError:
            try:
                check_games_stored(wh, con=con)
            except UsageError:
                raise no_games(wh.root, spec.batches) from None
            raise
        return check_games_stored(wh, spec.batches, spec.split if spec.games is None else None, con=con)
    finally:
        if con is not None:
            con.close()


def source_row(g: dict) -> dict:
    """The lineage kept of a game's manifest row (dates as ISO text)."""
    return {k: (g[k].isoformat() if isinstance(g.get(k), (dt.datetime, dt.date)) else g.get(k))
            for k in SOURCE_COLUMNS}


def plan_build(con, wh: Warehouse, *, lookbacks: tuple[int, ...], split: SplitSpec, unknown: str,
               batches=None, games=None, snapshot_id: str | None = None, row_targets: bool = False,
               asserted: bool = False) -> BuildPlan:
    """The games of the snapshot in file order, their splits, rows and sequences, and its id (on a
    refreshed connection; options already checked). ``asserted``: the ``sql/tests`` assertions
    passed on ``con`` (the build's checks), else the chosen games are checked by the row
    assertion here (``check_rows_match``)."""
    chosen = select_games(con, batches=batches, games=games)
    if not chosen:
        raise no_games(wh.root, batches, games)
    if not asserted:
        check_rows_match(con, chosen)
    check_held_out(split, chosen)
    split_of = assign_splits(((g["game_id"], g["batch_id"]) for g in chosen), split,
                             where=where_games(wh.root, batches, games))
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


def existing_snapshot(con, wh: Warehouse, plan: BuildPlan):
    """The published snapshot of ``plan``'s id when it holds the plan's content (the build is then a
    no-op), None when there is none to keep (no recorded snapshot of that id, or its folder is
    gone or damaged: it is built again). A recorded snapshot of that id with another content (an
    explicit ``snapshot_id`` reused after more games arrived, other parameters) is refused: runs
    and evaluations name snapshots by id, so an id names one immutable content."""
    from pipeline import paths
    from pipeline.snapshot import open_snapshot

    sid = plan.snapshot_id
    recorded = con.execute(statement("snapshot/recorded_snapshot"), [sid]).fetchone()
    dest = wh.snapshot_dir(sid)
    if recorded is None or not (dest / paths.SNAPSHOT_MANIFEST).is_file():
        return None
    try:
        snap = open_snapshot(dest)
        pq.read_schema(snap.file("windows"))  # its files are there (a damaged one: built again)
        snap.file("rows").stat()
    except (OSError, ValueError, KeyError, TypeError, pa.ArrowException):
        return None
    old = snap.manifest
    if content_id(old.parameters, old.games) == plan.content_id:
        return snap
    raise UsageError(f"snapshot id {sid!r} already names another snapshot ({len(old.games)} games, built "
                     f"{old.created_at}; this build would hold {len(plan.games)} games"
                     f"{'' if old.parameters == plan.parameters else ', other parameters'}); a snapshot id "
                     "names one immutable content",
                     fix="pass a new --snapshot-id, or leave it out for the content's own id")
