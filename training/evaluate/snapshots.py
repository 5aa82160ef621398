"""Evaluation snapshots: one ingested batch or one game as a snapshot whose games are all in
``test``, built through the build's front door (``pipeline.snapshot.build.build_snapshot``),
checked and recorded like any other."""

from __future__ import annotations

from pathlib import Path

from pipeline.paths import Warehouse


def batch_snapshot(wh: Warehouse, batch_id: str) -> Path:
    """An evaluation snapshot of one ingested batch (every game of it in ``test``; the default
    lookbacks), built through the build's front door, checked and recorded like any other."""
    from pipeline.snapshot.build import build_snapshot
    from pipeline.snapshot.plan import check_batch_ids
    from pipeline.snapshot.spec import SnapshotSpec
    from pipeline.snapshot.splits import SplitSpec

    spec = SnapshotSpec(batches=(batch_id,), split=SplitSpec(method="batch", test_batches=(batch_id,)))
    check_batch_ids(wh, spec.split, spec.batches, names={"batches": "--batch"})
    return build_snapshot(wh, spec).path


def game_snapshot(wh: Warehouse, game_id: str) -> Path:
    """An evaluation snapshot of one ingested game (in ``test``), built like ``batch_snapshot``."""
    from pipeline.snapshot.build import build_snapshot
    from pipeline.snapshot.spec import SnapshotSpec
    from pipeline.snapshot.splits import SplitSpec

    spec = SnapshotSpec(games=(game_id,), split=SplitSpec(method="games", test_games=(game_id,)))
    return build_snapshot(wh, spec).path
