"""How a flow run ends on a user's mistake (``pipeline.errors.UsageError``: a parameter out of
range, a batch directory that does not exist, a warehouse with no games): a ``Failed`` state
whose message is the error's one line, returned from the flow function (Prefect 3: a flow that
returns a state it made ends in that state), so that the run's log, the UI and serve.log show
``Finished in state Failed('no games stored in W: ingest a batch first')``.

The state carries the error as its data: a caller that runs the flow directly (``ss2d ingest``)
gets the same ``UsageError`` raised, which the CLI prints as one line with exit code 2. Outside
a flow run (the plain function, ``flow.fn(...)``) the error is raised as it is.

Prefect 3's process runner (``prefect serve``) then raises a failed run's exception once more at
its top level and logs it with a traceback ("Engine execution exited with unexpected
exception", "Execution of flow run ... exited with unexpected exception"), for any failed run.
For a refusal that traceback says nothing the state's message does not, so ``QuietRefusals``
drops exactly those records: the ones whose exception is an error this module turned into a
state (marked ``REFUSED``); every other exception keeps its traceback.
"""

from __future__ import annotations

import logging

from pipeline.errors import UsageError

#: attribute set on an error turned into a ``Failed`` state
REFUSED = "_ss2d_refused"
#: the loggers Prefect's engine logs a failed run's exception to (flow_engine.run_flow's
#: ``error_logger`` is the run's ``prefect.flow_runs`` logger; handle_engine_signals' is ``prefect.engine``)
ENGINE_LOGGERS = ("prefect.flow_runs", "prefect.engine")


class QuietRefusals(logging.Filter):
    """Drops a record whose exception is a refusal (its one line is already the run's state)."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        return not getattr(exc, REFUSED, False)


def _install() -> None:
    for name in ENGINE_LOGGERS:
        logger = logging.getLogger(name)
        if not any(isinstance(f, QuietRefusals) for f in logger.filters):
            logger.addFilter(QuietRefusals())


_install()  # at import: the flow modules import this before Prefect runs them


def refused(exc: UsageError):
    """The final state of a flow run refused for ``exc`` (raises ``exc`` outside a flow run)."""
    from prefect.context import FlowRunContext
    from prefect.states import Failed

    if FlowRunContext.get() is None:
        raise exc
    setattr(exc, REFUSED, True)
    return Failed(message=str(exc), data=exc)
