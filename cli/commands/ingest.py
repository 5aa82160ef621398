"""``ss2d ingest DIR``: run the ingest flow directly (progress bar), print the batch report.

With ``PREFECT_API_URL`` (see docs/operations.md) the run is recorded on that server; without
it on the project's server when one runs (``ss2d server start``), else on a throw-away server
Prefect starts for the run (10-30 s here; ``cli.commands.server.ensure_api``). Every argument
is checked first (``pipeline.ingest.parameters.check_parameters``): a mistake is one line and exit code 2.
"""

from __future__ import annotations

import json
import sys

from pipeline import lake, options
from pipeline.errors import UsageError
from pipeline.paths import ID_PATTERN


def _print(report: dict, *, as_json: bool) -> None:
    """A batch report on stdout: as JSON, or as ``pipeline.ingest.batch_report.format_report`` gives it."""
    from pipeline.ingest.batch_report import format_report

    if as_json:
        json.dump(report, sys.stdout, indent=2, default=str)
        print()
    else:
        print(format_report(report))


def show_last(args) -> int:
    """Print the report of the last finished ingest run (of ``--batch-id`` if given), e.g. one
    that a deployment ran: it is stored in the warehouse's ``ingest_runs`` table."""
    from pipeline.warehouse import db
    from pipeline.ingest import manifest
    from pipeline.paths import Warehouse, check_id

    wh = Warehouse.at(args.warehouse)
    if args.batch_id:
        check_id("batch id", args.batch_id)
    import duckdb

    con = db.connect(wh, read_only=True, copy_when_busy=True)
    try:
        report = manifest.last_report(con, args.batch_id or None)
    except duckdb.CatalogException:  # a warehouse no ingest has written to yet
        report = None
    finally:
        con.close()
    if report is None:
        print("no finished ingest run recorded" + (f" for batch {args.batch_id}" if args.batch_id else ""),
              file=sys.stderr)
        return 1
    _print(report, as_json=args.json)
    return 0


def run(args) -> int:
    if args.show_last:
        return show_last(args)
    if args.batch_dir is None:
        raise UsageError("a batch directory is required", fix="ss2d ingest DIR (or --show-last)")
    from cli.commands.server import flow_api
    from pipeline.ingest.ingest_options import IngestOptions
    from pipeline.ingest.manifest import BatchDirConflict, Status
    from pipeline.ingest.parameters import check_binding, check_parameters

    given = dict(scene_every=args.scene_every, compression=args.compression,
                 max_file_bytes=None if args.max_file_mb is None else int(args.max_file_mb * 10 ** 6))
    opts = IngestOptions(dask_address=args.dask_address, workers=args.workers, mcap=not args.no_mcap,
                         scene=not args.no_scene, progress=not args.no_progress, replace_batch=args.replace_batch,
                         dashboard=args.dashboard, **{k: v for k, v in given.items() if v is not None})
    _, _, wh, _ = check_parameters(args.batch_dir, args.batch_id, args.warehouse, opts)
    try:
        check_binding(args.batch_dir, args.batch_id, wh, args.replace_batch)
    except BatchDirConflict as exc:
        print(f"ss2d ingest: {exc}", file=sys.stderr)
        return 2
    from flows.ingest import ingest

    with flow_api("ss2d ingest"):
        report = ingest(batch_dir=args.batch_dir, batch_id=args.batch_id, warehouse_root=args.warehouse,
                        **opts.parameters())
    _print(report, as_json=args.json)
    for w in report.get("warnings") or []:
        print(f"ss2d ingest: warning: {w}", file=sys.stderr)
    return 1 if report["counts"][Status.FAILED] else 0


def register(sub) -> None:
    p = sub.add_parser("ingest", help="ingest a batch directory into the warehouse (Prefect flow on Dask)")
    p.add_argument("batch_dir", nargs="?", help="directory of match CSV files")
    p.add_argument("--show-last", action="store_true",
                   help="print the report of the last finished run (e.g. a deployment's) and exit")
    p.add_argument("--batch-id", help=f"partition value (default: the directory name); must match {ID_PATTERN}")
    p.add_argument("--replace-batch", action="store_true",
                   help="move the batch id to this directory when it belongs to another one (its games "
                        "from there that this directory lacks are removed); without it such a run is refused")
    p.add_argument("--warehouse", help="warehouse root (default $SS2D_WAREHOUSE or <repo>/warehouse)")
    p.add_argument("--dask-address", help="scheduler of an existing Dask cluster, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--workers", type=options.WORKERS.arg(),
                   help=f"LocalCluster process workers, 1 to {options.MAX_WORKERS} (default: one per CPU)")
    p.add_argument("--dashboard", action="store_true",
                   help="serve the LocalCluster's Dask dashboard on 127.0.0.1 (off by default: it has no "
                        "authentication) and print its address")
    p.add_argument("--no-mcap", action="store_true", help="skip the MCAP archive")
    p.add_argument("--no-scene", action="store_true", help="MCAP without the Foxglove scene topic")
    p.add_argument("--scene-every", type=options.SCENE_EVERY.arg(), default=None, metavar="K",
                   help="a scene message every K cycles (default pipeline.archive.SCENE_EVERY, 2: 5 Hz; "
                        "1: every cycle)")
    p.add_argument("--compression", choices=list(lake.COMPRESSIONS), default=None,
                   help="Parquet compression (default: pipeline.lake.COMPRESSION)")
    p.add_argument("--max-file-mb", type=options.MEGABYTES.arg(), default=None, metavar="MB",
                   help="a larger file is quarantined (too_large) before it is read (default "
                        "pipeline.ingest.gamefile.MAX_FILE_BYTES: 100 MB; a real game is ~10 MB)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)
