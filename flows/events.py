"""The project's own Prefect events, declared once: the flow that emits one and the deployment
trigger that reacts to it both import it from here.

``ss2d.ingest.completed``: an ingest run stored new or replaced games (never when it stored
none: an unchanged batch, or only quarantined files). Its resource is the batch
(``ss2d.batch.<batch_id>``); its payload holds the counts, the batch id and the warehouse root,
so that ``retrain`` runs on the warehouse the games went to (``flows.retrain.retrain_triggers``).
"""

from __future__ import annotations

INGEST_COMPLETED = "ss2d.ingest.completed"
#: resource id of a batch in an event: this prefix and the batch id
BATCH_RESOURCE = "ss2d.batch."


def ingest_completed(report: dict, warehouse_root: str):
    """Emit ``INGEST_COMPLETED`` for an ingest report (``pipeline.ingest.batch_report.build_report``) when its
    batch has new or replaced games; returns the event, or None when there were none (nothing
    emitted)."""
    from prefect.events import emit_event

    from pipeline.ingest.manifest import Status

    counts = report["counts"]
    new, replaced = int(counts.get(Status.INGESTED, 0)), int(counts.get(Status.REPLACED, 0))
    if new + replaced == 0:
        return None
    batch_id = report["batch_id"]
    return emit_event(event=INGEST_COMPLETED,
                      resource={"prefect.resource.id": BATCH_RESOURCE + batch_id, "prefect.resource.name": batch_id},
                      payload={"batch_id": batch_id, "ingested": new, "replaced": replaced,
                               "warehouse_root": str(warehouse_root), "flow_run_id": report.get("flow_run_id")})
