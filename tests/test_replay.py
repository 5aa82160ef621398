"""``ss2d replay``: a Foxglove WebSocket client on loopback receives every message of a game's
archive (and of a model's predictions file), in log-time order, paced by the speed; the command
line's mistakes are one line and exit 2; SIGINT stops the server (exit 0)."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

import pytest
from mcap.reader import make_reader

from pipeline.warehouse import db
from pipeline.ingest import manifest
from pipeline.viewing import replay
from pipeline.errors import UsageError
from pipeline.paths import REPO_ROOT, Warehouse

#: Foxglove WebSocket protocol: subprotocols a client offers, binary opcode of message data
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
OP_MESSAGE_DATA = 0x01
MODEL = "m1"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def game(tmp_path_factory, golden_path):
    """The golden file ingested by the project's worker (Parquet + MCAP archive + manifest row),
    two registered runs (``m1`` with a predictions file written by ``pipeline.viewing.predictions``,
    ``other`` without), as ``ss2d predict`` leaves them."""
    from pipeline.ingest.worker import ingest_file
    from training.registry import Registry

    root = tmp_path_factory.mktemp("wh")
    row = ingest_file(str(golden_path), "b1", Warehouse(root))
    con = db.connect(Warehouse(root))
    try:
        manifest.upsert(con, [row])
    finally:
        con.close()
    wh = Warehouse(root)
    archive = wh.archive_file("b1", row["game_id"])
    assert archive.is_file()
    _write_predictions(wh, "b1", row["game_id"])
    for run in (MODEL, "other"):
        Registry(Warehouse(root)).create_run(run, {"model": "dnn1"})
    return root, row["game_id"], archive


def _write_predictions(wh: Warehouse, batch_id: str, game_id: str) -> None:
    """Model ``m1``'s predictions of every other cycle of the game, written by the project's
    writer (``pipeline.viewing.predictions``) at the archive's log times (estimates: noise around the truth)."""
    import numpy as np
    import pyarrow.parquet as pq

    from pipeline import schema
    from pipeline.viewing import predictions

    t = pq.read_table(wh.frames_file(batch_id, game_id))
    cycles = t.column("cycle").to_numpy()[::2]
    truth = np.stack([np.stack([t.column(f"a_{o}_{k}").to_numpy(zero_copy_only=False)[::2] for k in "xy"], -1)
                      for o in schema.OPPONENTS], 1).astype(float)
    rng = np.random.default_rng(0)
    estimate = truth + rng.normal(0, 1, truth.shape)
    errors = np.hypot(*(estimate - truth).transpose(2, 0, 1))
    n = len(cycles)
    preds = predictions.GamePredictions(
        model=MODEL, game_id=game_id, batch_id=batch_id, cycles=cycles, estimate=estimate, truth=truth,
        noisy=truth.copy(), errors=errors, pos_count=np.zeros((n, schema.N_PLAYERS)),
        headline_mean=errors.mean(1), headline_n=np.full(n, schema.N_PLAYERS), headline_pos_count=3)
    predictions.write_predictions(preds, wh.predictions_file(MODEL, batch_id, game_id),
                                  time_base_ns=predictions.game_time_base(wh, batch_id, game_id))


def _file_messages(paths, skip=()) -> dict[str, list[tuple[int, bytes]]]:
    """Per topic, (log time, bytes) of every message of the files, as the mcap reader gives them."""
    out: dict[str, list] = {}
    for p in paths:
        with open(p, "rb") as f:
            for _s, ch, m in make_reader(f).iter_messages(log_time_order=True):
                if (str(p), ch.topic) not in skip:
                    out.setdefault(ch.topic, []).append((m.log_time, m.data))
    return out


