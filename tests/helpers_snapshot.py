"""Test snapshots that follow pipeline/snapshot.py's contract, made from the golden fixture.

The golden file (400 rows of one real match) is cut into pseudo-games of consecutive rows, so
that a test has train, validation and test games without any shared data.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.gamefile import read_game
from training.adhoc_snapshot import GameInput, write_snapshot

GOLDEN = Path(__file__).parent / "data" / "golden" / "2026-12-12-10-30-15_9_E6000.csv"
DEFAULT_SPLITS = ("train", "train", "validation", "test")


def golden_games(splits=DEFAULT_SPLITS) -> list[GameInput]:
    gf = read_game(GOLDEN)
    t = gf.table
    n = t.num_rows
    k = len(splits)
    out = []
    for i, split in enumerate(splits):
        lo, hi = i * n // k, (i + 1) * n // k
        out.append(GameInput(f"{gf.game_id}-p{i}", t.slice(lo, hi - lo), split, int(gf.observer_unum), "golden",
                             gf.sha256, f"{GOLDEN.name}#p{i}"))
    return out


def golden_snapshot(out: str | Path, *, splits=DEFAULT_SPLITS, lookbacks=(1, 5, 10)) -> Path:
    return write_snapshot(golden_games(splits), out, lookbacks=lookbacks)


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
    from pipeline import manifest
    from pipeline.ingest_worker import ingest_file
    from pipeline.paths import Warehouse

    wh = Warehouse.at(warehouse_root)
    rows = [ingest_file(str(f), batch_id, str(wh.root), mcap=False) for f in files]
    con = manifest.connect(wh.database)
    try:
        manifest.upsert(con, rows)
    finally:
        con.close()
    return rows
