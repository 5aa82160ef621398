"""The per-batch ingest report: what one run of the ingest did, counted from its files' results.

``build_report`` counts the ``IngestResult`` rows of a run (by status, quarantined by reason, rows,
bytes, throughput, what it cost); ``format_report`` writes it as Markdown that reads as plain text.
The ingest flow (``flows.ingest``) builds it at the end of a run, stores it with the run
(``pipeline.ingest.manifest.finish_run``) and publishes it as Prefect artifacts; ``ss2d ingest``
prints it.
"""

from __future__ import annotations

from collections import Counter

from pipeline.ingest import manifest
from pipeline.ingest.manifest import Status
from pipeline.ingest.worker import IngestResult


def build_report(results: list[IngestResult], *, batch_id: str, batch_dir: str, flow_run_id: str, wall_s: float,
                 orchestration_cpu_s: float, stale_temporaries: int = 0, moved_from: str | None = None,
                 dropped: list[str] | None = None, skipped: list[dict] | None = None,
                 warnings: list[str] | None = None) -> dict:
    """The per-batch report: counts by status, quarantined by reason, rows, bytes, throughput."""
    counts = Counter(r.status for r in results)
    reasons = Counter(r.reason for r in results if r.status in manifest.REJECTED_STATUSES)
    worker_cpu = sum(r.cpu_s or 0.0 for r in results)
    bytes_in = sum(r.bytes or 0 for r in results)
    rows = sum(r.rows or 0 for r in results if r.status in manifest.STORED_STATUSES)
    processed = [r for r in results if r.status in manifest.WRITTEN_STATUSES]
    by_name = sorted(results, key=lambda r: r.source_name)
    return {
        "batch_id": batch_id, "batch_dir": batch_dir, "flow_run_id": flow_run_id,
        "files_seen": len(results), "counts": {str(s): counts.get(s, 0) for s in manifest.ALL_STATUSES},
        "quarantined_by_reason": dict(sorted((str(k), v) for k, v in reasons.items())),
        "rows": rows, "rows_written": sum(r.rows or 0 for r in processed),
        "bytes_in": bytes_in, "bytes_out": sum(r.bytes_out or 0 for r in results),
        "parquet_bytes": sum(r.parquet_bytes or 0 for r in processed),
        "mcap_bytes": sum(r.mcap_bytes or 0 for r in processed),
        "wall_s": wall_s, "throughput_mb_s": bytes_in / 1e6 / wall_s if wall_s else None,
        "files_per_s": len(results) / wall_s if wall_s else None,
        "worker_cpu_s": worker_cpu, "orchestration_cpu_s": orchestration_cpu_s,
        "orchestration_share": orchestration_cpu_s / (orchestration_cpu_s + worker_cpu)
        if (orchestration_cpu_s + worker_cpu) else None,
        "worker_processes": len({r.pid for r in results if r.pid}),
        "peak_worker_rss_mb": max((r.peak_rss_mb or 0 for r in results), default=0),
        "stale_temporaries_removed": stale_temporaries,
        "moved_from": moved_from, "dropped": list(dropped or []),
        # entries of the batch directory that were not read, with why (pipeline.ingest.batchdir)
        "skipped": list(skipped or []),
        # what the user should know though nothing failed (an empty batch directory)
        "warnings": list(warnings or []),
        "problems": [{"file": r.source_name, "status": str(r.status), "reason": r.reason, "message": r.message}
                     for r in by_name if r.status in manifest.REJECTED_STATUSES],
        "duplicates": [{"file": r.source_name, "duplicate_of": r.duplicate_of}
                       for r in by_name if r.status == Status.DUPLICATE],
        "repaired": [{"file": r.source_name, "status": str(r.status), "damage": r.repaired}
                     for r in by_name if r.repaired],
    }


def _mb(n: float) -> str:
    return f"{n / 1e6:,.1f} MB"


