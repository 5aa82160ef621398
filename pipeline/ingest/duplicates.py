"""Files of one ingest run whose content is stored already: recorded as duplicates of one copy.

The same content (sha256) twice - in this run, or stored before by another batch or another name
of this batch - is stored once: ``resolve_duplicates`` marks every other copy ``duplicate`` of the
first (by name), with no outputs of its own, and names the originals that must be written once
more. The ingest flow (``flows.ingest``) calls it after the files' rows are upserted and before the
sweep removes what the duplicates' workers wrote.
"""

from __future__ import annotations

from pipeline import archive
from pipeline.ingest import manifest
from pipeline.ingest.manifest import ManifestRow, Status
from pipeline.ingest.worker import IngestResult
from pipeline.paths import Warehouse


def mark_failed(rows: list[ManifestRow], rejected: list[ManifestRow]) -> None:
    """The rows the manifest could not hold went in as failed (``manifest.upsert``): the report
    says so too."""
    for bad in rejected:
        for r in rows:
            if r.source_name == bad.source_name:
                r.update(status=Status.FAILED, reason=None, message=bad.message)


def written_by_another(r: ManifestRow, wh: Warehouse) -> bool:
    """Whether the stored Parquet or MCAP of result ``r`` names another file in its provenance
    (copies with one content share one partition, and the last writer's name is in it)."""
    from pipeline.lake import read_provenance

    try:
        if r.parquet_path and read_provenance(wh.path(r.parquet_path)).get("source_name") != r.source_name:
            return True
        if r.mcap_path and archive.archive_summary(wh.path(r.mcap_path))["provenance"].get("source_name") \
                != r.source_name:
            return True
    except Exception:  # noqa: BLE001 - unreadable: written again
        return True
    return False


def resolve_duplicates(results: list[IngestResult], con, batch_id: str, wh: Warehouse) -> list[str]:
    """Mark every file of this run whose content (sha256) is already stored - by a file of
    another batch, or of this batch outside this run, or by the first (by name) of this run's
    files with that content - as ``duplicate`` of that copy, with no outputs of its own (the
    sweep removes what its worker wrote). Upserts the changed rows. Returns the names of the
    originals to ingest once more: one
    whose stored Parquet another copy wrote (its provenance would name that copy), or one that
    was itself a known duplicate and so wrote nothing."""
    groups: dict[str, list[int]] = {}
    for i, r in enumerate(results):
        if r.status in manifest.LIVE_STATUSES and r.sha256:
            groups.setdefault(r.sha256, []).append(i)
    if not groups:
        return []
    others = manifest.stored_copies(con, sorted(groups), batch_id=batch_id,
                                    exclude_names=[r.source_name for r in results])
    changed, redo = [], []
    for sha, idx in groups.items():
        idx = sorted(idx, key=lambda i: results[i].source_name)
        if sha in others:
            first, dups = others[sha], idx
        else:
            orig = results[idx[0]]
            first, dups = orig.key, idx[1:]
            if orig.status == Status.DUPLICATE:
                redo.append(orig.source_name)
            elif dups and written_by_another(orig, wh):
                redo.append(orig.source_name)
        for i in dups:
            r = results[i]
            if r.status == Status.DUPLICATE and r.duplicate_of == first:
                continue
            r.update(status=Status.DUPLICATE, duplicate_of=first, quarantine_path=None, bytes_out=0,
                     **dict.fromkeys(manifest.OUTPUT_FIELDS),
                     message=f"{r.source_name}: same content (sha256 {sha[:16]}...) as {first}, "
                             f"stored once, under that name")
            changed.append(r)
    mark_failed(changed, manifest.upsert(con, changed))
    return redo
