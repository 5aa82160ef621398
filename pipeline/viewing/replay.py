"""Live replay: a game's MCAP archive (and a model's predictions of it) served over the Foxglove
WebSocket protocol, messages published at their log times scaled by a speed factor.

Foxglove connects to ``ws://127.0.0.1:8765`` (Open connection -> Foxglove WebSocket, or the
server's own link, ``Replay.app_url``) and shows the topics as they arrive, as if the game were
being played now. The server is the maintained ``foxglove-sdk`` (``foxglove.start_server``) on a
private ``foxglove.Context``, so two replays in one process do not share channels. It speaks the
WebSocket subprotocol ``SUBPROTOCOL`` (``foxglove.sdk.v1``) only: a client that offers only the
classic ``foxglove.websocket.v1`` (older Foxglove Studio and Lichtblick releases) is refused with
HTTP 400 in the handshake (no release of foxglove-sdk speaks both; the classic server,
``foxglove-websocket``, speaks only the old one and is deprecated for foxglove-sdk).

Clients joining and leaving: the SDK's Python listener has no connect callback, and its server
logs each client it registers, unregisters or drops in the handshake (logger
``foxglove.websocket.server``); ``ClientLog`` (``pipeline.viewing.replay_clients``) turns those records into ``ClientEvent``s for every
running ``Replay`` (``Replay.clients``, and ``on_client``).

The files are read with the ``mcap`` library and the schemas stored in them; messages pass
through undecoded (the bytes of the file are the bytes on the wire), one channel per topic,
with the file's schema name, encoding and data. Several files (the archive, then the
predictions) are merged by log time; at equal log times the earlier file's message goes first.
A topic that an earlier file already serves is skipped in a later one (``Replay.skipped``).

Over 400 lines on purpose: the files' merge, the pacing loop, its statistics and the server's
life are one story (``Replay``), read in the order a replay runs.

Pacing: message ``i`` is due at ``start + (log_time_i - log_time_0) / speed`` on a monotonic
clock; the loop sleeps until a message is due and never when it is late (a late message goes
out at once, and the lag is counted, so a slow stretch does not shift what follows).

Examples
--------
>>> SPEED.check(2)
2.0
>>> pace_due(10.0, 1_000_000_000, 2.0)  # one second of log time at 2x: due half a second later
10.5
"""

from __future__ import annotations

import heapq
import threading
import time
from contextlib import ExitStack, closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

from pipeline.errors import UsageError
from pipeline.options import SPEED
from pipeline.viewing.replay_clients import ClientEvent, ClientLog
from pipeline.paths import Warehouse

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
#: playback speed (``options.SPEED``): a factor of the log's own pace (10 = ten times faster than the game)
DEFAULT_SPEED = 1.0
#: the name the server gives itself to clients
SERVER_NAME = "ss2d replay"
#: a message this far behind its due time counts as late (s): one cycle of the game at 10x
LATE_AFTER_S = 0.010
#: after the first subscription, time for the client's other subscriptions to arrive (s)
SETTLE_S = 0.5
#: the WebSocket subprotocol foxglove-sdk's server speaks; the classic protocol's name, which it refuses
SUBPROTOCOL = "foxglove.sdk.v1"
LEGACY_SUBPROTOCOL = "foxglove.websocket.v1"
#: the Foxglove app's address for a WebSocket data source (used when the SDK gives no ``app_url``)
APP_URL = "https://app.foxglove.dev"
def app_url(ws_url: str) -> str:
    """The Foxglove app's link that opens ``ws_url`` as a Foxglove WebSocket data source, as
    foxglove-sdk writes it (``WebSocketServer.app_url``).

    >>> app_url("ws://127.0.0.1:8765")
    'https://app.foxglove.dev?ds=foxglove-websocket&ds.url=ws%3A%2F%2F127.0.0.1%3A8765'
    """
    from urllib.parse import urlencode

    return f"{APP_URL}?{urlencode({'ds': 'foxglove-websocket', 'ds.url': ws_url})}"


def pace_due(start: float, offset_ns: int, speed: float) -> float:
    """Monotonic-clock time (s) at which a message ``offset_ns`` after the first one is due."""
    return start + offset_ns / 1e9 / speed


