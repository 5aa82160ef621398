"""The ``retrain`` flow: snapshot the ingested batches, train a challenger, score it on the frozen
test games beside the champion, promote it only if it is better, and record the decision.

Four coarse tasks: ``build_training_snapshot`` (``pipeline.snapshot.build.build_snapshot``, the
build's front door, so the ``sql/tests`` assertions refuse a broken lake here too; the test games
are a pure function of the game ids and the split, and a game only ever leaves the test split as
games arrive, never joins it from train: ``pipeline.snapshot.splits``),
``train_challenger`` (``training.train``), ``score`` (``training.evaluate``: challenger,
champion and both baselines on the same test windows; metrics into ``eval_metrics``, a report
into ``warehouse/reports/``) and ``decide`` (the rule below; the decision goes to the registry's
``decisions.jsonl``, the DuckDB table ``model_decisions`` and a Prefect artifact).

Split: the hash of the game id at 80/10/10, with floors of ``RETRAIN_MIN_GAMES`` (train,
validation, test: at least ``MIN_TEST_GAMES`` test games) topped up from the games ranked by
hash; a ``split`` parameter (or a given ``snapshot``) keeps those floors, it may raise them but
not lower them. A warehouse with too few games for them ends the run ``Failed`` with one line
before any work (``flows.refusals``), so the flow never decides on fewer test games than the rule
needs, the first promotion included.

Rule (``training.promotion``, tested by simulation in tests/test_promotion.py): the challenger
is promoted when there is no champion, or when (1) at least ``MIN_TEST_GAMES`` test games are
scored, (2) the whole 95 % interval of its gain over the champion lies above ``min_improvement``
(a fraction; default 0) and (3) in no pos_count bin it is worse than last-seen with evidence
(the interval of its mean error minus last-seen's lies wholly above 1 cm). The gain is
``1 - challenger / champion`` of the mean position error at pos_count >= 3 on the test games;
its interval a Student-t interval over whole test games (the errors of one game are
correlated). Anything else keeps the champion, and the decision record says which condition
failed: too few games, no interval, a gain inside the noise, or a worse bin.

The challenger's budget is ``max_minutes`` (default ``DEFAULT_MAX_MINUTES``) on ``budget_clock``
(``"cpu"``, the default: the process's CPU time, fair when other jobs share the cores, as on a
served machine at night; or ``"wall"``; ``training.train.Budget``). ``train_challenger`` logs one line per epoch through the
run's Prefect logger (``training.train.epoch_line``: epoch, train loss, validation error at
pos_count >= 3, elapsed, budget left; a progress line at least every minute inside a long
epoch), and the flow logs the decision record. A challenger whose training fails or is
cancelled is marked so in the registry (``training.registry``: never ``latest``, never a
candidate).

Served as the deployment ``retrain/nightly`` in ``flows/deployments.py``: on a cron (nightly by
default), and on every ``ss2d.ingest.completed`` event (``flows.events``: an ingest stored new or
replaced games), with the event's warehouse (``retrain_triggers``). The deployment's budget
defaults come from ``SS2D_RETRAIN_MINUTES`` / ``SS2D_RETRAIN_CLOCK`` (``budget_parameters``);
the triggered run may have its own, ``SS2D_RETRAIN_TRIGGER_MINUTES`` /
``SS2D_RETRAIN_TRIGGER_CLOCK`` (the trigger's run parameters; unset: the deployment's). One run at a time: the
deployment's concurrency limit is 1 with ``CANCEL_NEW`` (``retrain_concurrency``), so a run that
would start while another is going is cancelled by the server, not queued; the games that
triggered it are in the next run's snapshot (the next ingest's, or the nightly one).
"""

from __future__ import annotations

import json

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact

from pipeline.warehouse import tables
from pipeline.errors import UsageError
from pipeline.paths import Warehouse
from training.evaluate import CONFIDENCE
from training.promotion import MIN_TEST_GAMES, NEVER_WORSE_TOLERANCE_M, RETRAIN_MIN_GAMES

