"""The training snapshot: the contract between the warehouse (writer) and the trainer.

A snapshot directory (``paths.SNAPSHOT_DIR``) describes itself (after lerobot's ``info.json``):
its ``manifest.json`` (``paths.SNAPSHOT_MANIFEST``, ``SnapshotManifest``) records the names of its
other files (``files``: role -> name, ``FILES`` by default) and the window index's schema
(``window_schema``: ``WindowSchema``, its columns and types, their groups, the file's row order and
the distance step), so that a reader asks the manifest, never a list of its own. A manifest
written before those fields opens with the contract's defaults (what every older build wrote).

- ``features.f32`` (``files["features"]``): one contiguous C-order float32 array of shape
  (n_rows, 184): the scaled, imputed noisy features (``pipeline.snapshot.features``), rows in (game, cycle)
  order, games in the order of ``manifest.games``; row ``r`` starts at byte ``feature_offset(r)``.
- ``rows.parquet`` (``files["rows"]``, ``rows_schema``): one row per feature row: ``row`` (int64),
  ``game_id``, ``batch_id``, ``cycle``, ``sequence_id`` (int32, 0-based PlayOn sequence number
  within the game: unique with ``game_id``; ``pipeline.schema.sequence_ids`` in Python, ``int_playon_sequences`` in
  the warehouse) and the observer's accurate position ``a_obs_x/y``; the 22 targets
  ``a_opp<u>_x/y`` (raw metres) only when built with ``row_targets=True`` (``parameters``
  says; they are in ``windows.parquet`` anyway and would cost ~8 % of the feature array).
- ``windows.parquet`` (``files["windows"]``, ``WINDOW_COLUMNS``): the window index, one row per
  (lookback, window), ordered by ``WINDOWS_ORDER`` (game, sequence_id, lookback, end_row): ``snapshot_id``,
  ``game_id``, ``batch_id``, ``sequence_id``, ``lookback`` (int16), ``end_cycle``, ``end_row`` (int64,
  row of the window's last step in the feature array; inputs are rows end_row-L+1 .. end_row, all
  in one sequence), ``split``, targets ``a_opp<u>_x/y`` (float32 metres), strata
  ``n_opp<u>_pos_count`` (int16, NULL = unknown) and ``dist_opp<u>`` (float32, accurate distance
  observer - opponent, metres, rounded to ``DIST_STEP``). ``Snapshot.windows(split, lookback)``
  is the reader: one split and lookback, in ``end_row`` order.
- ``manifest.json``: ``SnapshotManifest`` (also ``sources``: the ingest manifest row of every
  game, with the CSV's sha256, so that a model traces back to its files).

The one writer: ``pipeline.snapshot.build.build_snapshot`` (from a warehouse); tests and
benchmarks ingest their files into a temporary warehouse and build through it too. Readers open
a snapshot with ``open_snapshot`` (a directory) or ``resolve_snapshot`` (a directory or an id).
The warehouse's ``fct_windows`` view over the snapshots' window files is made by the snapshot
wing too (``pipeline.snapshot.view``).

Examples
--------
>>> feature_offset(2)
1472
>>> m = SnapshotManifest.from_json('{"snapshot_id": "s0", "created_at": "", "n_rows": 0, "n_features": 184, '
...     '"feature_columns": %s, "lookbacks": [5], "parameters": {}, "games": []}' % json.dumps(schema.FEATURE_COLUMNS))
>>> m.files["windows"], m.window_schema.dist_step   # an older manifest: the contract's defaults
('windows.parquet', 0.0078125)
"""

from __future__ import annotations

import functools
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from pipeline import paths, schema
from pipeline.errors import UsageError
from pipeline.paths import Warehouse

#: The splits a game can be in (``pipeline.snapshot.splits`` assigns them), in report order.
SPLITS = ("train", "validation", "test")