@dataclass
class ReplayStats:
    """What one replay served: counts per topic, log-time span, wall time and lag."""

    speed: float
    messages: dict[str, int] = field(default_factory=dict)
    #: distinct log times served (one per cycle in an archive)
    cycles: int = 0
    #: log time of the first and last message served (ns)
    first_log_time: int | None = None
    last_log_time: int | None = None
    wall_s: float = 0.0
    #: how late messages went out behind their due time (s): the largest, and the sum
    max_lag_s: float = 0.0
    total_lag_s: float = 0.0
    #: messages that went out more than ``late_after_s`` behind their due time
    late: int = 0
    late_after_s: float = 0.0
    #: passes through the files (``loop``)
    passes: int = 0
    stopped: bool = False
    #: clients that connected while it served
    clients: int = 0

    @property
    def total(self) -> int:
        return sum(self.messages.values())

    @property
    def log_span_s(self) -> float:
        if self.first_log_time is None:
            return 0.0
        return (self.last_log_time - self.first_log_time) / 1e9

    @property
    def mean_lag_s(self) -> float:
        return self.total_lag_s / self.total if self.total else 0.0

    def as_dict(self) -> dict:
        return {"speed": self.speed, "messages": dict(self.messages), "total": self.total, "cycles": self.cycles,
                "log_span_s": self.log_span_s, "wall_s": self.wall_s, "max_lag_s": self.max_lag_s,
                "mean_lag_s": self.mean_lag_s, "late": self.late, "late_after_s": self.late_after_s,
                "passes": self.passes, "stopped": self.stopped, "clients": self.clients}


def check_files(paths: list[str | Path]) -> list[Path]:
    """The files as paths, each an existing MCAP file with a summary, else a ``UsageError``."""
    from mcap.reader import make_reader

    out = []
    for p in paths:
        path = Path(p).expanduser()
        if not path.is_file():
            raise UsageError(f"{path} {'is not a file' if path.exists() else 'does not exist'}")
        try:
            with open(path, "rb") as f:
                summary = make_reader(f).get_summary()
        except Exception as exc:  # noqa: BLE001 - whatever the reader says: not a readable MCAP
            raise UsageError(f"{path} is not a readable MCAP file ({type(exc).__name__}: {exc})") from None
        if summary is None:
            raise UsageError(f"{path} has no MCAP summary section", fix="write it again with the project's writer")
        out.append(path)
    return out


def game_files(game: str, *, model: str | None = None, wh: Warehouse | None = None) -> list[Path]:
    """The files to replay for ``game``: its archive (``Warehouse.archive_file``, the batch from
    the manifest), then, with ``model``, that model's predictions of it
    (``Warehouse.predictions_file``). ``game`` may also be the path of an ``.mcap`` file (then
    without ``model``; a game id needs ``wh``). Anything missing is a ``UsageError`` naming it and the fix."""
    from pipeline.warehouse import db
    from pipeline.ingest import manifest
    from pipeline.paths import check_id

    path = Path(game).expanduser()
    if game.endswith(".mcap") or path.is_file():
        if model is not None:
            raise UsageError(f"--model needs a game id, not a file ({game})",
                             fix="give the game's id (ss2d inspect FILE prints it)")
        return check_files([path])
    if wh is None:
        raise ValueError(f"game {game!r} is a game id: its warehouse is needed (wh=)")
    con = db.connect(wh, read_only=True, copy_when_busy=True)
    try:
        rows = manifest.stored_game(con, game)
    finally:
        con.close()
    if not rows:
        raise UsageError(f"no game {game!r} in the warehouse {wh.root}",
                         fix="give a game id of an ingested file (ss2d inspect FILE prints it), or an .mcap path")
    if len(rows) > 1:
        raise UsageError(f"game {game} is stored in {len(rows)} batches ({', '.join(r['batch_id'] for r in rows)})",
                         fix="replay one of its archives by path: " + str(wh.archive_file(rows[0]["batch_id"], game)))
    batch_id = rows[0]["batch_id"]
    archive = wh.archive_file(batch_id, game)
    if not rows[0]["mcap_path"] or not archive.is_file():
        raise UsageError(f"game {game} of batch {batch_id} has no archive ({archive})",
                         fix="ingest the batch again with its MCAP archive (without --no-mcap)")
    files = [archive]
    if model is not None:
        check_id("model id", model)
        predictions = wh.predictions_file(model, batch_id, game)
        if not predictions.is_file():
            raise UsageError(f"no predictions of model {model} for game {game} ({predictions})",
                             fix=f"write them first (ss2d predict --model {model} --game {game}), or replay without --model")
        files.append(predictions)
    return check_files(files)


