"""Benchmark: one cycle of an agent's inference with the C++ export (``ss2d models export --format
cpp``) on one thread, against onnxruntime on one thread in the same run.

    python bench/inference_cpp.py                 # the default recipe's network (TrainConfig), untrained
    python bench/inference_cpp.py --calls 20000
    python bench/inference_cpp.py --model lstm6   # another architecture the C++ export carries

One cycle's whole work is timed on both sides. C++ (``bench/inference_cpp_driver.cpp``, timed
inside the process with ``std::chrono::steady_clock``): ``Denoiser::push`` of one raw row = the
feature scaling, the ring buffer (an LSTM: the first-layer projection of the new row), the
network over the window, the target decoding and the blend. onnxruntime (``intra_op_num_threads=1``,
sequential, as ``bench/inference.py``): the Python feature scaling of the new row
(``make_features_matrix``), the window shifted by one row, and ``session.run`` of the window (its
graph has the decoding and the blend). Both processes are pinned to the same single CPU. Each call
is timed twice: wall time (what an agent waits) and the thread's CPU time (what the call costs
without the time the scheduler gave other processes: on a busy shared machine the wall p99 is the
scheduler's, not the model's). The C++
is built four times, all ``-std=c++17``: with the flags the tests use (``-O2``: baseline x86-64,
whose kernels switch to AVX-512 or AVX2+FMA at run time where the CPU has them: the portable
binary), AVX2+FMA at most (``-DSS2D_NO_AVX512``, as that binary runs on a CPU without AVX-512),
with ``-march=native`` (the build machine's own vector units), and SSE2 only
(``-DSS2D_NO_DISPATCH``, a CPU without AVX2). Latency does not depend on the weights, so the default ``TrainConfig``
architecture and lookback (or ``--model`` / ``--lookback``) are exported untrained, with a served blend. Goal: p99 under
200 us.
"""

from __future__ import annotations

import argparse
import os
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

GOAL_P99_US = 200.0
FLAG_SETS = {"-O2 (widest kernels picked at run time)": ["-O2", "-std=c++17"],
             "-O2 -DSS2D_NO_AVX512 (AVX2+FMA at most)": ["-O2", "-std=c++17", "-DSS2D_NO_AVX512"],
             "-O2 -march=native": ["-O2", "-std=c++17", "-march=native"],
             "-O2 -DSS2D_NO_DISPATCH (SSE2 only)": ["-O2", "-std=c++17", "-DSS2D_NO_DISPATCH"]}


def pin_one_cpu() -> int:
    cpu = sorted(os.sched_getaffinity(0))[-1]
    os.sched_setaffinity(0, {cpu})
    return cpu