#: ``features.f32``: dtype and row width (row ``r`` starts at ``feature_offset(r)``).
FEATURE_DTYPE = np.dtype(np.float32)
N_FEATURES = len(schema.FEATURE_COLUMNS)

#: The files of a snapshot besides its manifest, by role (what ``SnapshotManifest.files`` records;
#: a manifest without the field names these).
FILES = {"features": "features.f32", "rows": "rows.parquet", "windows": "windows.parquet"}

#: ``windows.parquet``'s strata: distances are rounded to this step (metres) so that the column
#: compresses (``sql/marts/fct_windows.sql`` is rendered with its inverse, ``dist_steps_per_m``).
DIST_STEP = 1.0 / 128
#: ``windows.parquet``'s column groups: the targets, the noisy pos_count and the accurate distance
#: of each opponent (in ``schema.OPPONENTS`` order).
WINDOW_TARGETS = tuple(schema.TARGET_COLUMNS)
WINDOW_POS_COUNTS = tuple(f"n_{o}_pos_count" for o in schema.OPPONENTS)
WINDOW_DISTANCES = tuple(f"dist_{o}" for o in schema.OPPONENTS)
#: ``windows.parquet``: (name, DuckDB type) of its columns, the rows of ``sql/marts/fct_windows.sql``.
WINDOW_COLUMNS: tuple[tuple[str, str], ...] = (
    ("snapshot_id", "varchar"), ("game_id", "varchar"), ("batch_id", "varchar"), ("sequence_id", "integer"),
    ("lookback", "smallint"), ("end_cycle", "integer"), ("end_row", "bigint"), ("split", "varchar"),
    *((c, "float") for c in WINDOW_TARGETS),
    *((c, "smallint") for c in WINDOW_POS_COUNTS),
    *((c, "float") for c in WINDOW_DISTANCES))
#: The order of the rows of ``windows.parquet``.
WINDOWS_ORDER = ("game_id", "sequence_id", "lookback", "end_row")
_ARROW_TYPES = {"varchar": pa.string(), "integer": pa.int32(), "smallint": pa.int16(), "bigint": pa.int64(),
                "float": pa.float32()}


def _tuples(value) -> tuple:
    return tuple(tuple(v) if isinstance(v, list) else v for v in value)


@dataclass(frozen=True)
class WindowSchema:
    """What ``windows.parquet`` holds, as its manifest records it (``SnapshotManifest.window_schema``):
    its columns with their DuckDB types, the groups a reader takes as arrays, the file's row order
    and the step the distances are rounded to. The defaults are the contract's."""

    columns: tuple[tuple[str, str], ...] = WINDOW_COLUMNS
    order: tuple[str, ...] = WINDOWS_ORDER
    dist_step: float = DIST_STEP
    targets: tuple[str, ...] = WINDOW_TARGETS
    pos_counts: tuple[str, ...] = WINDOW_POS_COUNTS
    distances: tuple[str, ...] = WINDOW_DISTANCES

    def __post_init__(self) -> None:
        for name in ("columns", "order", "targets", "pos_counts", "distances"):
            object.__setattr__(self, name, _tuples(getattr(self, name)))
        names = {n for n, _ in self.columns}
        missing = [c for c in (*self.order, *self.targets, *self.pos_counts, *self.distances) if c not in names]
        if missing:
            raise ValueError(f"window schema: {missing[:5]} are not among its columns")

    def arrow(self) -> pa.Schema:
        return pa.schema([pa.field(n, _ARROW_TYPES[t]) for n, t in self.columns])


