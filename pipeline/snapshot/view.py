"""The ``fct_windows`` view of ``ss2d.duckdb``: every recorded snapshot's window index, made by the
snapshot wing (the warehouse's runner never makes it over files).

``renew_windows_view`` (re)creates it over the window files of the snapshots ``dim_snapshots``
records whose directory is there, each named as its manifest names it, relative to the root as
a pattern (``pipeline.paths.file_pattern``): a copied or moved warehouse reads its own files.
Other directories under ``snapshots/`` (e.g. ad-hoc snapshots of the trainer) are not part of it.
With no such file it is the window mart's empty relation (``pipeline.warehouse.declare_windows``
made it when the warehouse had no snapshot yet), so the assertions of ``sql/tests`` that read it
answer on a warehouse without snapshots.

Who renews it: ``pipeline.snapshot.build.publish`` (a new snapshot), the build before its
``sql/tests`` assertions, and ``ss2d sql``'s refresh, so that a snapshot deleted by hand leaves
the view (its file list names a missing file) only until the next of them.
"""

from __future__ import annotations

import json

from pipeline.paths import SNAPSHOT_MANIFEST, Warehouse, file_pattern
from pipeline.snapshot import FILES
from pipeline.warehouse import declare_windows, object_kind
from pipeline.warehouse.db import quote_path
from pipeline.warehouse.sqlfiles import statement

VIEW = "fct_windows"


def windows_file(wh: Warehouse, snapshot_id: str):
    """The window index of a snapshot of this warehouse, as its manifest names it (None when its
    directory or manifest is gone, or the file is)."""
    d = wh.snapshot_dir(snapshot_id)
    try:
        files = json.loads((d / SNAPSHOT_MANIFEST).read_text()).get("files") or FILES
        path = d / files["windows"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    return path if path.is_file() else None


def windows_files(con, wh: Warehouse) -> list:
    """The window files of the snapshots ``dim_snapshots`` records that are on disk, by snapshot id."""
    if object_kind(con, "dim_snapshots") != "table":
        return []
    ids = [r[0] for r in con.execute(statement("snapshot/recorded_ids")).fetchall()]
    return [f for f in (windows_file(wh, i) for i in ids) if f is not None]


def renew_windows_view(con, wh: Warehouse) -> int:
    """(Re)create ``fct_windows`` over the recorded snapshots' window files (the mart's empty
    relation when there are none). Returns the number of files."""
    files = windows_files(con, wh)
    if not files:
        con.execute(f"drop view if exists {VIEW}")
        declare_windows(con)
        return 0
    names = ", ".join(quote_path(file_pattern(wh.stored(f))) for f in files)
    con.execute(f"create or replace view {VIEW} as select * from read_parquet([{names}], union_by_name = true)")
    return len(files)
