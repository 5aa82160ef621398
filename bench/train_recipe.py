"""Benchmark: the project's default training recipe against a plain torch loop, same snapshot,
same budget, same threads, trained at the same time; both scored by ``training.evaluate`` on
the snapshot's test games beside last-seen and the kinematic baseline.

    python bench/train_recipe.py --snapshot SNAPSHOT_ID --warehouse WAREHOUSE --minutes 8
    python bench/train_recipe.py ... --recipe mirror=false --recipe lookback=5   # a variant of the recipe

The budget is each process's CPU time (``--clock cpu``, the default: the machine is shared, and
a CPU-minute is the same work whatever else runs) or wall-clock time (``--clock wall``). Both
trainers run as separate processes with one torch thread each (``--threads``).

The plain loop is the reference of issue 10, written out here in plain torch so that nothing of
the project's trainer is shared with it: LSTM(184 -> 256) over the window, its last state ->
128 -> ReLU -> 44 outputs; for a held opponent the estimate is the noisy position plus 3 m x the
first two outputs of its slot, for a forgotten one (52.5, 34) m x the other two; MSE in metres
over the 22 coordinates, equal weights; Adam 1e-3 with a cosine decay over the budget; batch
256; the epoch kept is the one with the lowest validation error at pos_count >= 3.

Prints the headline table (mean error at pos_count >= 3, gain over last-seen, forgotten
opponents, epochs), the paired-bootstrap intervals over test games, and the served model's
error per pos_count bin against last-seen. ``--json PATH`` writes the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402

from pipeline.features import held  # noqa: E402


# ---------------------------------------------------------------------------------------------
# the plain loop (reference)

class PlainLSTM(nn.Module):
    """The reference network; ``forward`` gives positions in metres (B, 22)."""

    def __init__(self):
        super().__init__()
        from training.models import OPP_XY_INDEX, TARGET_SCALE

        self.register_buffer("xy", torch.tensor(OPP_XY_INDEX))
        self.register_buffer("scale", torch.tensor(TARGET_SCALE))  # (52.5, 34) m per opponent
        self.lstm = nn.LSTM(184, 256, batch_first=True)
        self.head = nn.Sequential(nn.Linear(256, 128), nn.ReLU(), nn.Linear(128, 44))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, _ = self.lstm(x)
        out = self.head(h[:, -1])
        noisy = x[:, -1].index_select(1, self.xy)
        h = held(noisy[:, 0::2]).float().repeat_interleave(2, dim=1)
        return h * (noisy * self.scale + 3.0 * out[:, :22]) + (1 - h) * self.scale * out[:, 22:]


def plain_loop(snapshot: str, warehouse: str, lookback: int, minutes: float, clock: str, out: Path, seed: int) -> dict:
    from training.data import WindowDataset
    from training.evaluate import HEADLINE_POS_COUNT, position_errors, predict_model
    from pipeline.snapshot import resolve_snapshot

    torch.manual_seed(seed)
    snap = resolve_snapshot(snapshot, warehouse)
    tr = WindowDataset.from_snapshot(snap, "train", lookback)
    va = WindowDataset.from_snapshot(snap, "validation", lookback)
    model = PlainLSTM()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    now = time.process_time if clock == "cpu" else time.perf_counter
    t0, budget = now(), 60.0 * minutes
    best, epochs, history = math.inf, 0, []
    rng = np.random.default_rng(seed)
    pc = va.windows.pos_count
    ge3 = ~np.isnan(pc) & (np.nan_to_num(pc, nan=-1) >= HEADLINE_POS_COUNT)
    done, samples = False, 0
    while not done:
        order = rng.permutation(len(tr))
        model.train()
        for i in range(0, len(order), 256):
            frac = (now() - t0) / budget
            if frac >= 1:
                done = True
                break
            for g in opt.param_groups:
                g["lr"] = 1e-3 * 0.5 * (1 + math.cos(math.pi * frac))
            x, y = tr.batch(order[i:i + 256])
            loss = ((model(x) - y) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            samples += len(y)
        epochs += 1
        err = position_errors(predict_model(model, va.features, va.windows), va.windows.targets)
        v = float(err[ge3].mean())
        history.append({"epoch": epochs - 1, "val_pc_ge3": v, "val_forgotten": float(err[np.isnan(pc)].mean())})
        if v < best:
            best = v
            torch.save(model.state_dict(), out / "plain.pt")
    res = {"epochs": epochs, "best_val_pc_ge3": best, "history": history, "cpu_s": time.process_time(),
           "samples": samples, "train_cpu_s": now() - t0 if clock == "cpu" else None}
    (out / "plain.json").write_text(json.dumps(res))
    return res


def recipe(snapshot: str, warehouse: str, minutes: float, clock: str, threads: int, overrides: dict, out: Path) -> dict:
    from training.train import TrainConfig, train

    cfg = TrainConfig(snapshot=snapshot, warehouse=warehouse, max_minutes=minutes, budget_clock=clock,
                      num_threads=threads, progress=False, **overrides)
    r = train(cfg)
    tr = json.loads((r.run_dir / "metrics.json").read_text())["training"]
    steps = sum(h.get("steps", 0) for h in r.history if h["epoch"] >= 0)
    res = {"run_id": r.run_id, "epochs": r.epochs_run, "best_epoch": r.best_epoch, "stopped": r.stopped,
           "best_val_metrics": r.best_val_metrics, "config": cfg.to_dict(), "cpu_s": time.process_time(),
           "samples": min(steps * cfg.batch_size, r.epochs_run * tr["n_train_windows"]),
           "train_cpu_s": tr["elapsed_s"] if clock == "cpu" else None, "mirror": tr.get("mirror")}
    (out / "recipe.json").write_text(json.dumps(res, default=str))
    return res


def parse_overrides(items: list[str]) -> dict:
    from training.train import TrainConfig

    fields = {f.name: f for f in TrainConfig.__dataclass_fields__.values()}
    out = {}
    for item in items:
        k, _, v = item.partition("=")
        if k not in fields:
            raise SystemExit(f"--recipe {item}: no TrainConfig field {k!r}")
        out[k] = json.loads(v) if v.lower() not in ("none",) else None
        if isinstance(fields[k].default, str) and not isinstance(out[k], str) and out[k] is not None:
            out[k] = v
    return out


# ---------------------------------------------------------------------------------------------
# the comparison

def score(args, out: Path, rec: dict, plain: dict) -> dict:
    from training.evaluate import Method, bootstrap, evaluate_snapshot, headline, never_worse
    from training.registry import Registry
    from pipeline.snapshot import resolve_snapshot

    snap = resolve_snapshot(args.snapshot, args.warehouse)
    reg = Registry(args.warehouse)
    served, cfg = reg.load(rec["run_id"])
    bare, _ = reg.load(rec["run_id"], served=False)
    pm = PlainLSTM()
    pm.load_state_dict(torch.load(out / "plain.pt"))
    pm.eval()
    L = int(cfg["lookback"])
    names = {"recipe": f"recipe:{cfg['model']}", "bare": f"recipe:{cfg['model']} (network only)", "plain": "plain loop"}
    methods = [Method("last_seen", "baseline"), Method("kinematic", "baseline"),
               Method(names["recipe"], "model", served, L, rec["run_id"]), Method(names["bare"], "model", bare, L),
               Method(names["plain"], "model", pm, args.lookback_plain or L)]
    res = evaluate_snapshot(snap, methods, split="test")
    rows = headline(res)
    ls = res.metric("last_seen")
    boot = bootstrap(res, [names["recipe"], names["plain"], "last_seen"])
    return {"snapshot": snap.snapshot_id, "test_windows": len(res.windows), "lookback_scored": res.lookback,
            "headline": rows, "gain_vs_last_seen": {r["method"]: 1 - r["mean_pc_ge3"] / ls for r in rows},
            "epochs": {names["recipe"]: rec["epochs"], names["bare"]: rec["epochs"], names["plain"]: plain["epochs"]},
            "bootstrap": {"games": boot["games"], "slots": boot["slots"],
                          "mean": {k: v.as_dict() for k, v in boot["mean"].items()},
                          "gain": {f"{a} vs {b}": v.as_dict() for (a, b), v in boot["gain"].items()}},
            "served_vs_last_seen": never_worse(res, names["recipe"]),
            "recipe": rec, "plain": {k: v for k, v in plain.items() if k != "history"}, "names": names}


def throughput(rec: dict, plain: dict) -> str:
    """Training samples per CPU-second of each trainer's budget (its evaluation between epochs included)."""
    f = lambda d: "-" if not d.get("train_cpu_s") else f"{d['samples'] / d['train_cpu_s']:.0f}"  # noqa: E731
    return (f"samples per CPU-second of training (evaluation included): recipe {f(rec)} ({rec['samples']} samples, "
            f"{rec['epochs']} epochs), plain loop {f(plain)} ({plain['samples']} samples, {plain['epochs']} epochs)")


