"""``ss2d evaluate``: score registered models and the baselines on a snapshot's test split or on
any ingested batch; metrics go to the warehouse table ``eval_metrics``, figures and a markdown
report to ``warehouse/reports/<eval_id>/``."""

from __future__ import annotations

import json

from pipeline import options
from pipeline.errors import UsageError
from pipeline.snapshot import SPLITS


def run(args) -> int:
    from pipeline.paths import Warehouse
    from pipeline.snapshot import open_snapshot, resolve_snapshot
    from training.evaluate import Method, batch_snapshot, evaluate_snapshot, headline, store_metrics
    from training.registry import Registry
    from training.report import write_report

    wh = Warehouse.at(args.warehouse)
    reg = Registry(wh)
    refs = args.model or (["champion"] if reg.champion() else [])
    methods = [] if args.no_baselines else [Method("last_seen", "baseline"), Method("kinematic", "baseline")]
    methods += model_methods(reg, refs)
    if not methods:
        raise UsageError("nothing to score (no --model, no champion, --no-baselines)",
                         fix="pass --model RUN or leave the baselines on")
    if args.archive and not any(m.kind == "model" for m in methods):
        raise UsageError("--archive writes a model's predictions, and no model is scored",
                         fix="pass --model RUN (or promote a champion)")
    if args.batch:
        snap = open_snapshot(batch_snapshot(wh, args.batch))
        res = evaluate_snapshot(snap, methods, split="test", lookback=args.lookback, source_kind="batch",
                                source_id=args.batch)
    else:
        if not args.snapshot:
            raise UsageError("nothing to score on", fix="give --snapshot ID|DIR or --batch BATCH_ID")
        snap = resolve_snapshot(args.snapshot, wh)
        res = evaluate_snapshot(snap, methods, split=args.split, lookback=args.lookback)
    n = store_metrics(res, wh)
    report = write_report(res, args.report or wh.reports / res.eval_id)
    for m in methods:
        if m.kind == "model":
            reg.write_metrics(m.run_id, {"evaluation": {"eval_id": res.eval_id, "source": res.source_id,
                                                        "mean_pc_ge3": res.metric(m.name)}})
    out = {"eval_id": res.eval_id, "metrics_rows": n, "database": str(wh.database), "report": str(report),
           "headline": headline(res), **noise(res, [m.name for m in methods if m.kind == "model"])}
    if args.archive:
        from training.game_predictions import write_game_predictions, write_layouts

        files = write_game_predictions(res, snap, wh, methods)
        out["predictions"] = [p["path"] for p in files]
        out["layouts"] = write_layouts(wh, [m.run_id for m in methods if m.kind == "model"])
    if args.json:
        print(json.dumps(out, indent=2, default=str))
    else:
        print(format_headline(out))
    return 0


def model_methods(reg, refs: list[str]) -> list:
    """A scored ``Method`` per model reference (run id, prefix, ``champion``, ``latest``), each with
    a label unique in the evaluation (its rows in ``eval_metrics`` are keyed by it): the reference
    itself when it is a prefix, else ``model:<last 6 of the run id>``, lengthened to the whole run
    id where two runs would share one. The same run named twice is refused."""
    from training.evaluate import Method

    loaded, seen = [], {}
    for ref in refs:
        model, cfg = reg.load(ref)
        if cfg["run_id"] in seen:
            raise UsageError(f"--model {ref!r} and --model {seen[cfg['run_id']]!r} are the same run {cfg['run_id']}",
                             fix="name each model once")
        seen[cfg["run_id"]] = ref
        short = f"{cfg['model']}:{cfg['run_id'][-6:]}"
        loaded.append((ref if ref not in ("champion", "latest", cfg["run_id"]) else short, model, cfg))
    labels = [label for label, _, _ in loaded]
    out = []
    for label, model, cfg in loaded:
        if labels.count(label) > 1:
            label = f"{cfg['model']}:{cfg['run_id']}"
        out.append(Method(label, "model", model, int(cfg["lookback"]), cfg["run_id"]))
    assert len({m.name for m in out}) == len(out), [m.name for m in out]
    return out


def noise(res, models: list[str]) -> dict:
    """Bootstrap intervals over the scored games and each model's bins worse than last-seen."""
    from training.evaluate import noise_summary

    n = noise_summary(res, models)
    if n is None:
        return {}
    return {"bootstrap": {"games": n["games"], "confidence": n["confidence"], "mean_pc_ge3": n["mean_pc_ge3"],
                          "gain_over_last_seen": n["gain_over_reference"],
                          "gain_t_over_last_seen": n["gain_t_over_reference"]},
            "worse_than_last_seen": {m: [r["pos_count_bin"] for r in rows] for m, rows in n["worse_bins"].items()}}


