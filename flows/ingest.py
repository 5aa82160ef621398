"""The ``ingest`` flow: a batch directory of match files -> Parquet lake + MCAP archive +
quarantine + one manifest row per file, and a per-batch report (Prefect artifact).

Orchestration is coarse on purpose: a Prefect task costs ~165 ms of CPU on a Dask or
process runner here, a Dask item ~2 ms. So the flow has three tasks on the default thread
runner - ``plan_batch`` (clean stale temporaries, list files, read the manifest),
``process_files`` (one task that fans the files out with ``distributed.Client.map``, in
groups of up to ``GROUP_MAX`` files per Dask task, and upserts manifest rows as results
arrive) and ``publish_report`` - and per-file outcomes live in the manifest and the report,
never in task runs.

The per-file work is ``pipeline.ingest.worker.ingest_file`` (workers take paths and return
their manifest rows, ``IngestResult``; ``ingest_files`` runs a group). Before the run ends,
``publish_report`` refreshes the warehouse's derived layers with the new games on its writer
connection (every ingest - the CLI's, a deployment's, a direct call - passes through it), so the
plain ``duckdb`` CLI sees them at once. Only this process writes to DuckDB, and it holds
the database's lock only while it reads the plan or flushes manifest rows (a connection each
time, ``pipeline.warehouse.db.connect`` waits for another process's lock), so that two ingests or a query
during an ingest take turns.

Every parameter is checked before any work (``check_parameters``): the batch id, the default
being the directory's name, must already match ``pipeline.paths.ID_PATTERN`` (it is refused,
never rewritten), and the options make one ``pipeline.ingest.ingest_options.IngestOptions``, which
checks them (the ranges of ``pipeline.options``) and is what the tasks and workers take.
"""

from __future__ import annotations

import dataclasses
import os
import re
import sys
import time
import uuid
from collections import Counter
from contextlib import closing
from pathlib import Path

# at import, not per run: importing distributed costs ~1 CPU-s, once per process (a served
# deployment imports it once for all its runs)
import duckdb
from distributed import Client, LocalCluster, as_completed
from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact, create_table_artifact
from prefect.runtime import flow_run as runtime_flow_run

from flows.events import ingest_completed
from flows.refusals import refused
from flows.signals import sigint_shielded
from pipeline import archive
from pipeline.warehouse import db
from pipeline.ingest import manifest, runlock
from pipeline import warehouse as W
from pipeline.atomic import remove_stale_temporaries
from pipeline.ingest.batchdir import escaped, scan_batch
from pipeline.errors import UsageError
from pipeline.ingest.ingest_options import DEFAULTS, IngestOptions
from pipeline.ingest.worker import IngestResult, cpu_seconds, ingest_files, sweep_batch, worker_error_row
from pipeline.ingest.manifest import ManifestRow, Status
from pipeline.paths import Warehouse, check_id

#: Manifest rows are upserted in groups: every FLUSH_EVERY results or FLUSH_SECONDS.
FLUSH_EVERY = 100
FLUSH_SECONDS = 5.0
#: Files per Dask task, at most: the scheduler and client spend ~5 ms of this process's CPU
#: per task (about 5 % of a file's work), so large batches go out in groups; small ones one
#: file a task, with at least ``GROUP_SPREAD`` tasks per worker so that the workers stay even.
GROUP_MAX = 8
GROUP_SPREAD = 4
#: The in-process scheduler's periodic work, lighter: equal tasks need no work stealing (a
#: 100 ms callback), and no sampling profiler runs in the workers. A worker holds only the
#: task it runs (saturation 1.0), so that a worker that dies takes no queued group with it.
LOCAL_CLUSTER_CONFIG = {"distributed.admin.tick.interval": "1s", "distributed.admin.system-monitor.interval": "2s",
                        "distributed.worker.profile.enabled": False, "distributed.scheduler.work-stealing": False,
                        "distributed.scheduler.worker-saturation": 1.0}


