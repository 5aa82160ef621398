"""The warehouse's paths come from the templates of ``pipeline.paths``: a batch's directories are
the parents of its files, so the code that cleans or sweeps a batch and the code that writes it
name the same places."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.errors import UsageError
from pipeline.paths import Warehouse


def test_batch_directories_hold_the_batch_files(tmp_path):
    wh = Warehouse(Path(tmp_path))
    assert wh.frames_file("b1", "g1").parent.parent == wh.frames_batch("b1")
    assert wh.frames_batch("b1").parent == wh.frames and wh.frames.parent == wh.lake
    assert wh.archive_file("b1", "g1").parent == wh.archive_batch("b1")
    assert wh.archive_batch("b1").parent == wh.archive
    assert wh.quarantine_file("b1", "x.csv").parent.parent == wh.quarantine_dir("b1")
    assert wh.quarantine_dir("b1").parent == wh.quarantine
    assert wh.snapshot_dir("s1").parent == wh.snapshots
    assert {p.relative_to(tmp_path).parts[0] for p in (wh.lake, wh.archive, wh.quarantine, wh.snapshots)} == \
        {"lake", "archive", "quarantine", "snapshots"}
    for bad in ("../b", ".hidden"):
        with pytest.raises(UsageError):
            wh.frames_batch(bad)
        with pytest.raises(UsageError):
            wh.archive_batch(bad)
