"""Benchmark: one cycle of an agent's inference with the exported ONNX model on one CPU thread -
the cycle's whole work (``training.agent.OnnxAgent.step``: append one raw row to the ring buffer of
scaled rows, the (1, L, 184) window, ``session.run``; the served blend is in the graph) - next to the push
alone, ``session.run`` alone, the old loop that rebuilds the window from L raw rows every cycle, and torch
eager on the same window, all in the same run.

    python bench/inference.py                                  # the default recipe's network, untrained weights
    python bench/inference.py --warehouse W --model champion   # a registered model (its served blend included)

Latency does not depend on the weights, so without ``--model`` the default ``TrainConfig``
architecture and lookback are exported as they are built, with a served blend. The rows are
synthetic raw world-model rows in the fields' domains (``training.export_cpp.synthetic_rows``:
unknown objects, velocities and bodies as NaN), pushed with consecutive cycles. Each measure runs
``--calls`` timed calls per repeat after ``--warmup`` untimed ones; the p50 / p99 / max reported
are POOLED over all calls of all repeats (microseconds, wall time), with the thread's CPU time
(``time.thread_time_ns``: the call without the time the scheduler gave other processes) next to
them. onnxruntime ``intra_op_num_threads=1``, sequential (``training.agent.agent_session``);
torch ``torch.set_num_threads(1)``. The goal: the pooled p99 of the whole cycle under
1 ms.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from training.agent import agent_session  # noqa: E402,F401  (bench/inference_cpp.py imports it from here)

GOAL_P99_MS = 1.0


def percentiles(times_s: list[float]) -> dict:
    us = np.asarray(times_s) * 1e6
    return {"p50_us": float(np.percentile(us, 50)), "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max()),
            "n": len(us)}


def time_calls(fn, args: list, warmup: int) -> tuple[list[float], list[float]]:
    """Wall and thread CPU seconds of ``fn(a)`` for each ``a`` of ``args`` after ``warmup`` untimed calls."""
    for i in range(warmup):
        fn(args[i % len(args)])
    wall, cpu = [], []
    for a in args:
        c = time.thread_time_ns()
        t = time.perf_counter()
        fn(a)
        wall.append(time.perf_counter() - t)
        cpu.append((time.thread_time_ns() - c) * 1e-9)
    return wall, cpu


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--warehouse", default=None)
    p.add_argument("--model", default=None, help="registered run (id, prefix, champion, latest); default: untrained default recipe")
    p.add_argument("--calls", type=int, default=5000, help="timed calls per measure and repeat")
    p.add_argument("--warmup", type=int, default=200)
    p.add_argument("--repeats", type=int, default=3, help="repeat the timing; the figures pool the calls of all repeats")
    args = p.parse_args(argv)
    if args.calls < 100 or args.warmup < 0 or args.repeats < 1:
        p.error("--calls must be >= 100, --warmup >= 0, --repeats >= 1")
    torch.set_num_threads(1)
    from pipeline.snapshot.features import make_features_matrix
    from training.agent import OnnxAgent, WindowBuffer
    from training.config import TrainConfig
    from training.export import check_onnx, export_onnx
    from training.export_cpp import synthetic_rows
    from training.models import N_BLEND, make_denoiser

    if args.model:
        from pipeline.paths import Warehouse
        from training.registry import Registry

        model, cfg = Registry(Warehouse.at(args.warehouse)).load(args.model)
        name, L = f"{cfg['model']} ({cfg['run_id']})", int(cfg["lookback"])
    else:
        d = {f.name: f.default for f in TrainConfig.__dataclass_fields__.values()}
        model, L = make_denoiser(d["model"], d["lookback"], target=d["target"], dnn_window=d["dnn_window"]), d["lookback"]
        model.set_blend(np.linspace(0.1, 1.0, N_BLEND))  # a served blend in the graph, as an exported model has
        name = f"{d['model']} (default recipe, untrained)"
    model.eval()
    raw, _ = synthetic_rows(args.calls, seed=1, gaps=())
    raw = raw.astype(np.float64)
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        path = export_onnx(model, L, Path(tmp) / "model.onnx")
        check = check_onnx(model, path, L)
        sess = agent_session(path)
        agent = OnnxAgent(path, L, session=sess)
        feats = make_features_matrix(raw)
        padded = np.concatenate([np.repeat(feats[:1], L - 1, axis=0), feats])  # row k's window: padded[k:k + L]
        windows = [padded[None, k:k + L] for k in range(len(raw))]
        history: list[np.ndarray] = []

        def old_loop(row):  # the loop docs/results.md showed before the ring buffer: L rows scaled every cycle
            history.append(row)
            del history[:-L]
            rows = np.stack([history[0]] * (L - len(history)) + history)
            x = make_features_matrix(rows)[None]
            return sess.run(None, {"window": x})[0].reshape(11, 2)

        cycle = [0]

        def whole_cycle(row):  # what an agent runs: push one row (cycle + 1), session.run on the window
            cycle[0] += 1
            return agent.step(row, cycle[0])

        for row in raw[:L - 1]:  # a full window from the first timed call on (cycles go on across repeats)
            whole_cycle(row)
        buf = WindowBuffer(L)
        pushes = [0]

        def push_alone(row):  # the part of the cycle before session.run: scale one row into the buffer
            pushes[0] += 1
            return buf.push(row, pushes[0])

        measures = {
            "whole cycle: OnnxAgent.step (push row + run)": (whole_cycle, list(raw)),
            "WindowBuffer.push alone (scale one row)": (push_alone, list(raw)),
            "onnxruntime session.run alone": (lambda w: sess.run(None, {"window": w}), windows),
            "old loop: rebuild L rows + run (reference)": (old_loop, list(raw)),
            "torch eager, window alone (reference)": (None, windows),
        }
        pooled = {k: ([], []) for k in measures}
        for _ in range(args.repeats):
            for label, (fn, inputs) in measures.items():
                if fn is None:
                    with torch.inference_mode():
                        wall, cpu = time_calls(lambda w: model(torch.from_numpy(w)), inputs, args.warmup)
                else:
                    wall, cpu = time_calls(fn, inputs, args.warmup)
                pooled[label][0].extend(wall)
                pooled[label][1].extend(cpu)
        # the whole cycle computed what the model computes on the same windows
        agent.reset()
        got = [agent.step(r, c) for c, r in enumerate(raw[:L + 20])]
        want = sess.run(None, {"window": np.concatenate(windows[L - 1:L + 20])})[0].reshape(-1, 11, 2)
        same = all(g is None for g in got[:L - 1]) and np.abs(np.stack(got[L - 1:]) - want).max() < 1e-5
    fig = {k: (percentiles(w), percentiles(c)) for k, (w, c) in pooled.items()}
    print(f"model {name}, lookback {L}: one cycle = one raw row (184 fields) -> 11 opponents (x, y); "
          f"ONNX vs torch max diff {check['max_abs_diff']:.2g} m; whole cycle = session on the same windows: {same}; "
          f"load average {load:.2f} at start, {os.getloadavg()[0]:.2f} at the end")
    print(f"{'one thread':<46} {'p50 us':>8} {'p99 us':>8} {'max us':>8}   {'thread CPU: p50':>15} {'p99':>6}")
    for label, (t, c) in fig.items():
        print(f"{label:<46} {t['p50_us']:>8.0f} {t['p99_us']:>8.0f} {t['max_us']:>8.0f}   "
              f"{c['p50_us']:>15.0f} {c['p99_us']:>6.0f}")
    keys = list(fig)
    whole, push, run, old, eager = (fig[k][0] for k in keys)
    print(f"whole cycle / session.run alone: p50 {whole['p50_us'] / run['p50_us']:.2f}x, p99 {whole['p99_us'] / run['p99_us']:.2f}x "
          f"(+{whole['p50_us'] - run['p50_us']:.0f} us at p50, the push alone {push['p50_us']:.0f} us); "
          f"old loop / whole cycle: p50 {old['p50_us'] / whole['p50_us']:.2f}x, p99 {old['p99_us'] / whole['p99_us']:.2f}x; "
          f"torch eager / session.run p50 {eager['p50_us'] / run['p50_us']:.2f}x")
    print(f"goal: pooled p99 of the whole cycle < {GOAL_P99_MS:g} ms: "
          f"{'met' if whole['p99_us'] < 1000 * GOAL_P99_MS else 'NOT met'} ({whole['p99_us']:.0f} us; "
          f"{args.calls} calls x {args.repeats} repeats = {whole['n']} calls per measure, pooled)")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
