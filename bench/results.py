"""Benchmark: models against last-seen and the kinematic baseline on a snapshot's test games.

Trains each model for a wall-clock budget on the snapshot's train split (early stopping on
validation), scores every model and both baselines with ``training.evaluate`` on the test split,
and writes the table to ``docs/results.md`` (and the full evaluation report to the warehouse).

    python bench/results.py --snapshot warehouse/snapshots/<id>         # e.g. a 200-game simulated batch
    python bench/results.py --real DIR                                   # the three real matches in DIR

``--real`` builds a snapshot from the CSV files with each half of a match as its own pseudo-game:
test = both halves of the last file (a held-out match), validation = the second half of the
second file, train = the rest. Model specs are ``name[:target[:residual_scale[:unknown_weight]]]``
(target residual or absolute; residual scale in metres, ``none`` = the position scale; loss weight
of the forgotten opponents' slots).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import torch  # noqa: E402

from pipeline.paths import Warehouse  # noqa: E402
from pipeline.snapshot import open_snapshot  # noqa: E402
from training.evaluate import Method, evaluate_snapshot, headline, store_metrics  # noqa: E402
from training.registry import Registry  # noqa: E402
from training.train import TrainConfig, train  # noqa: E402

GOAL = 0.40  # the best LSTM should beat last-seen by at least 40 % at pos_count >= 3


def real_snapshot(real_dir: Path, out: Path, lookbacks) -> Path:
    """The three real matches, each half (cycle <= 3000, > 3000) written as its own CSV file,
    ingested by the real worker and built by the warehouse's snapshot builder with an explicit
    game split: test = both halves of the last match, validation = the second half of the one
    before, train = the other three halves."""
    import datetime as dt

    from pipeline import schema
    from pipeline.warehouse import db
    from pipeline.ingest import manifest
    from pipeline.ingest.gamefile import format_name, parse_name
    from pipeline.ingest.worker import ingest_file
    from pipeline.snapshot.build import build_snapshot
    from pipeline.snapshot.splits import SplitSpec

    files = sorted(real_dir.glob("*.csv"))
    if len(files) < 3:
        raise SystemExit(f"{real_dir}: need 3 real CSV files, found {len(files)}")
    csv_dir, wh = out / "csv", out / "warehouse"
    csv_dir.mkdir(parents=True, exist_ok=True)
    halves = []  # (match index, half, path)
    for i, f in enumerate(files):
        info = parse_name(f.name)
        lines = f.read_bytes().splitlines(keepends=True)
        first = [ln for ln in lines if int(ln.split(b",", 1)[0]) <= schema.CYCLES_PER_HALF]
        second = [ln for ln in lines if int(ln.split(b",", 1)[0]) > schema.CYCLES_PER_HALF]
        for h, part in ((1, first), (2, second)):
            name = format_name(info.kickoff_time + dt.timedelta(seconds=h - 1), info.observer_unum, info.server_port)
            (csv_dir / name).write_bytes(b"".join(part))
            halves.append((i, h, csv_dir / name))
    rows = [ingest_file(str(p), "real3", Warehouse(wh), mcap=False) for _, _, p in halves]
    con = db.connect(Warehouse(wh))
    try:
        manifest.upsert(con, rows)
    finally:
        con.close()
    gid = {(i, h): r["game_id"] for (i, h, _), r in zip(halves, rows)}
    last = len(files) - 1
    spec = SplitSpec(method="games", test_games=(gid[(last, 1)], gid[(last, 2)]),
                     validation_games=(gid[(last - 1, 2)],))
    return build_snapshot(Warehouse(wh), split=spec, lookbacks=tuple(lookbacks)).path


def fmt(v, pct=False):
    if v is None:
        return "-"
    return f"{100 * v:.0f} %" if pct else f"{v:.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--snapshot", help="snapshot directory")
    src.add_argument("--real", help="folder with the three real CSV files")
    ap.add_argument("--models", default="lstm7,lstm7:absolute,lstm6,dnn3,dnn1:absolute")
    ap.add_argument("--lookback", type=int, default=5)
    ap.add_argument("--minutes", type=float, default=4.0, help="wall-clock budget per model")
    ap.add_argument("--epochs", type=int, default=200)
    ap.add_argument("--patience", type=int, default=8)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--residual-scale", type=float, default=None,
                    help="metres per unit of the residual output (default: the position scale)")
    ap.add_argument("--weight-decay", type=float, default=0.0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--warehouse", default=str(REPO / "out" / "bench-results"))
    ap.add_argument("--out", default=str(REPO / "docs" / "results.md"))
    ap.add_argument("--label", default=None, help="what the data is, for the report")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    wh = Path(args.warehouse)
    if args.real:
        snap_path = real_snapshot(Path(args.real), Warehouse(wh).snapshot_dir("real3"), lookbacks=sorted({args.lookback, 5, 10}))
        label = args.label or ("3 real rcssserver matches (helios-base vs helios-base), each half a pseudo-game; "
                               "train 3 halves (1.5 matches), validation 1 half, test 1 held-out match")
    else:
        snap_path = Path(args.snapshot)
        label = args.label or f"snapshot {snap_path}"
    snap = open_snapshot(snap_path)
    reg = Registry(Warehouse(wh))
    methods = [Method("last_seen", "baseline"), Method("kinematic", "baseline")]
    runs = []
    for spec in args.models.split(","):
        parts = spec.split(":")
        name, target = parts[0], (parts[1] if len(parts) > 1 and parts[1] else "residual")
        rscale = (None if parts[2] in ("none", "0") else float(parts[2])) if len(parts) > 2 else args.residual_scale
        uw = float(parts[3]) if len(parts) > 3 else 1.0
        cfg = TrainConfig(snapshot=str(snap_path), model=name, lookback=args.lookback, target=target, epochs=args.epochs,
                          patience=args.patience, lr=args.lr, max_minutes=args.minutes, seed=args.seed,
                          residual_scale=rscale, weight_decay=args.weight_decay, unknown_weight=uw,
                          warehouse=str(wh), progress=False)
        t0 = time.perf_counter()
        r = train(cfg, registry=reg)
        secs = time.perf_counter() - t0
        model, mcfg = reg.load(r.run_id)
        label_m = (f"{name} ({target}{'' if target == 'absolute' or rscale is None else f', {rscale:g} m'}"
                   f"{'' if uw == 1.0 else f', forgotten x{uw:g}'})")
        methods.append(Method(label_m, "model", model, args.lookback, r.run_id))
        runs.append({"method": label_m, "run_id": r.run_id, "epochs": r.epochs_run, "best_epoch": r.best_epoch,
                     "stopped": r.stopped, "train_s": round(secs, 1), "best_val_loss": r.best_val_loss})
        print(f"trained {label_m}: {r.epochs_run} epochs in {secs:.0f} s, stopped by {r.stopped}", flush=True)
    res = evaluate_snapshot(snap, methods, split="test")
    store_metrics(res, Warehouse(wh))
    from training.report import write_report
    report = write_report(res, Warehouse(wh).reports / res.eval_id)
    head = {h["method"]: h for h in headline(res)}
    ls = head["last_seen"]["mean_pc_ge3"]
    kin = head["kinematic"]["mean_pc_ge3"]
    lines = [f"# Results: models against last-seen and the kinematic baseline", "",
             f"Data: {label}.  ",
             f"Snapshot `{snap.snapshot_id}`; test windows: {len(res.windows)} (lookback {res.lookback}); "
             f"games: {', '.join(g.game_id for g in snap.manifest.games_in('test'))}.  ",
             f"Command: `python bench/results.py {' '.join(argv if argv is not None else sys.argv[1:])}` "
             f"({args.threads} CPU threads, {args.minutes:g} min per model, seed {args.seed}).", "",
             "Mean / median / p90 position error in metres. `pc>=3`: opponents held with pos_count >= 3; "
             "`known`: all held opponents; `forgotten`: opponents the observer no longer holds "
             "(last-seen has no answer there); `opp5`: the paper's case (opponent 5 seen by player 9).", "",
             "| method | mean pc>=3 | median pc>=3 | p90 pc>=3 | vs last-seen | vs kinematic | known | forgotten (coverage) | opp5 pc>=3 |",
             "|---|---|---|---|---|---|---|---|---|"]
    for m, h in head.items():
        gain = None if ls is None or h["mean_pc_ge3"] is None else 1 - h["mean_pc_ge3"] / ls
        gk = None if kin is None or h["mean_pc_ge3"] is None else 1 - h["mean_pc_ge3"] / kin
        lines.append(f"| {m} | {fmt(h['mean_pc_ge3'])} | {fmt(h['median_pc_ge3'])} | {fmt(h['p90_pc_ge3'])} | "
                     f"{fmt(gain, True) if m != 'last_seen' else '-'} | {fmt(gk, True) if m != 'kinematic' else '-'} | "
                     f"{fmt(h['mean_known'])} | {fmt(h['mean_unknown'])} ({fmt(h['coverage_unknown'], True)}) | "
                     f"{fmt(h['opp5_mean_pc_ge3'])} |")
    lstms = {m: h for m, h in head.items() if m.startswith("lstm")}
    dnns = {m: h for m, h in head.items() if m.startswith("dnn")}
    lines += ["", f"Samples at pc>=3: {head['last_seen']['n_pc_ge3']}.", "", "## Goals", ""]
    if lstms:
        best = min(lstms, key=lambda m: lstms[m]["mean_pc_ge3"])
        g = 1 - lstms[best]["mean_pc_ge3"] / ls
        lines.append(f"- best LSTM ({best}) {100 * g:.0f} % below last-seen at pc>=3 (goal >= {100 * GOAL:.0f} %): "
                     f"{'met' if g >= GOAL else 'NOT met'}; beats kinematic: {'yes' if lstms[best]['mean_pc_ge3'] < kin else 'NO'}.")
    if dnns:
        bd = min(dnns, key=lambda m: dnns[m]["mean_pc_ge3"])
        lines.append(f"- best DNN ({bd}) beats last-seen: {'yes' if dnns[bd]['mean_pc_ge3'] < ls else 'NO'} "
                     f"({100 * (1 - dnns[bd]['mean_pc_ge3'] / ls):.0f} % below).")
    lines += ["", "## Runs", "", "| method | run | epochs | best epoch | stopped by | train s |", "|---|---|---|---|---|---|"]
    lines += [f"| {r['method']} | `{r['run_id']}` | {r['epochs']} | {r['best_epoch']} | {r['stopped']} | {r['train_s']} |"
              for r in runs]
    lines += ["", f"Full report with figures: `{report}` (eval id `{res.eval_id}`, metrics in "
              f"`{wh / 'ss2d.duckdb'}` table `eval_metrics`).", ""]
    text = "\n".join(lines)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)
    (wh / "results.json").write_text(json.dumps({"headline": head, "runs": runs, "eval_id": res.eval_id}, indent=2, default=str))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