class Replay:
    """The files' channels on a Foxglove WebSocket server; ``run`` publishes the messages.

    Use as a context manager (the server stops at exit)::

        with Replay([archive], port=8765, speed=2) as r:
            r.run(stop=threading.Event())
    """

    def __init__(self, paths: list[str | Path], *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 speed: float = DEFAULT_SPEED, backlog: int | None = None,
                 on_client: Callable[[ClientEvent], None] | None = None):
        self.speed = SPEED.check(speed, label="speed")
        self.paths = check_files(paths)
        self.host, self.requested_port, self.backlog = host, port, backlog
        self.server = None
        self.context = None
        #: channel per (file index, MCAP channel id); None where the topic is skipped
        self.channels: dict[tuple[int, int], object] = {}
        self.topics: list[str] = []
        #: ``(file, topic)`` of the channels a file before it already serves
        self.skipped: list[tuple[str, str]] = []
        #: ids of the channels some client subscribes to (set by the server's listener thread)
        self._subscribed: set[int] = set()
        self._lock = threading.Lock()
        self._changed = threading.Event()
        #: clients that connected, left or were refused while the server ran (``ClientLog``;
        #: with two replays in one process, each also hears the other's clients)
        self.clients: list[ClientEvent] = []
        self.on_client = on_client
        self._client_log: ClientLog | None = None

    # -- server ------------------------------------------------------------------------------
    def __enter__(self) -> "Replay":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> "Replay":
        import foxglove
        from foxglove.websocket import Capability, ServerListener

        self.context = foxglove.Context()
        self._make_channels()
        replay = self
        self._client_log = ClientLog.install()
        self._client_log.listeners.append(self._client_event)

        class _Listener(ServerListener):  # subscriptions: what ``wait_for_subscriber`` waits for
            def on_subscribe(self, client, channel) -> None:
                with replay._lock:
                    replay._subscribed.add(channel.id)
                replay._changed.set()

            def on_unsubscribe(self, client, channel) -> None:
                with replay._lock:
                    replay._subscribed.discard(channel.id)

        try:
            self.server = foxglove.start_server(
                name=SERVER_NAME, host=self.host, port=self.requested_port, context=self.context,
                capabilities=[Capability.Time], server_listener=_Listener(),
                message_backlog_size=self.backlog)
        except RuntimeError as exc:  # FoxgloveError: Failed to bind port: Address already in use
            self._stop_listening()
            why = str(exc).split(": ", 1)[-1]
            raise UsageError(f"cannot serve on {self.host}:{self.requested_port} ({why})",
                             fix="pass another --port, or stop what listens there") from None
        return self

    @property
    def port(self) -> int:
        return self.server.port if self.server is not None else self.requested_port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    @property
    def app_url(self) -> str:
        """The link that opens this server in the Foxglove app (the SDK's, else ``app_url``)."""
        url = self.server.app_url() if self.server is not None else None
        return url or app_url(self.url)

    @property
    def connected(self) -> int:
        """Clients connected now."""
        with self._lock:
            joined = sum(e.kind == "connected" for e in self.clients)
            return joined - sum(e.kind == "left" for e in self.clients)

    def _client_event(self, event: ClientEvent) -> None:
        if event.kind != "sdk":
            with self._lock:
                self.clients.append(event)
        if self.on_client is not None:
            self.on_client(event)

    def _stop_listening(self) -> None:
        if self._client_log is not None:
            try:
                self._client_log.listeners.remove(self._client_event)
            except ValueError:
                pass
            self._client_log = None

    def close(self) -> None:
        if self.server is not None:
            self.server.stop()  # unregisters the clients still connected: their "left" events
            self.server = None
        self._stop_listening()
        for ch in self.channels.values():
            if ch is not None:
                ch.close()
        self.channels.clear()

    def _make_channels(self) -> None:
        import foxglove
        from mcap.reader import make_reader

        served: set[str] = set()
        for i, path in enumerate(self.paths):
            with open(path, "rb") as f:
                summary = make_reader(f).get_summary()
            for cid, ch in sorted(summary.channels.items()):
                if ch.topic in served:
                    self.skipped.append((str(path), ch.topic))
                    self.channels[(i, cid)] = None
                    continue
                sch = summary.schemas.get(ch.schema_id)
                schema = foxglove.Schema(name=sch.name, encoding=sch.encoding, data=sch.data) if sch else None
                self.channels[(i, cid)] = foxglove.Channel(ch.topic, schema=schema, context=self.context,
                                                           message_encoding=ch.message_encoding,
                                                           metadata=dict(ch.metadata) or None)
                served.add(ch.topic)
                self.topics.append(ch.topic)

    # -- messages ----------------------------------------------------------------------------
    def messages(self) -> Iterator[tuple[int, int, int, bytes]]:
        """``(log_time, file index, channel id, data)`` of every message of the files, merged by
        log time (ties: file order, then each file's own order)."""
        from mcap.reader import make_reader

        with ExitStack() as stack:
            def one(i: int, path: Path):
                f = stack.enter_context(open(path, "rb"))
                for _schema, ch, m in make_reader(f).iter_messages(log_time_order=True):
                    yield m.log_time, i, ch.id, m.data

            yield from heapq.merge(*(one(i, p) for i, p in enumerate(self.paths)), key=lambda m: (m[0], m[1]))

    def wait_for_subscriber(self, timeout: float | None = None, stop: threading.Event | None = None, *,
                            every_channel: bool = False) -> bool:
        """Until a client subscribes to a channel (to every served channel with ``every_channel``):
        True; False when ``timeout`` passes or ``stop`` is set first."""
        wanted = {ch.id() for ch in self.channels.values() if ch is not None}
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            with self._lock:
                have = set(self._subscribed)
            if (wanted <= have) if every_channel else bool(have):
                return True
            if stop is not None and stop.is_set():
                return False
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return False
            self._changed.clear()
            self._changed.wait(0.1 if left is None else min(0.1, left))

    def run(self, *, stop: threading.Event | None = None, loop: bool = False,
            clock: Callable[[], float] = time.monotonic, late_after_s: float = LATE_AFTER_S,
            on_pass: Callable[[int], None] | None = None) -> ReplayStats:
        """Publish every message at its due time; again from the start with ``loop`` (the clients
        are told to reset: a new session), until the end or ``stop`` is set.

        ``late_after_s``: a message later than this behind its due time counts in
        ``ReplayStats.late``.
        """
        if self.server is None:
            raise RuntimeError("Replay.run before start()")
        stop = stop or threading.Event()
        stats = ReplayStats(speed=self.speed, late_after_s=late_after_s)
        stats.messages = {t: 0 for t in self.topics}
        server, channels, speed = self.server, self.channels, self.speed
        t_begin = clock()
        while not stop.is_set():
            if stats.passes:
                server.clear_session()
            stats.passes += 1
            if on_pass is not None:
                on_pass(stats.passes)
            start, first, last_time = None, None, None
            with closing(self.messages()) as messages:  # its files, also when stopped before the end
                for log_time, i, cid, data in messages:
                    ch = channels[(i, cid)]
                    if ch is None:
                        continue
                    if start is None:
                        start, first = clock(), log_time
                    due = pace_due(start, log_time - first, speed)
                    now = clock()
                    if stop.wait(due - now) if due > now else stop.is_set():
                        break
                    lag = clock() - due
                    if lag > 0:
                        stats.total_lag_s += lag
                        stats.max_lag_s = max(stats.max_lag_s, lag)
                        if lag > stats.late_after_s:
                            stats.late += 1
                    if log_time != last_time:
                        server.broadcast_time(log_time)
                        stats.cycles += 1
                        last_time = log_time
                    ch.log(data, log_time=log_time)
                    stats.messages[ch.topic()] += 1
                    if stats.first_log_time is None:
                        stats.first_log_time = log_time
                    stats.last_log_time = log_time
            if not loop:
                break
        stats.stopped = stop.is_set()
        stats.wall_s = clock() - t_begin
        with self._lock:
            stats.clients = sum(e.kind == "connected" for e in self.clients)
        return stats


def serve(paths: list[str | Path], *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
          speed: float = DEFAULT_SPEED, loop: bool = False, stop: threading.Event | None = None,
          wait_for_subscriber: bool = False, backlog: int | None = None,
          on_ready: Callable[[Replay], None] | None = None,
          on_client: Callable[[ClientEvent], None] | None = None) -> ReplayStats:
    """Serve ``paths`` until the end (or forever with ``loop``) or until ``stop`` is set.

    ``on_ready(replay)`` is called once the server listens (``replay.url``, ``replay.port``,
    ``replay.app_url``); ``on_client(event)`` for each client that connects, leaves or is refused
    (``ClientEvent``); with ``wait_for_subscriber`` playback begins ``SETTLE_S`` after a client
    first subscribes.
    """
    stop = stop or threading.Event()
    with Replay(paths, host=host, port=port, speed=speed, backlog=backlog, on_client=on_client) as replay:
        if on_ready is not None:
            on_ready(replay)
        if wait_for_subscriber and not (replay.wait_for_subscriber(stop=stop) and not stop.wait(SETTLE_S)):
            return ReplayStats(speed=replay.speed, stopped=True,
                               clients=sum(e.kind == "connected" for e in replay.clients))
        return replay.run(stop=stop, loop=loop)
