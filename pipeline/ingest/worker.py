"""The per-file work of ingest: plain Python, run on a Dask worker (or anywhere).

``ingest_file`` takes a path and what the manifest knows about that (batch, file name),
writes the outputs atomically (Parquet partition + MCAP archive, or a quarantine copy with
a JSON reason next to it) and returns the file's manifest row (an ``IngestResult``: a
``pipeline.ingest.manifest.ManifestRow`` with what the work cost). It never returns a
table. It never raises for bad input: a schema failure is quarantined; only IO errors are
retried (``IO_RETRIES`` times with backoff) and, if they persist, reported as ``failed``
(the manifest then holds no sha256 for the file, so the next run tries again).

Order of writes, so that a SIGKILL at any moment followed by a re-run ends in the state of
one clean run: new outputs first (temporary name, fsync, rename), then (in the flow process)
the manifest row is upserted, then (``sweep_batch``, in the flow) every output of the batch that no
manifest row references is removed. A re-run after a crash sees the old manifest row, redoes
the file, rewrites identical outputs, and its sweep removes what is left of the old ones.

Over 400 lines on purpose: the per-file job, its quarantine, the damage checks of what it wrote
and the batch's sweep share that order of writes; split apart, each would have to restate it.

Examples
--------
>>> plan_status(None, "abc", ok=True)
<Status.INGESTED: 'ingested'>
>>> plan_status(ManifestRow(batch_id="b", source_name="x.csv", sha256="old", status=Status.INGESTED), "new", ok=True)
<Status.REPLACED: 'replaced'>
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import hashlib
import json
import os
import resource
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from pipeline import archive, lake, schema
from pipeline.ingest import integrity
from pipeline.atomic import TMP_MARK, atomic_path, write_bytes_atomic
from pipeline.ingest.batchdir import TooLarge, escaped, open_regular, read_regular, utf8_problem
from pipeline.ingest.gamefile import GameFile, game_id_for, read_game_bytes
from pipeline.ingest.ingest_options import DEFAULTS, IngestOptions
from pipeline.paths import FRAMES_FILE, LEGACY_REASON_SUFFIX, QUARANTINE_FILES, QUARANTINE_REASONS, Warehouse
from pipeline.ingest.manifest import (CONTENT_FIELDS, GAME_FIELDS, PATH_FIELDS, STORED_FIELDS, STORED_STATUSES,
                               VERDICT_FIELDS, ManifestRow, Status)
from pipeline.problems import Reason

IO_RETRIES = 3
IO_BACKOFF_S = 0.2
#: glibc malloc settings for a process that ingests: blocks up to 32 MB (its maximum) come
#: from the heap, and freed memory stays there up to 512 MB, instead of each file's ~10-30 MB
#: buffers being mapped fresh and returned to the kernel - which cost ~2500 page faults and
#: 10-25 ms of system CPU per file (bench/ingest.py, docs/performance.md, "Ingest"). Peak RSS
#: is the same; a worker's RSS just stays at its peak between files.
MALLOC_MMAP_THRESHOLD = 32 << 20
MALLOC_TRIM_THRESHOLD = 512 << 20


def _retry_io(fn, *args, attempts: int = IO_RETRIES):
    """Call ``fn(*args)``, retrying OSError only; returns (result, tries)."""
    for i in range(attempts):
        try:
            return fn(*args), i + 1
        except OSError:
            if i == attempts - 1:
                raise
            time.sleep(IO_BACKOFF_S * 2 ** i)
    raise AssertionError("unreachable")


@dataclass(slots=True, kw_only=True)
class IngestResult(ManifestRow):
    """What the worker returns for one file: its manifest row, and what the work found and cost
    (for the report; not stored)."""

    #: the input file's path (escaped where not UTF-8)
    source_path: str | None = None
    #: bytes written (outputs or quarantine copy)
    bytes_out: int = 0
    io_tries: int = 1
    #: what was wrong with the stored outputs that were rewritten (same bytes as before), or None
    repaired: str | None = None
    cpu_s: float | None = None
    wall_s: float | None = None
    peak_rss_mb: float | None = None
    pid: int | None = None


def plan_status(known: ManifestRow | None, sha256: str, *, ok: bool) -> Status:
    """Manifest status of a file given its previous manifest row."""
    if not ok:
        return Status.QUARANTINED
    if known is None or not known.sha256:
        return Status.INGESTED
    return Status.UNCHANGED if known.sha256 == sha256 else Status.REPLACED


def quarantine_paths(wh: Warehouse, batch_id: str, name: str) -> tuple[Path, Path]:
    """A rejected file's copy and its reason (``pipeline.paths``: apart, so names cannot clash)."""
    return wh.quarantine_file(batch_id, name), wh.quarantine_reason(batch_id, name)


