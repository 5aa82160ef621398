"""Check of the denoiser inside a real agent: the estimates a patched helios-base
player logged online against the offline evaluation of the same game, the per-cycle cost inside
the agent, and the missed cycles.

    python bench/agent_online.py GAME_CSV ONLINE_CSV --warehouse WH --model RUN [--game-dir GAMEDIR]

GAME_CSV is the extractor's CSV of one game played with the patch of ``agent/`` (e.g. by
``../shared/realgen/game.sh``), ONLINE_CSV the log the patched player wrote beside it
(``<name>.ss2d.csv``: cycle, ready, push_us, push_cpu_us, call_us, x1, y1, ..., x11, y11), RUN the
registered run whose ``--format cpp`` export the player ran. The game is ingested into WH as a
batch of its own (``--batch-id``, default ``online-<file stem>``; a rerun finds it ingested),
an evaluation snapshot of that batch is built as ``ss2d evaluate --batch`` builds it, and the
served model predicts every window of the run's lookback with the evaluation's own code
(``training.evaluate.predict_windows``). Each window's end cycle is matched with the online row of
that cycle: the windows and the online estimates must be the same cycles, and the positions equal
within ``--atol`` metres (default 1e-3).

Cost: push() as the agent timed it (wall and the thread's CPU time) and the whole call (the row
built from the world model, taken as written, and push), p50 / p99 / max over every PlayOn cycle;
goal p99 under 1 ms. With ``--game-dir`` (the game's folder: the players' ``*.out`` and the
server's text log ``*.rcl``) the missed cycles are counted, the observer's (HB_obs unum 9, the
player that runs the denoiser) against the other players': the cycles in which the server's log
holds no ``(done)`` from a player (synch mode went on without its command), with the observer's
push() cost at each, and the players' own "missed ..." reports after kick-off.

Exit status 0 when the estimates agree and the windows match, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

ATOL_M = 1e-3
GOAL_P99_US = 1000.0
MISSED = re.compile(r"^(HB_\w+) (\d+): \[(\d+), (\d+)\] (missed .*)$")


def read_online(path: Path) -> dict[str, np.ndarray]:
    """The online log as arrays: cycle, ready, the three costs (us) and xy (n, 22; NaN where not ready)."""
    lines = Path(path).read_text().splitlines()
    head = lines[0].split(",")
    want = ["cycle", "ready", "push_us", "push_cpu_us", "call_us"]
    if head[:5] != want or len(head) != 5 + 22:
        raise SystemExit(f"{path}: not a patched player's log (header {head[:5]}..., want {want} + x1..y11)")
    rows = [l.split(",") for l in lines[1:] if l]
    num = lambda s: float(s) if s else np.nan  # noqa: E731
    a = np.array([[num(v) for v in r] for r in rows], dtype=np.float64)
    return {"cycle": a[:, 0].astype(np.int64), "ready": a[:, 1] == 1, "push_us": a[:, 2], "push_cpu_us": a[:, 3],
            "call_us": a[:, 4], "xy": a[:, 5:].astype(np.float32)}


def ingest_game(csv: Path, warehouse: Path, batch_id: str) -> dict:
    """Ingest the one game as batch ``batch_id`` (the CLI, as a team would); a game ingested
    before is found unchanged."""
    with tempfile.TemporaryDirectory(prefix="ss2d-online-") as tmp:
        batch = Path(tmp) / batch_id
        batch.mkdir()
        shutil.copy2(csv, batch / csv.name)
        cmd = [sys.executable, "-m", "cli.main", "ingest", str(batch), "--batch-id", batch_id, "--warehouse",
               str(warehouse), "--workers", "1", "--no-mcap", "--no-scene", "--no-progress", "--json",
               "--replace-batch"]
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    if r.returncode != 0:
        raise SystemExit(f"ingest failed ({r.returncode}): {r.stderr.strip()[-2000:]}")
    return json.loads(r.stdout)


def offline_predictions(warehouse: Path, batch_id: str, run: str):
    """(window end cycles, served model's positions (n, 22), lookback, snapshot id) of the batch's
    evaluation snapshot, as ``ss2d evaluate --batch`` scores it."""
    from pipeline.snapshot import resolve_snapshot
    from training.data import load_windows
    from training.evaluate import Method, batch_snapshot, predict_windows
    from pipeline.paths import Warehouse
    from training.registry import Registry

    wh = Warehouse(warehouse)
    reg = Registry(wh)
    model, cfg = reg.load(run, served=True)
    L = int(cfg["lookback"])
    snap = resolve_snapshot(str(batch_snapshot(wh, batch_id)), wh)
    windows = load_windows(snap, "test", L)
    games = sorted(set(windows.game_id.tolist()))
    if len(games) != 1:
        raise SystemExit(f"batch {batch_id}: {len(games)} games in its snapshot, want the one game")
    preds = predict_windows(snap.features, windows, [Method(cfg["run_id"], "model", model, L, cfg["run_id"])])
    return windows.end_cycle.astype(np.int64), preds[cfg["run_id"]], L, snap.snapshot_id


def stats(us: np.ndarray) -> dict:
    us = us[np.isfinite(us)]
    return {"n": int(len(us)), "p50_us": float(np.percentile(us, 50)), "p99_us": float(np.percentile(us, 99)),
            "max_us": float(us.max())}


RECV = re.compile(r"^(\d+),(\d+)\tRecv (HB_\w+?_\d+): (.*)$")


def cycles_without_done(game_dir: Path) -> dict[str, list[int]] | None:
    """Per player, the cycles of play (1 .. the last but one, time not stopped) in which the
    server's text log (``*.rcl``) holds no ``(done)`` from it: in synch mode the cycle went on
    without that player's command (a missed cycle). None without a text log."""
    logs = sorted(game_dir.glob("*.rcl"))
    if not logs:
        return None
    done: dict[str, set[int]] = {}
    last = 0
    with open(logs[0], errors="replace") as f:
        for line in f:
            m = RECV.match(line.rstrip("\n"))
            if not m or int(m.group(2)) != 0 or int(m.group(1)) < 1:
                continue
            c = int(m.group(1))
            last = max(last, c)
            if "(done)" in m.group(4):
                done.setdefault(m.group(3), set()).add(c)
    play = set(range(1, last))  # the last cycle ends the game: nobody's done counts there
    return {who: sorted(play - got) for who, got in sorted(done.items())}


def missed_reports(game_dir: Path) -> dict:
    """The players' "missed ..." lines after kick-off (cycle > 0), per player; the observer's apart."""
    per = {}
    for out in sorted(game_dir.glob("HB_*.p*.out")):
        for line in out.read_text(errors="replace").splitlines():
            m = MISSED.match(line.strip())
            if m and int(m.group(3)) > 0:
                key = f"{m.group(1)} {m.group(2)}"
                per[key] = per.get(key, 0) + 1
    players = len(list(game_dir.glob("HB_*.p*.out")))
    others = [v for k, v in per.items() if k != "HB_obs 9"]
    return {"players": players, "observer_missed": per.get("HB_obs 9", 0),
            "others_missed_total": int(sum(others)), "others_missed_max": int(max(others, default=0)),
            "per_player": per}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("game_csv", type=Path)
    p.add_argument("online_csv", type=Path)
    p.add_argument("--warehouse", type=Path, required=True)
    p.add_argument("--model", required=True, help="the run whose C++ export the player ran")
    p.add_argument("--batch-id", help="batch to ingest the game into (default online-<file stem>)")
    p.add_argument("--game-dir", type=Path, help="the game's folder (players' *.out): count missed cycles")
    p.add_argument("--atol", type=float, default=ATOL_M)
    p.add_argument("--json", action="store_true", help="print the summary as JSON only")
    args = p.parse_args(argv)
    batch_id = args.batch_id or "online-" + re.sub(r"[^A-Za-z0-9._-]", "-", args.game_csv.stem)

    online = read_online(args.online_csv)
    ingest_game(args.game_csv, args.warehouse, batch_id)
    end_cycle, pred, L, snapshot_id = offline_predictions(args.warehouse, batch_id, args.model)

    on_cycles = online["cycle"][online["ready"]]
    on_xy = dict(zip(on_cycles.tolist(), online["xy"][online["ready"]]))
    off = dict(zip(end_cycle.tolist(), pred))
    both = sorted(set(on_xy) & set(off))
    only_off, only_on = sorted(set(off) - set(on_xy)), sorted(set(on_xy) - set(off))
    diff = np.abs(np.stack([on_xy[c] for c in both]) - np.stack([off[c] for c in both])) if both else np.zeros((0, 22))
    finite = np.isfinite(diff)
    max_diff = float(diff[finite].max()) if finite.any() else float("nan")
    # a NaN on one side only is a difference too
    nan_mismatch = int((np.isnan(np.stack([on_xy[c] for c in both])) != np.isnan(np.stack([off[c] for c in both]))).sum()) \
        if both else 0
    dup = int(len(online["cycle"]) - len(set(online["cycle"].tolist())))

    summary = {
        "game_csv": args.game_csv.name, "batch_id": batch_id, "snapshot_id": snapshot_id, "model": args.model,
        "lookback": L, "online_rows": int(len(online["cycle"])), "online_estimates": int(online["ready"].sum()),
        "offline_windows": int(len(off)), "compared_cycles": len(both), "only_offline": len(only_off),
        "only_online": len(only_on), "duplicate_online_cycles": dup, "max_abs_diff_m": max_diff,
        "mean_abs_diff_m": float(diff[finite].mean()) if finite.any() else float("nan"),
        "nan_mismatches": nan_mismatch,
        "cost_push_wall": stats(online["push_us"]), "cost_push_cpu": stats(online["push_cpu_us"]),
        "cost_call_wall": stats(online["call_us"]),
        "cost_push_wall_estimates": stats(online["push_us"][online["ready"]]),
    }
    if only_off or only_on:
        summary["first_unmatched"] = {"offline": only_off[:5], "online": only_on[:5]}
    if args.game_dir:
        summary["missed"] = missed_reports(args.game_dir)
        nodone = cycles_without_done(args.game_dir)
        if nodone is not None:
            obs = nodone.pop("HB_obs_9", [])
            at = {int(c): (w, cpu) for c, w, cpu in zip(online["cycle"], online["push_us"], online["push_cpu_us"])}
            summary["missed_cycles"] = {
                "observer": obs, "others_max": max((len(v) for v in nodone.values()), default=0),
                "others_total": int(sum(len(v) for v in nodone.values())), "players_others": len(nodone),
                "observer_push_at_missed": {str(c): {"wall_us": at[c][0], "cpu_us": at[c][1]} for c in obs if c in at},
            }
    summary["ok"] = bool(both and not only_off and not only_on and max_diff < args.atol and nan_mismatch == 0)
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0 if summary["ok"] else 1
    print(f"{args.game_csv.name}: batch {batch_id}, snapshot {snapshot_id}, model {args.model} (lookback {L})")
    print(f"online rows {summary['online_rows']}, online estimates {summary['online_estimates']}, offline windows "
          f"{summary['offline_windows']}: compared {len(both)} cycles (only offline {len(only_off)}, only online "
          f"{len(only_on)})")
    print(f"max |online - offline| {max_diff:.3g} m (mean {summary['mean_abs_diff_m']:.3g} m; bound {args.atol:g}): "
          f"{'OK' if summary['ok'] else 'NOT OK'}")
    print(f"{'cost inside the agent (us)':<44} {'n':>6} {'p50':>8} {'p99':>8} {'max':>9}")
    for label, key in (("push(), wall", "cost_push_wall"), ("push(), thread CPU time", "cost_push_cpu"),
                       ("whole call (row as written + push), wall", "cost_call_wall")):
        s = summary[key]
        print(f"{label:<44} {s['n']:>6} {s['p50_us']:>8.0f} {s['p99_us']:>8.0f} {s['max_us']:>9.0f}")
    w = summary["cost_push_wall"]
    print(f"goal p99 < {GOAL_P99_US:g} us (push, wall): {'met' if w['p99_us'] < GOAL_P99_US else 'NOT met'}")
    if args.game_dir:
        m = summary["missed"]
        print(f"missed reports after kick-off: observer (HB_obs 9) {m['observer_missed']}, the other "
              f"{m['players'] - 1} players {m['others_missed_total']} in all (at most {m['others_missed_max']} each)")
        mc = summary.get("missed_cycles")
        if mc is not None:
            print(f"cycles without the player's (done) in the server's log (synch mode: missed): observer "
                  f"{len(mc['observer'])} {mc['observer']}, the other {mc['players_others']} players "
                  f"{mc['others_total']} in all (at most {mc['others_max']} each)")
            for c, t in mc["observer_push_at_missed"].items():
                print(f"  observer's push() at cycle {c}: wall {t['wall_us']:.0f} us, thread CPU {t['cpu_us']:.0f} us")
    return 0 if summary["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
