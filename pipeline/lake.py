"""The Parquet lake: one partition per (batch, game), written atomically with provenance.

Examples
--------
>>> PROVENANCE_KEYS[:3]
('source_name', 'sha256', 'layout')
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from pipeline import schema
from pipeline.atomic import atomic_path
from pipeline.paths import Warehouse

#: Provenance carried in every partition's key-value metadata (and in MCAP metadata).
PROVENANCE_KEYS = ("source_name", "sha256", "layout", "pipeline_version", "flow_run_id", "game_id", "batch_id",
                   "observer_unum", "kickoff_time", "server_port")
META_PREFIX = "ss2d."
#: Chosen by measurement (bench/ingest.py, docs/performance.md, "Ingest"): on a real 10 MB file snappy
#: writes in ~0.02 CPU-s and 3.4 MB, zstd level 1 in ~0.035 CPU-s and 2.7 MB. Ingest is
#: CPU-bound and DuckDB decodes snappy faster, so snappy; ``compression="zstd"`` is one argument away.
COMPRESSION = "snappy"
#: the compressions a lake partition may have
COMPRESSIONS = ("snappy", "zstd")
COMPRESSION_LEVEL = 1
ROW_GROUP_SIZE = 8192
#: Column statistics (min/max) only for ``cycle``: a game is one row group (4-7k rows), so the
#: 368 value columns' min/max would prune nothing (every game spans the pitch), and writing
#: them costs ~15 % of the Parquet stage (bench/ingest.py, docs/performance.md, "Ingest"). Dictionary
#: encoding off: float32 noise does not repeat.
STATISTICS_COLUMNS = ["cycle"]


def placement(batch_id: str, game_id: str) -> dict:
    """The provenance keys a partition's place decides (and the code that wrote it)."""
    return {"pipeline_version": schema.PIPELINE_VERSION, "game_id": game_id, "batch_id": batch_id}


def provenance(source: dict, *, batch_id: str, game_id: str, flow_run_id: str | None) -> dict:
    """The provenance of one game's outputs, every one of ``PROVENANCE_KEYS`` in that order: the
    source file's (``GameFile.metadata()``: name, sha256, layout, observer, kickoff time, port),
    the run's, and the partition's. The Parquet partition and the MCAP archive carry this dict.

    >>> p = provenance({"source_name": "a.csv", "sha256": "ab"}, batch_id="b1", game_id="g1", flow_run_id="r")
    >>> list(p) == list(PROVENANCE_KEYS), p["batch_id"], p["layout"]
    (True, 'b1', None)
    """
    full = {k: source.get(k) for k in PROVENANCE_KEYS}
    full.update(flow_run_id=flow_run_id, **placement(batch_id, game_id))
    return full


def provenance_metadata(provenance: dict) -> dict[bytes, bytes]:
    unknown = set(provenance) - set(PROVENANCE_KEYS)
    if unknown:
        raise ValueError(f"unknown provenance keys: {sorted(unknown)}")
    return {(META_PREFIX + k).encode(): ("" if v is None else str(v)).encode() for k, v in provenance.items()}


def read_provenance(path: str | Path) -> dict[str, str]:
    md = pq.read_schema(path).metadata or {}
    return {k.decode()[len(META_PREFIX):]: v.decode() for k, v in md.items() if k.decode().startswith(META_PREFIX)
            and k.decode()[len(META_PREFIX):] in PROVENANCE_KEYS}


def write_frames(table: pa.Table, wh: Warehouse, batch_id: str, game_id: str, provenance: dict, *,
                 compression: str = COMPRESSION) -> dict:
    """Write one game's canonical frames as ``part-0.parquet`` of its partition, atomically.
    Returns ``{"path", "rows", "bytes"}``."""
    if table.schema.names != list(schema.FRAME_COLUMNS):
        raise ValueError("write_frames takes a canonical frame table (pipeline.schema.FRAME_SCHEMA)")
    if not table.schema.equals(schema.FRAME_SCHEMA, check_metadata=False):
        table = table.cast(schema.FRAME_SCHEMA)
    md = dict(schema.FRAME_SCHEMA.metadata or {})
    md.update(provenance_metadata({**provenance, **placement(batch_id, game_id)}))
    table = table.replace_schema_metadata(md)
    dest = wh.frames_file(batch_id, game_id)
    with atomic_path(dest) as tmp:
        pq.write_table(table, tmp, compression=compression,
                       compression_level=COMPRESSION_LEVEL if compression == "zstd" else None,
                       row_group_size=ROW_GROUP_SIZE, use_dictionary=False,
                       write_statistics=STATISTICS_COLUMNS)
    return {"path": str(dest), "rows": table.num_rows, "bytes": dest.stat().st_size}



def partition_problem(path: str | Path) -> str | None:
    """Why the file at ``path`` is not a frames partition (unreadable footer, other columns or
    types), or None. Reads the footer only."""
    try:
        got = pq.read_schema(path)
    except Exception as exc:  # noqa: BLE001 - any unreadable footer is the answer
        return f"unreadable: {str(exc).splitlines()[0][:120]}"
    if got.names != list(schema.FRAME_COLUMNS):
        extra = [n for n in got.names if n not in schema.FRAME_COLUMNS][:3]
        return (f"{len(got.names)} columns, not the {len(schema.FRAME_COLUMNS)} frame columns"
                + (f" (has {', '.join(extra)})" if extra else ""))
    if not got.equals(schema.FRAME_SCHEMA, check_metadata=False):
        return "frame columns of other types"
    return None


def damaged_partitions(wh: Warehouse) -> list[tuple[Path, str]]:
    """(path, why) of every lake file that is not a frames partition (``partition_problem``)."""
    out = []
    if wh.frames.exists():
        for p in sorted(wh.frames.glob("*/*/*.parquet")):
            why = partition_problem(p)
            if why:
                out.append((p, why))
    return out
