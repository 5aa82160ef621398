"""The ``retrain`` flow: snapshot the ingested batches, train a challenger, score it on the frozen
test games beside the champion, promote it only if it is better, and record the decision.

Four coarse tasks: ``build_training_snapshot`` (``pipeline.snapshot_build``; the test games
are a pure function of the game ids, so they stay the same from one snapshot to the next),
``train_challenger`` (``training.train``), ``score`` (``training.evaluate``: challenger,
champion and both baselines on the same test windows; metrics into ``eval_metrics``, a report
into ``warehouse/reports/``) and ``decide`` (the rule below; the decision goes to the registry's
``decisions.jsonl``, the DuckDB table ``model_decisions`` and a Prefect artifact).

Rule: the challenger is promoted when there is no champion, or when the whole confidence
interval of its gain over the champion lies above ``min_improvement`` (a fraction; default 0).
The gain is ``1 - challenger / champion`` of the mean position error at pos_count >= 3 on the
test games, its interval a paired bootstrap over whole test games
(``training.evaluate.bootstrap``, 95 %): a challenger whose gain is inside the noise of which
games happen to be in the test split does not replace the champion. The decision record holds
both means with their intervals and the gain's.

Served as the deployment ``retrain/nightly`` in ``flows/deployments.py``: on a cron (nightly by
default), and on every ``ss2d.ingest.completed`` event (``flows.events``: an ingest stored new or
replaced games), with the event's warehouse (``retrain_triggers``). One run at a time: the
deployment's concurrency limit is 1 with ``CANCEL_NEW`` (``retrain_concurrency``), so a run that
would start while another is going is cancelled by the server, not queued; the games that
triggered it are in the next run's snapshot (the next ingest's, or the nightly one).
"""

from __future__ import annotations

import json
from pathlib import Path

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact

from pipeline import tables
from pipeline.paths import Warehouse
from training.evaluate import CONFIDENCE

DEFAULT_CRON = "0 2 * * *"  # nightly, 02:00
DECISIONS_TABLE = tables.MODEL_DECISIONS.name
#: a gain's lower bound must pass the bar by more than this (float noise of equal models' means)
GAIN_TOLERANCE = 1e-6
RULE = ("gain of the mean position error at pos_count >= 3 on the snapshot's test games (all opponents), "
        f"promoted when its {100 * CONFIDENCE:g} % paired-bootstrap interval over test games lies above min_improvement")


def retrain_triggers() -> list:
    """The deployment triggers of ``retrain``: an ingest that stored new or replaced games
    (``flows.events.INGEST_COMPLETED``, any batch) starts a run on that ingest's warehouse."""
    from prefect.events import DeploymentEventTrigger

    from flows.events import BATCH_RESOURCE, INGEST_COMPLETED

    return [DeploymentEventTrigger(name="retrain on new games", expect={INGEST_COMPLETED},
                                   match={"prefect.resource.id": BATCH_RESOURCE + "*"},
                                   parameters={"warehouse_root": "{{ event.payload.warehouse_root }}"})]


def retrain_concurrency():
    """At most one run of the deployment at a time; one that would start beside it is cancelled."""
    from prefect.client.schemas.objects import ConcurrencyLimitConfig, ConcurrencyLimitStrategy

    return ConcurrencyLimitConfig(limit=1, collision_strategy=ConcurrencyLimitStrategy.CANCEL_NEW)


@task(name="build_training_snapshot")
def build_training_snapshot(warehouse_root: str, batches: list[str] | None, lookbacks: list[int],
                            split: dict | None) -> str:
    from pipeline.snapshot_build import build_snapshot

    res = build_snapshot(warehouse_root, batches=batches, lookbacks=tuple(sorted(set(lookbacks))), split=split)
    return str(res.path)


@task(name="train_challenger")
def train_challenger(snapshot: str, warehouse_root: str, train_config: dict) -> str:
    from training.train import TrainConfig, train

    cfg = TrainConfig(snapshot=snapshot, warehouse=warehouse_root, progress=False, **train_config)
    return train(cfg).run_id