def format_report(report: dict) -> str:
    """Markdown (also readable as plain text) of a batch report."""
    c = report["counts"]
    lines = [f"# Ingest report: batch `{report['batch_id']}`", "",
             f"Flow run `{report['flow_run_id']}`, from `{report['batch_dir']}`.", "",
             "| files seen | ingested | replaced | unchanged | quarantined | failed | repaired | duplicate | kept "
             "| skipped |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
             f"| {report['files_seen']} | {c[Status.INGESTED]} | {c[Status.REPLACED]} | {c[Status.UNCHANGED]} | "
             f"{c[Status.QUARANTINED]} | {c[Status.FAILED]} | {c.get(Status.REPAIRED, 0)} | "
             f"{c.get(Status.DUPLICATE, 0)} | {c.get(Status.KEPT, 0)} | {len(report.get('skipped') or [])} |", "",
             "| rows (accepted) | rows written | bytes in | bytes out | Parquet | MCAP | wall | throughput |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|",
             f"| {report['rows']:,} | {report['rows_written']:,} | {_mb(report['bytes_in'])} | "
             f"{_mb(report['bytes_out'])} | {_mb(report['parquet_bytes'])} | {_mb(report['mcap_bytes'])} | "
             f"{report['wall_s']:.1f} s | {report['throughput_mb_s'] or 0:.1f} MB/s |", ""]
    if report.get("moved_from"):
        lines += [f"Batch moved here from `{report['moved_from']}` (--replace-batch); "
                  f"{len(report.get('dropped') or [])} of its files that this directory lacks were removed: "
                  + (", ".join(report["dropped"][:20]) or "none") + ".", ""]
    lines += [f"Warning: {w}." for w in report.get("warnings") or []] + ([""] if report.get("warnings") else [])
    share = report["orchestration_share"]
    lines.append(f"Worker CPU {report['worker_cpu_s']:.1f} s, orchestration CPU {report['orchestration_cpu_s']:.1f} s"
                 + (f" ({100 * share:.1f} %)" if share is not None else "")
                 + f", peak worker RSS {report['peak_worker_rss_mb']:.0f} MB.")
    derived = report.get("derived") or {}
    if derived.get("refreshed"):
        lines.append(f"Derived views refreshed in {derived['seconds']:.1f} s: the DuckDB CLI sees this batch.")
    elif derived.get("error"):
        lines.append(f"Derived views NOT refreshed: {derived['error']}")
    if report["quarantined_by_reason"]:
        if c.get(Status.KEPT):
            lines += ["", f"{c[Status.KEPT]} stored games: kept the stored version; the new version failed validation "
                          f"and was quarantined (status kept, below)."]
        lines += ["", "## Quarantined by reason", "", "| reason | files |", "|---|---:|"]
        lines += [f"| {k} | {v} |" for k, v in report["quarantined_by_reason"].items()]
        lines += ["", "## Files", "", "| file | status | reason | message |", "|---|---|---|---|"]
        for p in report["problems"][:200]:
            msg = (p["message"] or "").replace("|", "\\|")
            lines.append(f"| {p['file']} | {p['status']} | {p['reason']} | {msg[:300]} |")
    if report.get("duplicates"):
        lines += ["", "## Duplicates (same content as a stored file: not stored again)", "",
                  "| file | duplicate of |", "|---|---|"]
        lines += [f"| {d['file']} | {d['duplicate_of']} |" for d in report["duplicates"][:200]]
    if report.get("repaired"):
        lines += ["", "## Repaired (outputs missing or damaged, rewritten)", "", "| file | status | was |", "|---|---|---|"]
        lines += [f"| {d['file']} | {d['status']} | {d['damage'].replace('|', '/')} |" for d in report["repaired"][:200]]
    if report.get("skipped"):
        lines += ["", "## Skipped entries of the batch directory (not read)", "", "| entry | reason |", "|---|---|"]
        lines += [f"| {d['file']} | {d['reason']}: {d['message']} |" for d in report["skipped"][:200]]
    return "\n".join(lines) + "\n"
