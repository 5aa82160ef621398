"""Test snapshots that follow pipeline/snapshot/__init__.py's contract, made from the golden fixture.

The golden file (400 rows of one real match) is cut into files of consecutive rows (distinct
games), ingested and built into a snapshot by the real pipeline, so that a test has train,
validation and test games without any shared data.
"""

from __future__ import annotations

from pathlib import Path


GOLDEN = Path(__file__).parent / "data" / "golden" / "2026-12-12-10-30-15_9_E6000.csv"
DEFAULT_SPLITS = ("train", "train", "validation", "test")


def golden_snapshot(out: str | Path, *, splits=DEFAULT_SPLITS, lookbacks=(1, 5, 10)) -> Path:
    """A snapshot built the way users build one: the golden file cut into ``len(splits)`` CSV
    files, ingested by the real worker into a warehouse under ``out``, then the warehouse's
    snapshot builder with an explicit game split. Returns the snapshot directory."""
    from pipeline.paths import Warehouse
    from pipeline.snapshot.build import build_snapshot
    from pipeline.snapshot.splits import SplitSpec

    out = Path(out)
    rows = ingest_files(golden_pieces(out / "csv", len(splits)), out / "warehouse", "golden")
    ids = [r["game_id"] for r in rows]
    spec = SplitSpec(method="games",
                     validation_games=tuple(g for g, s in zip(ids, splits) if s == "validation"),
                     test_games=tuple(g for g, s in zip(ids, splits) if s == "test"))
    return build_snapshot(Warehouse(out / "warehouse"), split=spec, lookbacks=tuple(lookbacks), workers=1, overlap=False).path


def golden_pieces(folder: str | Path, n: int = 4) -> list[Path]:
    """The golden file cut into ``n`` CSV files of consecutive lines (distinct games: distinct bytes)."""
    import datetime as dt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lines = GOLDEN.read_bytes().splitlines(keepends=True)
    out = []
    for i in range(n):
        lo, hi = i * len(lines) // n, (i + 1) * len(lines) // n
        name = f"{dt.datetime(2026, 12, 12, 10, 30, 15) + dt.timedelta(minutes=i):%Y-%m-%d-%H-%M-%S}_9_E6000.csv"
        p = folder / name
        p.write_bytes(b"".join(lines[lo:hi]))
        out.append(p)
    return out


def ingest_files(files, warehouse_root: str | Path, batch_id: str = "b1") -> list[dict]:
    """Ingest files without Prefect (the ingest flow's worker + manifest upsert); returns rows."""
    from pipeline.warehouse import db
    from pipeline.ingest import manifest
    from pipeline.ingest.worker import ingest_file
    from pipeline.paths import Warehouse

    wh = Warehouse.at(warehouse_root)
    rows = [ingest_file(str(f), batch_id, wh, mcap=False) for f in files]
    con = db.connect(wh)
    try:
        manifest.upsert(con, rows)
    finally:
        con.close()
    return rows
