"""How a flow run ends on a user's mistake (``pipeline.errors.UsageError``: a parameter out of
range, a batch directory that does not exist, a warehouse with no games): a ``Failed`` state
whose message is the error's one line, returned from the flow function, so that Prefect's log
and the UI show ``Finished in state Failed('no games stored in W: ingest a batch first')``
without a traceback (Prefect 3: a flow that returns a state it made ends in that state).

The state carries the error as its data: a caller that runs the flow directly (``ss2d ingest``)
gets the same ``UsageError`` raised, which the CLI prints as one line with exit code 2. Outside
a flow run (the plain function, ``flow.fn(...)``) the error is raised as it is.
"""

from __future__ import annotations

from pipeline.errors import UsageError


def refused(exc: UsageError):
    """The final state of a flow run refused for ``exc`` (raises ``exc`` outside a flow run)."""
    from prefect.context import FlowRunContext
    from prefect.states import Failed

    if FlowRunContext.get() is None:
        raise exc
    return Failed(message=str(exc), data=exc)
