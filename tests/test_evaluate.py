"""Evaluation numbers on hand-made cases equal hand-computed ones; the warehouse table,
figures, report and ONNX export on a tiny snapshot."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from pipeline.paths import Warehouse
from training.data import Windows
from training.evaluate import (MIN_CELL_SAMPLES, Method, evaluate_snapshot, position_errors, read_metrics,
                               store_metrics, summarize)

torch.set_num_threads(1)


def hand_windows() -> Windows:
    # 4 windows; opponent 5 known with pos_count 0, 3, 5 then forgotten; others all pos_count 1
    pc = np.ones((4, 11), np.float32)
    pc[:, 4] = [0, 3, 5, np.nan]
    dist = np.full((4, 11), 7.0, np.float32)
    dist[:, 4] = [1.0, 12.0, 12.0, 30.0]
    return Windows(np.arange(4), 1, np.zeros((4, 22), np.float32), pc, dist, np.array(["g"] * 4, dtype=object),
                   np.arange(4))


def test_position_errors_are_distances():
    pred = np.zeros((1, 22))
    truth = np.zeros((1, 22))
    truth[0, 8:10] = [3.0, 4.0]  # opponent 5
    pred[0, 0] = np.nan
    e = position_errors(pred, truth)
    assert e[0, 4] == 5.0 and np.isnan(e[0, 0]) and e[0, 1] == 0.0


def test_summary_equals_hand_computed():
    w = hand_windows()
    e_a = np.full((4, 11), 1.0)
    e_a[:, 4] = [1.0, 2.0, 4.0, 9.0]
    e_b = e_a.copy()
    e_b[3, 4] = np.nan  # B (like last-seen) has no answer where opp5 is forgotten
    res = {r["method"] + "|" + r["scope"] + "|" + r["slice"] + "|" + str(r["pos_count_bin"]) + "|" + str(r["distance_bin"]): r
           for r in summarize({"A": e_a, "B": e_b}, w)}
    r = res["A|opp5|pos_count_ge3|None|None"]
    assert (r["n"], r["mean"], r["median"]) == (2, 3.0, 3.0)
    assert r["p90"] == pytest.approx(2.0 + 0.9 * 2.0)
    assert res["A|opp5|unknown|None|None"]["mean"] == 9.0
    assert res["B|opp5|unknown|None|None"]["n"] == 0 and res["B|opp5|unknown|None|None"]["mean"] is None
    assert res["B|opp5|unknown|None|None"]["coverage"] == 0.0
    assert res["B|opp5|overall|None|None"]["coverage"] == 0.75
    assert res["A|opp5|known|None|None"]["mean"] == pytest.approx(7.0 / 3.0)
    # all opponents: 40 known slots of error 1 (opp1-4, 6-11) + opp5's 1, 2, 4
    allk = res["A|all|known|None|None"]
    assert allk["n"] == 43 and allk["mean"] == pytest.approx((40 + 7) / 43)
    assert res["A|all|pos_count_ge3|None|None"]["n"] == 2
    assert res["A|opp5|pos_count|5|None"]["mean"] == 4.0
    assert res["A|opp5|distance|None|10-15"]["n"] == 2 and res["A|opp5|distance|None|10-15"]["mean"] == 3.0
    assert res["A|opp5|distance|None|0-1.5"]["n"] == 1
    assert res["A|opp5|distance|None|1.5-5"]["n"] == 0
    assert res["A|opp5|cell|3|10-15"]["mean"] == 2.0


def test_distance_bins_include_the_lower_edge():
    w = hand_windows()
    w.dist[0, 4] = 0.5
    e = np.ones((4, 11))
    rows = summarize({"A": e}, w, scopes=("opp5",))
    got = {r["distance_bin"]: r["n"] for r in rows if r["slice"] == "distance"}
    assert got["0-1.5"] == 1 and got["10-15"] == 2


def test_on_a_snapshot_with_models_baselines_warehouse_figures_report(tmp_path):
    from tests.helpers_snapshot import golden_snapshot
    from pipeline.snapshot import open_snapshot
    from training.models import make_denoiser
    from training.report import write_report

    snap = open_snapshot(golden_snapshot(tmp_path / "snap"))
    torch.manual_seed(0)
    model = make_denoiser("dnn1", 5, target="residual")
    with torch.no_grad():  # a residual model that outputs 0 is exactly last-seen where held
        for p in model.net.parameters():
            p.zero_()
    methods = [Method("last_seen", "baseline"), Method("kinematic", "baseline"), Method("zero", "model", model, 5, "r1")]
    res = evaluate_snapshot(snap, methods, split="test")
    assert res.lookback == 5 and len(res.windows) == snap.manifest.windows["5"]["test"]
    assert res.metric("zero", "known") == pytest.approx(res.metric("last_seen", "known"), abs=1e-4)
    assert res.metric("zero", "pos_count_ge3") == pytest.approx(res.metric("last_seen", "pos_count_ge3"), abs=1e-4)
    assert res.metric("last_seen", "unknown", stat="coverage") in (0.0, None)
    n = store_metrics(res, Warehouse(tmp_path / "wh"))
    t = read_metrics(Warehouse(tmp_path / "wh"), res.eval_id)
    assert t.num_rows == n > 0
    assert set(t.column("method").to_pylist()) == {"last_seen", "kinematic", "zero"}
    report = write_report(res, tmp_path / "report")
    text = report.read_text()
    assert "last_seen" in text and "heatmap_zero_minus_last_seen_all.png" in text
    for png in ("samples_per_pos_count.png", "error_vs_distance.png", "heatmap_zero_minus_last_seen_all.png"):
        assert (tmp_path / "report" / png).read_bytes()[:4] == b"\x89PNG"
    assert MIN_CELL_SAMPLES == 100


def test_onnx_export_matches_torch(tmp_path):
    from training.export import check_onnx, export_onnx
    from training.models import make_denoiser

    torch.manual_seed(0)
    for name, target in (("dnn1", "residual"), ("lstm8", "split")):
        m = make_denoiser(name, 3, target=target)
        p = export_onnx(m, 3, tmp_path / f"{name}.onnx")
        c = check_onnx(m, p, 3)
        assert c["ok"] and c["runtime"] == "onnxruntime", c
    # the served blend is part of the graph: the exported model pulls held opponents to the noisy position
    m.set_blend(np.linspace(0.0, 1.0, 31))
    p = export_onnx(m, 3, tmp_path / "blend.onnx")
    c = check_onnx(m, p, 3)
    assert c["ok"], c
    m.set_blend(np.zeros(31))
    p = export_onnx(m, 3, tmp_path / "zero.onnx")
    x = np.random.default_rng(1).uniform(-1, 1, (4, 3, 184)).astype(np.float32)
    from training.baselines import last_seen
    from training.export import onnx_outputs

    got = onnx_outputs(p, x)[0]
    held = ~np.isnan(last_seen(x))
    assert np.allclose(got[held], last_seen(x)[held], atol=1e-4)  # weight 0 everywhere: last-seen where held


def test_evaluate_any_ingested_batch_with_a_registered_model(tmp_path, capsys):
    from cli.main import main
    from tests.helpers_snapshot import golden_pieces, golden_snapshot, ingest_files
    from training.registry import Registry
    from training.train import TrainConfig, train

    wh = tmp_path / "wh"
    ingest_files(golden_pieces(tmp_path / "b2", 2), wh, "b2")
    snap = golden_snapshot(tmp_path / "snap")
    r = train(TrainConfig(snapshot=str(snap), model="dnn1", lookback=5, epochs=1, eval_batches=2, warehouse=str(wh),
                          progress=False))
    assert main(["evaluate", "--batch", "b2", "--model", r.run_id, "--warehouse", str(wh), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    methods = {h["method"] for h in out["headline"]}
    assert {"last_seen", "kinematic"} <= methods and len(methods) == 3
    t = read_metrics(Warehouse(wh), out["eval_id"])
    assert set(t.column("source_kind").to_pylist()) == {"batch"} and set(t.column("source_id").to_pylist()) == {"b2"}
    assert Registry(Warehouse(wh)).runs()[0]["metrics"]["evaluation"]["eval_id"] == out["eval_id"]


def test_paper_case_is_opponent_5_seen_by_player_9():
    w = hand_windows()
    e = np.ones((4, 11))
    e[:, 4] = [1.0, 2.0, 4.0, 9.0]
    rows = summarize({"A": e}, w, scopes=("opp5",), observer=np.array([9, 9, 7, 9]))
    r = next(r for r in rows if r["slice"] == "pos_count_ge3")
    assert (r["n"], r["mean"]) == (1, 2.0)  # the window seen by player 7 is left out