def outputs_damage(known: ManifestRow, wh: Warehouse, batch_id: str) -> str | None:
    """What is wrong with the outputs the manifest row ``known`` names, by the cheap checks
    (``integrity.check``: present, regular, the recorded size, magic bytes at both ends), or
    None when they are intact. A quarantine copy in the older layout counts as
    damaged, so that a re-ingest moves it."""
    if known.status not in STORED_STATUSES and (known.status == Status.QUARANTINED or known.reason):
        q = known.quarantine_path
        if not q or stored_or_none(wh, q) != wh.stored(
                quarantine_paths(wh, batch_id, known.source_name)[0]):
            return "quarantine copy in an old layout"
        qp = wh.path(q)
        bad = integrity.check(qp, "quarantine", known.bytes)
        if bad is None and not wh.reason_of(qp).is_file():
            bad = "reason file missing"
        return None if bad is None else f"{wh.stored(qp)}: {bad}"
    for kind, path, size in (("parquet", known.parquet_path, known.parquet_bytes),
                             ("mcap", known.mcap_path, known.mcap_bytes)):
        if kind == "mcap" and not path:
            continue
        rel = stored_or_none(wh, path)
        bad = integrity.check(wh.path(rel), kind, size) if rel else "no path recorded"
        if bad is not None:
            return f"{rel or path}: {bad}"
    return None


def stored_or_none(wh: Warehouse, path: str | None) -> str | None:
    """``wh.stored(path)``, or None where ``path`` is empty or names no file of this
    warehouse's layout (then it is never read: the file counts as missing)."""
    try:
        return wh.stored(path) if path else None
    except ValueError:
        return None


def sweep_batch(wh: Warehouse, batch_id: str, referenced: set[str]) -> list[str]:
    """Remove the outputs of batch ``batch_id`` that no manifest row references (the previous
    version of a replaced file, what a killed run wrote for a file that changed since);
    ``referenced``: the paths the rows store (relative to the root, ``Warehouse.stored``).
    Run by the flow after its last manifest upsert; returns what was removed.

    Doing this in one place after the manifest is written, rather than in each worker, keeps
    two files with the same content (one partition) safe and makes a killed run's leftovers
    go away on the next run."""
    removed: list[str] = []
    # the stored (relative) paths, resolved against this root: a path the manifest stores
    # that names no file of this warehouse protects nothing here
    referenced = {str(wh.root / r) for r in (stored_or_none(wh, p) for p in referenced) if r}
    frames = wh.frames_batch(batch_id)
    if frames.is_dir():
        for part in frames.iterdir():
            if part.is_dir() and str(part / FRAMES_FILE) not in referenced:
                shutil.rmtree(part, ignore_errors=True)
                removed.append(str(part))
    arch = wh.archive_batch(batch_id)
    if arch.is_dir():
        for f in arch.glob("*.mcap"):
            if str(f) not in referenced:
                f.unlink(missing_ok=True)
                removed.append(str(f))
    q = wh.quarantine_dir(batch_id)
    if q.is_dir():
        keep = set(referenced) | {str(wh.reason_of(p)) for p in referenced
                                  if Path(p).parent.parent == q or Path(p).parent == q}
        for f in [*q.iterdir(), *(q / QUARANTINE_FILES).glob("*"), *(q / QUARANTINE_REASONS).glob("*")]:
            if f.name.startswith(TMP_MARK) or not f.is_file() or f.is_symlink():
                continue
            # the older layout: <name> and <name>.reason.json side by side
            base = str(f)[: -len(LEGACY_REASON_SUFFIX)] if f.name.endswith(LEGACY_REASON_SUFFIX) else str(f)
            if str(f) not in keep and base not in referenced:
                f.unlink(missing_ok=True)
                removed.append(str(f))
    return removed


