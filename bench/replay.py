"""Benchmark: ``ss2d replay`` of a whole game at 10x speed on one core, with a Foxglove WebSocket
client connected and subscribed to every channel: the achieved rate against the target
(messages/s and cycles/s), the lag behind the due times, the server's CPU share of its core,
and whether the client received every message.

    python bench/replay.py [--speed 10] [--cycles 6000] [--real DIR_OR_FILE] [--cpu N] [--json FILE]

The game: a simulated match of ``--cycles`` cycles (``pipeline.simulate``), or the first match
file of ``--real``; ingested by the project's worker (Parquet + MCAP archive) into a temporary
warehouse. This process (the replay server: the pacing loop and the SDK's threads) is pinned to
core ``--cpu``; the client is a separate process (``--client`` mode of this script) on the
other cores, so that its decoding is not counted against the server's core.

Goal: a 6000-cycle game at 10x speed on one core without falling behind: the achieved
rate within 1 % of the target, and the largest lag under one cycle of the game at that speed
(``LAG_GOAL_CYCLES``) apart from rare scheduler stalls of a shared machine, which the count of
late messages shows.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.viewing import replay  # noqa: E402

RATE_GOAL = 0.99
LAG_GOAL_CYCLES = 1.0
CYCLE_S = 0.1  # one rcssserver cycle


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def make_archive(work: Path, *, cycles: int, real: str | None, seed: int) -> tuple[Path, dict]:
    """A game's archive written by the project's ingest worker; (path, its manifest row)."""
    from pipeline.ingest.worker import ingest_file
    from pipeline.paths import Warehouse

    if real:
        src = Path(real)
        if src.is_dir():
            src = sorted(p for p in src.iterdir() if p.suffix == ".csv")[0]
    else:
        from pipeline.simulate.game import simulate_game

        out = work / "csv"
        out.mkdir()
        src = Path(simulate_game(seed, 0, out, n_cycles=cycles)["files"][0]["path"])
    wh = Warehouse(work / "wh")
    row = ingest_file(str(src), "bench", wh)
    if row["status"] not in ("ingested", "replaced", "unchanged") or not row.get("mcap_path"):
        raise SystemExit(f"bench/replay.py: {src} was not ingested: {row.get('status')} {row.get('message')}")
    return wh.path(row["mcap_path"]), row  # the manifest stores it relative to the root


async def _client(url: str, expect: int, idle_s: float) -> dict:
    import struct

    import websockets

    counts: dict[str, int] = {}
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], max_size=None) as ws:
        channels: dict[int, str] = {}
        while True:
            msg = json.loads(await ws.recv())
            if msg["op"] == "advertise":
                channels.update({c["id"]: c["topic"] for c in msg["channels"]})
                break
        subs = dict(enumerate(sorted(channels)))
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": c} for i, c in subs.items()]}))
        n, last_time, out_of_order = 0, 0, 0
        try:
            while n < expect:
                frame = await asyncio.wait_for(ws.recv(), idle_s)
                if isinstance(frame, bytes) and frame[0] == 0x01:
                    sub, t = struct.unpack_from("<IQ", frame, 1)
                    topic = channels[subs[sub]]
                    counts[topic] = counts.get(topic, 0) + 1
                    out_of_order += t < last_time
                    last_time = max(last_time, t)
                    n += 1
        except asyncio.TimeoutError:
            pass
    return {"received": n, "messages": counts, "out_of_order": out_of_order}


def run_client(url: str, expect: int, idle_s: float) -> None:
    print(json.dumps(asyncio.run(_client(url, expect, idle_s))), flush=True)


def bench(args) -> dict:
    work = Path(tempfile.mkdtemp(prefix="bench-replay-"))
    try:
        t0 = time.perf_counter()
        archive, row = make_archive(work, cycles=args.cycles, real=args.real, seed=args.seed)
        prep_s = time.perf_counter() - t0
        cores = sorted(os.sched_getaffinity(0))
        server_core = args.cpu if args.cpu is not None else cores[-1]
        client_cores = [c for c in cores if c != server_core] or cores
        os.sched_setaffinity(0, {server_core})  # before the server starts: its threads inherit it
        with replay.Replay([archive], port=0, speed=args.speed, backlog=args.backlog) as r:
            expect = sum(1 for _ in r.messages())
            client = subprocess.Popen(
                [sys.executable, __file__, "--client", r.url, "--expect", str(expect)], stdout=subprocess.PIPE,
                text=True, preexec_fn=lambda: os.sched_setaffinity(0, set(client_cores)))
            if not r.wait_for_subscriber(timeout=120, every_channel=True):
                client.kill()
                raise SystemExit("bench/replay.py: the client did not subscribe within 120 s")
            c0, w0 = _cpu(), time.perf_counter()
            stats = r.run(late_after_s=LAG_GOAL_CYCLES * CYCLE_S / args.speed)
            cpu_s, wall_s = _cpu() - c0, time.perf_counter() - w0
            out, _ = client.communicate(timeout=120)
        got = json.loads(out.strip().splitlines()[-1])
    finally:
        shutil.rmtree(work, ignore_errors=True)
    span = stats.log_span_s
    target_wall = span / args.speed
    res = {"game": row["source_name"], "rows": row["rows"], "archive_mb": row["mcap_bytes"] / 1e6,
           "prep_s": prep_s, "speed": args.speed, "server_core": server_core, "client_cores": client_cores,
           "messages": stats.total, "cycles": stats.cycles, "log_span_s": span,
           "target_wall_s": target_wall, "wall_s": wall_s,
           "target_msg_s": stats.total / target_wall, "achieved_msg_s": stats.total / wall_s,
           "target_cycles_s": stats.cycles / target_wall, "achieved_cycles_s": stats.cycles / wall_s,
           "rate_ratio": target_wall / wall_s, "max_lag_ms": 1000 * stats.max_lag_s,
           "mean_lag_ms": 1000 * stats.mean_lag_s, "late": stats.late, "late_after_ms": 1000 * stats.late_after_s,
           "server_cpu_s": cpu_s, "server_core_share": cpu_s / wall_s, "client": got,
           "load_1min": os.getloadavg()[0]}
    res["ok"] = bool(res["rate_ratio"] >= RATE_GOAL and got["received"] == stats.total and not got["out_of_order"])
    return res


def report(res: dict) -> str:
    c = res["client"]
    return "\n".join([
        f"replay of {res['game']} ({res['rows']} rows, {res['cycles']} cycles, {res['messages']} messages, "
        f"{res['archive_mb']:.1f} MB archive) at {res['speed']:g}x; server on core {res['server_core']}, "
        f"client on {res['client_cores']}; load {res['load_1min']:.1f}",
        f"{'':24}{'target':>12}{'achieved':>12}",
        f"{'messages/s':24}{res['target_msg_s']:12.1f}{res['achieved_msg_s']:12.1f}",
        f"{'cycles/s':24}{res['target_cycles_s']:12.1f}{res['achieved_cycles_s']:12.1f}",
        f"{'wall s':24}{res['target_wall_s']:12.2f}{res['wall_s']:12.2f}",
        f"achieved / target rate {res['rate_ratio']:.4f} (goal >= {RATE_GOAL}); lag mean {res['mean_lag_ms']:.2f} ms, "
        f"largest {res['max_lag_ms']:.1f} ms; {res['late']} messages later than {res['late_after_ms']:.0f} ms "
        f"(one cycle at this speed)",
        f"server CPU {res['server_cpu_s']:.2f} s = {100 * res['server_core_share']:.1f} % of its core; client received "
        f"{c['received']} of {res['messages']} ({c['out_of_order']} out of order)",
        f"{'OK: did not fall behind' if res['ok'] else 'NOT MET'}",
    ])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--speed", type=float, default=10.0)
    p.add_argument("--cycles", type=int, default=6000, help="cycles of the simulated match (default 6000)")
    p.add_argument("--real", help="a match CSV file, or a directory (its first .csv), instead of a simulated game")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cpu", type=int, help="core of the server (default the last one allowed)")
    p.add_argument("--backlog", type=int, help="the SDK's per-client queue (default the SDK's)")
    p.add_argument("--json", help="also write the figures here")
    p.add_argument("--client", help=argparse.SUPPRESS)
    p.add_argument("--expect", type=int, help=argparse.SUPPRESS)
    p.add_argument("--idle", type=float, default=10.0, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.client:
        run_client(args.client, args.expect, args.idle)
        return 0
    res = bench(args)
    print(report(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    return 0 if res["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