#: the scheduler's HTTP server listens here only: the dashboard, when asked for, has no authentication
DASHBOARD_ADDRESS = "127.0.0.1:0"


def check_parameters(batch_dir: str, batch_id: str | None, warehouse_root: str | None,
                     opts: IngestOptions | None = None, **options) -> tuple[Path, str, Warehouse, IngestOptions]:
    """(batch directory, batch id, warehouse, options), resolved and checked, or a
    ``UsageError`` naming the parameter, what is wrong and the fix. ``options``: the fields of
    ``IngestOptions`` by name, when ``opts`` is not given. Runs before any work (the CLI calls it
    before Prefect)."""
    opts = IngestOptions(**options) if opts is None else opts
    bdir = Path(batch_dir).expanduser().resolve()
    if not bdir.is_dir():
        what = "is not a directory" if bdir.exists() else "does not exist"
        raise UsageError(f"batch directory {bdir} {what}", fix="give the folder that holds the match CSV files")
    if batch_id is None:
        bid = check_id("batch id", bdir.name,
                       fix="the folder's name is the default batch id: pass --batch-id ID (batch_id=) with a safe one")
    else:
        bid = check_id("batch id", batch_id, fix="pass a --batch-id (batch_id=) that matches it")
    wh = Warehouse(Warehouse.at(warehouse_root).check_root().root.expanduser().resolve())
    return bdir, bid, wh, opts


def check_binding(batch_dir: str, batch_id: str | None, wh: Warehouse, replace_batch: bool) -> None:
    """Before a run: raise ``manifest.BatchDirConflict`` when the batch id belongs to another
    directory (the flow checks again; this lets ``ss2d ingest`` refuse in one line before
    Prefect starts). Skipped where the database cannot be read now (the flow then decides)."""

    bdir = Path(batch_dir).expanduser().resolve()
    if replace_batch or not wh.database.is_file():
        return
    try:
        con = db.connect(wh, read_only=True, wait_s=0, notify=None)
    except (duckdb.Error, UsageError):  # busy now: the flow decides when it holds the lock
        return
    try:
        manifest.check_batch_dir(con, batch_id or bdir.name, str(bdir))
    except duckdb.Error:  # a warehouse from before batches were bound: the flow migrates it
        return
    finally:
        con.close()


def _io_error_only(task, task_run, state) -> bool:
    """Retry condition: only an IO error (e.g. the database or the batch directory
    momentarily unavailable) is retried; anything else fails the task at once."""
    try:
        state.result()
    except UsageError:
        return False  # a busy warehouse was already waited for (pipeline.warehouse.db)
    except (OSError, duckdb.IOException) as exc:
        return db.database_problem(exc) is None  # a damaged or read-only database stays so
    except Exception:
        return False
    return False


@task(name="plan_batch", retries=2, retry_delay_seconds=1, retry_condition_fn=_io_error_only)
def plan_batch(batch_dir: str, batch_id: str, wh: Warehouse, flow_run_id: str, replace_batch: bool = False) -> dict:
    """Bind the batch id to its directory (or refuse: ``manifest.BatchDirConflict``), clean
    stale temporaries of this batch, list its files, read what the manifest knows."""
    with closing(db.connect(wh)) as con:
        moved_from = manifest.bind_batch(con, batch_id, batch_dir, flow_run_id, replace=replace_batch)
        stale = sum(remove_stale_temporaries(d) for d in (wh.frames_batch(batch_id), wh.archive_batch(batch_id),
                                                           wh.quarantine_dir(batch_id)))
        listed, skipped = scan_batch(batch_dir)
        files = [str(p) for p in listed]
        # a batch moved to this directory: the old directory's files it lacks leave the batch
        dropped = manifest.drop_missing(con, batch_id, [escaped(Path(f).name) for f in files]) if moved_from else []
        known = manifest.read_batch(con, batch_id)
        interrupted = manifest.unfinished_runs(con, batch_id, exclude=flow_run_id)
        manifest.start_run(con, flow_run_id, batch_id, str(batch_dir))
    return {"files": files, "known": known, "interrupted": sorted(interrupted), "stale_temporaries": stale,
            "moved_from": moved_from, "dropped": dropped, "skipped": [e.to_dict() for e in skipped]}


