"""Issue 13: a 200 MB file made a worker peak at ~900 MB, growing with the file. Now a file over
the cap (``pipeline.ingest.gamefile.MAX_FILE_BYTES``, 100 MB; ``--max-file-mb``) is quarantined as
``too_large`` before it is read, hashed and copied in chunks so that memory stays flat."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from pipeline.ingest.gamefile import MAX_FILE_BYTES, read_game
from pipeline.paths import REPO_ROOT, Warehouse
from pipeline.problems import Reason
from tests.test_ingest import batch_rows
from tests.test_ingest_batches import GOLDEN, good_name


def test_the_cap_is_100_mb_and_the_option_is_checked():
    from cli.main import build_parser

    assert MAX_FILE_BYTES == 100 * 10 ** 6
    assert build_parser().parse_args(["ingest", "d", "--max-file-mb", "0.5"]).max_file_mb == 0.5
    for bad in ("0", "-1", "x"):
        with pytest.raises(SystemExit):
            build_parser().parse_args(["ingest", "d", "--max-file-mb", bad])


def test_a_file_over_the_cap_is_quarantined_before_it_is_read(ingest, tmp_path):
    batch, root = tmp_path / "b", tmp_path / "wh"
    batch.mkdir()
    big = GOLDEN.name
    (batch / big).write_bytes(GOLDEN.read_bytes())  # 873 KB
    small = b"".join(GOLDEN.read_bytes().splitlines(keepends=True)[:100])
    (batch / good_name(1)).write_bytes(small)
    cap = 500_000
    report = ingest(batch, root, max_file_bytes=cap)
    assert report["counts"]["ingested"] == 1 and report["counts"]["quarantined"] == 1
    assert report["quarantined_by_reason"] == {"too_large": 1}
    wh = Warehouse.at(root)
    rows = batch_rows(root, "b")
    r = rows[big]
    assert r["reason"] == Reason.TOO_LARGE.value and str(cap // 1000) in r["message"].replace(",", "")
    assert r["bytes"] == GOLDEN.stat().st_size and r["sha256"]
    q = wh.quarantine_file("b", big)
    assert q.read_bytes() == GOLDEN.read_bytes()
    assert json.loads(wh.quarantine_reason("b", big).read_text())["reason"] == "too_large"
    mtime = q.stat().st_mtime_ns
    again = ingest(batch, root, max_file_bytes=cap)
    assert again["counts"]["quarantined"] == 1 and again["counts"]["unchanged"] == 1
    assert q.stat().st_mtime_ns == mtime  # known and intact: not copied again
    # ss2d inspect's reader refuses it the same way
    gf = read_game(batch / big, max_bytes=cap)
    assert gf.report.reason == Reason.TOO_LARGE


def test_memory_stays_flat_for_a_file_over_the_cap(tmp_path):
    """A 60 MB file (sparse) over a 5 MB cap, in a fresh process: the peak RSS grows by far
    less than the file (reading it whole, as before, grows it by the file at least)."""
    f = tmp_path / "b" / "huge.csv"
    f.parent.mkdir()
    with open(f, "wb") as fh:
        fh.write(b"1,2,3\n")
        fh.truncate(60 * 10 ** 6)
    code = f"""
import resource, json
from pipeline.ingest.worker import ingest_file
from pipeline.paths import Warehouse
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
r = ingest_file({str(f)!r}, "b", Warehouse({str(tmp_path / "wh")!r}), None, max_file_bytes=5 * 10 ** 6)
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({{"reason": r["reason"], "grew_mb": (after - before) / 1024}}))
"""
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["reason"] == "too_large"
    assert res["grew_mb"] < 20, res