def report(r: dict) -> str:
    f = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    lines = [f"snapshot {r['snapshot']}: {r['test_windows']} test windows, {r['bootstrap']['games']} test games, "
             f"{r['bootstrap']['slots']} slots at pos_count >= 3", "",
             "| method | mean pc>=3 (m) | vs last-seen | known | forgotten | epochs |", "|---|---|---|---|---|---|"]
    for h in r["headline"]:
        g = r["gain_vs_last_seen"][h["method"]]
        lines.append(f"| {h['method']} | {f(h['mean_pc_ge3'])} | {'-' if h['method'] == 'last_seen' else f'{100 * g:.0f} %'} | "
                     f"{f(h['mean_known'])} | {f(h['mean_unknown'])} | {r['epochs'].get(h['method'], '-')} |")
    lines += ["", "paired bootstrap over test games (95 %):"]
    for k, v in r["bootstrap"]["mean"].items():
        lines.append(f"  mean {k}: {v['value']:.3f} m [{v['lo']:.3f}, {v['hi']:.3f}]")
    n = r["names"]
    for k in (f"{n['recipe']} vs {n['plain']}", f"{n['recipe']} vs last_seen", f"{n['plain']} vs last_seen"):
        v = r["bootstrap"]["gain"][k]
        lines.append(f"  gain {k}: {100 * v['value']:.1f} % [{100 * v['lo']:.1f}, {100 * v['hi']:.1f}]")
    lines += ["", "| pos_count | slots | served recipe | last-seen | not worse |", "|---|---|---|---|---|"]
    for b in r["served_vs_last_seen"]:
        lines.append(f"| {b['pos_count_bin']} | {b['n']} | {f(b[n['recipe']])} | {f(b['last_seen'])} | "
                     f"{'-' if b['ok'] is None else ('yes' if b['ok'] else 'NO')} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--snapshot", required=True, help="snapshot id or directory")
    p.add_argument("--warehouse", required=True)
    p.add_argument("--minutes", type=float, default=8.0, help="budget per trainer (default 8)")
    p.add_argument("--clock", choices=("cpu", "wall"), default="cpu")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--recipe", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a TrainConfig field of the recipe (repeatable)")
    p.add_argument("--lookback-plain", type=int, default=None, help="plain loop lookback (default: the recipe's)")
    p.add_argument("--out", default=None, help="work folder (default <warehouse>/bench/train_recipe-<time>)")
    p.add_argument("--json", default=None, help="write the figures here")
    p.add_argument("--validation-only", action="store_true",
                   help="score nothing on the test games: print each trainer's best validation error and throughput")
    p.add_argument("--worker", choices=("recipe", "plain"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.minutes <= 0 or args.threads < 1:
        p.error("--minutes must be > 0 and --threads >= 1")
    overrides = parse_overrides(args.recipe)
    out = Path(args.out or Path(args.warehouse) / "bench" / f"train_recipe-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    if args.worker:
        torch.set_num_threads(args.threads)
        if args.worker == "plain":
            from training.train import TrainConfig

            L = args.lookback_plain or overrides.get("lookback", TrainConfig.__dataclass_fields__["lookback"].default)
            plain_loop(args.snapshot, args.warehouse, L, args.minutes, args.clock, out, args.seed)
        else:
            recipe(args.snapshot, args.warehouse, args.minutes, args.clock, args.threads, overrides, out)
        return 0
    env = {**os.environ, "OMP_NUM_THREADS": str(args.threads)}
    base = [sys.executable, __file__, *(argv if argv is not None else sys.argv[1:]), "--out", str(out)]
    t0 = time.perf_counter()
    procs = {w: subprocess.Popen(base + ["--worker", w], env=env) for w in ("recipe", "plain")}
    for w, pr in procs.items():
        if pr.wait() != 0:
            raise SystemExit(f"{w} trainer failed (exit {pr.returncode})")
    wall = time.perf_counter() - t0
    rec = json.loads((out / "recipe.json").read_text())
    plain = json.loads((out / "plain.json").read_text())
    print(throughput(rec, plain))
    if args.validation_only:
        v = (rec.get("best_val_metrics") or {}).get("pc_ge3")
        print(f"validation error pc>=3 (best epoch): recipe {'-' if v is None else f'{v:.3f} m'} "
              f"({rec['epochs']} epochs), plain {plain['best_val_pc_ge3']:.3f} m ({plain['epochs']} epochs); "
              f"mirror pairs {rec.get('mirror')}; overrides {overrides or 'none'}")
        if args.json:
            Path(args.json).write_text(json.dumps({"recipe": rec, "plain": plain, "overrides": overrides}, indent=2, default=str))
        return 0
    r = score(args, out, rec, plain)
    r.update(minutes=args.minutes, clock=args.clock, threads=args.threads, wall_s=wall,
             load_average=os.getloadavg(), overrides=overrides)
    print(report(r))
    print(f"\nbudget {args.minutes} {args.clock}-minutes per trainer, {args.threads} thread(s) each, both at once "
          f"({wall:.0f} s wall); CPU s: recipe {rec['cpu_s']:.0f}, plain {plain['cpu_s']:.0f}; overrides {overrides or 'none'}")
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