DEFAULT_CRON = "0 2 * * *"  # nightly, 02:00
#: the challenger's budget: minutes on the clock below (a deployment parameter, ``max_minutes``)
DEFAULT_MAX_MINUTES = 30.0
#: "wall" (elapsed time) or "cpu" (the training process's CPU time): ``budget_clock``
#: (issue 21: a challenger's budget is on the CPU clock, so a busy machine does not shrink it)
DEFAULT_BUDGET_CLOCK = "cpu"
#: environment variables of the served deployment's budget: (minutes, clock) of the cron and manual
#: runs, and of the triggered runs
BUDGET_ENV = ("SS2D_RETRAIN_MINUTES", "SS2D_RETRAIN_CLOCK")
TRIGGER_BUDGET_ENV = ("SS2D_RETRAIN_TRIGGER_MINUTES", "SS2D_RETRAIN_TRIGGER_CLOCK")
DECISIONS_TABLE = tables.MODEL_DECISIONS.name
RULE = (f"gain of the mean position error at pos_count >= 3 on the snapshot's test games (all opponents), "
        f"promoted when at least {MIN_TEST_GAMES} test games are scored, its {100 * CONFIDENCE:g} % t interval "
        f"over test games lies above min_improvement, and no pos_count bin is worse than last-seen by more than "
        f"{NEVER_WORSE_TOLERANCE_M:g} m with its whole interval")


def budget_parameters(max_minutes: float | str | None = None, budget_clock: str | None = None, *,
                      env: tuple[str, str] = BUDGET_ENV, defaults: bool = True) -> dict:
    """``{"max_minutes", "budget_clock"}`` run parameters: the arguments given, else the
    environment variables ``env``, else (``defaults``) ``DEFAULT_MAX_MINUTES`` /
    ``DEFAULT_BUDGET_CLOCK``; a value left unset is left out. Checked (a served deployment's
    bad setting fails at serve time, in one line)."""
    import os

    from pipeline import options
    from training.config import BUDGET_CLOCKS

    minutes = max_minutes if max_minutes is not None else os.environ.get(env[0]) or None
    clock = budget_clock if budget_clock is not None else os.environ.get(env[1]) or None
    out = {}
    if minutes is not None:
        try:
            out["max_minutes"] = options.MINUTES.check(float(minutes), label=env[0])
        except ValueError as exc:
            raise UsageError(f"{env[0]}={minutes!r}: {exc}") from None
    elif defaults:
        out["max_minutes"] = DEFAULT_MAX_MINUTES
    if clock is not None:
        if clock not in BUDGET_CLOCKS:
            raise UsageError(f"{env[1]}={clock!r}: the budget clock is one of {', '.join(BUDGET_CLOCKS)}")
        out["budget_clock"] = clock
    elif defaults:
        out["budget_clock"] = DEFAULT_BUDGET_CLOCK
    return out


def retrain_split(split: dict | None = None):
    """The retrain flow's ``SplitSpec``: ``split`` (a ``SplitSpec`` as a dict; default the hash
    at 80/10/10) with its floors raised to at least ``RETRAIN_MIN_GAMES``. A bad dict is a
    ``UsageError``."""
    from pipeline.snapshot.splits import SplitSpec

    try:
        spec = SplitSpec() if split is None else SplitSpec.from_dict(dict(split))
    except (TypeError, ValueError) as exc:
        raise UsageError(f"split {split!r}: {exc}", fix="pass a pipeline.snapshot.splits.SplitSpec as a dict") from None
    return spec.with_floors(RETRAIN_MIN_GAMES)


def check_snapshot_floors(snapshot: str, spec) -> None:
    """A given snapshot's splits hold at least ``spec``'s floors (else a one-line ``UsageError``)."""
    from pipeline.snapshot import open_snapshot
    from pipeline.snapshot.splits import SplitSpec, check_split_counts

    try:
        snap = open_snapshot(snapshot)
    except (OSError, ValueError, KeyError) as exc:
        raise UsageError(f"snapshot {snapshot}: cannot be read ({exc})", fix="pass a built snapshot's directory") from None
    built = snap.manifest.parameters.get("split")
    method = SplitSpec.from_dict(built) if built else SplitSpec(method="games")
    check_split_counts({g.game_id: g.split for g in snap.manifest.games}, method.with_floors(spec.min_games),
                       where=f"snapshot {snap.snapshot_id}")


def retrain_triggers(max_minutes: float | None = None, budget_clock: str | None = None) -> list:
    """The deployment triggers of ``retrain``: an ingest that stored new or replaced games
    (``flows.events.INGEST_COMPLETED``, any batch) starts a run on that ingest's warehouse, with
    its own budget where one is given (the arguments, else ``TRIGGER_BUDGET_ENV``; else the
    deployment's ``max_minutes`` / ``budget_clock``)."""
    from prefect.events import DeploymentEventTrigger

    from flows.events import BATCH_RESOURCE, INGEST_COMPLETED

    params = {"warehouse_root": "{{ event.payload.warehouse_root }}",
              **budget_parameters(max_minutes, budget_clock, env=TRIGGER_BUDGET_ENV, defaults=False)}
    return [DeploymentEventTrigger(name="retrain on new games", expect={INGEST_COMPLETED},
                                   match={"prefect.resource.id": BATCH_RESOURCE + "*"}, parameters=params)]


