"""A challenger judged against the champion: the retrain flow's scoring, decision and its record.

``score_challenger`` scores the challenger, the champion and both baselines on the same test
windows of a snapshot (``training.evaluate``), stores the metrics (``eval_metrics``) and a report
(``warehouse/reports/``), and returns what the promotion rule reads (``promotion_evidence``).
``decide`` applies the rule (``training.promotion.decide``, through ``decide_rule``), promotes and
exports a winner, and records the decision: the registry's ``decisions.jsonl`` and the DuckDB table
``model_decisions`` (``record_decision``). ``decision_markdown`` is the decision as the flow's
artifact shows it. The flow (``flows.retrain``) runs them as its ``score`` and ``decide`` tasks.
"""

from __future__ import annotations

import json

from pipeline.paths import Warehouse
from pipeline.warehouse import tables
from training.evaluate import CONFIDENCE
from training.promotion import MIN_TEST_GAMES, NEVER_WORSE_TOLERANCE_M

DECISIONS_TABLE = tables.MODEL_DECISIONS.name
RULE = (f"gain of the mean position error at pos_count >= 3 on the snapshot's test games (all opponents), "
        f"promoted when at least {MIN_TEST_GAMES} test games are scored, its {100 * CONFIDENCE:g} % t interval "
        f"over test games lies above min_improvement, and no pos_count bin is worse than last-seen by more than "
        f"{NEVER_WORSE_TOLERANCE_M:g} m with its whole interval")


def score_challenger(snapshot: str, wh: Warehouse, challenger: str, champion: str | None, *,
                     log=None) -> dict:
    """The challenger (and the champion, if any) with last-seen and kinematic on the test windows
    of ``snapshot``: the metrics into ``eval_metrics``, a report into the warehouse's reports, each
    model's evaluation into its registry metrics; returns the scores and the promotion evidence.
    ``log``: a callable that takes one line (the flow's logger)."""
    from pipeline.snapshot import open_snapshot
    from training.evaluate import Method, bootstrap, evaluate_snapshot, store_metrics
    from training.registry import Registry
    from training.report import write_report

    reg = Registry(wh)
    methods = [Method("last_seen", "baseline"), Method("kinematic", "baseline")]
    names = {}
    for role, run_id in (("challenger", challenger), ("champion", champion)):
        if run_id is None:
            continue
        model, cfg = reg.load(run_id)
        names[role] = f"{role}:{cfg['model']}"
        methods.append(Method(names[role], "model", model, int(cfg["lookback"]), run_id))
    if log is not None:
        log(f"scoring {', '.join(m.name for m in methods)} on the test games")
    res = evaluate_snapshot(open_snapshot(snapshot), methods, split="test")
    store_metrics(res, wh)
    report = write_report(res, wh.reports / res.eval_id, title=f"retrain: challenger {challenger} vs champion {champion}")
    # relative to the root, like every path the warehouse stores
    out = {"eval_id": res.eval_id, "report": reg.stored(report), "n_test_windows": len(res.windows)}
    for role, name in names.items():
        out[role] = {"name": name, "mean_pc_ge3": res.metric(name), "median_pc_ge3": res.metric(name, stat="median"),
                     "mean_known": res.metric(name, "known"), "mean_unknown": res.metric(name, "unknown")}
    try:
        boot = bootstrap(res, list(names.values()) + ["last_seen"])
    except ValueError:  # no slot at pos_count >= 3 that every method answers: no intervals
        boot = None
    if boot is not None:
        out["bootstrap"] = {"games": boot["games"], "slots": boot["slots"], "confidence": boot["confidence"]}
        for role, name in names.items():
            out[role]["interval_pc_ge3"] = boot["mean"][name].as_dict()
    out.update(promotion_evidence(res, names["challenger"], names.get("champion")))
    out["last_seen"] = {"mean_pc_ge3": res.metric("last_seen")}
    out["kinematic"] = {"mean_pc_ge3": res.metric("kinematic")}
    for role in names:
        run_id = challenger if role == "challenger" else champion
        reg.write_metrics(run_id, {"evaluation": {"eval_id": res.eval_id, "snapshot_id": res.snapshot_id, **out[role]}})
    return out


def promotion_evidence(res, challenger: str, champion: str | None) -> dict:
    """What the promotion rule reads from an evaluation: the number of test games scored at
    pos_count >= 3, the challenger's gain over the champion with its t interval over games, and
    the challenger's per-bin difference to last-seen (``training.promotion``)."""
    from training.evaluate import PC_LABELS, game_sums
    from training.promotion import never_worse_bins, paired_gain

    methods = [challenger] + ([champion] if champion else [])
    _, counts, sums = game_sums(res, methods)
    out = {"test_games_scored": int((counts > 0).sum())}
    if champion:
        gain = paired_gain(counts, sums[0], sums[1], confidence=CONFIDENCE)
        out["gain"] = None if gain is None else gain.as_dict()
    per_bin = {}
    for label in PC_LABELS:
        _, c, s = game_sums(res, [challenger, "last_seen"], "pos_count", pos_count_bin=label)
        per_bin[label] = (c, s[0], s[1])
    out["never_worse"] = never_worse_bins(per_bin, confidence=CONFIDENCE)
    return out