@functools.cache
def tune_malloc() -> bool:
    """Apply ``MALLOC_MMAP_THRESHOLD``/``MALLOC_TRIM_THRESHOLD`` to this process (once; glibc
    only, elsewhere a no-op). Returns whether it took."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_mmap_threshold = -1, -3  # from <malloc.h>
        return bool(libc.mallopt(m_mmap_threshold, MALLOC_MMAP_THRESHOLD)
                    and libc.mallopt(m_trim_threshold, MALLOC_TRIM_THRESHOLD))
    except (OSError, AttributeError):
        return False


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def cpu_seconds() -> float:
    """CPU seconds (user + system) this process has used."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def ingest_file(path: str, batch_id: str, wh: Warehouse, known: ManifestRow | None = None, *,
                flow_run_id: str | None = None, options: IngestOptions = DEFAULTS, **changes) -> IngestResult:
    """Ingest one file with ``options`` (``pipeline.ingest.ingest_options``; ``changes``: some of its
    fields given by name instead, e.g. ``mcap=False``); ``known``: the file's manifest row, if
    any (a mapping of its columns is taken too). Returns the file's ``IngestResult``. A file
    over ``options.max_file_bytes`` is quarantined (``too_large``) without being read into
    memory; a symbolic link or anything but a regular file is not read (``failed``, io_error)."""
    tune_malloc()
    if changes:
        options = dataclasses.replace(options, **changes)
    if isinstance(known, dict):
        known = ManifestRow.of(known)
    t0, c0 = time.perf_counter(), cpu_seconds()
    p = Path(path)
    # what the manifest, the report and every message call the file: escaped when not UTF-8
    name, source = escaped(p.name), escaped(str(p))
    # the fields of the result, gathered as the work goes (then one IngestResult)
    out: dict = {"batch_id": batch_id, "source_name": name, "source_path": source, "flow_run_id": flow_run_id}

    def done(**kw) -> IngestResult:
        out.update(kw)
        return IngestResult(**out, cpu_s=cpu_seconds() - c0, wall_s=time.perf_counter() - t0,
                            peak_rss_mb=_peak_rss_mb(), pid=os.getpid())

    try:
        data, tries = _retry_io(read_regular, p, options.max_file_bytes)
    except TooLarge as exc:
        try:
            return done(**_quarantine_too_large(p, exc, known, wh, batch_id, flow_run_id))
        except OSError as err:
            return done(status=Status.FAILED, reason=Reason.IO_ERROR.value, sha256=None, bytes=exc.size,
                        message=f"{source}: [io_error] cannot quarantine a too large file: {escaped(str(err))}")
    except OSError as exc:
        return done(status=Status.FAILED, reason=Reason.IO_ERROR.value, io_tries=IO_RETRIES,
                    message=f"{source}: [io_error] cannot read after {IO_RETRIES} tries: {escaped(str(exc))}", sha256=None,
                    bytes=None, rows=None)
    out["io_tries"] = tries
    # the hash decides ``unchanged`` only when the manifest knows the file; otherwise the
    # parse computes it anyway (hashing 10 MB costs ~10 ms)
    sha = hashlib.sha256(data).hexdigest() if known and known.sha256 else None
    damage = None
    if sha is not None and known.sha256 == sha and known.status == Status.DUPLICATE:
        # still the same content as the stored copy it duplicates (the flow checks that copy)
        keep = known.fields(GAME_FIELDS + ("duplicate_of", "message"))
        return done(status=Status.DUPLICATE, sha256=sha, bytes=len(data), **keep)
    if sha is not None and known.status == Status.KEPT and _rejected_sha(known, wh, batch_id, name) == sha:
        # still the version rejected before, its copy in place: the stored version stays kept
        return done(**_keep_stored(known))
    # a stored game of 0 rows (an old warehouse stored a header line alone) is judged again
    rejudge = known is not None and known.status in STORED_STATUSES and known.rows == 0
    if sha is not None and known.sha256 == sha and not rejudge and \
            (damage := outputs_damage(dataclasses.replace(known, source_name=name), wh, batch_id)) is None:
        # same bytes, outputs in place: nothing to do (a quarantined file stays quarantined)
        keep = known.fields(STORED_FIELDS + VERDICT_FIELDS + ("quarantine_path",))
        keep.update({k: stored_or_none(wh, keep[k]) for k in PATH_FIELDS})
        status = Status.QUARANTINED if known.status == Status.QUARANTINED else Status.UNCHANGED
        if known.status == Status.KEPT:
            # back to the stored version: the rejected copy is no longer referenced (the sweep removes it)
            keep.update(reason=None, message=None, quarantine_path=None)
        return done(status=status, sha256=sha, bytes=len(data), **keep)

    gf = read_game_bytes(data, source, bad_name=utf8_problem(p.name))
    md = gf.metadata()
    out.update({k: md[k] for k in GAME_FIELDS + CONTENT_FIELDS + VERDICT_FIELDS})
    sha = gf.sha256
    status = plan_status(known, sha, ok=gf.ok)
    if damage is not None:
        # same bytes as before, but an output is missing or damaged: rewritten below
        out["repaired"] = damage
        if status == Status.UNCHANGED:
            status = Status.REPAIRED
    try:
        if gf.ok:
            out.update(_write_outputs(gf, md, wh, batch_id, flow_run_id, options))
        elif _new_version_of_stored(known, sha):
            # a damaged new version of a stored game: quarantined beside it, the stored one stays
            q = _quarantine(data, gf, md, wh, batch_id, name, flow_run_id)
            return done(**_keep_stored(known, q["quarantine_path"], md["reason"], md["message"]),
                        bytes_out=q["bytes_out"])
        else:
            out.update(_quarantine(data, gf, md, wh, batch_id, name, flow_run_id))
            out["game_id"] = md["game_id"] if md["sha256"] else None
    except OSError as exc:
        return done(status=Status.FAILED, reason=Reason.IO_ERROR.value,
                    message=f"{source}: [io_error] cannot write outputs: {escaped(str(exc))}", sha256=None)
    return done(status=status)


