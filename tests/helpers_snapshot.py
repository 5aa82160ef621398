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