def decide_rule(challenger: float | None, champion: float | None, min_improvement: float = 0.0,
                gain: dict | None = None, *, games: int = 0, never_worse: list[dict] | None = None,
                min_test_games: int | None = None) -> tuple[bool, str]:
    """(promote?, why): ``training.promotion.decide`` on the two mean errors at pos_count >= 3,
    the interval of the challenger's gain (``{"value", "lo", "hi", "games"}``, fractions), the
    number of test games scored and the per-bin never-worse rows."""
    from training.promotion import Ratio, decide

    return decide(champion=champion is not None, gain=Ratio(**gain) if gain else None, games=games,
                  worse_bins=[r for r in never_worse or () if r["ok"] is False], min_improvement=min_improvement,
                  min_test_games=MIN_TEST_GAMES if min_test_games is None else min_test_games,
                  challenger_mean=challenger, champion_mean=champion)


def record_decision_table(wh: Warehouse, decision: dict) -> None:
    """One row of ``model_decisions`` for ``decision`` (its columns from the table's declaration,
    ``pipeline.warehouse.tables.MODEL_DECISIONS``; the whole record as JSON in ``detail``)."""
    from pipeline.warehouse import db

    con = db.connect(wh)  # creates the table (pipeline.warehouse.tables.MODEL_DECISIONS)
    try:
        row = {n: decision.get(n) for n in tables.MODEL_DECISIONS.names if n not in ("decided_at", "detail")}
        row["detail"] = json.dumps(decision, default=str)
        cols = ", ".join(row)
        con.execute(f"insert into {DECISIONS_TABLE} (decided_at, {cols}) values (current_timestamp"
                    f"{', ?' * len(row)})", list(row.values()))
    finally:
        con.close()


def decide_and_record(wh: Warehouse, snapshot: str, challenger: str, champion: str | None, scores: dict,
                      min_improvement: float, flow_run_id: str | None, export_onnx: bool = True) -> dict:
    """The rule on ``scores`` (``score_challenger``): a challenger that wins is promoted (and
    exported to ONNX when ``export_onnx``; a failed export is recorded, the promotion stands); the
    decision record goes to the registry and ``model_decisions``, and is returned."""
    from pipeline.snapshot import open_snapshot
    from training.registry import Registry

    reg = Registry(wh)
    ch = scores.get("challenger", {}).get("mean_pc_ge3")
    cp = scores.get("champion", {}).get("mean_pc_ge3") if champion else None
    promote, why = decide_rule(ch, cp, min_improvement, scores.get("gain") if champion else None,
                               games=scores.get("test_games_scored", 0), never_worse=scores.get("never_worse"))
    onnx = None
    if promote:
        reg.promote(challenger, reason=f"retrain: {why}")
        if export_onnx:
            from training.export import export_registered

            try:
                onnx = export_registered(reg, challenger)
                onnx["path"] = reg.stored(onnx["path"])
            except Exception as exc:  # the promotion stands; the failed export is recorded
                onnx = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    decision = {"flow_run_id": flow_run_id, "snapshot_id": open_snapshot(snapshot).snapshot_id,
                "challenger": challenger, "champion_before": champion,
                "champion_after": challenger if promote else champion, "promoted": promote, "reason": why,
                "rule": RULE, "min_improvement": min_improvement, "challenger_mean_pc_ge3": ch,
                "champion_mean_pc_ge3": cp, "gain": scores.get("gain") if champion else None,
                "challenger_interval_pc_ge3": scores.get("challenger", {}).get("interval_pc_ge3"),
                "champion_interval_pc_ge3": scores.get("champion", {}).get("interval_pc_ge3") if champion else None,
                "bootstrap": scores.get("bootstrap"), "last_seen_mean_pc_ge3": scores["last_seen"]["mean_pc_ge3"],
                "kinematic_mean_pc_ge3": scores["kinematic"]["mean_pc_ge3"], "eval_id": scores["eval_id"],
                "test_games_scored": scores.get("test_games_scored"), "never_worse": scores.get("never_worse"),
                "report": scores["report"], "onnx": onnx}
    reg.record_decision(decision)
    record_decision_table(wh, decision)
    return decision


def decision_markdown(d: dict) -> str:
    """The decision as the retrain flow's artifact shows it (Markdown)."""
    f = lambda v: "-" if v is None else f"{v:.3f} m"  # noqa: E731
    ci = lambda i: "-" if not i else f"[{i['lo']:.3f}, {i['hi']:.3f}]"  # noqa: E731
    b = d.get("bootstrap") or {}
    return "\n".join([f"# retrain: {'PROMOTED' if d['promoted'] else 'kept champion'}", "",
                      f"{d['reason']} (rule: {d['rule']})", "",
                      f"intervals: {100 * b.get('confidence', 0.95):.0f} % over {d.get('test_games_scored', '-')} test games "
                      "(means: paired bootstrap; gain: t interval)",
                      "", "| | mean error pc>=3 | interval |", "|---|---|---|",
                      f"| challenger `{d['challenger']}` | {f(d['challenger_mean_pc_ge3'])} | {ci(d.get('challenger_interval_pc_ge3'))} |",
                      f"| champion `{d['champion_before']}` | {f(d['champion_mean_pc_ge3'])} | {ci(d.get('champion_interval_pc_ge3'))} |",
                      f"| last-seen | {f(d['last_seen_mean_pc_ge3'])} | |", f"| kinematic | {f(d['kinematic_mean_pc_ge3'])} | |",
                      "", f"snapshot `{d['snapshot_id']}`, eval `{d['eval_id']}`, report `{d['report']}`"])