async def _client(url: str, n_channels: int, expect: int, timeout: float = 60.0) -> list[tuple[str, int, bytes]]:
    """Speak the Foxglove WebSocket protocol: read serverInfo and advertise, subscribe to every
    channel, collect (topic, log time, payload) of ``expect`` message-data frames."""
    import websockets

    async with websockets.connect(url, subprotocols=SUBPROTOCOLS, max_size=None) as ws:
        assert ws.subprotocol in SUBPROTOCOLS
        channels: dict[int, str] = {}
        while len(channels) < n_channels:
            msg = json.loads(await asyncio.wait_for(ws.recv(), timeout))
            if msg["op"] == "advertise":
                channels.update({c["id"]: c["topic"] for c in msg["channels"]})
        subs = {i: cid for i, cid in enumerate(sorted(channels))}
        await ws.send(json.dumps({"op": "subscribe",
                                  "subscriptions": [{"id": i, "channelId": c} for i, c in subs.items()]}))
        got = []
        while len(got) < expect:
            frame = await asyncio.wait_for(ws.recv(), timeout)
            if isinstance(frame, bytes) and frame[0] == OP_MESSAGE_DATA:
                sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                got.append((channels[subs[sub_id]], log_time, frame[13:]))
        return got


def _serve_to_client(files, speed: float) -> tuple[list, replay.ReplayStats, replay.Replay]:
    """Replay ``files`` at ``speed`` to a client that subscribes to every channel first."""
    out: dict = {}
    r = replay.Replay(files, port=_free_port(), speed=speed, backlog=100_000).start()
    try:
        expect = sum(len(v) for v in _file_messages(files, set(r.skipped)).values())

        def play():
            try:
                assert r.wait_for_subscriber(timeout=60, every_channel=True)
                out["stats"] = r.run()
            except BaseException as exc:  # noqa: BLE001 - surfaced in the test's thread
                out["error"] = exc

        t = threading.Thread(target=play)
        t.start()
        got = asyncio.run(_client(r.url, len(r.topics), expect))
        t.join(60)
    finally:
        r.close()
    if "error" in out:
        raise out["error"]
    return got, out["stats"], r


def _check_received(got, files, skip=()):
    want = _file_messages(files, skip)
    times = [t for _topic, t, _d in got]
    assert times == sorted(times), "messages out of log-time order"
    by_topic: dict[str, list] = {}
    for topic, t, data in got:
        by_topic.setdefault(topic, []).append((t, data))
    assert {k: len(v) for k, v in by_topic.items()} == {k: len(v) for k, v in want.items()}
    assert by_topic == want  # the file's bytes, in the file's order, per topic


def test_client_receives_the_archive_in_log_time_order(game):
    root, game_id, archive = game
    files = replay.game_files(game_id, wh=Warehouse(root))
    assert files == [archive]
    got, stats, r = _serve_to_client(files, speed=200)
    in_file = {topic: len(v) for topic, v in _file_messages(files).items()}
    assert in_file["/noisy"] == in_file["/accurate"] == 400 and in_file["/field"] == 1  # golden: 400 cycles
    assert 0 < in_file["/scene"] <= 400
    assert stats.messages == in_file and stats.cycles == 400 and not stats.stopped
    _check_received(got, files)


def test_model_predictions_are_merged_by_log_time(game):
    root, game_id, archive = game
    files = replay.game_files(game_id, model=MODEL, wh=Warehouse(root))
    assert files == [archive, Warehouse(root).predictions_file(MODEL, "b1", game_id)]
    got, stats, r = _serve_to_client(files, speed=200)
    assert not r.skipped
    assert {stats.messages[f"/{k}/{MODEL}"] for k in ("denoised", "scene", "errors")} == {200}  # every other cycle
    _check_received(got, files)
    # equal log times: the archive's messages before the predictions'
    first = [topic for topic, t, _d in got if t == got[0][1]]
    assert first.index("/noisy") < first.index(f"/denoised/{MODEL}")


def test_a_topic_an_earlier_file_serves_is_skipped(game, tmp_path):
    import shutil

    _root, _game_id, archive = game
    copy = shutil.copy(archive, tmp_path / "copy.mcap")
    got, stats, r = _serve_to_client([archive, copy], speed=200)
    assert {f for f, _topic in r.skipped} == {str(copy)}
    assert sorted(topic for _f, topic in r.skipped) == sorted(r.topics) == sorted(stats.messages)
    _check_received(got, [archive])  # one copy of each message


