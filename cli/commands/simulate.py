"""``ss2d simulate``: synthetic AutoTest batches, and their statistics next to real files.

    ss2d simulate --games 1000 --out batch/ --seed 7 --workers 2 [--writers 9,5]
    ss2d simulate --profile batch/ [--real ../shared/data/real] [--markdown docs/simulator.md]
    ss2d simulate --games 50 --out batch/ --seed 7 --profile     # generate, then profile
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from pipeline import options, schema
from pipeline.errors import UsageError
from pipeline.simulate import constants as K

REPO = Path(__file__).resolve().parents[2]
DEFAULT_REAL = REPO.parent / "shared" / "data" / "real"


def _writers(text: str) -> tuple[int, ...]:
    try:
        out = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise UsageError(f"--writers: expected unums like 9,5, got {text!r}") from None
    if not out or any(not 1 <= u <= schema.N_PLAYERS for u in out) or len(set(out)) != len(out):
        raise UsageError(f"--writers: distinct unums 1..{schema.N_PLAYERS}, got {text!r}")
    return out


def generate(args) -> dict:
    from pipeline.simulate.batch import iter_batch

    writers = _writers(args.writers)
    t0, c0 = time.perf_counter(), time.process_time()
    n_files = n_bytes = goals = 0
    rss = 0.0
    step = max(1, args.games // 10)
    for k, s in enumerate(iter_batch(args.games, args.out, seed=args.seed, workers=args.workers, writers=writers,
                                     n_cycles=args.cycles, servers=args.servers), start=1):
        n_files += len(s["files"])
        n_bytes += sum(f["bytes"] for f in s["files"])
        rss = max(rss, s.get("max_rss_mb", 0.0))
        goals += sum(s["score"])
        if not args.quiet and (k % step == 0 or k == args.games):
            print(f"  {k}/{args.games} games, {n_files} files, {n_bytes / 1e6:.0f} MB, "
                  f"{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    wall = time.perf_counter() - t0
    return {"out": str(args.out), "games": args.games, "files": n_files, "bytes": n_bytes, "wall_s": round(wall, 2),
            "seed": args.seed, "workers": args.workers, "writers": list(writers), "cycles": args.cycles,
            "parent_cpu_s": round(time.process_time() - c0, 2), "max_worker_rss_mb": round(rss, 1),
            "goals_per_game": round(goals / max(args.games, 1), 2)}


def profile(batch: Path, real: Path | None, markdown: Path | None, as_json: bool) -> int:
    from pipeline.simulate.profile import batch_files, comparison_markdown, profile_paths, summary

    files = batch_files(batch)
    if not files:
        print(f"no CSV files in {batch}", file=sys.stderr)
        return 2
    sim = summary(profile_paths(files, on_error=lambda p, m: print(f"unreadable: {p}: {m}", file=sys.stderr)))
    real_sum = None
    if real is not None and real.exists():
        real_sum = summary(profile_paths(batch_files(real)))
    table = comparison_markdown(sim, real_sum)
    if as_json:
        json.dump({"simulated": sim, "real": real_sum}, sys.stdout, indent=2, default=float)
        print()
    else:
        print(f"simulated: {batch} ({sim['games']} files); real: {real if real_sum else '-'}")
        print(table)
    if markdown:
        markdown.write_text(table + "\n")
    return 0


def run(args) -> int:
    real = Path(args.real) if args.real else (DEFAULT_REAL if DEFAULT_REAL.exists() else None)
    markdown = Path(args.markdown) if args.markdown else None
    if args.profile not in (None, True) and args.games is None:
        return profile(Path(args.profile), real, markdown, args.json)
    if args.games is None or args.out is None:
        print("ss2d simulate: --games and --out are needed (or --profile DIR)", file=sys.stderr)
        return 2
    for name, value, lo in (("--games", args.games, 0), ("--workers", args.workers, 1), ("--cycles", args.cycles, K.MIN_CYCLES),
                            ("--servers", args.servers, 1)):
        if value < lo:
            print(f"ss2d simulate: {name} must be >= {lo}, got {value}", file=sys.stderr)
            return 2
    _writers(args.writers)
    info = generate(args)
    if args.json and not args.profile:
        json.dump(info, sys.stdout, indent=2)
        print()
    elif not args.quiet:
        print(f"wrote {info['files']} files ({info['bytes'] / 1e6:.0f} MB) to {info['out']} in {info['wall_s']} s "
              f"with {info['workers']} workers; peak worker RSS {info['max_worker_rss_mb']} MB; "
              f"{info['goals_per_game']} goals per game")
    if args.profile:
        target = Path(args.out) if args.profile is True else Path(args.profile)
        return profile(target, real, markdown, args.json)
    return 0


def register(sub) -> None:
    p = sub.add_parser("simulate", help="write a synthetic AutoTest batch (Layout A), or profile a batch against real files")
    p.add_argument("--games", type=options.COUNT.arg(), help="number of matches")
    p.add_argument("--out", help="batch directory to write")
    p.add_argument("--seed", type=options.SEED.arg(), default=0, help="batch seed: the same seed gives the same bytes")
    p.add_argument("--workers", type=options.WORKERS.arg(), default=1, help="worker processes")
    p.add_argument("--writers", default="9", help="unums of the players that write a file, e.g. 9,5")
    p.add_argument("--cycles", type=options.COUNT.arg(), default=schema.CYCLES_PER_MATCH, help="cycles per match (tests use fewer)")
    p.add_argument("--servers", type=options.COUNT.arg(), default=K.DEFAULT_SERVERS,
                   help="parallel rcssserver ports the names imitate (E6000, E6010, ...)")
    p.add_argument("--profile", nargs="?", const=True, default=None, metavar="DIR",
                   help="print the statistics of DIR (or of --out once written) next to the real files")
    p.add_argument("--real", help=f"real batch to compare with (default {DEFAULT_REAL} if present)")
    p.add_argument("--markdown", help="also write the comparison table to this file")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)
