"""The ``build-training`` flow: a warehouse -> one training snapshot (features + window index +
split manifest), through the build's one front door ``pipeline.snapshot.build.build_snapshot``.

The parameters are the flat form of ``pipeline.snapshot.spec.SnapshotSpec`` (``ss2d
build-training`` passes its options as them, and ``--no-flow`` calls the front door with the same
spec). Two coarse tasks: ``build`` (the whole snapshot in this process: the checks, among them
the ``sql/tests`` assertions on the build's connection, then DuckDB for the window mart and numpy
for the feature file) and ``publish`` (``publish_summary``: a markdown artifact with the games and windows per split,
the sizes and the times). A refused build (a bad parameter, no games, too few for the split's
floors, a lake that breaks the assertions) ends the run ``Failed`` with that one line
(``flows.refusals``).
"""

from __future__ import annotations

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact

from pipeline.paths import Warehouse
from pipeline.snapshot.spec import DEFAULTS, SnapshotSpec

SPLIT = DEFAULTS.split


@task(name="build-snapshot")
def build(wh: Warehouse, parameters: dict) -> dict:
    from pipeline.snapshot.build import build_snapshot

    return build_snapshot(wh, SnapshotSpec.from_parameters(**parameters)).summary()


@task(name="publish")
def publish_summary(summary: dict) -> None:
    lines = [f"# Training snapshot `{summary['snapshot_id']}`", "", f"`{summary['path']}`, {summary['n_rows']} rows", "",
             "| split | games | " + " | ".join(f"windows L={L}" for L in summary["windows"]) + " |",
             "|---|---|" + "---|" * len(summary["windows"])]
    for s, n in summary["games"].items():
        lines.append(f"| {s} | {n} | " + " | ".join(str(summary["windows"][L][s]) for L in summary["windows"]) + " |")
    lines += ["", "| file | bytes |", "|---|---|"] + [f"| {k} | {v} |" for k, v in sorted(summary["bytes"].items())]
    lines += ["", "seconds: " + ", ".join(f"{k} {v}" for k, v in summary["seconds"].items())]
    create_markdown_artifact("\n".join(lines), key="training-snapshot", description="training snapshot")


@flow(name="build-training", log_prints=True)
def build_training(warehouse_root: str | None = None, lookbacks: list[int] = list(DEFAULTS.lookbacks),
                   split_method: str | None = None, fractions: list[float] = list(SPLIT.fractions),
                   salt: str = SPLIT.salt, validation_batches: list[str] = [], test_batches: list[str] = [],
                   validation_games: list[str] = [], test_games: list[str] = [],
                   min_games: list[int] = list(SPLIT.min_games), unknown: str = DEFAULTS.unknown,
                   batches: list[str] | None = None, games: list[str] | None = None,
                   snapshot_id: str | None = None, row_targets: bool = DEFAULTS.row_targets,
                   check: bool = DEFAULTS.check) -> dict:
    """Materialize a training snapshot of the warehouse; returns its summary. The parameters
    after ``warehouse_root`` are ``SnapshotSpec.from_parameters``'s (``split_method`` None:
    hash, or batch / games when held-out lists are given)."""
    params = {k: v for k, v in locals().items() if k != "warehouse_root"}
    from flows.refusals import refused
    from pipeline.errors import UsageError
    from pipeline.snapshot.plan import preflight

    try:  # every check that only reads, before a task starts
        spec = SnapshotSpec.from_parameters(**params)
        wh = Warehouse.at(warehouse_root)
        preflight(wh, spec)
        summary = build(wh, spec.parameters())
    except UsageError as exc:
        return refused(exc)
    publish_summary(summary)
    get_run_logger().info("snapshot %s: %d rows, games %s, windows %s", summary["snapshot_id"], summary["n_rows"],
                          summary["games"], summary["windows"])
    return summary
