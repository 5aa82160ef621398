"""The clients of a replay: the foxglove-sdk server logs each client it registers, unregisters
or drops in the handshake (its Python listener has no connect callback); ``ClientLog`` turns those
records into ``ClientEvent``s for every running ``pipeline.viewing.replay.Replay``."""

from __future__ import annotations

import logging
import re
import threading
from dataclasses import dataclass
from typing import Callable

#: the SDK's logger of the server's clients, and its lines: (pattern, ``ClientEvent.kind``)
SDK_SERVER_LOGGER = "foxglove.websocket.server"
SDK_CLIENT_LINES = ((re.compile(r"^Registered client (\S+)$"), "connected"),
                    (re.compile(r"^Unregistered client (\S+)$"), "left"),
                    (re.compile(r"^Dropping client (\S+?): (.+)$"), "refused"))


@dataclass(frozen=True)
class ClientEvent:
    """A client joined (``connected``), left (``left``) or was refused in the handshake
    (``refused``; ``detail``: the SDK's reason, e.g. ``handshake failed``: most often a client
    that offers only ``LEGACY_SUBPROTOCOL``). ``address``: the client's host:port."""

    kind: str
    address: str
    detail: str = ""


class ClientLog(logging.Handler):
    """The SDK's log records of clients, as ``ClientEvent``s to every registered listener; its
    other records of level WARNING and above as ``ClientEvent("sdk", "", message)``. Installed
    once per process (``ClientLog.install``) on the ``foxglove`` logger, which then no longer
    propagates to the root logger (so the SDK prints nothing by itself)."""

    _installed: "ClientLog | None" = None
    _lock = threading.Lock()

    def __init__(self) -> None:
        super().__init__(level=logging.INFO)
        self.listeners: list[Callable[[ClientEvent], None]] = []

    @classmethod
    def install(cls) -> "ClientLog":
        with cls._lock:
            if cls._installed is None:
                import foxglove

                handler = cls()
                logger = logging.getLogger("foxglove")
                logger.addHandler(handler)
                logger.propagate = False
                if logger.level == logging.NOTSET or logger.level > logging.INFO:
                    logger.setLevel(logging.INFO)
                # the SDK logs through Python's logging once enabled; its first call also runs
                # logging.basicConfig unless the root logger has a handler: give it one meanwhile
                # (FOXGLOVE_LOG_LEVEL above INFO would silence the client lines)
                root, guard = logging.getLogger(), logging.NullHandler()
                root.addHandler(guard)
                try:
                    foxglove.set_log_level("INFO")
                finally:
                    root.removeHandler(guard)
                cls._installed = handler
            return cls._installed

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = record.getMessage()
        except Exception:  # noqa: BLE001 - a record that cannot be formatted is not ours to report
            return
        event = None
        if record.name == SDK_SERVER_LOGGER:
            for rx, kind in SDK_CLIENT_LINES:
                m = rx.match(msg)
                if m:
                    event = ClientEvent(kind, m.group(1), m.group(2) if kind == "refused" else "")
                    break
        if event is None and record.levelno >= logging.WARNING:
            event = ClientEvent("sdk", "", msg)
        if event is not None:
            for listener in list(self.listeners):
                listener(event)
