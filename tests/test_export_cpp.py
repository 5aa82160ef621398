"""``ss2d models export RUN --format cpp``: the generated C++ (compiled here with g++ -O2
-std=c++17) run over a real game's rows, reset at every PlayOn sequence start, equals the torch
model and onnxruntime on the same windows (under 1e-3 m), for an LSTM, two DNNs (flat window,
last row; the three target codings) and two per-opponent networks (the default ``perop``: split
and residual targets) with a served blend, and equals ``ss2d evaluate``'s predictions on the
game's own snapshot; a Transformer is refused in one line; a damaged or foreign weights file is
refused."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest
import torch

from pipeline import schema
from pipeline.formats.base import to_matrix
from pipeline.ingest.gamefile import read_game
from pipeline.paths import Warehouse
from pipeline.schema import sequence_ids
from tests.helpers_snapshot import GOLDEN

torch.set_num_threads(1)

#: (run id, architecture, lookback, target, DNN window, blend weights per pos_count 0..30)
RUNS = {
    "lstm": ("cpp-lstm8", "lstm8", 5, "split", "flat", np.linspace(0.05, 1.0, 31)),
    "dnn": ("cpp-dnn1", "dnn1", 4, "residual", "flat", np.linspace(1.0, 0.2, 31)),
    "dnn-last-row": ("cpp-dnn2-last", "dnn2", 3, "absolute", "last", np.linspace(0.3, 0.9, 31)),
    "perop": ("cpp-perop", "perop", 10, "split", "flat", np.linspace(0.1, 1.0, 31)),
    "perop-residual": ("cpp-perop-res", "perop", 4, "residual", "flat", np.linspace(0.9, 0.2, 31)),
}
ATOL_M = 1e-3


def register(wh, run_id, name, lookback, target, window, blend, seed=0):
    """A run in the warehouse's registry with random weights and a served blend, stored the way
    the trainer stores its best checkpoint."""
    from training.models import make_denoiser
    from training.registry import Registry, save_checkpoint
    from training.train import TrainConfig

    torch.manual_seed(seed)
    model = make_denoiser(name, lookback, target=target, dnn_window=window, blend=blend)
    cfg = TrainConfig(snapshot="none", model=name, lookback=lookback, target=target, dnn_window=window,
                      run_id=run_id, warehouse=str(wh), progress=False)
    reg = Registry(Warehouse(wh))
    d = reg.create_run(run_id, cfg.to_dict())
    save_checkpoint(d / "best.pt", model, cfg, epoch=0, val_loss=1.0)
    reg.set_status(run_id, "finished")


def cli(*argv) -> tuple[int, str, str]:
    from cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(list(argv))
    return rc, out.getvalue(), err.getvalue()


def golden_rows():
    """(raw noisy rows n x 184 in FEATURE_COLUMNS order, NaN = unknown; cycles), in cycle order,
    as the reader gives them."""
    g = read_game(GOLDEN)
    assert g.ok
    raw = to_matrix(g.table, schema.FEATURE_COLUMNS)
    cycles = g.table.column("cycle").to_numpy()
    order = np.argsort(cycles, kind="stable")
    return raw[order], cycles[order]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Both runs registered, exported through the command line, and the check driver compiled
    against each export."""
    from training.export_cpp import CHECK_DRIVER, compile_driver

    tmp = tmp_path_factory.mktemp("cpp")
    wh = tmp / "wh"
    out = {}
    for key, (run_id, name, lookback, target, window, blend) in RUNS.items():
        register(wh, run_id, name, lookback, target, window, blend)
        rc, stdout, stderr = cli("models", "export", run_id, "--format", "cpp", "--warehouse", str(wh))
        assert rc == 0, stderr
        res = json.loads(stdout)
        header_dir = res["header"].rsplit("/", 1)[0]
        exe = compile_driver(header_dir, CHECK_DRIVER, tmp / f"driver-{key}")  # g++ -O2 -std=c++17
        # the other kernels: for this machine's vector units (AVX / AVX-512 where it has them), AVX2
        # at most, and SSE2 only (a plain -O2 build picks AVX-512 or AVX2 at run time where the CPU
        # has them)
        others = {label: compile_driver(header_dir, CHECK_DRIVER, tmp / f"driver-{key}-{label}",
                                        flags=("-O2", "-std=c++17", flag))
                  for label, flag in (("native", "-march=native"), ("avx2", "-DSS2D_NO_AVX512"),
                                      ("sse2", "-DSS2D_NO_DISPATCH"))}
        out[key] = {"wh": wh, "run_id": run_id, "lookback": lookback, "res": res, "exe": exe, "others": others}
    return out