def test_pacing_follows_log_time_and_never_sleeps_when_behind(game):
    _root, _game_id, archive = game
    with replay.Replay([archive], port=_free_port(), speed=100) as r:
        t0 = time.monotonic()
        stats = r.run()
        wall = time.monotonic() - t0
    span = stats.log_span_s
    assert span > 30  # the golden game spans ~41 s of log time
    assert wall >= span / 100 * 0.99  # not earlier than the log's pace at 100x
    assert stats.max_lag_s < 2.0 and stats.total == 1001

    # a clock that jumps 10^4 s ahead once the replay has read its start: every message is late,
    # and none waits for its due time
    readings = []

    def late_clock():
        readings.append(None)
        return time.monotonic() + (0 if len(readings) <= 2 else 1e4)

    with replay.Replay([archive], port=_free_port(), speed=1) as r:
        t0 = time.monotonic()
        stats = r.run(clock=late_clock)
        wall = time.monotonic() - t0
    assert wall < span / 4  # at 1x this would take ~41 s if it slept
    assert stats.total == 1001 and stats.late == stats.total and stats.max_lag_s > 9000


def test_loop_starts_again_until_stopped(game):
    _root, _game_id, archive = game
    stop = threading.Event()
    with replay.Replay([archive], port=_free_port(), speed=5000) as r:
        stats = r.run(stop=stop, loop=True, on_pass=lambda n: stop.set() if n == 3 else None)
    assert stats.passes == 3 and stats.stopped
    assert stats.messages["/noisy"] == 2 * 400  # two whole passes, the third stopped before its first message


def test_lookup_mistakes_are_usage_errors(game, tmp_path):
    root, game_id, archive = game
    with pytest.raises(UsageError, match="no game 'gnope'"):
        replay.game_files("gnope", wh=Warehouse(root))
    with pytest.raises(UsageError, match="no predictions of model other"):
        replay.game_files(game_id, model="other", wh=Warehouse(root))
    with pytest.raises(UsageError, match="--model needs a game id"):
        replay.game_files(str(archive), model=MODEL, wh=Warehouse(root))
    (tmp_path / "x.mcap").write_bytes(b"not mcap")
    with pytest.raises(UsageError, match="not a readable MCAP"):
        replay.game_files(str(tmp_path / "x.mcap"))
    with pytest.raises(UsageError, match="speed must be"):
        replay.Replay([archive], speed=0)


def _cli(args, capsys) -> tuple[int, list[str]]:
    from cli.main import main

    rc = main(args)
    return rc, [line for line in capsys.readouterr().err.splitlines() if line]


def test_cli_mistakes_are_one_line_and_exit_2(game, capsys):
    root, game_id, archive = game
    wh = ["--warehouse", str(root)]
    rc, err = _cli(["replay", "gnope", *wh], capsys)
    assert rc == 2 and len(err) == 1 and err[0].startswith("ss2d replay: no game 'gnope'")
    rc, err = _cli(["replay", game_id, "--model", "other", *wh], capsys)
    assert rc == 2 and len(err) == 1 and "no predictions of model other" in err[0]
    rc, err = _cli(["replay", game_id, "--model", "nosuch", *wh], capsys)
    assert rc == 2 and len(err) == 1 and "model 'nosuch': not found" in err[0]
    with pytest.raises(SystemExit) as exc:  # argparse's type check: before any IO
        _cli(["replay", game_id, "--speed", "-1", *wh], capsys)
    err = [line for line in capsys.readouterr().err.splitlines() if line]
    assert exc.value.code == 2 and len(err) == 1 and "--speed: must be a number greater than 0" in err[0]
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        rc, err = _cli(["replay", game_id, "--port", str(port), *wh], capsys)
    assert rc == 2 and len(err) == 1 and err[0].startswith(f"ss2d replay: cannot serve on 127.0.0.1:{port}")


def test_sigint_stops_the_server_and_exits_0(game):
    root, game_id, archive = game
    port = _free_port()
    env = {**os.environ, "SS2D_WAREHOUSE": str(root)}
    t_first = min(t for v in _file_messages([archive]).values() for t, _d in v)
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "replay", game_id, "--port", str(port), "--loop",
                             "--wait"],
                            cwd=REPO_ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stderr.readline()  # the line the command prints once the server listens
        assert f"on ws://127.0.0.1:{port}" in first, first + proc.stderr.read()
        link = proc.stderr.readline()  # and the app's link to it
        assert link.startswith("ss2d replay: open in Foxglove: https://app.foxglove.dev?"), link
        got = asyncio.run(_client(f"ws://127.0.0.1:{port}", 4, expect=1))
        assert got[0][1] == t_first  # --wait: playback began once the client subscribed
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    lines = [line for line in err.splitlines() if line and " client 127.0.0.1:" not in line]
    assert proc.returncode == 0, err
    assert len(lines) == 1 and lines[0].startswith("ss2d replay: stopped, server closed"), err
    with socket.socket() as s:  # nothing listens there any more (TIME_WAIT of closed connections aside)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))
        s.listen()


