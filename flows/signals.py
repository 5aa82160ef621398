"""Ctrl-C and the processes a command starts.

A terminal's Ctrl-C sends SIGINT to every process of its foreground process group: to ``ss2d``
and to the helpers it started, Prefect's temporary API server and the Dask LocalCluster's
worker processes. Stopped by it, the server left the interrupted flow retrying its last state
updates for minutes, and each worker printed its own ``KeyboardInterrupt`` traceback. Helpers
started inside ``sigint_shielded()`` do not see Ctrl-C: only ``ss2d`` does, and it stops them as
it unwinds (SIGTERM to the server, the cluster's close), as it always did at exit. SIGTERM and
SIGKILL reach them as before.

Two mechanisms, since a helper may be started by another thread (the Dask nanny spawns its
worker from its event loop's thread) and may install its own handler (uvicorn does): SIGINT is
ignored (a disposition every thread shares, kept across exec, and left ignored by a starting
Python, so asyncio installs no handler either) and blocked in this thread (a mask kept across
exec whatever handler the program installs). A Ctrl-C inside the block is lost: the block is
only the helper's start, a few seconds.
"""

from __future__ import annotations

import contextlib
import signal
import threading


@contextlib.contextmanager
def sigint_shielded():
    """Processes started while the block runs never see SIGINT (see the module). Outside the
    main thread, or where the platform lacks signal masks, it does nothing."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        signal.signal(signal.SIGINT, handler if handler is not None else signal.SIG_DFL)
