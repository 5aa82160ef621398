"""The deployments that ``flows/serving.py`` serves, listed explicitly in one place.

A new deployment is one factory in ``DEPLOYMENTS`` (the retrain flow adds its own here). Each
factory takes the served warehouse (``ss2d server serve --warehouse W``; ``flows.serving`` passes
it, resolved) and makes it the deployment's default ``warehouse_root``: the cron's runs, a
manual ``prefect deployment run 'ingest/batch' --param batch_dir=DIR`` and a triggered run all
use W unless a run names another (the trigger passes its event's warehouse).
"""

from __future__ import annotations

#: the parameter of every served flow that names the warehouse
WAREHOUSE_PARAMETER = "warehouse_root"


def warehouse_parameters(warehouse_root: str | None) -> dict:
    """The deployment parameters that bind a served deployment to its warehouse (none when
    ``warehouse_root`` is None: the flow then resolves ``$SS2D_WAREHOUSE`` or ``<repo>/warehouse``
    when it runs)."""
    return {} if warehouse_root is None else {WAREHOUSE_PARAMETER: str(warehouse_root)}


def ingest_deployment(warehouse_root: str | None = None):
    """``ingest/batch``: ingest the batch directory given as ``batch_dir``."""
    from flows.ingest import ingest

    return ingest.to_deployment(
        name="batch",
        description="Ingest one AutoTest batch directory: Parquet lake, MCAP archive, quarantine, manifest.",
        tags=["ss2d", "ingest"],
        parameters=warehouse_parameters(warehouse_root),
    )


def retrain_deployment(warehouse_root: str | None = None):
    """``retrain/nightly``: snapshot the ingested batches, train a challenger (the default recipe),
    promote it only if the interval of its gain over the champion on the frozen test games lies
    above ``min_improvement`` (cron from ``SS2D_RETRAIN_CRON``, default nightly; and when an
    ingest stores new or replaced games; one run at a time, see ``flows.retrain``). The
    challenger's budget is a parameter: ``max_minutes`` (default 30, or ``SS2D_RETRAIN_MINUTES``)
    on ``budget_clock`` (``cpu``, or ``SS2D_RETRAIN_CLOCK``: ``wall``); the triggered run takes
    ``SS2D_RETRAIN_TRIGGER_MINUTES`` / ``SS2D_RETRAIN_TRIGGER_CLOCK`` where they are set."""
    import os

    from flows.retrain import DEFAULT_CRON, budget_parameters, retrain, retrain_concurrency, retrain_triggers

    return retrain.to_deployment(
        name="nightly",
        description="Retrain: snapshot -> challenger -> compare with the champion -> promote or keep.",
        tags=["ss2d", "retrain"],
        # the warehouse and the challenger's budget (visible and editable per run)
        parameters={**warehouse_parameters(warehouse_root), **budget_parameters()},
        cron=os.environ.get("SS2D_RETRAIN_CRON", DEFAULT_CRON),
        triggers=retrain_triggers(),
        concurrency_limit=retrain_concurrency(),
    )


#: factories of the served deployments, in the order ``serve`` lists them
DEPLOYMENTS = [
    ingest_deployment,
    retrain_deployment,
]


def all_deployments(warehouse_root: str | None = None) -> list:
    """Every served deployment, bound to ``warehouse_root`` (see ``warehouse_parameters``)."""
    return [make(warehouse_root) for make in DEPLOYMENTS]