@pytest.mark.parametrize("key", list(RUNS))
def test_cpp_equals_torch_and_onnxruntime_on_a_real_game(exported, key, tmp_path):
    from pipeline.snapshot.features import make_features_matrix
    from training.data import gather
    from training.export import export_onnx, onnx_outputs
    from training.export_cpp import run_driver
    from training.registry import Registry

    e = exported[key]
    res, L = e["res"], e["lookback"]
    # the export's own check ran (compiled, compared with torch on synthetic rows) and passed
    assert res["checked"] and res["ok"] and res["max_abs_diff"] < ATOL_M and res["blended"]
    run_dir = Registry(Warehouse(e["wh"])).run_dir(e["run_id"])
    assert res["header"] == str(run_dir / "cpp" / "ss2d_denoiser.hpp")
    stored = json.loads((run_dir / "metrics.json").read_text())["cpp"]
    assert stored["ok"] is True and stored["header"] == "models/runs/%s/cpp/ss2d_denoiser.hpp" % e["run_id"]

    raw, cycles = golden_rows()
    seq = sequence_ids(cycles)
    starts = np.r_[True, np.diff(seq) != 0]
    assert starts.sum() >= 2  # the real game has several PlayOn sequences: the reset is exercised
    ready, xy = run_driver(e["exe"], run_dir / "cpp" / "ss2d_denoiser.weights", raw, cycles, starts, tmp_path)

    # the training windows: rows L-1 .. of every sequence (fct_windows: step >= lookback - 1)
    first = np.flatnonzero(starts)[seq]
    ends = np.flatnonzero(np.arange(len(seq)) - first >= L - 1)
    assert np.array_equal(np.flatnonzero(ready), ends) and len(ends) > 100

    model, cfg = Registry(Warehouse(e["wh"])).load(e["run_id"])  # the served model (blend included)
    assert model.blended and cfg["lookback"] == L
    x = gather(make_features_matrix(raw), ends, L)
    with torch.no_grad():
        want = model(torch.from_numpy(x)).numpy()
        bare = model.decode(torch.from_numpy(x), model.net(torch.from_numpy(x))).numpy()
    onnx, runtime = onnx_outputs(export_onnx(model, L, tmp_path / "model.onnx"), x)
    assert runtime == "onnxruntime"
    d_torch, d_onnx = np.abs(xy[ends] - want).max(), np.abs(xy[ends] - onnx).max()
    assert d_torch < ATOL_M and d_onnx < ATOL_M, (d_torch, d_onnx)
    assert np.abs(want - bare).max() > 0.05  # the blend moves estimates: the C++ applies it too
    assert np.isfinite(xy[ends]).all() and np.abs(xy[ends]).max() > 1.0

    # push(cycle, row, xy) resets itself at the same places: the same estimates, bit for bit
    ready2, xy2 = run_driver(e["exe"], run_dir / "cpp" / "ss2d_denoiser.weights", raw, cycles, None, tmp_path)
    assert np.array_equal(ready2, ready) and np.array_equal(xy2[ends], xy[ends])
    # the other kernels: still the reference's estimates
    for label, exe in e["others"].items():
        ready3, xy3 = run_driver(exe, run_dir / "cpp" / "ss2d_denoiser.weights", raw, cycles, starts, tmp_path)
        assert np.array_equal(ready3, ready) and np.abs(xy3[ends] - want).max() < ATOL_M, label


def test_header_constants_come_from_the_schema(exported):
    text = open(exported["lstm"]["res"]["header"]).read()
    assert f"kUnknownY = {schema.UNKNOWN_POSITION['paper'][1]!r}" in text
    assert f"kUnknownBody = {float(schema.UNKNOWN_BODY)!r}" in text
    assert all(f'"{c}"' in text for c in schema.FEATURE_COLUMNS)
    assert 'kRunId[] = "cpp-lstm8"' in text and "LstmNetwork<kLookback, kNetOutputs, 128, 64, 32>" in text
    # the per-opponent network: its widths (player encoder, context, unum embedding) then the MLP's
    perop = open(exported["perop"]["res"]["header"]).read()
    assert "PerOpNetwork<kLookback, kNetOutputs, 32, 64, 8, 128, 128>" in perop and "kKind = 3;  // perop" in perop
    assert "kSizes[kSizeSlots] = {128, 128, 32, 64, 8, 0, 0, 0}" in perop and "kObserverObject = 9;" in perop


