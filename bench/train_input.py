"""Benchmark: does the input pipeline starve the model? Data loading against step time.

For each (model, lookback), times ``get_batch`` (the fancy-index gather of B windows from the
memory-mapped features + targets) and the training step (forward, backward, Adam) separately over
shuffled batches of the train split, and prints the share of the step spent loading data.

    python bench/train_input.py --snapshot out/bench-results/snapshots/real3
    python bench/train_input.py                  # a snapshot of the golden fixture in a temp dir

Goal: data loading under 10 % of step time for LSTM 7 at batch 64 on CPU.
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

from pipeline.snapshot import open_snapshot  # noqa: E402
from training.data import WindowDataset, epoch_order  # noqa: E402
from training.models import make_denoiser  # noqa: E402
from training.train import compute_loss, get_batch  # noqa: E402

GOAL = 0.10


def measure(snap, model_name: str, lookback: int, batch: int, steps: int, device: torch.device) -> dict:
    """Warm page cache: the trainer sends no read-ahead hints then (``use_prefetch``, after epoch 0)."""
    return measure_ds(WindowDataset.from_snapshot(snap, "train", lookback), model_name, lookback, batch, steps, device,
                      prefetch=False)


def measure_ds(ds: WindowDataset, model_name: str, lookback: int, batch: int, steps: int, device: torch.device, *,
               prefetch: bool = True) -> dict:
    """The trainer's loop (get_batch, read-ahead of the next batch, step), data and step timed apart."""
    model = make_denoiser(model_name, lookback).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    order = epoch_order(len(ds), 0, 0)
    n_batches = max(1, len(ds) // batch)
    t_data = t_step = 0.0
    d_all, s_all = [], []
    for i in range(steps + 5):
        idx = order[(i % n_batches) * batch:(i % n_batches + 1) * batch]
        t0 = time.perf_counter()
        x, y = get_batch(ds, idx, device)
        if prefetch:
            j = (i + 1) % n_batches
            ds.prefetch(order[j * batch:(j + 1) * batch])
        t1 = time.perf_counter()
        loss = compute_loss(model, x, y)  # the trainer's loss, whatever the target
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if device.type == "cuda":
            torch.cuda.synchronize()
        t2 = time.perf_counter()
        if i >= 5:  # warm-up steps left out
            t_data += t1 - t0
            t_step += t2 - t1
            d_all.append(t1 - t0)
            s_all.append(t2 - t1)
    return {"model": model_name, "lookback": lookback, "batch": batch, "steps": steps,
            "data_ms_median": 1000 * float(np.median(d_all)), "step_ms_median": 1000 * float(np.median(s_all)),
            "data_ms": 1000 * t_data / steps, "step_ms": 1000 * t_step / steps,
            "data_share": t_data / (t_data + t_step), "samples_per_s": steps * batch / (t_data + t_step)}


def _evict(path: Path) -> None:
    import os

    fd = os.open(path, os.O_RDONLY)
    try:
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)  # this file only
    finally:
        os.close(fd)


def cold_training(n_rows: int, model_name: str, lookback: int, batch: int, steps: int, folder: Path,
                  device: torch.device) -> list[dict]:
    """Training steps over random windows of a feature file of ``n_rows`` rows that is NOT in the
    page cache (evicted with posix_fadvise DONTNEED, this file only): the scale of a 1000-game
    snapshot (4.8 M rows, 3.5 GB) read from disk, without and with the read-ahead hint."""
    from training.data import Windows

    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "cold-features.f32"
    mm = np.memmap(path, dtype=np.float32, mode="w+", shape=(n_rows, 184))
    chunk = 1 << 18
    for i in range(0, n_rows, chunk):
        mm[i:i + chunk] = np.float32(0.1)
    mm.flush()
    del mm
    out = []
    try:
        n = 200_000
        ends = np.random.default_rng(0).integers(lookback - 1, n_rows, size=n)
        w = Windows(ends, lookback, np.zeros((n, 22), np.float32), np.zeros((n, 11), np.float32),
                    np.zeros((n, 11), np.float32), np.array(["g"] * n, dtype=object), ends)
        for use_prefetch in (False, True):
            _evict(path)
            feats = np.memmap(path, dtype=np.float32, mode="r", shape=(n_rows, 184))
            ds = WindowDataset(feats, w)
            r = measure_ds(ds, model_name, lookback, batch, steps, device, prefetch=use_prefetch)
            r.update(cold_rows=n_rows, prefetch=use_prefetch, gb=n_rows * 184 * 4 / 1e9)
            out.append(r)
            del ds, feats
    finally:
        path.unlink(missing_ok=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--snapshot", default=None)
    ap.add_argument("--cases", default="lstm7:5,lstm7:15,lstm6:5,dnn3:5,dnn1:5", help="model:lookback,...")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--cold-rows", type=int, default=0,
                    help="also time gathers from an uncached feature file of this many rows (4800000 = 1000 games)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    tmp = None
    if args.snapshot:
        path = Path(args.snapshot)
    else:
        from tests.helpers_snapshot import golden_snapshot

        tmp = tempfile.TemporaryDirectory()
        path = golden_snapshot(Path(tmp.name) / "snap", lookbacks=(5, 15), splits=("train",) * 3 + ("test",))
    snap = open_snapshot(path)
    lbs = sorted(snap.manifest.lookbacks)
    device = torch.device(args.device)
    print(f"snapshot {snap.snapshot_id}: {snap.manifest.n_rows} rows, lookbacks {lbs}; device {device}, "
          f"{args.threads} threads, batch {args.batch}, {args.steps} timed steps")
    print("| model | L | data ms/batch (median) | step ms (median) | data share (of total time) | samples/s |")
    print("|---|---|---|---|---|---|")
    results = []
    for case in args.cases.split(","):
        name, _, L = case.partition(":")
        L = int(L or 5)
        if L not in lbs:
            print(f"| {name} | {L} | (snapshot has no lookback {L}) | | | |")
            continue
        r = measure(snap, name, L, args.batch, args.steps, device)
        results.append(r)
        print(f"| {name} | {L} | {r['data_ms']:.3f} ({r['data_ms_median']:.3f}) | {r['step_ms']:.1f} "
              f"({r['step_ms_median']:.1f}) | {100 * r['data_share']:.2f} % | "
              f"{r['samples_per_s']:.0f} |", flush=True)
    goal = [r for r in results if r["model"] == "lstm7" and r["lookback"] == 5]
    if goal:
        ok = goal[0]["data_share"] < GOAL
        print(f"\nLSTM 7, L=5, batch {args.batch}: data loading {100 * goal[0]['data_share']:.2f} % of the step "
              f"(goal < {100 * GOAL:.0f} %): {'met' if ok else 'NOT met'}")
    if args.cold_rows:
        print(f"\nLSTM 7, L=5, batch {args.batch}, random windows of a {args.cold_rows * 184 * 4 / 1e9:.1f} GB feature "
              f"file evicted from the page cache ({args.cold_rows} rows):")
        print("| read-ahead hint | data ms/batch | step ms | data share |")
        print("|---|---|---|---|")
        for r in cold_training(args.cold_rows, "lstm7", 5, args.batch, args.steps, REPO / "out", device):
            print(f"| {'yes' if r['prefetch'] else 'no'} | {r['data_ms']:.2f} | {r['step_ms']:.1f} | "
                  f"{100 * r['data_share']:.2f} % |", flush=True)
    if tmp:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
