"""Issue 13: ``build-training --snapshot-id ../x`` wrote outside the warehouse, and batch ids were
renamed silently (``a/b`` -> ``a_b``, so ``a/b`` and ``a_b`` collided). Every id that becomes a
path (batch, snapshot, run) is checked against ``pipeline.paths.ID_PATTERN`` before any write,
and refused with the pattern in the message, never rewritten."""

from __future__ import annotations

import pytest

from cli.main import main
from pipeline.paths import Warehouse
from tests.helpers_snapshot import golden_pieces, ingest_files


def _pattern():
    from pipeline.paths import ID_PATTERN  # the fix's names: imported per test, so that the
    return ID_PATTERN                      # tests fail (not error) on the code before it


def _usage_error():
    from pipeline.errors import UsageError
    return UsageError

UNSAFE = ["../x", "..", ".", "a/b", "a b", ".hidden", "-x", "x" * 129, "", "a\\b", "é"]


@pytest.mark.parametrize("value", UNSAFE)
def test_unsafe_ids_are_refused_with_the_pattern(value):
    from pipeline.paths import check_id

    with pytest.raises(_usage_error()) as e:
        check_id("batch id", value)
    assert _pattern() in str(e.value)


def test_path_templates_refuse_unsafe_ids(tmp_path):
    wh = Warehouse(tmp_path)
    for call in (lambda: wh.snapshot_dir("../x"), lambda: wh.frames_partition("a/b", "g"),
                 lambda: wh.quarantine_dir(".."), lambda: wh.archive_file("../../etc", "g")):
        with pytest.raises(_usage_error()):
            call()


@pytest.fixture(scope="module")
def small_warehouse(tmp_path_factory):
    out = tmp_path_factory.mktemp("ids")
    ingest_files(golden_pieces(out / "csv", 4), out / "wh", "b1")
    return out


@pytest.mark.parametrize("flow", [True, False], ids=["flow", "no-flow"])
def test_build_training_snapshot_id_outside_the_warehouse(small_warehouse, flow, capsys):
    wh = small_warehouse / "wh"
    before = sorted(p.relative_to(small_warehouse) for p in small_warehouse.rglob("*"))
    argv = ["build-training", "--warehouse", str(wh), "--snapshot-id", "../escaped", "--lookbacks", "1"]
    rc = main(argv + ([] if flow else ["--no-flow"]))
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and _pattern() in err, err
    assert not (wh / "escaped").exists() and not (small_warehouse / "escaped").exists()
    after = sorted(p.relative_to(small_warehouse) for p in small_warehouse.rglob("*"))
    assert after == before


def test_library_builder_refuses_too(small_warehouse):
    from pipeline.snapshot.build import build_snapshot

    with pytest.raises(_usage_error(), match="snapshot id"):
        build_snapshot(Warehouse(small_warehouse / "wh"), snapshot_id="../escaped", lookbacks=(1,), workers=1)
    assert not (small_warehouse / "wh" / "escaped").exists()


def test_batch_id_is_refused_not_renamed(tmp_path, capsys):
    batch = tmp_path / "week1"
    golden_pieces(batch, 1)
    rc = main(["ingest", str(batch), "--batch-id", "a/b", "--warehouse", str(tmp_path / "wh"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "'a/b'" in err and _pattern() in err
    assert not (tmp_path / "wh").exists()


def test_unsafe_folder_name_says_to_pass_batch_id(tmp_path, capsys):
    batch = tmp_path / "AutoTest 2026#3"
    golden_pieces(batch, 1)
    rc = main(["ingest", str(batch), "--warehouse", str(tmp_path / "wh"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "--batch-id" in err and _pattern() in err
    assert not (tmp_path / "wh").exists()


def test_run_ids_are_checked(tmp_path, capsys):
    rc = main(["train", "--snapshot", "s1", "--run-id", "../../evil", "--warehouse", str(tmp_path / "wh")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "run id" in err and _pattern() in err
    from training.registry import Registry

    with pytest.raises(_usage_error()):
        Registry(Warehouse(tmp_path / "wh")).run_dir("../x")