@task(name="score")
def score(snapshot: str, warehouse_root: str, challenger: str, champion: str | None) -> dict:
    from pipeline.snapshot import open_snapshot
    from training.evaluate import Method, bootstrap, evaluate_snapshot, store_metrics
    from training.registry import Registry
    from training.report import write_report

    wh = Warehouse.at(warehouse_root)
    reg = Registry(wh.root)
    methods = [Method("last_seen", "baseline"), Method("kinematic", "baseline")]
    names = {}
    for role, run_id in (("challenger", challenger), ("champion", champion)):
        if run_id is None:
            continue
        model, cfg = reg.load(run_id)
        names[role] = f"{role}:{cfg['model']}"
        methods.append(Method(names[role], "model", model, int(cfg["lookback"]), run_id))
    res = evaluate_snapshot(open_snapshot(snapshot), methods, split="test")
    store_metrics(res, wh.database)
    report = write_report(res, wh.reports / res.eval_id, title=f"retrain: challenger {challenger} vs champion {champion}")
    # relative to the root, like every path the warehouse stores (issue 17)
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
        if "champion" in names:
            out["gain"] = boot["gain"][(names["challenger"], names["champion"])].as_dict()
    out["last_seen"] = {"mean_pc_ge3": res.metric("last_seen")}
    out["kinematic"] = {"mean_pc_ge3": res.metric("kinematic")}
    for role in names:
        run_id = challenger if role == "challenger" else champion
        reg.write_metrics(run_id, {"evaluation": {"eval_id": res.eval_id, "snapshot_id": res.snapshot_id, **out[role]}})
    return out


def decide_rule(challenger: float | None, champion: float | None, min_improvement: float = 0.0,
                gain: dict | None = None) -> tuple[bool, str]:
    """(promote?, why) from the two mean errors at pos_count >= 3 and the interval of the
    challenger's gain over the champion (``{"value", "lo", "hi"}``, fractions)."""
    if champion is None:
        return True, "no champion yet"
    if challenger is None:
        return False, "challenger has no score at pos_count >= 3"
    if gain is None:  # no interval (e.g. no shared slots): the point estimate alone
        gain = {"value": 1.0 - challenger / champion, "lo": 1.0 - challenger / champion, "hi": 1.0 - challenger / champion}
    what = (f"challenger {challenger:.3f} m vs champion {champion:.3f} m: gain {100 * gain['value']:.1f} % "
            f"[{100 * gain['lo']:.1f}, {100 * gain['hi']:.1f}]")
    if gain["lo"] > min_improvement + GAIN_TOLERANCE:
        return True, f"{what} lies above {100 * min_improvement:g} %"
    return False, f"{what} does not lie above {100 * min_improvement:g} % (inside the noise or worse)"


def _record_decision_table(database: Path, decision: dict) -> None:
    from pipeline import db

    con = db.connect(database)  # creates the table (pipeline.tables.MODEL_DECISIONS)
    try:
        row = {n: decision.get(n) for n in tables.MODEL_DECISIONS.names if n not in ("decided_at", "detail")}
        row["detail"] = json.dumps(decision, default=str)
        cols = ", ".join(row)
        con.execute(f"insert into {DECISIONS_TABLE} (decided_at, {cols}) values (current_timestamp"
                    f"{', ?' * len(row)})", list(row.values()))
    finally:
        con.close()


@task(name="decide")
def decide(warehouse_root: str, snapshot: str, challenger: str, champion: str | None, scores: dict,
           min_improvement: float, flow_run_id: str | None, export_onnx: bool = True) -> dict:
    from pipeline.snapshot import open_snapshot
    from training.registry import Registry

    reg = Registry(warehouse_root)
    ch = scores.get("challenger", {}).get("mean_pc_ge3")
    cp = scores.get("champion", {}).get("mean_pc_ge3") if champion else None
    promote, why = decide_rule(ch, cp, min_improvement, scores.get("gain") if champion else None)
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
                "report": scores["report"], "onnx": onnx}
    reg.record_decision(decision)
    _record_decision_table(Warehouse.at(warehouse_root).database, decision)
    return decision