def _open_client(dask_address: str | None, workers: int | None, *, dashboard: bool = False):
    """A client of ``dask_address``, or of a new LocalCluster of ``workers`` process workers (on
    loopback; with a dashboard on 127.0.0.1 only when ``dashboard``)."""
    import logging

    for name in ("distributed", "distributed.scheduler", "distributed.nanny", "distributed.core",
                 "distributed.worker", "distributed.http.proxy"):
        logging.getLogger(name).setLevel(logging.WARNING)
    if dask_address:
        return Client(dask_address), None
    n = workers or os.cpu_count() or 1
    import dask

    # an idle LocalCluster costs ~3.5 % of a core in this process (event-loop ticks, system
    # monitor); these settings bring it to ~2.5 %, and no sampling profiler runs in the workers
    dask.config.set(LOCAL_CLUSTER_CONFIG)
    # the scheduler's HTTP server (health, metrics; the dashboard's pages only when asked for)
    # listens on a free loopback port: never every interface, never a fixed port two runs share
    with sigint_shielded():  # a Ctrl-C stops this process, which closes the cluster (flows.signals)
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=DASHBOARD_ADDRESS, scheduler_kwargs={"dashboard": dashboard})
    return Client(cluster), cluster


def group_size(n_files: int, n_workers: int) -> int:
    """Files per Dask task: up to ``GROUP_MAX``, and at least ``GROUP_SPREAD`` tasks a worker.

    >>> group_size(12, 2), group_size(1000, 2), group_size(40, 2)
    (1, 8, 5)
    """
    return max(1, min(GROUP_MAX, n_files // (GROUP_SPREAD * max(1, n_workers))))


def _adopt(result: IngestResult, known: ManifestRow | None, interrupted: set[str]) -> IngestResult:
    """A file a killed run already finished keeps the status that run gave it, so that
    kill + re-run ends in the same manifest as one clean run."""
    if (result.status == Status.UNCHANGED and known and known.flow_run_id in interrupted
            and known.status in manifest.WRITTEN_STATUSES):
        result.status = known.status
    return result


def _mark_failed(rows: list[ManifestRow], rejected: list[ManifestRow]) -> None:
    """The rows the manifest could not hold went in as failed (``manifest.upsert``): the report
    says so too."""
    for bad in rejected:
        for r in rows:
            if r.source_name == bad.source_name:
                r.update(status=Status.FAILED, reason=None, message=bad.message)


@task(name="process_files", retries=2, retry_delay_seconds=2, retry_condition_fn=_io_error_only)
def process_files(plan: dict, batch_id: str, wh: Warehouse, flow_run_id: str,
                  opts: IngestOptions) -> list[IngestResult]:
    """Fan the files out on Dask; upsert the manifest as results arrive; return the results."""
    from tqdm import tqdm

    files, known, interrupted = plan["files"], plan["known"], set(plan["interrupted"])
    results: list[IngestResult] = []
    if not files:
        return results
    client, cluster = _open_client(opts.dask_address, opts.workers, dashboard=opts.dashboard)
    if opts.dashboard and cluster is not None:
        get_run_logger().info("Dask dashboard (this machine only): %s", client.dashboard_link)
        print(f"Dask dashboard: {client.dashboard_link}", file=sys.stderr)
    pending: list[IngestResult] = []
    last_flush = time.monotonic()

    def flush() -> None:
        # a connection per flush (~50 ms of CPU, every FLUSH_SECONDS at most): the database's
        # lock is held only meanwhile, so another ingest or a query can take its turn
        nonlocal last_flush
        if pending:
            with closing(db.connect(wh)) as con:
                _mark_failed(pending, manifest.upsert(con, pending))
            pending.clear()
        last_flush = time.monotonic()

    try:
        names = [escaped(Path(f).name) for f in files]  # as the manifest records them
        # a known duplicate whose stored copy is gone is processed again in full
        with closing(db.connect(wh)) as con:
            known = {n: (dataclasses.replace(k, sha256=None) if k.status == Status.DUPLICATE and not
                         (k.duplicate_of and manifest.is_stored(con, k.duplicate_of)) else k)
                     for n, k in known.items()}
        # client.nthreads() lists every worker (scheduler_info() returns at most 5 in some
        # distributed versions)
        n_workers = len(client.nthreads()) or 1
        size = group_size(len(files), n_workers)
        groups = [list(range(i, min(i + size, len(files)))) for i in range(0, len(files), size)]
        run_key = uuid.uuid4().hex[:12]
        worker_kw = dict(flow_run_id=flow_run_id, options=opts, pure=False)
        futures = client.map(ingest_files, [[files[i] for i in g] for g in groups], [batch_id] * len(groups),
                             [wh] * len(groups), [[known.get(names[i]) for i in g] for g in groups],
                             key=[f"ingest-{run_key}-{j}" for j in range(len(groups))], **worker_kw)
        by_key = {f.key: g for f, g in zip(futures, groups)}
        bar = tqdm(total=len(files), unit="file", disable=not opts.progress, file=sys.stderr, dynamic_ncols=True)
        done = as_completed(futures)
        for fut in done:
            group = by_key.pop(fut.key)
            try:
                group_results = fut.result()
            except Exception as exc:  # a lost worker (Dask already retried the task)
                fut.release()
                if len(group) > 1:
                    # the group again, one file a task: only the file that kills its worker fails
                    for i in group:
                        single = client.submit(ingest_files, [files[i]], batch_id, wh, [known.get(names[i])],
                                               key=f"ingest-{run_key}-f{i}", **worker_kw)
                        by_key[single.key] = [i]
                        done.add(single)
                    continue
                # the batch goes on, the file's row says why
                group_results = [worker_error_row(batch_id, names[i], exc, flow_run_id) for i in group]
            fut.release()
            for i, res in zip(group, group_results):
                name = names[i]
                res = _adopt(res, known.get(name), interrupted)
                results.append(res)
                if res.status != Status.FAILED or not known.get(name):
                    # a file that could not be read this time keeps its previous row and outputs
                    pending.append(res)
            bar.update(len(group))
            if len(pending) >= FLUSH_EVERY or time.monotonic() - last_flush > FLUSH_SECONDS:
                flush()
        bar.close()
        flush()
        # the same content twice (in this run, or stored before): stored once, the others
        # recorded as duplicates of the first copy
        with closing(db.connect(wh)) as con:
            redo = resolve_duplicates(results, con, batch_id, wh)
        for name in redo:  # an original whose stored copy another file wrote, or that has none
            i = names.index(name)
            try:
                res = client.submit(ingest_files, [files[i]], batch_id, wh, [None],
                                    key=f"ingest-{run_key}-d{i}", **worker_kw).result()[0]
            except Exception as exc:  # noqa: BLE001 - a lost worker: the row as it is, redone next run
                get_run_logger().warning("could not rewrite %s as the stored copy of its duplicates: %s", name, exc)
                continue
            j = next(j for j, r in enumerate(results) if r.source_name == name)
            if res.status == Status.INGESTED and results[j].status in manifest.STORED_STATUSES:
                res.status = results[j].status  # the run's outcome for the file stays
            results[j] = res
            pending.append(res)
        flush()
        # outputs no manifest row of the batch references: old versions, a killed run's leftovers
        with closing(db.connect(wh)) as con:
            known_now = manifest.read_batch(con, batch_id)
        referenced = {p for r in known_now.values() for p in r.paths()}
        swept = sweep_batch(wh, batch_id, referenced)
        if swept:
            get_run_logger().info("removed %d unreferenced outputs of batch %s", len(swept), batch_id)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return results


def _written_by_another(r: ManifestRow, wh: Warehouse) -> bool:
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
            elif dups and _written_by_another(orig, wh):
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
    _mark_failed(changed, manifest.upsert(con, changed))
    return redo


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


def _artifact_key(batch_id: str) -> str:
    return ("ingest-" + re.sub(r"[^a-z0-9-]+", "-", batch_id.lower())).strip("-")[:100]


def refresh_derived(con, wh: Warehouse, report: dict) -> dict:
    """Re-create the derived views over the lake on the ingest's own writer connection, when the
    run stored or removed games (``warehouse.keep_fresh``): the database is then current for the
    plain ``duckdb`` CLI the moment the ingest ends. A refresh
    that fails (e.g. another batch's damaged partition) does not fail the ingest: its one line
    goes to the log and the report, and ``ss2d sql`` says it again."""
    c = report["counts"]
    changed = any(c.get(s, 0) for s in manifest.WRITTEN_STATUSES) or bool(report.get("dropped"))
    t0 = time.perf_counter()
    try:
        done = W.keep_fresh(con, wh, changed=changed)
    except (duckdb.Error, UsageError) as exc:
        line = str(exc).splitlines()[0]
        get_run_logger().warning("derived tables not refreshed: %s", line)
        return {"refreshed": False, "error": line}
    if done is None:
        return {"refreshed": False, "seconds": 0.0}
    return {"refreshed": True, "seconds": round(time.perf_counter() - t0, 3)}


@task(name="publish_report", retries=2, retry_delay_seconds=1, retry_condition_fn=_io_error_only)
def publish_report(report: dict, wh: Warehouse) -> str:
    """Refresh the derived layers (``refresh_derived``), mark the run finished in the warehouse
    and publish the report as Prefect artifacts."""
    with closing(db.connect(wh)) as con:
        report["derived"] = refresh_derived(con, wh, report)
        manifest.finish_run(con, report["flow_run_id"], report)
    md = format_report(report)
    key = _artifact_key(report["batch_id"])
    create_markdown_artifact(key=key, markdown=md, description=f"ingest report of batch {report['batch_id']}")
    c = report["counts"]
    table = [{"metric": k, "value": v} for k, v in (
        ("files seen", report["files_seen"]), *c.items(), ("rows", report["rows"]), ("bytes in", report["bytes_in"]),
        ("bytes out", report["bytes_out"]), ("wall s", round(report["wall_s"], 2)),
        ("throughput MB/s", round(report["throughput_mb_s"] or 0, 1)))]
    table += [{"metric": f"quarantined: {k}", "value": v} for k, v in report["quarantined_by_reason"].items()]
    create_table_artifact(key=key + "-table", table=table, description="ingest counts")
    return md


@flow(name="ingest", log_prints=True)
def ingest(batch_dir: str, batch_id: str | None = None, warehouse_root: str | None = None,
           dask_address: str | None = DEFAULTS.dask_address, workers: int | None = DEFAULTS.workers,
           mcap: bool = DEFAULTS.mcap, scene: bool = DEFAULTS.scene, scene_every: int = DEFAULTS.scene_every,
           compression: str = DEFAULTS.compression, progress: bool = DEFAULTS.progress,
           replace_batch: bool = DEFAULTS.replace_batch, max_file_bytes: int = DEFAULTS.max_file_bytes,
           dashboard: bool = DEFAULTS.dashboard) -> dict:
    """Ingest one AutoTest batch directory.

    The parameters after ``warehouse_root`` are the fields of ``pipeline.ingest.ingest_options.IngestOptions``
    (a deployment takes them by name: ``--param scene_every=1``), defaults and all; they are
    checked, into one ``IngestOptions``, before any work.

    Parameters
    ----------
    batch_dir : directory of match CSV files (one game each).
    batch_id : partition value; default the directory's name. Either must match
        ``pipeline.paths.ID_PATTERN`` (refused, not rewritten).
    warehouse_root : default ``$SS2D_WAREHOUSE`` or ``<repo>/warehouse`` (served: the
        warehouse of ``ss2d server serve --warehouse``, the deployment's default).
    dask_address : ``tcp://host:8786`` of an existing Dask scheduler; default a LocalCluster
        of ``workers`` process workers (default one per CPU; 1 to ``options.MAX_WORKERS``).
    mcap, scene : write the MCAP archive, and its Foxglove scene topic.
    scene_every : a scene message every k cycles (default ``archive.SCENE_EVERY``; 1 = every cycle).
    compression : Parquet compression (``snappy`` or ``zstd``).
    progress : a progress bar on stderr (the ``ss2d ingest`` command sets it).
    replace_batch : move ``batch_id`` to this directory when it is bound to another one (the
        directory of its first ingest); without it such a run is refused
        (``pipeline.ingest.manifest.BatchDirConflict``) before anything is written.
    max_file_bytes : a larger file is quarantined (``too_large``) before it is read (default
        ``pipeline.ingest.gamefile.MAX_FILE_BYTES``, 100 MB).
    dashboard : the LocalCluster's Dask dashboard, on 127.0.0.1 (its address is logged); off
        by default (it has no authentication).

    Returns the batch report (see ``build_report``).
    """
    t0, c0 = time.perf_counter(), cpu_seconds()
    try:
        bdir, bid, wh, opts = check_parameters(batch_dir, batch_id, warehouse_root, IngestOptions.of(locals()))
    except UsageError as exc:  # one line in the run's final state, no traceback (flows.refusals)
        return refused(exc)
    run_id = str(runtime_flow_run.id or f"local-{uuid.uuid4()}")
    logger = get_run_logger()
    # held for the whole run: ``ss2d doctor`` then knows that this batch's fresh outputs are in flight
    with runlock.holding(wh, bid):
        return _run(bdir, bid, wh, run_id, opts, logger, t0, c0)


def _run(bdir: Path, bid: str, wh: Warehouse, run_id: str, opts: IngestOptions, logger, t0: float, c0: float) -> dict:
    plan = plan_batch(str(bdir), bid, wh, run_id, opts.replace_batch)
    logger.info("batch %s: %d files, %d known to the manifest, %d stale temporaries removed", bid,
                len(plan["files"]), len(plan["known"]), plan["stale_temporaries"])
    warnings = []
    if not plan["files"]:
        # not an error (an AutoTest run may have produced nothing yet), but never silent
        skipped = plan["skipped"]
        warnings.append(f"batch directory {bdir} holds no files to ingest"
                        + (f" ({len(skipped)} entries skipped: " + ", ".join(f"{e['file']} ({e['reason']})"
                                                                              for e in skipped[:5])
                           + (", ..." if len(skipped) > 5 else "") + ")" if skipped else " (it is empty)")
                        + "; nothing was stored")
    for w in warnings:
        logger.warning("batch %s: %s", bid, w)
    results = process_files(plan, bid, wh, run_id, opts)
    report = build_report(results, batch_id=bid, batch_dir=str(bdir), flow_run_id=run_id,
                          wall_s=time.perf_counter() - t0, orchestration_cpu_s=cpu_seconds() - c0,
                          stale_temporaries=plan["stale_temporaries"], moved_from=plan["moved_from"],
                          dropped=plan["dropped"], skipped=plan["skipped"], warnings=warnings)
    publish_report(report, wh)
    ingest_completed(report, str(wh.root))  # new or replaced games: the event that triggers ``retrain``
    c = report["counts"]
    logger.info("batch %s: %d ingested, %d replaced, %d unchanged, %d kept (new version rejected), %d quarantined, "
                "%d failed, %d repaired, %d duplicate", bid, c[Status.INGESTED], c[Status.REPLACED],
                c[Status.UNCHANGED], c[Status.KEPT], c[Status.QUARANTINED], c[Status.FAILED], c[Status.REPAIRED],
                c[Status.DUPLICATE])
    return report


if __name__ == "__main__":  # pragma: no cover - `python -m flows.ingest DIR`
    print(format_report(ingest(sys.argv[1], progress=True)))
