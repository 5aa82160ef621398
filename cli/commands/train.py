"""``ss2d train``: train one model on a snapshot; ``ss2d models``: the model registry."""

from __future__ import annotations

import dataclasses
import json

from pipeline import options
from pipeline.errors import UsageError
from pipeline.paths import check_id
from training.config import ARCHITECTURES, BUDGET_CLOCKS, LOSSES, MIRROR_SWAPS, SCHEDULES, SERVE_MODES, SPLIT_RESIDUAL_SCALE, TARGETS, TrainConfig


#: the options that set a TrainConfig field of the same name (dest); one left out takes the
#: TrainConfig default (the benchmarked recipe)
TRAIN_FIELDS = frozenset(f.name for f in dataclasses.fields(TrainConfig)) - {"snapshot", "warehouse"}


def run_train(args) -> int:
    from pipeline.paths import Warehouse
    from pipeline.snapshot import resolve_snapshot
    from training.train import TrainConfig, train

    wh = Warehouse.at(args.warehouse)
    if args.run_id is not None:
        check_id("run id", args.run_id, fix="pass a --run-id that matches it")
    if args.snapshot and not args.resume:
        resolve_snapshot(args.snapshot, wh)  # a bad reference is one line, before any work

    resume = bool(args.resume)
    if resume:
        from training.registry import Registry
        from training.train import resume_config

        reg = Registry(wh)
        config = reg.run_dir(args.resume) / "config.json"
        if not config.exists():
            raise UsageError(f"no training run {args.resume!r} in {reg.runs_dir}", fix="see `ss2d models list`")
        cfg = resume_config(config, wh)
        cfg.epochs = args.epochs if args.epochs is not None else cfg.epochs
        cfg.progress = not args.quiet
        cfg.num_threads = args.threads or cfg.num_threads
    else:
        given = {k: v for k, v in vars(args).items() if k in TRAIN_FIELDS and v is not None}
        if given.get("residual_scale") == 0:
            given["residual_scale"] = None
        cfg = TrainConfig(snapshot=args.snapshot, warehouse=args.warehouse, num_threads=args.threads,
                          progress=not args.quiet, **given)
    res = train(cfg, resume=resume)
    out = {"run_id": res.run_id, "run_dir": str(res.run_dir), "best_val_loss": res.best_val_loss,
           "best_val_metrics": res.best_val_metrics, "best_epoch": res.best_epoch, "epochs_run": res.epochs_run,
           "stopped": res.stopped}
    if args.promote:
        from training.registry import Registry

        Registry(wh).promote(res.run_id, reason="ss2d train --promote")
        out["promoted"] = True
    print(json.dumps(out, indent=2))
    return 0


def run_models(args) -> int:
    from pipeline.paths import Warehouse
    from training.registry import Registry

    reg = Registry(Warehouse.at(args.warehouse))
    if args.action == "list":
        # the candidates (finished, with weights) and running runs; failed, cancelled and killed
        # runs only with --all, never as candidates
        champ = (reg.champion() or {}).get("run_id")
        hidden: dict[str, int] = {}
        for r in reg.runs():
            if not (args.all or r["candidate"] or r["status"] == "running"):
                hidden[r["status"]] = hidden.get(r["status"], 0) + 1
                continue
            c, tr = r["config"], r["metrics"].get("training", {})
            ev = r["metrics"].get("evaluation", {})
            status = r["status"] if r["candidate"] or r["status"] != "finished" else "finished, no weights"
            print(f"{'*' if r['run_id'] == champ else ' '} {r['run_id']}  {status:<9} {c['model']:<11} "
                  f"L={c['lookback']:<2} {c['target']:<8} snapshot={c.get('snapshot_id')}  val pc>=3={_val(tr)}"
                  + (f"  pc>=3 mean={ev['mean_pc_ge3']:.2f} m" if ev.get("mean_pc_ge3") is not None else "")
                  + (f"  ({r['error']})" if r.get("error") and not r["candidate"] else ""))
        if hidden:
            print(f"  ({', '.join(f'{n} {s}' for s, n in sorted(hidden.items()))} run(s) not listed: not candidates; "
                  "`ss2d models list --all` shows them)")
        return 0
    if args.action == "champion":
        print(json.dumps(reg.champion(), indent=2))
        return 0
    if args.action == "promote":
        if not args.run:
            raise UsageError("which run?", fix="ss2d models promote RUN (see `ss2d models list`)")
        print(json.dumps(reg.promote(reg.resolve(args.run), reason=args.reason), indent=2))
        return 0
    if args.action == "export":
        if args.format == "cpp":
            from training.export_cpp import export_registered_cpp

            out = export_registered_cpp(reg, args.run or "champion", path=args.output)
        else:
            from training.export import export_registered

            out = export_registered(reg, args.run or "champion", path=args.output)
        print(json.dumps(out, indent=2))
        return 0
    if args.action == "decisions":
        for d in reg.decisions():
            print(json.dumps(d))
        return 0
    return 2