def time_ort(sess, raw: np.ndarray, lookback: int, calls: int, warmup: int) -> tuple[list[float], list[float]]:
    """onnxruntime's cycle as the agent runs it: the new row scaled, the window shifted by a row,
    ``session.run`` (timed by ``bench.inference.time_calls``)."""
    from bench.inference import time_calls
    from pipeline.snapshot.features import make_features_matrix

    window = make_features_matrix(raw[:lookback].astype(np.float64))[None]

    def cycle(row):
        f = make_features_matrix(row[None])
        window[0, :-1] = window[0, 1:]
        window[0, -1] = f[0]
        sess.run(None, {"window": window})

    rows = [raw[k % len(raw)] for k in range(warmup, warmup + calls)]
    return time_calls(cycle, rows, warmup)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--calls", type=int, default=5000)
    p.add_argument("--warmup", type=int, default=200)
    p.add_argument("--repeats", type=int, default=3, help="repeat the timing; the figures pool every call of every repeat")
    p.add_argument("--model", help="architecture (default: TrainConfig's)")
    p.add_argument("--lookback", type=int, help="lookback (default: TrainConfig's)")
    args = p.parse_args(argv)
    if args.calls < 100 or args.warmup < 0 or args.repeats < 1:
        p.error("--calls must be >= 100, --warmup >= 0, --repeats >= 1")
    from training.config import ARCHITECTURES

    if args.model is not None and args.model not in ARCHITECTURES:
        p.error(f"--model must be one of {', '.join(ARCHITECTURES)}")
    if args.lookback is not None and args.lookback < 1:
        p.error("--lookback must be >= 1")
    import torch

    torch.set_num_threads(1)
    from bench.inference import agent_session, percentiles
    from training.config import TrainConfig
    from training.export import export_onnx
    from training.export_cpp import (compile_driver, check_cpp, export_cpp, find_compiler, synthetic_rows,
                                     WEIGHTS_NAME)
    from training.models import N_BLEND, make_denoiser

    cpu = pin_one_cpu()
    d = {f.name: f.default for f in TrainConfig.__dataclass_fields__.values()}
    d["model"] = args.model or d["model"]
    L = d["lookback"] = args.lookback or d["lookback"]
    model = make_denoiser(d["model"], L, target=d["target"], dnn_window=d["dnn_window"])
    model.set_blend(np.linspace(0.1, 1.0, N_BLEND))
    model.eval()
    raw, _ = synthetic_rows(2000, seed=1, gaps=())
    cxx = find_compiler()
    if cxx is None:
        print("no C++ compiler (set CXX, or install g++)", file=sys.stderr)
        return 2
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="ss2d-bench-cpp-") as tmp:
        tmp = Path(tmp)
        export_cpp(model, L, tmp, run_id="bench")
        check = check_cpp(model, tmp, L)
        rec = np.zeros(len(raw), dtype=[("cycle", "<i4"), ("reset", "<i4"), ("row", "<f4", (raw.shape[1],))])
        rec["cycle"], rec["row"] = np.arange(len(raw)), raw
        (tmp / "rows.bin").write_bytes(struct.pack("<i", len(raw)) + rec.tobytes())
        exes = {label: compile_driver(tmp, REPO / "bench" / "inference_cpp_driver.cpp", tmp / f"bench{i}",
                                      compiler=cxx, flags=flags)
                for i, (label, flags) in enumerate(FLAG_SETS.items())}
        sess = agent_session(export_onnx(model, L, tmp / "model.onnx"))
        runs = {label: ([], []) for label in [*exes, "onnxruntime"]}  # wall, thread CPU seconds of every call
        for _ in range(args.repeats):
            for label, exe in exes.items():
                subprocess.run([str(exe), str(tmp / WEIGHTS_NAME), str(tmp / "rows.bin"), str(args.calls),
                                str(args.warmup), str(tmp / "times.bin")], check=True, capture_output=True)
                ns = np.frombuffer((tmp / "times.bin").read_bytes(), dtype="<i8").reshape(-1, 2)
                runs[label][0].extend(ns[:, 0] * 1e-9)
                runs[label][1].extend(ns[:, 1] * 1e-9)
            wall, cpu_t = time_ort(sess, raw, L, args.calls, args.warmup)
            runs["onnxruntime"][0].extend(wall)
            runs["onnxruntime"][1].extend(cpu_t)
    # pooled over all calls of all repeats (a best repeat hides the slow calls an agent meets)
    best = {k: percentiles(w) for k, (w, _) in runs.items()}
    cpu_best = {k: percentiles(c) for k, (_, c) in runs.items()}
    model_name = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
    flags = set(next((l.split(":", 1)[1].split() for l in open("/proc/cpuinfo") if l.startswith("flags")), []))
    isa = "AVX-512" if "avx512f" in flags else ("AVX2+FMA" if {"avx2", "fma"} <= flags else "SSE2")
    default = "default recipe" if (args.model, args.lookback) == (None, None) else "not the default recipe"
    print(f"model {d['model']} ({default}, untrained, served blend), lookback {L}, target {d['target']}: "
          f"one cycle = push one raw row -> 11 opponents (x, y); CPU {cpu} only ({model_name}); "
          f"load average {load:.2f} at start, {os.getloadavg()[0]:.2f} at the end; compiler {Path(cxx).name}; "
          f"the plain -O2 build runs its {isa} kernels on this CPU")
    print(f"C++ vs torch on synthetic rows: max diff {check.get('max_abs_diff', float('nan')):.2g} m "
          f"({check.get('windows', 0)} windows)")
    print(f"{'runtime (1 thread)':<48} {'p50 us':>8} {'p99 us':>8} {'max us':>8}   {'thread CPU time: p50':>20} {'p99':>6}")
    labels = {"onnxruntime": "onnxruntime session.run + Python row scaling"}
    for k, t in best.items():
        c = cpu_best[k]
        print(f"{'C++ ' + k if k != 'onnxruntime' else labels[k]:<48} {t['p50_us']:>8.0f} {t['p99_us']:>8.0f} "
              f"{t['max_us']:>8.0f}   {c['p50_us']:>20.0f} {c['p99_us']:>6.0f}")
    ort = best["onnxruntime"]
    for k in exes:
        print(f"onnxruntime / C++ ({k}): p50 {ort['p50_us'] / best[k]['p50_us']:.2f}x, "
              f"p99 {ort['p99_us'] / best[k]['p99_us']:.2f}x, thread CPU time p99 "
              f"{cpu_best['onnxruntime']['p99_us'] / cpu_best[k]['p99_us']:.2f}x; goal p99 < {GOAL_P99_US:g} us: "
              f"{'met' if best[k]['p99_us'] < GOAL_P99_US else 'NOT met'} (thread CPU time p99 "
              f"{cpu_best[k]['p99_us']:.0f} us: {'met' if cpu_best[k]['p99_us'] < GOAL_P99_US else 'NOT met'})")
    print(f"({args.calls} calls x {args.repeats} repeats, pooled)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
