"""The ``retrain`` flow: snapshot the ingested batches, train a challenger, score it on the frozen
test games beside the champion, promote it only if it is better, and record the decision.

Four coarse tasks: ``build_training_snapshot`` (``pipeline.snapshot.build.build_snapshot``, the
build's front door, so the ``sql/tests`` assertions refuse a broken lake here too; the test games
are a pure function of the game ids and the split, and a game only ever leaves the test split as
games arrive, never joins it from train: ``pipeline.snapshot.splits``),
``train_challenger`` (``training.train``), ``score`` (``training.challenge.score_challenger``:
challenger, champion and both baselines on the same test windows; metrics into ``eval_metrics``, a
report into ``warehouse/reports/``) and ``decide`` (``training.challenge.decide_and_record``: the
rule below; the decision goes to the registry's ``decisions.jsonl``, the DuckDB table
``model_decisions``), and the flow publishes it as a Prefect artifact.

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
served machine at night; or ``"wall"``; ``training.host.Budget``). ``train_challenger`` logs one line per epoch through the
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

from pipeline.errors import UsageError
from pipeline.paths import Warehouse
from training.promotion import RETRAIN_MIN_GAMES

DEFAULT_CRON = "0 2 * * *"  # nightly, 02:00
#: the challenger's budget: minutes on the clock below (a deployment parameter, ``max_minutes``)
DEFAULT_MAX_MINUTES = 30.0
#: "wall" (elapsed time) or "cpu" (the training process's CPU time): ``budget_clock``
#: (the CPU clock by default, so that a busy machine does not shrink a challenger's budget)
DEFAULT_BUDGET_CLOCK = "cpu"
#: environment variables of the served deployment's budget: (minutes, clock) of the cron and manual
#: runs, and of the triggered runs
BUDGET_ENV = ("SS2D_RETRAIN_MINUTES", "SS2D_RETRAIN_CLOCK")
TRIGGER_BUDGET_ENV = ("SS2D_RETRAIN_TRIGGER_MINUTES", "SS2D_RETRAIN_TRIGGER_CLOCK")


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
    """Challenger, champion and both baselines on the snapshot's test games
    (``training.challenge.score_challenger``)."""
    from training.challenge import score_challenger

    return score_challenger(snapshot, wh, challenger, champion,
                            log=get_run_logger().info)


@task(name="decide")
def decide(wh: Warehouse, snapshot: str, challenger: str, champion: str | None, scores: dict,
           min_improvement: float, flow_run_id: str | None, export_onnx: bool = True) -> dict:
    """The promotion rule, the promotion and the decision's record (``training.challenge.decide_and_record``)."""
    from training.challenge import decide_and_record

    return decide_and_record(wh, snapshot, challenger, champion, scores, min_improvement,
                             flow_run_id, export_onnx)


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
    from training.challenge import decision_markdown
    from training.config import TrainConfig
    from training.registry import Registry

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
        wh = wh.resolved()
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
    create_markdown_artifact(decision_markdown(decision), key="retrain-decision",
                             description="retrain: challenger vs champion")
    logger.info("%s: %s", "promoted" if decision["promoted"] else "kept champion", decision["reason"])
    logger.info("decision record: %s", json.dumps(decision, default=str, sort_keys=True))
    return decision


if __name__ == "__main__":  # pragma: no cover
    print(json.dumps(retrain(), indent=2, default=str))