def register(sub) -> None:
    p = sub.add_parser("train", help="train a model (per-opponent, DNN, LSTM, Transformer) on a training snapshot")
    p.add_argument("--snapshot", help="snapshot directory or id (under the warehouse's snapshots/)")
    d = {f.name: f.default for f in dataclasses.fields(TrainConfig)}
    p.add_argument("--model", default=None, choices=list(ARCHITECTURES), help=f"architecture (default {d['model']})")
    p.add_argument("--lookback", type=options.LOOKBACK.arg(), default=None, help=f"window rows (default {d['lookback']})")
    p.add_argument("--target", default=None, choices=list(TARGETS),
                   help=f"split: a correction head where held and an absolute head where forgotten (default "
                        f"{d['target']}); residual: one shared output; absolute: the position")
    p.add_argument("--residual-scale", type=options.NON_NEGATIVE.arg(), default=None,
                   help=f"metres per unit of the correction output (default {SPLIT_RESIDUAL_SCALE:g} for split, the "
                        f"position scale 52.5 / 34 m for residual; 0: that default)")
    p.add_argument("--unknown-weight", type=options.NON_NEGATIVE.arg(), default=None,
                   help=f"loss weight of forgotten opponents' slots (default {d['unknown_weight']:g}: plain MSE)")
    p.add_argument("--loss", default=None, choices=list(LOSSES),
                   help=f"mse: squared error per coordinate; distance: Euclidean distance in metres; huber: Huber "
                        f"on the distance (default {d['loss']})")
    p.add_argument("--huber-delta", type=options.POSITIVE.arg(), default=None,
                   help=f"metres where --loss huber turns linear (default {d['huber_delta']:g})")
    p.add_argument("--pc3-weight", type=options.NON_NEGATIVE.arg(), default=None,
                   help=f"loss weight of held opponents at pos_count >= 3 (default {d['pc3_weight']:g})")
    p.add_argument("--ema", type=options.EMA_DECAY.arg(), default=None,
                   help=f"decay per step of an average of the weights, validated and saved (default {d['ema']:g}: none; "
                        f"e.g. 0.999)")
    p.add_argument("--no-mirror", dest="mirror", action="store_false", default=None,
                   help="do not mirror the pitch (y -> -y) for half of every batch")
    p.add_argument("--mirror-swap", default=None, choices=list(MIRROR_SWAPS),
                   help=f"the mirror's unum pairs: data (paired by mean y over the training windows) or none "
                        f"(default {d['mirror_swap']})")
    p.add_argument("--weight-decay", type=options.NON_NEGATIVE.arg(), default=None)
    p.add_argument("--dnn-window", default=None, choices=["flat", "last"], help="DNN input: flat window or last row")
    p.add_argument("--batch-size", type=options.COUNT.arg(), default=None, help=f"default {d['batch_size']}")
    p.add_argument("--lr", type=options.POSITIVE.arg(), default=None, help=f"peak learning rate (default {d['lr']:g})")
    p.add_argument("--schedule", default=None, choices=list(SCHEDULES),
                   help=f"learning rate over the budget or the epochs (default {d['schedule']})")
    p.add_argument("--epochs", type=options.COUNT.arg(), default=None, help=f"maximum epochs (default {d['epochs']})")
    p.add_argument("--patience", type=options.COUNT.arg(), default=None,
                   help=f"early stopping: epochs without validation gain (default {d['patience']})")
    p.add_argument("--eval-batches", type=options.COUNT.arg(), default=None, help="training batches of the initial model's loss estimate")
    p.add_argument("--val-windows", type=options.COUNT.arg(), default=None,
                   help=f"validation windows scored each epoch (default {d['val_windows']})")
    p.add_argument("--max-minutes", type=options.MINUTES.arg(), default=None, help="time budget (see --budget-clock)")
    p.add_argument("--budget-clock", default=None, choices=list(BUDGET_CLOCKS),
                   help=f"wall-clock or this process's CPU time (default {d['budget_clock']})")
    p.add_argument("--serve", default=None, choices=list(SERVE_MODES),
                   help=f"blend: per pos_count blend with the noisy position fitted on validation; model: the network "
                        f"as is (default {d['serve']})")
    p.add_argument("--seed", type=options.SEED.arg(), default=None)
    p.add_argument("--device", default=None, help="auto (CUDA when present), cpu, cuda, cuda:1 ...")
    p.add_argument("--threads", type=options.THREADS.arg(), default=None,
                   help="torch CPU threads (default: half the cores, at most 4, fewer under load)")
    p.add_argument("--run-id", default=None)
    p.add_argument("--resume", metavar="RUN_ID", default=None, help="continue a run from its last checkpoint")
    p.add_argument("--promote", action="store_true", help="make the run the champion")
    p.add_argument("--warehouse", default=None, help="warehouse root (default $SS2D_WAREHOUSE or ./warehouse)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=lambda a: run_train(a) if (a.snapshot or a.resume) else _need_snapshot())

    m = sub.add_parser("models", help="model registry: list, champion, promote, export (ONNX or C++), decisions")
    m.add_argument("action", choices=["list", "champion", "promote", "export", "decisions"])
    m.add_argument("run", nargs="?", help="run id, prefix, 'latest' or 'champion'")
    m.add_argument("--reason", default="manual (ss2d models promote)")
    m.add_argument("--format", choices=["onnx", "cpp"], default="onnx",
                   help="export: onnx (default), or cpp: header-only C++17 + weights file for a librcsc agent "
                        "(DNN, LSTM and perop; docs/agent.md)")
    m.add_argument("--output", default=None,
                   help="export: ONNX path (default <run>/model.onnx); with --format cpp a directory (default <run>/cpp)")
    m.add_argument("--all", action="store_true",
                   help="list: also the failed, cancelled and killed runs (never candidates)")
    m.add_argument("--warehouse", default=None)
    m.set_defaults(func=run_models)


def _val(training: dict) -> str:
    v = (training.get("best_val_metrics") or {}).get("pc_ge3")
    return "-" if v is None else f"{v:.2f} m"


def _need_snapshot() -> int:
    raise UsageError("--snapshot is required", fix="pass --snapshot ID|DIR (or --resume RUN_ID)")