KEPT_PREFIX = "kept the stored version"


def _new_version_of_stored(known: ManifestRow | None, sha: str) -> bool:
    """Whether bytes of sha256 ``sha`` are another version of the game ``known`` stores (with
    rows: a stored game of 0 rows is no version worth keeping)."""
    return bool(known and known.status in STORED_STATUSES and known.sha256
                and known.sha256 != sha and known.rows != 0)


def _keep_stored(known: ManifestRow, quarantine_path: str | None = None, reason: str | None = None,
                 message: str | None = None) -> dict:
    """The fields of a stored file's row whose new version was rejected: the stored version's
    fields, status ``kept``, the rejected copy's path, its reason, and a message that says what
    was kept."""
    if quarantine_path is None:  # the same rejected version as before
        quarantine_path, reason, message = known.quarantine_path, known.reason, known.message
    else:
        message = (f"{KEPT_PREFIX} (sha256 {known.sha256[:16]}..., {known.rows} rows); the new version was "
                   f"quarantined: {message}")
    return {**known.fields(STORED_FIELDS + CONTENT_FIELDS), "status": Status.KEPT, "quarantine_path": quarantine_path,
            "reason": reason, "message": message}


def _rejected_sha(known: ManifestRow, wh: Warehouse, batch_id: str, name: str) -> str | None:
    """The sha256 of the rejected version a ``kept`` row's quarantine copy holds (from its reason
    file), when the copy is in place; else None (the file is judged again)."""
    q = known.quarantine_path
    if not q or stored_or_none(wh, q) != wh.stored(quarantine_paths(wh, batch_id, name)[0]):
        return None
    q = wh.path(q)
    try:
        reason = json.loads(wh.reason_of(q).read_text())
    except (OSError, ValueError):
        return None
    if integrity.check(q, "quarantine", reason.get("bytes")) is not None:
        return None
    return reason.get("sha256")


def ingest_files(paths: list[str], batch_id: str, wh: Warehouse, knowns: list[ManifestRow | None],
                 **kw) -> list[IngestResult]:
    """``ingest_file`` of several files in a row: one Dask task for a group of files, so that
    the scheduler's ~5 ms per task is paid once per group. A file whose ingest raises (a bug:
    bad input never raises) gets a ``failed`` row naming the error; the others go on."""
    out = []
    for path, known in zip(paths, knowns):
        try:
            out.append(ingest_file(path, batch_id, wh, known, **kw))
        except Exception as exc:  # noqa: BLE001 - reported in the file's manifest row
            out.append(worker_error_row(batch_id, escaped(Path(path).name), exc, kw.get("flow_run_id")))
    return out


def worker_error_row(batch_id: str, name: str, exc: BaseException, flow_run_id: str | None) -> IngestResult:
    """The result of a file whose ingest raised or whose worker was lost: ``failed``, with the
    error in the message (no reason code: not the file's fault)."""
    return IngestResult(batch_id=batch_id, source_name=name, status=Status.FAILED, reason=None,
                        message=f"{name}: worker error {type(exc).__name__}: {exc}", flow_run_id=flow_run_id)