def window_schema() -> pa.Schema:
    """The Arrow schema of ``windows.parquet`` (the contract's; a snapshot's own:
    ``manifest.window_schema.arrow()``)."""
    return WindowSchema().arrow()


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
    #: the snapshot's files by role (``FILES``), names relative to its directory
    files: dict = field(default_factory=lambda: dict(FILES))
    #: what ``windows.parquet`` holds (``WindowSchema``)
    window_schema: WindowSchema = field(default_factory=WindowSchema)
    sources: list = field(default_factory=list)  # ingest manifest rows of the games (lineage)

    def __post_init__(self) -> None:
        self.games = [g if isinstance(g, SnapshotGame) else SnapshotGame(**g) for g in self.games]
        if not isinstance(self.window_schema, WindowSchema):
            self.window_schema = WindowSchema(**self.window_schema)
        self.files = dict(self.files)
        if set(self.files) != set(FILES) or not all(isinstance(n, str) and n and "/" not in n and n != ".."
                                                    for n in self.files.values()):
            raise ValueError(f"snapshot {self.snapshot_id}: files must name {sorted(FILES)} inside the "
                             f"snapshot's directory, got {self.files}")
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


def read_manifest(path: str | Path) -> SnapshotManifest:
    """The manifest of the snapshot directory ``path``."""
    return SnapshotManifest.from_json((Path(path) / paths.SNAPSHOT_MANIFEST).read_text())


def column_array(table: pa.Table, columns, dtype=np.float32) -> np.ndarray:
    """(n, len(columns)) array of ``table``'s ``columns`` (a group of ``WindowSchema``), NULL as NaN."""
    if not table.num_rows:
        return np.zeros((0, len(columns)), dtype)
    out = []
    for c in columns:
        col = table.column(c)
        if col.null_count:
            col = col.cast(pa.float64()).fill_null(np.nan)
        out.append(col.to_numpy(zero_copy_only=False).astype(dtype))
    return np.stack(out, axis=1)


@dataclass
class Snapshot:
    """An opened snapshot: the manifest and the memory-mapped features; the window index is read
    on first use (``window_index``), and ``windows`` gives one split and lookback of it."""

    path: Path
    manifest: SnapshotManifest
    features: np.ndarray  # memmap, read-only

    @property
    def snapshot_id(self) -> str:
        return self.manifest.snapshot_id

    @property
    def window_schema(self) -> WindowSchema:
        return self.manifest.window_schema

    def file(self, role: str) -> Path:
        """The file of ``role`` (a key of ``FILES``), as the manifest names it."""
        return self.path / self.manifest.files[role]

    @functools.cached_property
    def window_index(self) -> pa.Table:
        """The whole window index (``windows.parquet``, in the file's order ``schema.order``)."""
        return pq.read_table(self.file("windows"))

    @property
    def lookbacks(self) -> list[int]:
        """The lookbacks the snapshot was built with (the manifest's; else those of its rows)."""
        return sorted(self.manifest.lookbacks) or self.lookbacks_with_windows()

    def lookbacks_with_windows(self) -> list[int]:
        t = self.window_index
        return sorted(pc.unique(t.column("lookback")).to_pylist()) if t.num_rows else []

    def windows(self, split: str | None, lookback: int) -> pa.Table:
        """The window rows of ``split`` (None: every split) and ``lookback``, in ``end_row`` order
        (the order of the feature rows). A lookback without windows is a ``ValueError`` naming
        those the snapshot has."""
        if split is not None and split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS} or None, got {split!r}")
        have = self.lookbacks_with_windows()
        if lookback not in have:
            raise ValueError(f"snapshot {self.snapshot_id} has no windows of lookback {lookback}; it has {have}")
        t = self.window_index
        mask = pc.equal(t.column("lookback"), lookback)
        if split is not None:
            mask = pc.and_(mask, pc.equal(t.column("split"), split))
        return t.filter(mask).sort_by("end_row")

    def rows(self) -> pa.Table:
        return pq.read_table(self.file("rows"))


def open_snapshot(path: str | Path) -> Snapshot:
    path = Path(path)
    manifest = read_manifest(path)
    feats = np.memmap(path / manifest.files["features"], dtype=FEATURE_DTYPE, mode="r",
                      shape=(manifest.n_rows, manifest.n_features))
    return Snapshot(path, manifest, feats)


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
