"""``ss2d doctor``: check a whole warehouse against its manifest, one line per problem.

For every manifest row: a stored game's Parquet and MCAP are present, of the recorded size,
with their magic bytes, and of the recorded CRC-32 (``integrity.check(full=True)``); a
quarantined file's copy is present with the input's size and sha256, next to its reason; a
duplicate's stored copy is still stored. Then every file under ``lake/``, ``archive/`` and
``quarantine/`` that no row references is orphaned (temporaries of a killed run included).
A re-ingest of the batch repairs what is damaged or missing and removes the orphans.

A stored game of 0 rows (stored before a game needed a data row) is ``invalid``. Two findings are
notes, not damage (``NOTE_KINDS``): ``kept``, a stored game whose new version failed validation
and sits in the quarantine beside it; ``running``, a batch an ingest writes now
(``pipeline.ingest.runlock``), whose files are then not judged as orphaned.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pipeline.ingest import integrity, manifest, runlock
from pipeline.ingest.manifest import ManifestRow, Status
from pipeline.paths import Warehouse


#: Kinds of finding that are news, not damage: a stored game whose new version was rejected
#: (``kept``), a batch an ingest is writing right now (``running``). Only the others make
#: ``ss2d doctor`` exit 1.
NOTE_KINDS = (Status.KEPT.value, "running")


@dataclass(frozen=True)
class Finding:
    kind: str  # missing | damaged | orphaned | dangling | invalid, or a NOTE_KINDS one
    path: str
    detail: str

    def line(self, root: Path) -> str:
        try:
            shown = str(Path(self.path).relative_to(root))
        except ValueError:
            shown = self.path
        return f"{self.kind}: {shown}: {self.detail}"


def problems_of(findings: list[Finding]) -> list[Finding]:
    """The findings that are damage (not ``NOTE_KINDS``)."""
    return [f for f in findings if f.kind not in NOTE_KINDS]


def _kind_of(problem: str) -> str:
    return "missing" if problem == "missing" else "damaged"


def _quarantine_copy(wh: Warehouse, q: Path | None, referenced: set, size: int | None = None, **check) -> str | None:
    """A quarantine copy (and its reason file) counted as referenced; what is wrong with the copy
    (``integrity.check``), or None."""
    if q:
        referenced.add(str(q))
        referenced.add(str(wh.reason_of(q)))
    return integrity.check(q, "quarantine", size, **check)


def _resolved(wh: Warehouse, stored: str | None) -> Path | None:
    """A stored path under this warehouse's root (``Warehouse.path``); None where it names no
    file of the layout (never read where it points: it is missing here)."""
    try:
        return wh.path(stored)
    except ValueError:
        return None


def check_rows(rows: list[ManifestRow], wh: Warehouse, *, full: bool = True) -> tuple[list[Finding], set[str]]:
    """Findings of the manifest rows, and every path they reference (reason files included),
    resolved against ``wh``'s root (the stored paths are relative to it)."""
    out: list[Finding] = []
    referenced: set[str] = set()
    stored = {r.key for r in rows if r.status in manifest.STORED_STATUSES}
    for r in rows:
        who = f"batch {r.batch_id}, file {r.source_name}"
        if r.status in manifest.STORED_STATUSES:
            for kind, given, size, crc32 in (("parquet", r.parquet_path, r.parquet_bytes, r.parquet_crc32),
                                             ("mcap", r.mcap_path, r.mcap_bytes, r.mcap_crc32)):
                if kind == "mcap" and not given:
                    continue
                path = _resolved(wh, given)
                if path is None:
                    out.append(Finding("missing", str(given), f"not a file of this warehouse ({who})"))
                    continue
                referenced.add(str(path))
                bad = integrity.check(path, kind, size, crc32=crc32, full=full)
                if bad:
                    out.append(Finding(_kind_of(bad), str(path), f"{bad} ({who})"))
            if r.rows == 0:
                # stored before a game needed a data row (a header line alone): build-training fails on it
                out.append(Finding("invalid", who, f"a stored game of {r.rows} rows ([empty_file] a game "
                                                   f"file holds at least one data row); a re-ingest of batch "
                                                   f"{r.batch_id} quarantines it"))
            if r.status == Status.KEPT:
                q = _resolved(wh, r.quarantine_path)
                bad = _quarantine_copy(wh, q, referenced)
                if bad:
                    out.append(Finding(_kind_of(bad), str(q), f"rejected new version's copy: {bad} ({who})"))
                shown = wh.stored(q) if q else q
                out.append(Finding(Status.KEPT.value, who, f"the stored version is kept; the source's new version "
                                                            f"failed validation ([{r.reason}]) and is quarantined at "
                                                            f"{shown}: fix or restore the source file"))
        elif r.status == Status.QUARANTINED:
            q = _resolved(wh, r.quarantine_path)
            bad = _quarantine_copy(wh, q, referenced, r.bytes, sha256=r.sha256, full=full)
            if bad:
                out.append(Finding(_kind_of(bad), str(q), f"quarantine copy: {bad} ({who})"))
            elif not wh.reason_of(q).is_file():
                out.append(Finding("missing", str(wh.reason_of(q)), f"reason of a quarantine copy ({who})"))
        elif r.status == Status.DUPLICATE and r.duplicate_of not in stored:
            out.append(Finding("dangling", who, f"duplicate of {r.duplicate_of}, which is not stored"))
    return out, referenced


def _files(wh: Warehouse) -> list[Path]:
    out = []
    for top in (wh.frames, wh.archive, wh.quarantine):
        if top.is_dir():
            out += [p for p in top.rglob("*") if not p.is_dir()]
    return sorted(out)


def check_warehouse(wh: Warehouse, *, full: bool = True) -> list[Finding]:
    """Every problem of warehouse ``wh`` (raises ``FileNotFoundError`` without a database)."""
    if not wh.database.is_file():
        raise FileNotFoundError(f"no warehouse database at {wh.database}")
    from pipeline.warehouse import db

    running = runlock.running_batches(wh)
    con = db.connect(wh, read_only=True, copy_when_busy=True)
    try:
        rows = manifest.read_rows(con)
        runs = manifest.running_since(con) if running else {}
    finally:
        con.close()
    findings, referenced = check_rows(rows, wh, full=full)
    # a batch an ingest writes now: its fresh outputs have no manifest row yet (the rows follow
    # them), and its old versions go at the end of the run; neither is judged meanwhile
    busy = [d for b in running for d in (wh.frames_batch(b), wh.archive_batch(b), wh.quarantine_dir(b))]
    for b in running:
        f, t = runs.get(b, (None, None))
        findings.append(Finding("running", f"batch {b}", "an ingest is writing this batch now"
                                + (f" (flow run {f}, started {t:%Y-%m-%d %H:%M:%S} UTC)" if f and t else "")
                                + ": its new outputs are not judged as orphaned; run ss2d doctor again when it "
                                  "has finished"))
    for p in _files(wh):
        if str(p) not in referenced and not any(d in p.parents for d in busy):
            what = "temporary file of a killed run" if p.name.startswith(".tmp-") else "no manifest row references it"
            findings.append(Finding("orphaned", str(p), what))
    return findings
