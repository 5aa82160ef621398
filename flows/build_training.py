"""The ``build-training`` flow: a warehouse -> one training snapshot (features + window index +
split manifest), see ``pipeline.snapshot_build``.

Three coarse tasks on the default runner, each a function of ``pipeline.warehouse`` or
``pipeline.snapshot_build`` (which ``ss2d build-training --no-flow`` calls the same way):
``check_warehouse`` (refresh the SQL layers, run the
``sql/tests`` assertions: a snapshot is not built over a lake that breaks them), ``build``
(the whole snapshot in this process: DuckDB for the window mart, numpy for the feature file) and
``publish`` (a markdown artifact with the games and windows per split, the sizes and the times).
"""

from __future__ import annotations

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact

from pipeline import warehouse as W
from pipeline.snapshot_build import build_snapshot
from pipeline.paths import Warehouse
from pipeline.snapshot_plan import DEFAULT_LOOKBACKS, check_batch_ids
from pipeline.splits import DEFAULT_FRACTIONS, DEFAULT_SALT, NO_MIN_GAMES, SplitSpec


@task(name="check-warehouse")
def check_warehouse(warehouse_root: str | None) -> list[dict]:
    return W.check_warehouse(warehouse_root)


@task(name="build-snapshot")
def build(warehouse_root: str | None, parameters: dict) -> dict:
    return build_snapshot(warehouse_root, **parameters).summary()


@task(name="publish")
def publish(summary: dict) -> None:
    lines = [f"# Training snapshot `{summary['snapshot_id']}`", "", f"`{summary['path']}`, {summary['n_rows']} rows", "",
             "| split | games | " + " | ".join(f"windows L={L}" for L in summary["windows"]) + " |",
             "|---|---|" + "---|" * len(summary["windows"])]
    for s, n in summary["games"].items():
        lines.append(f"| {s} | {n} | " + " | ".join(str(summary["windows"][L][s]) for L in summary["windows"]) + " |")
    lines += ["", "| file | bytes |", "|---|---|"] + [f"| {k} | {v} |" for k, v in sorted(summary["bytes"].items())]
    lines += ["", "seconds: " + ", ".join(f"{k} {v}" for k, v in summary["seconds"].items())]
    create_markdown_artifact("\n".join(lines), key="training-snapshot", description="training snapshot")


@flow(name="build-training", log_prints=True)
def build_training(warehouse_root: str | None = None, lookbacks: list[int] = list(DEFAULT_LOOKBACKS),
                   split_method: str = "hash", fractions: list[float] = list(DEFAULT_FRACTIONS),
                   salt: str = DEFAULT_SALT,
                   validation_batches: list[str] = [], test_batches: list[str] = [],
                   validation_games: list[str] = [], test_games: list[str] = [],
                   min_games: list[int] = list(NO_MIN_GAMES), unknown: str = "paper", batches: list[str] | None = None, games: list[str] | None = None,
                   snapshot_id: str | None = None, row_targets: bool = False, check: bool = True) -> dict:
    """Materialize a training snapshot of the warehouse; returns its summary. A warehouse with no
    games (of ``batches``), or too few for the split's floors (``min_games``), ends the run
    ``Failed`` with that one line (``flows.refusals``)."""
    from flows.refusals import refused
    from pipeline.errors import UsageError
    from pipeline.paths import Warehouse
    from pipeline.snapshot_plan import check_games_stored

    try:
        spec = SplitSpec(method=split_method, fractions=tuple(fractions), salt=salt,
                         validation_batches=tuple(validation_batches), test_batches=tuple(test_batches),
                         validation_games=tuple(validation_games), test_games=tuple(test_games),
                         min_games=tuple(min_games))
        check_games_stored(Warehouse.at(warehouse_root), batches, spec if games is None else None)
    except UsageError as exc:
        return refused(exc)
    log = get_run_logger()
    # an unknown batch id fails the run here, in one line, before the warehouse is touched
    check_batch_ids(Warehouse.at(warehouse_root), spec, batches)
    if check:
        check_warehouse(warehouse_root)
    summary = build(warehouse_root, {"lookbacks": tuple(lookbacks), "split": spec, "unknown": unknown,
                                     "batches": batches, "games": games, "snapshot_id": snapshot_id,
                                     "row_targets": row_targets})
    publish(summary)
    log.info("snapshot %s: %d rows, games %s, windows %s", summary["snapshot_id"], summary["n_rows"],
             summary["games"], summary["windows"])
    return summary