def _write_outputs(gf: GameFile, md: dict, wh: Warehouse, batch_id: str, flow_run_id: str | None,
                   options: IngestOptions) -> dict:
    prov = lake.provenance(md, batch_id=batch_id, game_id=gf.game_id, flow_run_id=flow_run_id)
    res, _ = _retry_io(lambda: lake.write_frames(gf.table, wh, batch_id, gf.game_id, prov,
                                                 compression=options.compression))
    # the CRC-32 of the file just written, from the page cache (~1 ms a game; the MCAP writer
    # keeps its own as it writes)
    out = {"parquet_path": wh.stored(res["path"]), "parquet_bytes": res["bytes"], "bytes_out": res["bytes"],
           "parquet_crc32": integrity.crc32_file(res["path"])}
    if options.mcap:
        dest = wh.archive_file(batch_id, gf.game_id)
        a, _ = _retry_io(lambda: archive.write_archive(gf.table, dest, {**prov, "rows": str(gf.table.num_rows)},
                                                        kickoff_time=md["kickoff_time"], scene=options.scene,
                                                        scene_every=options.scene_every))
        out.update(mcap_path=wh.stored(a["path"]), mcap_bytes=a["bytes"], mcap_messages=a["messages"], mcap_crc32=a["crc32"])
        out["bytes_out"] += a["bytes"]
    return out


def _quarantine(data: bytes, gf: GameFile, md: dict, wh: Warehouse, batch_id: str, name: str,
                flow_run_id: str | None) -> dict:
    return _write_quarantine(lambda tmp: tmp.write_bytes(data), len(data), md, wh, batch_id, name, flow_run_id)


def _write_quarantine(write_copy, size: int, md: dict, wh: Warehouse, batch_id: str, name: str,
                      flow_run_id: str | None) -> dict:
    dest, reason_path = quarantine_paths(wh, batch_id, name)
    reason = {"source_name": name, "batch_id": batch_id, "sha256": md["sha256"], "bytes": md["bytes"],
              "layout": md["layout"], "reason": md["reason"], "message": md["message"],
              "problems": md["problems"], "flow_run_id": flow_run_id, "pipeline_version": schema.PIPELINE_VERSION}
    # the reason first, then the copy: a copy is never without its reason
    _retry_io(write_bytes_atomic, reason_path, json.dumps(reason, indent=2, default=str).encode())
    with atomic_path(dest) as tmp:
        _retry_io(write_copy, tmp)
    return {"quarantine_path": wh.stored(dest), "bytes_out": size}


def _quarantine_too_large(p: Path, exc: TooLarge, known: ManifestRow | None, wh: Warehouse, batch_id: str,
                          flow_run_id: str | None) -> dict:
    """Quarantine a file over the size cap, reading it in 1 MB chunks (hash, then copy) so that
    a worker's memory does not grow with the file. Returns the fields of its result."""
    from pipeline.problems import make_problem

    def chunks():
        fd, _size = open_regular(p)
        with os.fdopen(fd, "rb") as f:
            while chunk := f.read(integrity.CHUNK):
                yield chunk

    h = hashlib.sha256()
    for chunk in chunks():
        h.update(chunk)
    sha = h.hexdigest()
    problem = make_problem(Reason.TOO_LARGE, escaped(str(p)), f"file is {exc.size:,} bytes, over the cap of {exc.cap:,} "
                                                      f"(a real game is ~10 MB; raise it with --max-file-mb)",
                           value=exc.size)
    md = {"sha256": sha, "bytes": exc.size, "layout": None, "reason": Reason.TOO_LARGE.value,
          "message": problem.message, "problems": [problem.to_dict()]}
    out = {"status": Status.QUARANTINED, "sha256": sha, "bytes": exc.size, "game_id": game_id_for(sha), "layout": None,
           "rows": 0, "reason": Reason.TOO_LARGE.value, "message": problem.message}

    def copy(tmp: Path) -> None:
        with open(tmp, "wb") as dst:
            for chunk in chunks():
                dst.write(chunk)

    # a new version of a stored game: quarantined beside it, the stored one stays (as in ingest_file)
    if known and known.status == Status.KEPT and _rejected_sha(known, wh, batch_id, escaped(p.name)) == sha:
        return _keep_stored(known)
    if _new_version_of_stored(known, sha):
        q = _write_quarantine(copy, exc.size, md, wh, batch_id, escaped(p.name), flow_run_id)
        return _keep_stored(known, q["quarantine_path"], out["reason"], out["message"]) | {"bytes_out": q["bytes_out"]}
    damage = None
    if known and known.sha256 == sha and known.status == Status.QUARANTINED:
        damage = outputs_damage(dataclasses.replace(known, source_name=escaped(p.name)), wh, batch_id)
        if damage is None:
            return out | {"quarantine_path": stored_or_none(wh, known.quarantine_path)}
        out["repaired"] = damage
    return out | _write_quarantine(copy, exc.size, md, wh, batch_id, escaped(p.name), flow_run_id)