# ----------------------------------------------------------------------------------------
# who joins (issue 18): each client that connects and leaves is logged, a classic-only viewer is
# told why it is refused, and the app link is printed beside the ws:// address


async def _join(url: str, subprotocols: list[str]) -> tuple[str, str]:
    """Connect offering ``subprotocols``, read the server's first message, leave; returns the
    client's own host:port and the subprotocol the server chose."""
    import websockets

    async with websockets.connect(url, subprotocols=subprotocols, max_size=None) as ws:
        assert json.loads(await asyncio.wait_for(ws.recv(), 30))["op"] == "serverInfo"
        host, port = ws.local_address[:2]
        return f"{host}:{port}", ws.subprotocol


async def _refused(url: str, subprotocols: list[str]) -> int:
    """The HTTP status with which the server refuses a handshake offering ``subprotocols``."""
    import websockets

    with pytest.raises(websockets.exceptions.InvalidStatus) as exc:
        async with websockets.connect(url, subprotocols=subprotocols):
            pass
    return exc.value.response.status_code


def _wait_for(pred, timeout=30.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.05)
    return pred()


def test_replay_records_each_client_that_connects_and_leaves(game):
    _root, _game_id, archive = game
    seen = []
    with replay.Replay([archive], port=_free_port(), speed=1, on_client=seen.append) as r:
        addr, proto = asyncio.run(_join(r.url, SUBPROTOCOLS))
        assert proto == replay.SUBPROTOCOL
        assert _wait_for(lambda: replay.ClientEvent("left", addr) in r.clients)
        assert r.clients.index(replay.ClientEvent("connected", addr)) < r.clients.index(replay.ClientEvent("left", addr))
        assert r.connected == 0
        # a viewer offering only the classic subprotocol: HTTP 400, and the refusal is recorded
        assert asyncio.run(_refused(r.url, [replay.LEGACY_SUBPROTOCOL])) == 400
        assert _wait_for(lambda: any(e.kind == "refused" for e in r.clients))
        assert seen == [e for e in seen if e.kind != "sdk"] and set(r.clients) <= set(seen)
        # the link opens this server in the Foxglove app
        from urllib.parse import parse_qs, urlparse

        link = urlparse(r.app_url)
        assert (link.scheme, link.netloc) == ("https", "app.foxglove.dev")
        assert parse_qs(link.query) == {"ds": ["foxglove-websocket"], "ds.url": [r.url]}
        assert r.app_url == replay.app_url(r.url)


def test_cli_prints_the_link_and_each_client_that_joins_and_leaves(game):
    import queue

    root, game_id, _archive = game
    port = _free_port()
    env = {**os.environ, "SS2D_WAREHOUSE": str(root)}
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "replay", game_id, "--port", str(port), "--loop"],
                            cwd=REPO_ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x.rstrip("\n")) for x in proc.stderr], daemon=True).start()
    got: list[str] = []

    def until(text: str) -> str:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                got.append(lines.get(timeout=1))
            except queue.Empty:
                continue
            if text in got[-1]:
                return got[-1]
        raise AssertionError(f"no line with {text!r} in {got}")

    try:
        url = f"ws://127.0.0.1:{port}"
        until(f"on {url}")
        link = until("open in Foxglove: ")
        assert replay.app_url(url) in link and url in link and replay.SUBPROTOCOL in link
        addr, _proto = asyncio.run(_join(url, [replay.SUBPROTOCOL]))
        until(f"client {addr} connected (1 connected)")
        until(f"client {addr} left (0 connected)")
        assert asyncio.run(_refused(url, [replay.LEGACY_SUBPROTOCOL])) == 400
        refused = until("refused")
        assert replay.SUBPROTOCOL in refused and replay.LEGACY_SUBPROTOCOL in refused
        proc.send_signal(signal.SIGINT)
        assert "1 client" in until("ss2d replay: stopped, server closed")
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
    # the SDK printed nothing by itself (its records go through the replay's lines only)
    assert all(x.startswith("ss2d replay: ") for x in got), got
