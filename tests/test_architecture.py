"""docs/architecture.md's walks are true of the code: every name exists, and running the walk
calls them, first calls in the order the page lists them.

A walk is a section ``## Walk N: ...`` whose numbered items each start with a dotted name in
backticks (``1. `pipeline.ingest.gamefile.read_game` - ...``). Each walk has a driver here that runs
it on the golden fixture in this process; a profiler records the first call of every listed
function.
"""

from __future__ import annotations

import importlib
import re
import sys
import threading
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parent.parent / "docs" / "architecture.md"
WALK = re.compile(r"^## Walk (\d+):(.*)$", re.M)
ITEM = re.compile(r"^\d+\. `([A-Za-z_][\w.]*)`", re.M)


def walks() -> dict[int, list[str]]:
    text = DOC.read_text()
    heads = list(WALK.finditer(text))
    out = {}
    for i, m in enumerate(heads):
        body = text[m.end(): heads[i + 1].start() if i + 1 < len(heads) else len(text)]
        body = body.split("\n## ", 1)[0]
        out[int(m.group(1))] = ITEM.findall(body)
    return out


def resolve(dotted: str):
    """The object a dotted name names: the longest importable module prefix, then attributes."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError:
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(dotted)


def code_of(obj):
    """The code object a call of ``obj`` runs (Prefect flows and tasks keep theirs in ``fn``)."""
    for attr in ("fn", "__wrapped__", "__func__"):
        while hasattr(obj, attr) and not hasattr(obj, "__code__"):
            obj = getattr(obj, attr)
    if isinstance(obj, type):
        obj = obj.__init__
    return obj.__code__


def first_calls(names: list[str], run) -> list[str]:
    codes = {code_of(resolve(n)): n for n in names}
    order: list[str] = []

    def profile(frame, event, arg):
        if event == "call":
            name = codes.get(frame.f_code)
            if name is not None and name not in order:
                order.append(name)

    sys.setprofile(profile)
    threading.setprofile(profile)
    try:
        run()
    finally:
        sys.setprofile(None)
        threading.setprofile(None)
    return order


def test_the_page_has_three_walks():
    w = walks()
    assert sorted(w) == [1, 2, 3], w
    assert all(len(names) >= 4 for names in w.values()), w


@pytest.mark.parametrize("n", [1, 2, 3])
def test_every_name_of_a_walk_exists(n):
    for name in walks()[n]:
        code_of(resolve(name))  # raises if the name is gone or is not a function


def _walk1(tmp: Path):
    from pipeline.warehouse import db
    from pipeline.ingest import manifest
    from pipeline.ingest.worker import ingest_file
    from pipeline.paths import Warehouse
    from tests.helpers_snapshot import golden_pieces

    wh = Warehouse.at(tmp / "wh")
    rows = [ingest_file(str(p), "b1", wh) for p in golden_pieces(tmp / "csv", 1)]
    con = db.connect(wh)
    try:
        manifest.upsert(con, rows)
    finally:
        con.close()


def _walk2(tmp: Path):
    from tests.helpers_snapshot import golden_snapshot

    golden_snapshot(tmp / "snap")


def _walk3(tmp: Path):
    from tests.helpers_snapshot import golden_snapshot
    from training.train import TrainConfig, train

    snap = golden_snapshot(tmp / "snap")
    train(TrainConfig(snapshot=str(snap), lookback=5, epochs=1, max_steps_per_epoch=2, batch_size=32, num_threads=1,
                      val_windows=64, eval_batches=1, warehouse=str(tmp / "snap" / "warehouse"), progress=False))


DRIVERS = {1: _walk1, 2: _walk2, 3: _walk3}


@pytest.mark.parametrize("n", [1, 2, 3])
def test_a_walk_calls_its_names_in_order(n, tmp_path):
    names = walks()[n]
    assert first_calls(names, lambda: DRIVERS[n](tmp_path)) == names