def test_cpp_perop_equals_ss2d_evaluate_on_the_games_snapshot(exported, tmp_path):
    """The default network's C++ estimates on the golden game's rows are ``ss2d evaluate``'s: the
    game ingested and built into a snapshot by the pipeline, its windows predicted by the
    evaluation's own code (``training.evaluate.predict_windows``), matched by end cycle."""
    from pipeline.snapshot import resolve_snapshot
    from tests.helpers_snapshot import golden_snapshot
    from training.data import load_windows
    from training.evaluate import Method, predict_windows
    from training.export_cpp import run_driver
    from training.registry import Registry

    e = exported["perop"]
    L = e["lookback"]
    snap = resolve_snapshot(str(golden_snapshot(tmp_path / "snap", splits=("test",), lookbacks=(L,))))
    windows = load_windows(snap, "test", L)
    model, cfg = Registry(Warehouse(e["wh"])).load(e["run_id"], served=True)
    assert model.blended and cfg["model"] == "perop"
    want = predict_windows(snap.features, windows, [Method(e["run_id"], "model", model, L, e["run_id"])])[e["run_id"]]

    raw, cycles = golden_rows()
    ready, xy = run_driver(e["exe"], Registry(Warehouse(e["wh"])).run_dir(e["run_id"]) / "cpp" / "ss2d_denoiser.weights",
                           raw, cycles, None, tmp_path)
    # the same windows on both sides: the C++'s estimates at exactly the evaluation's end cycles
    assert np.array_equal(np.sort(cycles[ready]), np.sort(windows.end_cycle.astype(np.int64))) and len(windows) > 100
    row = {int(c): i for i, c in enumerate(cycles)}
    got = xy[[row[int(c)] for c in windows.end_cycle]]
    assert np.abs(got - want).max() < ATOL_M, np.abs(got - want).max()


