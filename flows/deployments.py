"""The deployments that ``flows/serve.py`` serves, listed explicitly in one place.

A new deployment is one factory in ``DEPLOYMENTS`` (the retrain flow adds its own here).
Users trigger them by name, e.g. ``prefect deployment run 'ingest/batch' --param batch_dir=DIR``.
"""

from __future__ import annotations


def ingest_deployment():
    """``ingest/batch``: ingest the batch directory given as ``batch_dir``."""
    from flows.ingest import ingest

    return ingest.to_deployment(
        name="batch",
        description="Ingest one AutoTest batch directory: Parquet lake, MCAP archive, quarantine, manifest.",
        tags=["ss2d", "ingest"],
    )


def retrain_deployment():
    """``retrain/nightly``: snapshot the ingested batches, train a challenger (the default recipe),
    promote it only if the interval of its gain over the champion on the frozen test games lies
    above ``min_improvement`` (cron from ``SS2D_RETRAIN_CRON``, default nightly; and when an
    ingest stores new or replaced games; one run at a time, see ``flows.retrain``). The
    challenger's budget is a parameter: ``max_minutes`` (default 30, or ``SS2D_RETRAIN_MINUTES``)
    on ``budget_clock`` (``wall``, or ``SS2D_RETRAIN_CLOCK``: ``cpu``); the triggered run takes
    ``SS2D_RETRAIN_TRIGGER_MINUTES`` / ``SS2D_RETRAIN_TRIGGER_CLOCK`` where they are set."""
    import os

    from flows.retrain import DEFAULT_CRON, budget_parameters, retrain, retrain_concurrency, retrain_triggers

    return retrain.to_deployment(
        name="nightly",
        description="Retrain: snapshot -> challenger -> compare with the champion -> promote or keep.",
        tags=["ss2d", "retrain"],
        parameters=budget_parameters(),  # the challenger's budget (visible and editable per run)
        cron=os.environ.get("SS2D_RETRAIN_CRON", DEFAULT_CRON),
        triggers=retrain_triggers(),
        concurrency_limit=retrain_concurrency(),
    )


#: factories of the served deployments, in the order ``serve`` lists them
DEPLOYMENTS = [
    ingest_deployment,
    retrain_deployment,
]


def all_deployments() -> list:
    return [make() for make in DEPLOYMENTS]
