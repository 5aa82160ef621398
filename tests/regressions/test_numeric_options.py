"""Issue 13: ``--workers -1`` hung and ``0`` silently meant every CPU. Every numeric option of
every ``ss2d`` command, and the ingest flow's parameters, is checked before any work starts:
one line with the valid range, exit code 2."""

from __future__ import annotations

import pytest

from cli.main import main
from pipeline.paths import Warehouse

BAD = [
    ["ingest", "DIR", "--workers", "-1"],
    ["ingest", "DIR", "--workers", "0"],
    ["ingest", "DIR", "--workers", "two"],
    ["ingest", "DIR", "--scene-every", "0"],
    ["sql", "x", "--limit", "-1"],
    ["build-training", "--lookbacks", "0,5"],
    ["build-training", "--lookbacks", ","],
    ["build-training", "--fractions", "0.8,-0.1,0.3"],
    ["train", "--snapshot", "s", "--lookback", "0"],
    ["train", "--snapshot", "s", "--lr", "0"],
    ["train", "--snapshot", "s", "--batch-size", "0"],
    ["train", "--snapshot", "s", "--epochs", "-3"],
    ["train", "--snapshot", "s", "--max-minutes", "nan"],
    ["train", "--snapshot", "s", "--seed", "-1"],
    ["train", "--snapshot", "s", "--threads", "0"],
    ["evaluate", "--snapshot", "s", "--lookback", "-5"],
    ["simulate", "--games", "0", "--out", "x"],
    ["simulate", "--games", "2", "--workers", "-1", "--out", "x"],
    ["simulate", "--games", "2", "--cycles", "0", "--out", "x"],
    ["server", "start", "--port", "70000"],
    ["server", "stop", "--timeout", "-1"],
]


@pytest.mark.parametrize("argv", BAD, ids=[" ".join(a) for a in BAD])
def test_out_of_range_is_one_line_with_the_range(argv, tmp_path, capsys):
    argv = [str(tmp_path) if a == "DIR" else a for a in argv]
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2
    assert len(err.splitlines()) == 1, err
    assert "must be" in err or "needs" in err, err
    assert "Traceback" not in err


def test_build_training_fractions_must_sum_to_one(tmp_path, capsys):
    rc = main(["build-training", "--warehouse", str(tmp_path / "wh"), "--fractions", "0.5,0.5,0.5", "--no-flow"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "summing to 1" in err
    assert not (tmp_path / "wh").exists()


@pytest.mark.parametrize("kw, word", [({"workers": -1}, "workers"), ({"workers": 0}, "workers"),
                                      ({"scene_every": 0}, "scene_every"), ({"compression": "lz4"}, "compression")])
def test_ingest_flow_parameters_checked_before_any_work(kw, word, tmp_path):
    """The flow's own check (deployments take parameters without the CLI): raised before Prefect
    runs a task or anything is written."""
    from pipeline.ingest.parameters import check_parameters
    from pipeline.errors import UsageError

    batch = tmp_path / "b1"
    batch.mkdir()
    args = {"workers": None, "scene_every": 2, "compression": "zstd", **kw}
    with pytest.raises(UsageError, match=word):
        check_parameters(str(batch), None, str(tmp_path / "wh"), **args)
    assert not (tmp_path / "wh").exists()


def test_snapshot_builder_checks_workers_and_lookbacks(tmp_path):
    from pipeline.errors import UsageError
    from pipeline.snapshot.build import build_snapshot

    with pytest.raises(UsageError, match="workers must be an integer from 1"):
        build_snapshot(Warehouse(tmp_path / "wh"), workers=0)
    with pytest.raises(UsageError, match="lookbacks must be an integer from 1"):
        build_snapshot(Warehouse(tmp_path / "wh"), lookbacks=(5, -1))
    assert not (tmp_path / "wh").exists()


@pytest.mark.parametrize("kw", [{"lookback": 0}, {"epochs": 0}, {"max_minutes": -1.0}, {"seed": -1},
                                {"min_improvement": 1.5}, {"batches": ["../b"]}])
def test_retrain_flow_parameters_checked_before_any_work(kw, tmp_path):
    from flows.retrain import retrain
    from pipeline.errors import UsageError

    with pytest.raises(UsageError):
        retrain.fn(warehouse_root=str(tmp_path / "wh"), **kw)
    assert not (tmp_path / "wh").exists()
