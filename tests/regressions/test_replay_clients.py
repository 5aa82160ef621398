"""Issue 18: ``ss2d replay`` said nothing when a client connected or left, a viewer offering only
the classic ``foxglove.websocket.v1`` subprotocol was refused with only the SDK's "handshake
failed", and no link opened the app on the stream. Now each client's arrival, departure and
refusal reaches the replay (``Replay.clients``, ``on_client``), the CLI prints a line for each,
and ``Replay.app_url`` is the Foxglove app's link to the server."""

from __future__ import annotations

import asyncio
import json
import socket
import time

import pytest

from pipeline.viewing import replay
from pipeline.paths import Warehouse


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _until(pred, timeout=30.0) -> bool:
    deadline = time.monotonic() + timeout
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.05)
    return pred()


def test_clients_joining_leaving_and_refused_are_reported(tmp_path, golden_path):
    import websockets

    from cli.commands.replay import client_line
    from pipeline.ingest.worker import ingest_file

    row = ingest_file(str(golden_path), "b1", Warehouse(tmp_path))
    events = []

    async def join(url):
        async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as ws:
            assert json.loads(await ws.recv())["op"] == "serverInfo"
            return "%s:%d" % ws.local_address[:2]

    async def classic(url):
        with pytest.raises(websockets.exceptions.InvalidStatus):
            async with websockets.connect(url, subprotocols=["foxglove.websocket.v1"]):
                pass

    with replay.Replay([Warehouse.at(tmp_path).path(row["mcap_path"])], port=_free_port(), on_client=events.append) as r:
        assert f"ds.url=ws%3A%2F%2F127.0.0.1%3A{r.port}" in r.app_url
        addr = asyncio.run(join(r.url))
        assert _until(lambda: [(e.kind, e.address) for e in events if e.address == addr] == [("connected", addr),
                                                                                            ("left", addr)])
        asyncio.run(classic(r.url))
        assert _until(lambda: any(e.kind == "refused" for e in events))
    refused = next(e for e in events if e.kind == "refused")
    assert "foxglove.websocket.v1" in client_line(refused, 0) and "foxglove.sdk.v1" in client_line(refused, 0)
    joined = next(e for e in events if e.kind == "connected")
    assert client_line(joined, 1) == f"ss2d replay: client {addr} connected (1 connected)"