def retrain_concurrency():
    """At most one run of the deployment at a time; one that would start beside it is cancelled."""
    from prefect.client.schemas.objects import ConcurrencyLimitConfig, ConcurrencyLimitStrategy

    return ConcurrencyLimitConfig(limit=1, collision_strategy=ConcurrencyLimitStrategy.CANCEL_NEW)


@task(name="build_training_snapshot")
def build_training_snapshot(wh: Warehouse, parameters: dict) -> str:
    """The snapshot of ``pipeline.snapshot.spec.SnapshotSpec.from_parameters(**parameters)``,
    through the build's front door (the ``sql/tests`` assertions included); its directory."""
    from pipeline.snapshot.build import build_snapshot
    from pipeline.snapshot.spec import SnapshotSpec

    spec = SnapshotSpec.from_parameters(**parameters)
    logger = get_run_logger()
    logger.info("building the training snapshot of %s (batches %s, lookbacks %s)", wh.root,
                "all" if spec.batches is None else ", ".join(spec.batches), list(spec.lookbacks))
    res = build_snapshot(wh, spec)
    s = res.summary()
    logger.info("snapshot %s: %d rows, games %s, %.0f s", s["snapshot_id"], s["n_rows"], s["games"],
                s["seconds"].get("total", 0.0))
    return str(res.path)


@task(name="train_challenger")
def train_challenger(snapshot: str, wh: Warehouse, train_config: dict, flow_run_id: str | None = None) -> str:
    """Train the challenger, one log line per epoch (and a progress line at least once a minute)
    through the run's logger; its registry status says whether it finished, failed or was cancelled."""
    from training.train import TrainConfig, epoch_line, train

    logger = get_run_logger()
    cfg = TrainConfig(snapshot=snapshot, warehouse=str(wh.root), progress=False, **train_config)
    budget = "no budget" if cfg.max_minutes is None else f"{cfg.max_minutes:g} min on the {cfg.budget_clock} clock"
    logger.info("training challenger %s L=%d, at most %d epochs, %s", cfg.model, cfg.lookback, cfg.epochs, budget)
    res = train(cfg, on_epoch=lambda rec: logger.info("%s", epoch_line(rec)),
                run_info={"flow_run_id": flow_run_id} if flow_run_id else None)
    logger.info("challenger %s: %d epochs, stopped by %s, best epoch %d (validation error pc>=3 %s)", res.run_id,
                res.epochs_run, res.stopped, res.best_epoch,
                "-" if not res.best_val_metrics or res.best_val_metrics.get("pc_ge3") is None
                else f"{res.best_val_metrics['pc_ge3']:.3f} m")
    return res.run_id


@task(name="score")
def score(snapshot: str, wh: Warehouse, challenger: str, champion: str | None) -> dict:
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
    get_run_logger().info("scoring %s on the test games", ", ".join(m.name for m in methods))
    res = evaluate_snapshot(open_snapshot(snapshot), methods, split="test")
    store_metrics(res, wh)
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


def _record_decision_table(wh: Warehouse, decision: dict) -> None:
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


@task(name="decide")
def decide(wh: Warehouse, snapshot: str, challenger: str, champion: str | None, scores: dict,
           min_improvement: float, flow_run_id: str | None, export_onnx: bool = True) -> dict:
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
    _record_decision_table(wh, decision)
    return decision


def _markdown(d: dict) -> str:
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


