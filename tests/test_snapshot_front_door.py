"""One front door for a snapshot build: every caller (the function, ``ss2d build-training`` with
and without ``--no-flow``, the ``build-training`` flow, the retrain flow, the evaluation
snapshots) goes through ``build_snapshot(wh, spec)``, so none builds over a lake that
breaks the ``sql/tests`` assertions; and the flow's parameters are ``SnapshotSpec``'s."""

from __future__ import annotations

import inspect

import pytest

from cli.main import main
from pipeline.warehouse import db
from pipeline.paths import Warehouse
from pipeline.snapshot.spec import DEFAULTS, SnapshotSpec
from pipeline.warehouse import AssertionsFailed
from tests.helpers_snapshot import golden_pieces, ingest_files
from training.promotion import RETRAIN_MIN_GAMES

BROKEN = "warehouse assertions failed: manifest_rows_equal_lake_rows"


@pytest.fixture(scope="module")
def broken(tmp_path_factory):
    """Enough games for the retrain flow's floors, whose manifest row counts disagree with their partitions."""
    root = tmp_path_factory.mktemp("wh")
    rows = ingest_files(golden_pieces(tmp_path_factory.mktemp("csv"), sum(RETRAIN_MIN_GAMES)), root, "b1")
    con = db.connect(Warehouse(root))
    try:
        con.execute("update manifest set rows = rows + 1")
    finally:
        con.close()
    return root, [r["game_id"] for r in rows]


def _no_snapshot(root) -> bool:
    snaps = Warehouse.at(root).snapshots
    return not snaps.exists() or not any(snaps.iterdir())


def test_the_function_and_the_evaluation_snapshots_refuse_a_broken_lake(broken):
    from pipeline.snapshot.build import build_snapshot
    from training.evaluate import batch_snapshot, game_snapshot

    root, gids = broken
    for call in (lambda: build_snapshot(Warehouse(root), lookbacks=(1,), workers=1),
                 lambda: build_snapshot(Warehouse(root), SnapshotSpec(lookbacks=(1,), workers=1)),
                 lambda: batch_snapshot(Warehouse.at(root), "b1"), lambda: game_snapshot(Warehouse.at(root), gids[0])):
        with pytest.raises(AssertionsFailed, match=BROKEN):
            call()
    # only an explicit field skips them (the builder's own row check still refuses this lake)
    with pytest.raises(ValueError, match="the manifest says") as exc:
        build_snapshot(Warehouse(root), SnapshotSpec(lookbacks=(1,), workers=1, check=False))
    assert not isinstance(exc.value, AssertionsFailed)
    assert _no_snapshot(root)


def test_the_command_line_refuses_a_broken_lake(broken, capsys):
    root, _ = broken
    assert main(["build-training", "--no-flow", "--warehouse", str(root), "--lookbacks", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and BROKEN in err, err
    assert _no_snapshot(root)


def test_the_flows_refuse_a_broken_lake_in_one_line(broken, prefect_harness):
    from flows.build_training import build_training
    from flows.retrain import retrain
    from training.registry import Registry

    root, _ = broken
    state = build_training(warehouse_root=str(root), lookbacks=[1], return_state=True)
    assert state.is_failed() and BROKEN in state.message and "\n" not in state.message, state.message
    state = retrain(warehouse_root=str(root), model="dnn1", lookback=5, epochs=1, export_onnx=False, return_state=True)
    assert state.is_failed() and BROKEN in state.message and "\n" not in state.message, state.message
    assert _no_snapshot(root) and Registry(Warehouse(root)).runs() == []


def test_the_flow_parameters_are_the_spec_declared_once():
    from flows.build_training import build_training

    sig = inspect.signature(build_training.fn).parameters
    flat = DEFAULTS.parameters(run=False)
    assert set(sig) - {"warehouse_root"} == set(flat)
    for name, value in flat.items():
        default = sig[name].default
        assert (default if name != "split_method" else "hash") == value, name  # None: inferred, hash here
    assert SnapshotSpec.from_parameters(**flat) == DEFAULTS
    spec = SnapshotSpec(lookbacks=[10, 5, 5], batches=["b1"], split={"method": "batch", "test_batches": ["b2"],
                                                                      "min_games": [1, 1, 1]}, workers=1)
    assert spec.lookbacks == (5, 10) and spec.batches == ("b1",) and spec.split.min_games == (1, 1, 1)
    assert SnapshotSpec.from_parameters(**spec.parameters()) == spec
    assert SnapshotSpec.from_parameters(validation_games=["g1"]).split.method == "games"


@pytest.mark.parametrize("bad, word", [({"lookbacks": ()}, "at least one"), ({"unknown": "x"}, "unknown"),
                                       ({"batches": ["../x"]}, "batch id"), ({"snapshot_id": "../x"}, "snapshot id"),
                                       ({"workers": 0}, "workers"), ({"check": "no"}, "check"),
                                       ({"split": {"method": "rows"}}, "split method")])
def test_a_bad_spec_is_one_usage_error(bad, word):
    from pipeline.errors import UsageError

    with pytest.raises(UsageError, match=word):
        SnapshotSpec(**bad)
