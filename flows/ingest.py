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

Every parameter is checked before any work (``pipeline.ingest.parameters.check_parameters``): the batch id, the default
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
from pipeline.warehouse import db
from pipeline.ingest import manifest, runlock
from pipeline import warehouse as W
from pipeline.atomic import remove_stale_temporaries
from pipeline.ingest.batchdir import escaped, scan_batch
from pipeline.errors import UsageError
from pipeline.ingest.ingest_options import DEFAULTS, IngestOptions
from pipeline.ingest.batch_report import build_report, format_report
from pipeline.ingest.duplicates import mark_failed, resolve_duplicates
from pipeline.ingest.manifest import ManifestRow, Status
from pipeline.ingest.parameters import check_parameters
from pipeline.ingest.worker import IngestResult, cpu_seconds, ingest_files, sweep_batch, worker_error_row
from pipeline.paths import Warehouse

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
                mark_failed(pending, manifest.upsert(con, pending))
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

    Returns the batch report (``pipeline.ingest.batch_report.build_report``).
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