@flow(name="retrain", log_prints=True)
def retrain(warehouse_root: str | None = None, batches: list[str] | None = None, model: str | None = None,
            lookback: int | None = None, target: str | None = None, epochs: int | None = None,
            max_minutes: float | None = DEFAULT_MAX_MINUTES, budget_clock: str = DEFAULT_BUDGET_CLOCK,
            seed: int = 0, split: dict | None = None, min_improvement: float = 0.0,
            train_overrides: dict | None = None, snapshot: str | None = None, export_onnx: bool = True) -> dict:
    """Retrain and maybe promote.

    Parameters
    ----------
    warehouse_root : default ``$SS2D_WAREHOUSE`` or ``<repo>/warehouse`` (served: the
        warehouse of ``ss2d server serve --warehouse``, the deployment's default).
    batches : batch ids to snapshot (default every ingested batch).
    model, lookback, target, epochs, seed : the challenger's training config (None:
        ``TrainConfig``'s default, the benchmarked recipe); ``train_overrides`` sets any other
        ``TrainConfig`` field (``lr``, ``patience``, ...).
    max_minutes : the challenger's training budget in minutes (default ``DEFAULT_MAX_MINUTES``,
        30; None: no budget, the epochs alone); checked between steps.
    budget_clock : the clock of the budget: ``"cpu"`` (default; the training process's CPU
        time) or ``"wall"``.
    split : a ``pipeline.snapshot.splits.SplitSpec`` as a dict (default: hash of the game id, 80/10/10),
        its ``min_games`` raised to ``RETRAIN_MIN_GAMES`` (``retrain_split``).
    min_improvement : the share by which the challenger's gain interval must lie above zero.
    snapshot : an existing snapshot directory instead of building one.
    export_onnx : export a promoted challenger to ONNX (checked against torch) beside its checkpoint.

    Returns the decision (also in ``decisions.jsonl`` and the table ``model_decisions``). A
    parameter out of range, a warehouse with no games (of ``batches``) to snapshot, or with too
    few for the split's floors (or a ``snapshot`` below them), ends the run ``Failed`` with that
    one line as its message (``flows.refusals``), before any work.
    """
    from prefect.runtime import flow_run as runtime_flow_run

    from flows.refusals import refused
    from pipeline import options
    from pipeline.paths import check_id
    from pipeline.snapshot.plan import preflight
    from pipeline.snapshot.spec import DEFAULT_LOOKBACKS, SnapshotSpec
    from training.registry import Registry
    from training.config import TrainConfig

    given = {"model": model, "lookback": lookback, "target": target, "epochs": epochs}
    defaults = {k: TrainConfig.__dataclass_fields__[k].default for k in given}
    model, lookback, target, epochs = (given[k] if given[k] is not None else defaults[k] for k in given)
    wh = Warehouse.at(warehouse_root)
    try:  # the parameters (a deployment's, typed by hand) are checked before any work
        options.LOOKBACK.check(lookback, label="lookback")
        options.COUNT.check(epochs, label="epochs")
        options.MINUTES.check_optional(max_minutes, label="max_minutes")
        from training.config import BUDGET_CLOCKS

        if budget_clock not in BUDGET_CLOCKS:
            raise UsageError(f"budget_clock must be one of {', '.join(BUDGET_CLOCKS)}, got {budget_clock!r}")
        options.SEED.check(seed, label="seed")
        options.FRACTION.check(min_improvement, label="min_improvement")
        for b in batches or ():
            check_id("batch id", b)
        wh = Warehouse(wh.check_root().root.expanduser().resolve())
        split_spec = retrain_split(split)
        if snapshot is None:
            spec = SnapshotSpec(batches=batches, split=split_spec)
            preflight(wh, spec)  # reads only: nothing is created where the warehouse has no games
            reg = Registry(wh)
            champ = (reg.champion() or {}).get("run_id")
            champ_lookback = reg.load(champ)[1]["lookback"] if champ else lookback
            spec = spec.replace(lookbacks=DEFAULT_LOOKBACKS + (lookback, champ_lookback))
            snapshot = build_training_snapshot(wh, spec.parameters())
        else:
            check_snapshot_floors(snapshot, split_spec)
    except UsageError as exc:  # one line in the run's final state, no traceback
        return refused(exc)
    logger = get_run_logger()
    snap = snapshot
    reg = Registry(wh)
    champ = (reg.champion() or {}).get("run_id")
    logger.info("snapshot %s", snap)
    cfg = {"model": model, "lookback": lookback, "target": target, "epochs": epochs, "max_minutes": max_minutes,
           "budget_clock": budget_clock, "seed": seed, **(train_overrides or {})}
    flow_run_id = str(runtime_flow_run.id) if runtime_flow_run.id else None
    challenger = train_challenger(snap, wh, cfg, flow_run_id)
    logger.info("challenger %s trained; champion %s", challenger, champ)
    scores = score(snap, wh, challenger, champ)
    decision = decide(wh, snap, challenger, champ, scores, min_improvement, flow_run_id, export_onnx)
    create_markdown_artifact(_markdown(decision), key="retrain-decision",
                             description="retrain: challenger vs champion")
    logger.info("%s: %s", "promoted" if decision["promoted"] else "kept champion", decision["reason"])
    logger.info("decision record: %s", json.dumps(decision, default=str, sort_keys=True))
    return decision


if __name__ == "__main__":  # pragma: no cover
    print(json.dumps(retrain(), indent=2, default=str))