def test_damaged_or_foreign_weights_are_refused(exported, tmp_path):
    from training.export_cpp import run_driver

    raw, cycles = golden_rows()
    lstm, dnn = exported["lstm"], exported["dnn"]
    weights = lstm["res"]["weights"]
    cases = {}
    b = bytearray(open(weights, "rb").read())
    b[len(b) // 2] ^= 0x01
    cases["checksum mismatch"] = bytes(b)
    cases["size does not match"] = bytes(b[:-100])
    cases["weights of run 'cpp-dnn1'"] = open(dnn["res"]["weights"], "rb").read()
    for message, data in cases.items():
        p = tmp_path / "bad.weights"
        p.write_bytes(data)
        with pytest.raises(RuntimeError, match=message):
            run_driver(lstm["exe"], p, raw[:10], cycles[:10], None, tmp_path)


def test_transformer_is_refused_in_one_line(tmp_path):
    wh = tmp_path / "wh"
    register(wh, "cpp-tf", "transformer", 5, "split", "flat", None)
    rc, out, err = cli("models", "export", "cpp-tf", "--format", "cpp", "--warehouse", str(wh))
    assert rc == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "DNN, LSTM and per-opponent" in err and "--format onnx" in err
    assert not (wh / "models" / "runs" / "cpp-tf" / "cpp").exists()


def test_without_a_compiler_the_files_are_written_and_the_check_says_so(tmp_path, monkeypatch):
    wh = tmp_path / "wh"
    register(wh, "cpp-nocxx", "dnn1", 3, "split", "last", np.full(31, 0.5))
    monkeypatch.setenv("CXX", "no-such-compiler-here")
    rc, out, err = cli("models", "export", "cpp-nocxx", "--format", "cpp", "--warehouse", str(wh))
    assert rc == 0, err
    res = json.loads(out)
    assert res["checked"] is False and res["ok"] is None and "no-such-compiler-here" in res["reason"]
    d = wh / "models" / "runs" / "cpp-nocxx" / "cpp"
    assert (d / "ss2d_denoiser.hpp").stat().st_size > 0 and (d / "ss2d_denoiser.weights").stat().st_size > 160
    assert json.loads((d.parent / "metrics.json").read_text())["cpp"]["checked"] is False


def test_as_written_equals_the_extractor_text_read_back(exported, tmp_path):
    """Denoiser::as_written(v): v printed as the extractor prints it (%g) and read as the CSV
    reader reads it (correctly rounded float32), NaN kept."""
    import struct
    import subprocess

    import pyarrow as pa

    rng = np.random.default_rng(3)
    v = np.concatenate([rng.uniform(-60, 60, 300), rng.uniform(-1, 1, 100) * 10.0 ** rng.integers(-44, 3, 100),
                        rng.integers(0, 1001, 50).astype(float), [np.nan, 0.0, -0.0, 52.49999999, 1e-45]])
    rows, out = tmp_path / "v.bin", tmp_path / "f.bin"
    rows.write_bytes(struct.pack("<i", len(v)) + v.astype("<f8").tobytes())
    subprocess.run([str(exported["lstm"]["exe"]), "-", str(rows), str(out), "written"], check=True)
    got = np.frombuffer(out.read_bytes(), "<f4")
    text = ["nan" if np.isnan(x) else "%g" % x for x in v]
    want = pa.array(text).cast(pa.float32()).to_numpy(zero_copy_only=False)
    assert np.array_equal(got, want, equal_nan=True)
    assert not np.array_equal(got, v.astype(np.float32), equal_nan=True)  # not a plain float32 cast


def test_a_compiler_that_fails_is_one_line(tmp_path, monkeypatch):
    wh = tmp_path / "wh"
    register(wh, "cpp-badcxx", "dnn1", 3, "split", "flat", None)
    fake = tmp_path / "old-c++"
    fake.write_text("#!/bin/sh\necho 'x.cpp:1:1: error: this compiler has no C++17' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setenv("CXX", str(fake))
    rc, out, err = cli("models", "export", "cpp-badcxx", "--format", "cpp", "--warehouse", str(wh))
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert "could not compile" in err and "no C++17" in err and "set CXX" in err
    assert (wh / "models" / "runs" / "cpp-badcxx" / "cpp" / "ss2d_denoiser.hpp").exists()


def test_push_cycle_resets_as_the_python_agent_window_buffer(exported, tmp_path):
    """The glue an agent uses (docs/agent.md, agent/sample_player.patch): push(cycle, row, xy) on
    every PlayOn cycle. Its reset rule is training.agent.WindowBuffer's (a new sequence wherever
    the cycle is not the previous one + 1: a gap, the same cycle again, a jump back, a sequence
    shorter than L), and where both have a window the C++ estimate is the served model's on the
    WindowBuffer's window."""
    from training.agent import WindowBuffer
    from training.export_cpp import run_driver
    from training.registry import Registry

    e = exported["lstm"]
    L = e["lookback"]
    raw, _ = golden_rows()
    # runs of consecutive cycles: long, exactly L, L - 1, a repeated cycle, a jump back, a gap of 2
    runs = [(100, 40), (141, L), (200, L - 1), (208, 3 * L), (208 + 3 * L - 1, L + 4), (50, 2 * L), (50 + 2 * L + 1, L)]
    cycles = np.concatenate([np.arange(s, s + n) for s, n in runs])
    rows = raw[:len(cycles)]
    assert len(rows) == len(cycles)
    ready, xy = run_driver(e["exe"], Registry(Warehouse(e["wh"])).run_dir(e["run_id"]) / "cpp" / "ss2d_denoiser.weights",
                           rows, cycles, None, tmp_path)

    buf = WindowBuffer(L)
    windows = []
    for r, c in zip(rows, cycles):
        w = buf.push(r, cycle=int(c))
        windows.append(None if w is None else w.copy())  # a view, valid until the next push
    want_ready = np.array([w is not None for w in windows])
    assert np.array_equal(ready, want_ready)
    # every run restarts the window: a run of n rows gives n - L + 1 estimates (none for n < L)
    assert ready.sum() == sum(max(n - L + 1, 0) for _, n in runs)
    model, _ = Registry(Warehouse(e["wh"])).load(e["run_id"])
    x = np.concatenate([w for w in windows if w is not None])
    with torch.no_grad():
        want = model(torch.from_numpy(x)).numpy()
    assert np.abs(xy[ready] - want).max() < ATOL_M


def test_a_per_opponent_network_the_header_does_not_compute_is_refused():
    """The export reads a ``PerOpponent``'s sizes from its layers and refuses, in one line, one
    whose layers are not the header's ``PerOpNetwork`` (rather than export weights it would
    misread)."""
    from pipeline.errors import UsageError
    from training.export_cpp import architecture
    from training.models import make_denoiser

    model = make_denoiser("perop", 6)
    arch = architecture(model)
    assert (arch.kind, arch.hidden, arch.n_out, arch.widths) == ("perop", (128, 128), 44, (32, 64, 8))
    model.net.player[1] = torch.nn.Tanh()  # an encoder the header does not run
    with pytest.raises(UsageError, match="not the ones the C\\+\\+ export carries"):
        architecture(model)
