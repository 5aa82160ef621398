"""The training snapshot: the contract between the warehouse (writer) and the trainer.

A snapshot directory (``paths.SNAPSHOT_DIR``) holds the files named in ``pipeline.paths``:

- ``features.f32`` (``SNAPSHOT_FEATURES``): one contiguous C-order float32 array of shape
  (n_rows, 184): the scaled, imputed noisy features (``pipeline.snapshot.features``), rows in (game, cycle)
  order, games in the order of ``manifest.games``; row ``r`` starts at byte ``feature_offset(r)``.
- ``rows.parquet`` (``SNAPSHOT_ROWS``, ``rows_schema``): one row per feature row: ``row`` (int64),
  ``game_id``, ``batch_id``, ``cycle``, ``sequence_id`` (int32, 0-based PlayOn sequence number
  within the game: unique with ``game_id``; ``pipeline.schema.sequence_ids`` in Python, ``int_playon_sequences`` in
  the warehouse) and the observer's accurate position ``a_obs_x/y``; the 22 targets
  ``a_opp<u>_x/y`` (raw metres) only when built with ``row_targets=True`` (``parameters``
  says; they are in ``windows.parquet`` anyway and would cost ~8 % of the feature array).
- ``windows.parquet`` (``SNAPSHOT_WINDOWS``, ``WINDOW_COLUMNS``): the window index, one row per
  (lookback, window), ordered by ``WINDOWS_ORDER`` (game, sequence_id, lookback, end_row; readers
  select a lookback and sort by end_row): ``snapshot_id``, ``game_id``, ``batch_id``, ``sequence_id``,
  ``lookback`` (int16), ``end_cycle``, ``end_row`` (int64, row of the window's last step in the
  feature array; inputs are rows end_row-L+1 .. end_row, all in one sequence), ``split``,
  targets ``a_opp<u>_x/y`` (float32 metres), strata ``n_opp<u>_pos_count`` (int16, NULL =
  unknown) and ``dist_opp<u>`` (float32, accurate distance observer - opponent, metres,
  rounded to 1/128 m).
- ``manifest.json`` (``SNAPSHOT_MANIFEST``): ``SnapshotManifest`` (``sources``: the ingest
  manifest row of every game, with the CSV's sha256, so that a model traces back to its files).

The one writer: ``pipeline.snapshot.build.build_snapshot`` (from a warehouse); tests and
benchmarks ingest their files into a temporary warehouse and build through it too. Readers open
a snapshot with ``open_snapshot`` (a directory) or ``resolve_snapshot`` (a directory or an id).

Examples
--------
>>> feature_offset(2)
1472
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline import paths, schema
from pipeline.errors import UsageError
from pipeline.paths import Warehouse

#: The splits a game can be in (``pipeline.snapshot.splits`` assigns them), in report order.
SPLITS = ("train", "validation", "test")

#: ``features.f32``: dtype and row width (row ``r`` starts at ``feature_offset(r)``).
FEATURE_DTYPE = np.dtype(np.float32)
N_FEATURES = len(schema.FEATURE_COLUMNS)

#: ``windows.parquet``: (name, DuckDB type) of its columns, the rows of ``sql/marts/fct_windows.sql``.
WINDOW_COLUMNS: tuple[tuple[str, str], ...] = (
    ("snapshot_id", "varchar"), ("game_id", "varchar"), ("batch_id", "varchar"), ("sequence_id", "integer"),
    ("lookback", "smallint"), ("end_cycle", "integer"), ("end_row", "bigint"), ("split", "varchar"),
    *((c, "float") for c in schema.TARGET_COLUMNS),
    *((f"n_{o}_pos_count", "smallint") for o in schema.OPPONENTS),
    *((f"dist_{o}", "float") for o in schema.OPPONENTS))
#: The order of the rows of ``windows.parquet``.
WINDOWS_ORDER = ("game_id", "sequence_id", "lookback", "end_row")
_ARROW_TYPES = {"varchar": pa.string(), "integer": pa.int32(), "smallint": pa.int16(), "bigint": pa.int64(),
                "float": pa.float32()}


def window_schema() -> pa.Schema:
    """The Arrow schema of ``windows.parquet``."""
    return pa.schema([pa.field(n, _ARROW_TYPES[t]) for n, t in WINDOW_COLUMNS])


def rows_schema(row_targets: bool) -> pa.Schema:
    """The Arrow schema of ``rows.parquet`` (the 22 targets only with ``row_targets``)."""
    fields = [("row", pa.int64()), ("game_id", pa.string()), ("batch_id", pa.string()), ("cycle", pa.int32()),
              ("sequence_id", pa.int32())]
    if row_targets:
        fields += [(c, pa.float32()) for c in schema.TARGET_COLUMNS]
    fields += [("a_obs_x", pa.float32()), ("a_obs_y", pa.float32())]
    return pa.schema(fields)


def feature_offset(row: int) -> int:
    """Byte offset of feature row ``row`` in ``features.f32``."""
    return row * N_FEATURES * FEATURE_DTYPE.itemsize



@dataclass
class SnapshotGame:
    game_id: str
    batch_id: str
    sha256: str
    source_name: str
    split: str
    rows: int
    row_start: int  # first row of the game in features.f32


@dataclass
class SnapshotManifest:
    snapshot_id: str
    created_at: str
    n_rows: int
    n_features: int
    feature_columns: list[str]
    lookbacks: list[int]
    parameters: dict
    games: list[SnapshotGame]
    windows: dict = field(default_factory=dict)  # {"5": {"train": n, ...}, ...}
    sources: list = field(default_factory=list)  # ingest manifest rows of the games (lineage)

    def __post_init__(self) -> None:
        self.games = [g if isinstance(g, SnapshotGame) else SnapshotGame(**g) for g in self.games]
        if self.n_features != len(self.feature_columns):
            raise ValueError(f"snapshot {self.snapshot_id}: n_features {self.n_features} != "
                             f"{len(self.feature_columns)} feature columns")
        if list(self.feature_columns) != list(schema.FEATURE_COLUMNS):
            raise ValueError(f"snapshot {self.snapshot_id}: feature order differs from pipeline.schema")
        bad = {g.split for g in self.games} - set(SPLITS)
        if bad:
            raise ValueError(f"snapshot {self.snapshot_id}: unknown split(s) {sorted(bad)}")

    def games_in(self, split: str) -> list[SnapshotGame]:
        return [g for g in self.games if g.split == split]

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, default=str)

    @classmethod
    def from_json(cls, text: str) -> "SnapshotManifest":
        return cls(**json.loads(text))


@dataclass
class Snapshot:
    """An opened snapshot: the memory-mapped features, the window index and the manifest."""

    path: Path
    manifest: SnapshotManifest
    features: np.ndarray  # memmap, read-only
    windows: pa.Table

    @property
    def snapshot_id(self) -> str:
        return self.manifest.snapshot_id

    def rows(self) -> pa.Table:
        return pq.read_table(self.path / paths.SNAPSHOT_ROWS)


def open_snapshot(path: str | Path) -> Snapshot:
    path = Path(path)
    manifest = SnapshotManifest.from_json((path / paths.SNAPSHOT_MANIFEST).read_text())
    feats = np.memmap(path / paths.SNAPSHOT_FEATURES, dtype=FEATURE_DTYPE, mode="r",
                      shape=(manifest.n_rows, manifest.n_features))
    windows = pq.read_table(path / paths.SNAPSHOT_WINDOWS)
    return Snapshot(path, manifest, feats, windows)


def resolve_snapshot(ref: str, wh: Warehouse | None = None) -> Snapshot:
    """A snapshot from its directory or its id (under ``wh``'s ``snapshots/``; ``wh`` None: a
    directory only); a reference that names neither is a ``UsageError``."""
    p = Path(ref)
    if not (p / paths.SNAPSHOT_MANIFEST).exists():
        if not paths.is_id(ref) or wh is None:
            raise UsageError(f"snapshot {ref!r}: no snapshot directory ({paths.SNAPSHOT_MANIFEST}) there, "
                             f"and not a snapshot id ({paths.ID_PATTERN})",
                             fix=f"give a snapshot id under {wh.snapshots} or a snapshot's directory" if wh is not None
                             else "give a snapshot's directory")
        p = wh.snapshot_dir(ref)
        if not (p / paths.SNAPSHOT_MANIFEST).exists():
            raise UsageError(f"snapshot {ref!r}: no {paths.SNAPSHOT_MANIFEST} at {ref} or {p}",
                             fix="build one with `ss2d build-training`, or give a snapshot's directory")
    return open_snapshot(p)
