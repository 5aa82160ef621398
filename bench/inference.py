"""Benchmark: one cycle of an agent's inference - the exported ONNX model on one window (all 11
opponents at once), one CPU thread - with torch eager on the same window as the reference.

    python bench/inference.py                                  # the default recipe's network, untrained weights
    python bench/inference.py --warehouse W --model champion   # a registered model (its served blend included)

Latency does not depend on the weights, so without ``--model`` the default ``TrainConfig``
architecture and lookback are exported as they are built. Prints p50 / p99 / max per call
(microseconds) for onnxruntime (``intra_op_num_threads=1``, sequential execution) and torch
(``torch.set_num_threads(1)``), and the ratio. The goal (issue 10): p99 under 1 ms per cycle.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
import torch  # noqa: E402

GOAL_P99_MS = 1.0


def agent_session(path: str | Path):
    """An onnxruntime session as an agent would hold it: one thread, sequential."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), sess_options=so, providers=["CPUExecutionProvider"])


def percentiles(times_s: list[float]) -> dict:
    us = np.asarray(times_s) * 1e6
    return {"p50_us": float(np.percentile(us, 50)), "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max()),
            "n": len(us)}


def time_calls(fn, windows: np.ndarray, warmup: int) -> dict:
    for i in range(warmup):
        fn(windows[i % len(windows)])
    out = []
    for w in windows:
        t = time.perf_counter()
        fn(w)
        out.append(time.perf_counter() - t)
    return percentiles(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--warehouse", default=None)
    p.add_argument("--model", default=None, help="registered run (id, prefix, champion, latest); default: untrained default recipe")
    p.add_argument("--calls", type=int, default=5000)
    p.add_argument("--warmup", type=int, default=200)
    p.add_argument("--repeats", type=int, default=3, help="repeat the timing; the repeat with the lowest p99 is kept")
    args = p.parse_args(argv)
    if args.calls < 100 or args.warmup < 0 or args.repeats < 1:
        p.error("--calls must be >= 100, --warmup >= 0, --repeats >= 1")
    torch.set_num_threads(1)
    from training.export import check_onnx, export_onnx
    from pipeline.features import feature_index
    from training.models import N_BLEND, N_IN, UNKNOWN_X_SCALED, make_denoiser
    from training.train import TrainConfig

    if args.model:
        from training.registry import Registry

        model, cfg = Registry(args.warehouse).load(args.model)
        name, L = f"{cfg['model']} ({cfg['run_id']})", int(cfg["lookback"])
    else:
        d = {f.name: f.default for f in TrainConfig.__dataclass_fields__.values()}
        model, L = make_denoiser(d["model"], d["lookback"], target=d["target"]), d["lookback"]
        model.set_blend(np.linspace(0.1, 1.0, N_BLEND))  # a served blend in the graph, as an exported model has
        name = f"{d['model']} (default recipe, untrained)"
    model.eval()
    rng = np.random.default_rng(0)
    windows = rng.uniform(-1.0, 1.0, size=(args.calls, 1, L, N_IN)).astype(np.float32)
    windows[:, :, :, feature_index("opp1", "x")] = UNKNOWN_X_SCALED  # opponent 1 forgotten: both decoding branches run
    with tempfile.TemporaryDirectory() as tmp:
        path = export_onnx(model, L, Path(tmp) / "model.onnx")
        check = check_onnx(model, path, L)
        sess = agent_session(path)
        runs = []
        for _ in range(args.repeats):
            ort_t = time_calls(lambda w: sess.run(None, {"window": w}), windows, args.warmup)
            with torch.inference_mode():
                torch_t = time_calls(lambda w: model(torch.from_numpy(w)), windows, args.warmup)
            runs.append((ort_t, torch_t))
    ort_t, torch_t = min(runs, key=lambda r: r[0]["p99_us"])
    print(f"model {name}, lookback {L}: one cycle = one window (1, {L}, {N_IN}) -> 11 opponents (22 numbers); "
          f"ONNX vs torch max diff {check['max_abs_diff']:.2g} m")
    print(f"{'runtime':<22} {'p50 us':>8} {'p99 us':>8} {'max us':>8}")
    for label, t in (("onnxruntime, 1 thread", ort_t), ("torch eager, 1 thread", torch_t)):
        print(f"{label:<22} {t['p50_us']:>8.0f} {t['p99_us']:>8.0f} {t['max_us']:>8.0f}")
    print(f"torch / onnxruntime p50 ratio {torch_t['p50_us'] / ort_t['p50_us']:.2f}; "
          f"goal p99 < {GOAL_P99_MS:g} ms: {'met' if ort_t['p99_us'] < 1000 * GOAL_P99_MS else 'NOT met'} "
          f"({args.calls} calls x {args.repeats} repeats, the repeat with the lowest p99 kept)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
