"""``ss2d replay GAME [--model M] [--speed 2] [--port 8765] [--loop] [--wait]``: serve a game's
archive (and a model's predictions of it) over the Foxglove WebSocket protocol on 127.0.0.1
(``pipeline.viewing.replay``); connect Foxglove to the ``ws://`` address it prints, or open the app link it
prints beside it. Each client that connects, leaves or is refused (a viewer that offers only the
classic ``foxglove.websocket.v1`` subprotocol) gets a line on stderr.

GAME is a game id (its batch from the manifest) or the path of an ``.mcap`` file; ``--model``
takes what ``ss2d predict`` takes (a run id, a unique prefix, ``champion``, ``latest``). Ctrl-C
(SIGINT) or SIGTERM stops the server: one line, exit 0. An unknown game, a model without
predictions of it, a port in use or a bad speed: one line, exit 2.
"""

from __future__ import annotations

import signal
import sys
import threading


def run(args) -> int:
    from pipeline.paths import Warehouse
    from pipeline.viewing import replay

    wh = Warehouse.at(args.warehouse)
    model = None
    if args.model is not None:  # a run id, a unique prefix, champion or latest, as ss2d predict takes
        from training.registry import Registry

        model = Registry(wh).resolve(args.model)
    files = replay.game_files(args.game, model=model, wh=wh)
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}

    current: list[replay.Replay] = []

    def ready(r: replay.Replay) -> None:
        current.append(r)
        skipped = "".join(f"; {topic} of {f} skipped (served from the first file)" for f, topic in r.skipped)
        print(f"ss2d replay: serving {', '.join(str(f) for f in files)} on {r.url} at {r.speed:g}x "
              f"({len(r.topics)} topics{', looping' if args.loop else ''}"
              f"{', waiting for a client' if args.wait else ''}){skipped}; Ctrl-C stops", file=sys.stderr, flush=True)
        print(f"ss2d replay: open in Foxglove: {r.app_url} (or Open connection -> Foxglove WebSocket -> {r.url}; "
              f"subprotocol {replay.SUBPROTOCOL})", file=sys.stderr, flush=True)

    def client(event: replay.ClientEvent) -> None:
        print(client_line(event, current[0].connected if current else None), file=sys.stderr, flush=True)

    try:
        stats = replay.serve(files, host=replay.DEFAULT_HOST, port=args.port, speed=args.speed, loop=args.loop,
                             stop=stop, wait_for_subscriber=args.wait, on_ready=ready, on_client=client)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    how = "stopped" if stats.stopped else "done"
    print(f"ss2d replay: {how}, server closed: {stats.total} messages, {stats.cycles} cycles in {stats.wall_s:.1f} s "
          f"(largest lag {1000 * stats.max_lag_s:.0f} ms), {stats.clients} client{'s' if stats.clients != 1 else ''}",
          file=sys.stderr)
    return 0


def client_line(event, connected: int | None) -> str:
    """The line printed for a client that connects, leaves or is refused (``replay.ClientEvent``)."""
    from pipeline.viewing import replay

    now = "" if connected is None else f" ({connected} connected)"
    if event.kind == "connected":
        return f"ss2d replay: client {event.address} connected{now}"
    if event.kind == "left":
        return f"ss2d replay: client {event.address} left{now}"
    if event.kind == "refused":
        return (f"ss2d replay: client {event.address} refused ({event.detail}): this server speaks the "
                f"{replay.SUBPROTOCOL} subprotocol only, and a viewer offering only {replay.LEGACY_SUBPROTOCOL} "
                f"(older Foxglove Studio and Lichtblick releases) cannot join; use the current Foxglove app "
                f"(docs/operations.md, section 5)")
    return f"ss2d replay: foxglove-sdk: {event.detail}"


def register(sub) -> None:
    from pipeline import options
    from pipeline.viewing import replay

    p = sub.add_parser("replay", help="serve a game's archive (and a model's predictions) to Foxglove over WebSocket")
    p.add_argument("game", metavar="GAME", help="game id (looked up in the manifest) or path of an .mcap file")
    p.add_argument("--model", help="also serve this model's predictions of the game (written by ss2d predict): "
                                   "run id, prefix, 'champion' or 'latest'")
    p.add_argument("--speed", type=options.SPEED.arg(), default=replay.DEFAULT_SPEED,
                   help=f"playback speed, a factor of the game's pace ({options.SPEED.describe()}; default %(default)g)")
    p.add_argument("--port", type=options.PORT.arg(), default=replay.DEFAULT_PORT,
                   help="port on 127.0.0.1 (default %(default)s)")
    p.add_argument("--loop", action="store_true", help="start again at the end (until Ctrl-C)")
    p.add_argument("--wait", action="store_true", help="begin when a client subscribes")
    p.add_argument("--warehouse", help="warehouse root (default $SS2D_WAREHOUSE or <repo>/warehouse)")
    p.set_defaults(func=run)
