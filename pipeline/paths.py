"""Where everything is stored, declared once as templates (after lerobot's datasets).

The warehouse root defaults to ``<repo>/warehouse`` and is overridden by ``SS2D_WAREHOUSE``
or by passing a root explicitly. A root becomes a ``Warehouse`` once, at the edge (``Warehouse.at``:
the command line's ``--warehouse``, a flow's ``warehouse_root`` parameter, a benchmark's argument);
every library function takes that ``Warehouse`` (``wh: Warehouse``), never a root.

Examples
--------
>>> from pathlib import Path
>>> w = Warehouse(Path("/tmp/wh"))
>>> str(w.frames_partition("b1", "g0123"))
'/tmp/wh/lake/frames/batch_id=b1/game_id=g0123'

Every path the warehouse stores (manifest columns, ``dim_snapshots.path``, the views' file
patterns, the registry's files) is relative to its root (portable roots): ``Warehouse.stored`` makes
one, ``Warehouse.path`` resolves one against the current root, so that a copy, a move or a
restored backup works as the original and never reads or touches it. An absolute path of an
older warehouse - under this root, or under the root of the warehouse it was copied from -
resolves by its suffix after the root (``layout_suffix``), never by reading the other root.

>>> w.stored(w.archive_file("b1", "g0123"))
'archive/batch_id=b1/g0123.mcap'
>>> str(w.path("archive/batch_id=b1/g0123.mcap"))
'/tmp/wh/archive/batch_id=b1/g0123.mcap'
>>> str(w.path("/elsewhere/old-wh/lake/frames/batch_id=b1/game_id=g1/part-0.parquet"))
'/tmp/wh/lake/frames/batch_id=b1/game_id=g1/part-0.parquet'
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import UsageError

REPO_ROOT = Path(__file__).resolve().parent.parent
SQL_DIR = REPO_ROOT / "sql"
DEFAULT_ROOT = REPO_ROOT / "warehouse"
ENV_ROOT = "SS2D_WAREHOUSE"

LAKE_DIR = "lake"
FRAMES_DIR = LAKE_DIR + "/frames"
FRAMES_BATCH = FRAMES_DIR + "/batch_id={batch_id}"
FRAMES_PARTITION = FRAMES_BATCH + "/game_id={game_id}"
FRAMES_FILE = "part-0.parquet"
#: the lake's files as a pattern relative to the root (what the ``stg_frames`` view reads)
FRAMES_PATTERN = FRAMES_DIR + "/*/*/" + FRAMES_FILE
ARCHIVE_DIR = "archive"
ARCHIVE_BATCH = ARCHIVE_DIR + "/batch_id={batch_id}"
ARCHIVE_FILE = ARCHIVE_BATCH + "/{game_id}.mcap"
#: A model's estimates of one game, for Foxglove beside the game's archive. Kept in
#: its own tree, not under ``archive/``: a re-ingest removes every file there that the manifest
#: does not reference.
PREDICTIONS_FILE = "predictions/model_id={model_id}/batch_id={batch_id}/{game_id}.mcap"
#: The Foxglove layout that goes with a model's predictions files: the repository's
#: template (``pipeline.viewing.predictions.LAYOUT_TEMPLATE``) with the model's topics, beside them; and
#: the layout comparing two models, written when an evaluation scores two.
PREDICTIONS_LAYOUT = "predictions/model_id={model_id}/foxglove-layout.json"
COMPARISON_LAYOUT = "predictions/comparison/{model_a}_vs_{model_b}/foxglove-layout.json"
QUARANTINE_ROOT = "quarantine"
QUARANTINE_DIR = QUARANTINE_ROOT + "/batch_id={batch_id}"
#: A rejected file's byte-for-byte copy, and (apart, so that no input name can clash with a
#: reason: ``x.csv`` and ``x.csv.json`` may both be inputs) the JSON that says why.
QUARANTINE_FILES, QUARANTINE_REASONS = "files", "reasons"
QUARANTINE_FILE = QUARANTINE_DIR + "/" + QUARANTINE_FILES + "/{name}"
QUARANTINE_REASON = QUARANTINE_DIR + "/" + QUARANTINE_REASONS + "/{name}"  # {name}: fit_name(file name, REASON_SUFFIX)
REASON_SUFFIX = ".json"
#: Layout of quarantines of older versions (copy and reason side by side), still read
#: where a manifest row points there; a re-ingest moves them to the layout above.
LEGACY_REASON_SUFFIX = ".reason.json"
#: Longest file name (bytes) of common file systems (ext4, xfs, btrfs, tmpfs).
NAME_MAX = 255
DATABASE_FILE = "ss2d.duckdb"
#: One lock file per batch that a running ingest holds (``pipeline.ingest.runlock``), so that ``ss2d
#: doctor`` knows a run is writing the batch's outputs (the kernel lets go of it when the run dies).
INGEST_LOCK = ".ingest-locks/{batch_id}.lock"
SNAPSHOTS_DIR = "snapshots"
SNAPSHOT_DIR = SNAPSHOTS_DIR + "/{snapshot_id}"
MODELS_DIR = "models"
REPORTS_DIR = "reports"
#: The manifest of a training snapshot: the file that makes a directory a snapshot. It names the
#: snapshot's other files itself (``pipeline.snapshot.SnapshotManifest.files``).
SNAPSHOT_MANIFEST = "manifest.json"


#: The files a warehouse stores the paths of, as templates: ``layout_suffix`` finds one at the
#: end of an absolute path of an older (or another) warehouse. The quarantine's older
#: layout (copy and reason side by side) is one of them.
STORED_LAYOUTS = (FRAMES_PARTITION + "/" + FRAMES_FILE, ARCHIVE_FILE, QUARANTINE_FILE, QUARANTINE_REASON,
                  QUARANTINE_DIR + "/{name}", SNAPSHOT_DIR, SNAPSHOT_DIR + "/{name}", PREDICTIONS_FILE,
                  MODELS_DIR + "/runs/{run_id}/{name}", REPORTS_DIR + "/{name}", REPORTS_DIR + "/{eval_id}/{name}")


def _layout_regex(template: str) -> str:
    """A template as a regular expression: each ``{field}`` one path component."""
    out, pos = [], 0
    for m in re.finditer(r"\{\w+\}", template):
        out += [re.escape(template[pos:m.start()]), "[^/]+"]
        pos = m.end()
    return "".join(out) + re.escape(template[pos:])


#: Group 1: the layout path at the end of an absolute path (after the root it was stored
#: under; the longest prefix wins, so a root whose own path looks like the layout is skipped).
LAYOUT_SUFFIX_RE = "^/(?:.*/)?(" + "|".join(f"(?:{_layout_regex(t)})" for t in STORED_LAYOUTS) + ")$"
_LAYOUT_SUFFIX = re.compile(LAYOUT_SUFFIX_RE)


def layout_suffix(path: str) -> str | None:
    """The warehouse layout path that absolute ``path`` ends in (its part after the root of the
    warehouse that stored it), or None. Only the string is read: never the file.

    >>> layout_suffix("/a/b/wh/quarantine/batch_id=b1/files/x.csv")
    'quarantine/batch_id=b1/files/x.csv'
    >>> layout_suffix("/a/b/somewhere/else.csv") is None
    True
    """
    m = _LAYOUT_SUFFIX.match(str(path))
    return m.group(1) if m else None


def file_pattern(relative: str) -> str:
    """A relative file path as a DuckDB pattern that matches only that file: DuckDB looks for a
    pattern (a glob) under ``file_search_path`` only (``pipeline.warehouse.db`` sets it to the root), but
    for a plain relative path it tries the process's working directory first - another
    warehouse's files when one runs there. The file name's first character becomes a
    one-character class.

    >>> file_pattern("snapshots/s1/windows.parquet")
    'snapshots/s1/[w]indows.parquet'
    """
    head, _, name = str(relative).rpartition("/")
    if not name or any(c in relative for c in "*?[]{}"):
        raise ValueError(f"not a plain relative file path: {relative!r}")
    return (head + "/" if head else "") + f"[{name[0]}]{name[1:]}"


#: Every id that becomes a path component (batch, snapshot, training run): a letter or digit
#: first, then letters, digits and ``._-``, at most 128 characters (so never ``.``, ``..``, a
#: separator or a hidden name). Checked before any write; ids are refused, never rewritten.
ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$"
_ID_RE = re.compile(ID_PATTERN)


def is_id(value) -> bool:
    return isinstance(value, str) and _ID_RE.fullmatch(value) is not None


def check_id(kind: str, value: str, *, fix: str | None = None) -> str:
    """``value`` if it matches ``ID_PATTERN``, else a ``UsageError`` naming ``kind`` and the pattern.

    >>> check_id("batch id", "week-1.a")
    'week-1.a'
    >>> check_id("snapshot id", "../x")
    Traceback (most recent call last):
    ...
    pipeline.errors.UsageError: snapshot id '../x' is not allowed (ids match ^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$)
    """
    if not is_id(value):
        raise UsageError(f"{kind} {value!r} is not allowed (ids match {ID_PATTERN})", fix=fix)
    return value


def fit_name(name: str, suffix: str = "", limit: int = NAME_MAX) -> str:
    """``name + suffix`` when it fits in ``limit`` bytes, else a prefix of ``name`` and a hash
    of all of it (so distinct names stay distinct) before ``suffix``.

    >>> fit_name("a.csv", ".json")
    'a.csv.json'
    >>> n = fit_name("x" * 300, ".json"); len(n.encode()), n.endswith(".json")
    (255, True)
    """
    import hashlib

    if len((name + suffix).encode()) <= limit:
        return name + suffix
    tag = "~" + hashlib.sha256(name.encode()).hexdigest()[:16]
    room = limit - len((tag + suffix).encode())
    prefix = name.encode()[:max(room, 0)].decode("utf-8", "ignore")
    return prefix + tag + suffix


def default_root() -> Path:
    return Path(os.environ.get(ENV_ROOT, DEFAULT_ROOT))


@dataclass(frozen=True)
class Warehouse:
    """Every path of one warehouse root (made absolute, links kept, so that a path built from
    it is never read against another directory than the root; see ``stored``)."""

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(os.path.abspath(self.root)))

    @classmethod
    def at(cls, root: str | Path | None = None) -> "Warehouse":
        """The warehouse at ``root`` (None: ``SS2D_WAREHOUSE`` or ``<repo>/warehouse``): the one
        conversion of a root, made at the edges; the library takes the result."""
        return cls(Path(root) if root is not None else default_root())

    def check_root(self) -> "Warehouse":
        """This warehouse, when its root is a directory or can become one; else a ``UsageError``."""
        for p in (self.root, *self.root.parents):
            if p.exists():
                if not p.is_dir():
                    where = "" if p == self.root else f" ({p} is a file)"
                    raise UsageError(f"the warehouse root {self.root} is not a directory{where}",
                                     fix=f"pass --warehouse DIR (or set {ENV_ROOT}) naming a directory")
                break
        return self

    def resolved(self) -> "Warehouse":
        """This warehouse checked (``check_root``) and named by its real path (``~`` expanded,
        links resolved): how a run that others will find again (a flow, a served process) names it."""
        return Warehouse(self.check_root().root.expanduser().resolve())

    def inside(self, path: str | Path) -> str | None:
        """``path`` relative to the root (``/`` separators) when it lies under it, as given or
        with links resolved; else None. A relative ``path`` is taken from the working directory
        (a path the user gave)."""
        p = Path(path)
        for root in (Path(os.path.abspath(self.root)), Path(os.path.realpath(self.root))):
            for q in (Path(os.path.abspath(p)), Path(os.path.realpath(p))):
                try:
                    return q.relative_to(root).as_posix()
                except ValueError:
                    continue
        return None

    def stored(self, path: str | Path | None) -> str | None:
        """``path`` as the warehouse stores it: relative to the root, with ``/`` separators (None
        stays None). A relative ``path`` is a stored one already (relative to the root: the
        paths built from a ``Warehouse`` are absolute); an absolute one must lie under the root
        (as given or with links resolved), or end in a path of the layout (an older
        warehouse's, ``layout_suffix``), else ``ValueError``."""
        if path is None:
            return None
        p = Path(path)
        if not p.is_absolute():
            if ".." in p.parts:
                raise ValueError(f"stored path {str(path)!r} leaves the warehouse root")
            return p.as_posix()
        inside = self.inside(p)
        if inside is not None:
            return inside
        suffix = layout_suffix(str(p))
        if suffix is None:
            raise ValueError(f"{path} is not inside the warehouse {self.root}")
        return suffix

    def path(self, stored: str | Path | None) -> Path | None:
        """A stored path resolved against this (the current) root (None stays None). An absolute
        one (written by an older version, perhaps by the warehouse this one was copied from) is
        read by its layout suffix under this root; one that names no file of the layout raises
        ``ValueError`` rather than being read where it points."""
        if stored is None or stored == "":
            return None
        return self.root / self.stored(stored)

    @property
    def lake(self) -> Path:
        return self.root / LAKE_DIR

    @property
    def frames(self) -> Path:
        return self.root / FRAMES_DIR

    def ingest_lock(self, batch_id: str) -> Path:
        check_id("batch id", batch_id)
        return self.root / INGEST_LOCK.format(batch_id=batch_id)

    @property
    def ingest_locks(self) -> Path:
        return self.root / Path(INGEST_LOCK).parent

    def frames_batch(self, batch_id: str) -> Path:
        """The partitions of one batch."""
        check_id("batch id", batch_id)
        return self.root / FRAMES_BATCH.format(batch_id=batch_id)

    def frames_partition(self, batch_id: str, game_id: str) -> Path:
        check_id("batch id", batch_id)
        return self.root / FRAMES_PARTITION.format(batch_id=batch_id, game_id=game_id)

    def frames_file(self, batch_id: str, game_id: str) -> Path:
        return self.frames_partition(batch_id, game_id) / FRAMES_FILE

    @property
    def archive(self) -> Path:
        return self.root / ARCHIVE_DIR

    def archive_batch(self, batch_id: str) -> Path:
        """The archives of one batch."""
        check_id("batch id", batch_id)
        return self.root / ARCHIVE_BATCH.format(batch_id=batch_id)

    def archive_file(self, batch_id: str, game_id: str) -> Path:
        check_id("batch id", batch_id)
        return self.root / ARCHIVE_FILE.format(batch_id=batch_id, game_id=game_id)

    def predictions_file(self, model_id: str, batch_id: str, game_id: str) -> Path:
        return self.root / PREDICTIONS_FILE.format(model_id=model_id, batch_id=batch_id, game_id=game_id)

    def predictions_layout(self, model_id: str) -> Path:
        check_id("model id", model_id)
        return self.root / PREDICTIONS_LAYOUT.format(model_id=model_id)

    def comparison_layout(self, model_a: str, model_b: str) -> Path:
        check_id("model id", model_a)
        check_id("model id", model_b)
        return self.root / COMPARISON_LAYOUT.format(model_a=model_a, model_b=model_b)

    @property
    def quarantine(self) -> Path:
        return self.root / QUARANTINE_ROOT

    def quarantine_dir(self, batch_id: str) -> Path:
        check_id("batch id", batch_id)
        return self.root / QUARANTINE_DIR.format(batch_id=batch_id)

    def quarantine_file(self, batch_id: str, name: str) -> Path:
        return self.root / QUARANTINE_FILE.format(batch_id=batch_id, name=name)

    def quarantine_reason(self, batch_id: str, name: str) -> Path:
        return self.root / QUARANTINE_REASON.format(batch_id=batch_id, name=fit_name(name, REASON_SUFFIX))

    def reason_of(self, quarantine_path: str | Path) -> Path:
        """The reason file of a quarantine copy (either layout)."""
        q = Path(quarantine_path)
        if q.parent.name == QUARANTINE_FILES:
            return q.parent.parent / QUARANTINE_REASONS / fit_name(q.name, REASON_SUFFIX)
        return q.with_name(q.name + LEGACY_REASON_SUFFIX)

    @property
    def database(self) -> Path:
        return self.root / DATABASE_FILE

    def snapshot_dir(self, snapshot_id: str) -> Path:
        check_id("snapshot id", snapshot_id)
        return self.root / SNAPSHOT_DIR.format(snapshot_id=snapshot_id)

    @property
    def snapshots(self) -> Path:
        return self.root / SNAPSHOTS_DIR

    @property
    def models(self) -> Path:
        return self.root / MODELS_DIR

    @property
    def reports(self) -> Path:
        return self.root / REPORTS_DIR