def _m(v) -> str:
    return "-" if v is None else f"{v:.2f}"


def format_headline(out: dict) -> str:
    """The headline metrics as a table (metres; pc = the observer's pos_count of the opponent)."""
    rows = out["headline"]
    base = next((r["mean_pc_ge3"] for r in rows if r["method"] == "last_seen"), None)
    lines = [f"evaluation {out['eval_id']}: metrics in {out['database']} (eval_metrics), report {out['report']}", "",
             f"{'method':<24} {'mean pc>=3':>10} {'vs last-seen':>12} {'median':>7} {'p90':>6} {'known':>6} "
             f"{'forgotten':>9} {'opp5 pc>=3':>10}"]
    for r in rows:
        gain = "" if base in (None, 0) or r["mean_pc_ge3"] is None else f"{100 * (r['mean_pc_ge3'] / base - 1):+.0f} %"
        lines.append(f"{r['method']:<24} {_m(r['mean_pc_ge3']):>10} {gain:>12} {_m(r['median_pc_ge3']):>7} "
                     f"{_m(r['p90_pc_ge3']):>6} {_m(r['mean_known']):>6} {_m(r['mean_unknown']):>9} "
                     f"{_m(r['opp5_mean_pc_ge3']):>10}")
    b = out.get("bootstrap")
    if b:
        lines += ["", f"{100 * b['confidence']:.0f} % intervals, paired bootstrap over {b['games']} games"
                  + (" (one game: nothing to resample, the intervals are points):" if b["games"] < 2 else ":")]
        for m, i in b["mean_pc_ge3"].items():
            g, t = b["gain_over_last_seen"].get(m), b.get("gain_t_over_last_seen", {}).get(m)
            lines.append(f"  {m:<24} mean pc>=3 {i['value']:.3f} m [{i['lo']:.3f}, {i['hi']:.3f}]"
                         + ("" if g is None else f", gain over last-seen {100 * g['value']:.1f} % "
                                                 f"[{100 * g['lo']:.1f}, {100 * g['hi']:.1f}]")
                         + ("" if t is None else f" (per-game t interval, the promotion rule's: "
                                                 f"[{100 * t['lo']:.1f}, {100 * t['hi']:.1f}])"))
        for m, bins in out["worse_than_last_seen"].items():
            lines.append(f"  {m}: " + ("not worse than last-seen in any pos_count bin" if not bins
                                       else "worse than last-seen at pos_count " + ", ".join(bins)))
    if out.get("predictions"):
        lines += ["", f"predictions for Foxglove ({len(out['predictions'])} files):"]
        lines += [f"  {p}" for p in out["predictions"]]
        lines += ["", "Foxglove layouts (Layouts -> Import from file; open a game's archive and its predictions with it):"]
        lines += [f"  {'compare ' + ' and '.join(lay['models']) if lay['kind'] == 'comparison' else lay['models'][0]}: "
                  f"{lay['path']}" for lay in out.get("layouts", [])]
    return "\n".join(lines)


def register(sub) -> None:
    p = sub.add_parser("evaluate", help="score models and baselines (last-seen, kinematic); metrics, figures, report")
    p.add_argument("--snapshot", help="snapshot directory or id")
    p.add_argument("--batch", help="an ingested batch id: every game of it is scored")
    p.add_argument("--model", action="append", help="run id, prefix, 'champion' or 'latest' (repeatable; "
                                                      "default: the champion)")
    p.add_argument("--split", default="test", choices=list(SPLITS))
    p.add_argument("--lookback", type=options.LOOKBACK.arg(), default=None, help="window set (default: the largest a model needs, >= 5)")
    p.add_argument("--no-baselines", action="store_true")
    p.add_argument("--report", default=None, help="report folder (default warehouse/reports/<eval_id>)")
    p.add_argument("--warehouse", default=None)
    p.add_argument("--archive", action="store_true",
                   help="also write each model's predictions of every scored game as an MCAP file for Foxglove "
                        "(warehouse/predictions/model_id=RUN/batch_id=B/GAME.mcap) and the Foxglove layout of each "
                        "model beside them (and one comparing two models when two are scored)")
    p.add_argument("--json", action="store_true", help="print the headline as JSON")
    p.set_defaults(func=run)
