"""An ingest's parameters, resolved and checked before any work: the batch directory, the batch
id (the directory's name by default; refused, never rewritten, unless it matches
``pipeline.paths.ID_PATTERN``), the warehouse root and the ``IngestOptions``.

The ingest flow (``flows.ingest.ingest``) checks them first thing, and ``ss2d ingest`` checks them
before Prefect starts, so that a mistake is one ``UsageError`` line either way.
"""

from __future__ import annotations

from pathlib import Path

import duckdb

from pipeline.errors import UsageError
from pipeline.ingest import manifest
from pipeline.ingest.ingest_options import IngestOptions
from pipeline.paths import Warehouse, check_id
from pipeline.warehouse import db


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
    wh = Warehouse.at(warehouse_root).resolved()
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