def _markdown(d: dict) -> str:
    f = lambda v: "-" if v is None else f"{v:.3f} m"  # noqa: E731
    ci = lambda i: "-" if not i else f"[{i['lo']:.3f}, {i['hi']:.3f}]"  # noqa: E731
    b = d.get("bootstrap") or {}
    return "\n".join([f"# retrain: {'PROMOTED' if d['promoted'] else 'kept champion'}", "",
                      f"{d['reason']} (rule: {d['rule']})", "",
                      f"intervals: {100 * b.get('confidence', 0.95):.0f} %, paired bootstrap over {b.get('games', '-')} test games",
                      "", "| | mean error pc>=3 | interval |", "|---|---|---|",
                      f"| challenger `{d['challenger']}` | {f(d['challenger_mean_pc_ge3'])} | {ci(d.get('challenger_interval_pc_ge3'))} |",
                      f"| champion `{d['champion_before']}` | {f(d['champion_mean_pc_ge3'])} | {ci(d.get('champion_interval_pc_ge3'))} |",
                      f"| last-seen | {f(d['last_seen_mean_pc_ge3'])} | |", f"| kinematic | {f(d['kinematic_mean_pc_ge3'])} | |",
                      "", f"snapshot `{d['snapshot_id']}`, eval `{d['eval_id']}`, report `{d['report']}`"])


@flow(name="retrain", log_prints=True)
def retrain(warehouse_root: str | None = None, batches: list[str] | None = None, model: str | None = None,
            lookback: int | None = None, target: str | None = None, epochs: int | None = None,
            max_minutes: float | None = 30.0,
            seed: int = 0, split: dict | None = None, min_improvement: float = 0.0,
            train_overrides: dict | None = None, snapshot: str | None = None, export_onnx: bool = True) -> dict:
    """Retrain and maybe promote.

    Parameters
    ----------
    warehouse_root : default ``$SS2D_WAREHOUSE`` or ``<repo>/warehouse``.
    batches : batch ids to snapshot (default every ingested batch).
    model, lookback, target, epochs, max_minutes, seed : the challenger's training config (None:
        ``TrainConfig``'s default, the benchmarked recipe); ``train_overrides`` sets any other
        ``TrainConfig`` field (``lr``, ``patience``, ...).
    split : a ``pipeline.splits.SplitSpec`` as a dict (default: hash of the game id, 80/10/10).
    min_improvement : the share by which the challenger's gain interval must lie above zero.
    snapshot : an existing snapshot directory instead of building one.
    export_onnx : export a promoted challenger to ONNX (checked against torch) beside its checkpoint.

    Returns the decision (also in ``decisions.jsonl`` and the table ``model_decisions``).
    """
    from prefect.runtime import flow_run as runtime_flow_run

    from pipeline import options
    from pipeline.paths import check_id
    from training.registry import Registry
    from training.config import TrainConfig

    given = {"model": model, "lookback": lookback, "target": target, "epochs": epochs}
    defaults = {k: TrainConfig.__dataclass_fields__[k].default for k in given}
    model, lookback, target, epochs = (given[k] if given[k] is not None else defaults[k] for k in given)
    # the parameters (a deployment's, typed by hand) are checked before any work
    options.LOOKBACK.check(lookback, label="lookback")
    options.COUNT.check(epochs, label="epochs")
    options.MINUTES.check_optional(max_minutes, label="max_minutes")
    options.SEED.check(seed, label="seed")
    options.FRACTION.check(min_improvement, label="min_improvement")
    for b in batches or ():
        check_id("batch id", b)
    logger = get_run_logger()
    root = str(Warehouse.at(warehouse_root).root.expanduser().resolve())
    reg = Registry(root)
    champ = (reg.champion() or {}).get("run_id")
    champ_lookback = reg.load(champ)[1]["lookback"] if champ else lookback
    snap = snapshot or build_training_snapshot(root, batches, [5, 10, 15, lookback, champ_lookback], split)
    logger.info("snapshot %s", snap)
    cfg = {"model": model, "lookback": lookback, "target": target, "epochs": epochs, "max_minutes": max_minutes,
           "seed": seed, **(train_overrides or {})}
    challenger = train_challenger(snap, root, cfg)
    logger.info("challenger %s trained; champion %s", challenger, champ)
    scores = score(snap, root, challenger, champ)
    decision = decide(root, snap, challenger, champ, scores, min_improvement,
                      str(runtime_flow_run.id) if runtime_flow_run.id else None, export_onnx)
    create_markdown_artifact(_markdown(decision), key="retrain-decision",
                             description="retrain: challenger vs champion")
    logger.info("%s: %s", "promoted" if decision["promoted"] else "kept champion", decision["reason"])
    return decision


if __name__ == "__main__":  # pragma: no cover
    print(json.dumps(retrain(), indent=2, default=str))
