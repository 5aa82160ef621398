"""Benchmark: the default recipe's gain against the number of training games, on one
warehouse.

    python bench/learning_curve.py --warehouse W --snapshot BASE --sizes 6,13,26,48 --minutes 8 --seeds 1 --json lc8.json

``--snapshot BASE`` names the games: its train games are the pool, its validation and test games
are held out at every size (``--test-from-train K`` / ``--validation-from-train K`` take the
first K games of the pool's order as test / validation games instead, for a base without
them). The pool is put in a fixed order (sorted by game id, then shuffled with ``--order-seed``),
and size k trains on its first k games: the subsets are nested, and the validation and test
games are the SAME at every size. Each size's snapshot is built through the project's front door,
``ss2d build-training --games ... --validation-games ... --test-games ...`` (``--no-flow``: the
same builder without a Prefect server), into ``--warehouse``, with the base's lookbacks; its id is
the builder's content hash, so a rerun reuses it.

At each size the recipe (``TrainConfig()`` with any ``--recipe FIELD=VALUE``) trains with
``--seeds`` seeds, and with ``--plain`` the plain loop beside it, by bench/train_recipe.py's own
workers (``train_arms``: one process and one torch thread each, the same budget on the CPU clock);
everything is scored by its ``score_seeds`` on ``--split`` (default test; make choices on
validation), the same way as bench/train_recipe.py: the recipe's network alone (bare) and served
(its blend), each as a mean paired gain over last-seen with its interval over seeds and games
(``bench.protocol.seeds_games_gain``; with one seed, over games only), the forgotten opponents'
error, and the plain loop's gain where trained.

Prints one table row per size and writes ``--json``. The full runs (the merger's; 8 and 30
CPU-minutes, on real games held out by batch with test games in BASE):

    python bench/learning_curve.py --warehouse W --snapshot BASE --sizes 6,13,26,52,100 --minutes 8 --seeds 1 --plain --json lc8.json
    python bench/learning_curve.py --warehouse W --snapshot BASE --sizes 6,13,26,52,100 --minutes 30 --seeds 1 --json lc30.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from bench.train_recipe import ARM_LABELS, parse_overrides, pct, score_seeds, train_arms  # noqa: E402


def game_order(game_ids: list[str], seed: int) -> list[str]:
    """The pool in its fixed order: sorted, then a seeded permutation (the first k = size k)."""
    ids = sorted(game_ids)
    return [ids[i] for i in np.random.default_rng(seed).permutation(len(ids))]


def plan_sizes(pool: list[str], validation: list[str], test: list[str], sizes: list[int], *,
               test_from_train: int = 0, validation_from_train: int = 0) -> dict:
    """The games of every size: ``{"test", "validation", "pool", "sizes": {k: train games}}``;
    the held-out games are taken off the front of ``pool`` (already in its order) when asked."""
    pool = list(pool)
    test = list(test) + pool[:test_from_train]
    pool = pool[test_from_train:]
    validation = list(validation) + pool[:validation_from_train]
    pool = pool[validation_from_train:]
    too_big = [k for k in sizes if k > len(pool)]
    if too_big:
        raise SystemExit(f"learning_curve: sizes {too_big} exceed the {len(pool)} training games of the pool")
    return {"test": test, "validation": validation, "pool": pool, "sizes": {k: pool[:k] for k in sizes}}


def build_size(warehouse: str, train: list[str], validation: list[str], test: list[str], lookbacks: list[int]) -> dict:
    """One size's snapshot by ``ss2d build-training`` (its summary, from ``--json``)."""
    cmd = [sys.executable, "-m", "cli.main", "build-training", "--warehouse", str(warehouse),
           "--games", ",".join(train + validation + test), "--validation-games", ",".join(validation),
           "--lookbacks", ",".join(map(str, lookbacks)), "--no-flow", "--json"]
    if test:
        cmd += ["--test-games", ",".join(test)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"learning_curve: ss2d build-training failed (exit {r.returncode}): "
                         f"{(r.stderr or r.stdout).strip().splitlines()[-1:]}")
    return json.loads(r.stdout)


def row(k: int, summary: dict, score: dict) -> dict:
    lb = str(score["lookback_scored"])
    o = score["over_seeds"]
    out = {"train_games": k, "snapshot": summary["snapshot_id"],
           "train_windows": (summary.get("windows", {}).get(lb) or {}).get("train"),
           "last_seen": score["baselines"]["last_seen"]["mean_pc_ge3"]}
    for a in o:
        out[a] = {"mean_pc_ge3": o[a]["mean_pc_ge3"]["mean"], "gain_vs_last_seen": score["gain_vs_last_seen"][a],
                  "forgotten": o[a]["forgotten"]["mean"], "epochs": o[a]["epochs"]["mean"]}
    if "gain_recipe_vs_plain" in score:
        out["recipe_vs_plain"] = score["gain_recipe_vs_plain"]
    return out


def table(rows: list[dict]) -> str:
    f = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    plain = any("plain" in r for r in rows)
    head = ["train games", "train windows", "last-seen (m)", "recipe pc>=3 (m)", f"{ARM_LABELS['recipe']} vs last-seen",
            f"{ARM_LABELS['served']} vs last-seen", "forgotten (m)", "recipe epochs"]
    if plain:
        head += ["plain pc>=3 (m)", "plain vs last-seen", "plain forgotten (m)", "plain epochs", "recipe vs plain"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        c = [str(r["train_games"]), str(r["train_windows"] or "-"), f(r["last_seen"]), f(r["recipe"]["mean_pc_ge3"]),
             pct(r["recipe"]["gain_vs_last_seen"]), pct(r["served"]["gain_vs_last_seen"]), f(r["recipe"]["forgotten"]),
             f"{r['recipe']['epochs']:.0f}"]
        if plain:
            c += [f(r["plain"]["mean_pc_ge3"]), pct(r["plain"]["gain_vs_last_seen"]), f(r["plain"]["forgotten"]),
                  f"{r['plain']['epochs']:.0f}", pct(r.get("recipe_vs_plain"))]
        lines.append("| " + " | ".join(c) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--warehouse", required=True, help="the warehouse (the per-size snapshots are built into it)")
    p.add_argument("--snapshot", required=True, help="base snapshot: its train games are the pool, its validation "
                   "and test games are held out at every size")
    p.add_argument("--sizes", required=True, help="numbers of training games, comma separated (e.g. 6,13,26,48)")
    p.add_argument("--minutes", type=float, default=8.0, help="budget per trainer (default 8)")
    p.add_argument("--clock", choices=("cpu", "wall"), default="cpu")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seeds", type=int, default=1, help="seeds per size (default 1)")
    p.add_argument("--seed", type=int, default=0, help="the first seed (default 0)")
    p.add_argument("--plain", action="store_true", help="train the plain loop beside the recipe at each size")
    p.add_argument("--split", choices=("validation", "test"), default="test", help="the split that scores (default test)")
    p.add_argument("--order-seed", type=int, default=0, help="seed of the pool's fixed order (default 0)")
    p.add_argument("--test-from-train", type=int, default=0, metavar="K", help="hold out the pool's first K games as test")
    p.add_argument("--validation-from-train", type=int, default=0, metavar="K",
                   help="hold out the next K games of the pool as validation")
    p.add_argument("--recipe", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a TrainConfig field of the recipe (repeatable)")
    p.add_argument("--out", default=None, help="work folder (default <warehouse>/bench/learning_curve-<time>)")
    p.add_argument("--json", default=None, help="write the figures here")
    args = p.parse_args(argv)
    try:
        sizes = sorted({int(x) for x in args.sizes.split(",") if x})
    except ValueError:
        p.error(f"--sizes {args.sizes!r}: comma-separated whole numbers")
    if not sizes or sizes[0] < 1 or args.minutes <= 0 or args.seeds < 1:
        p.error("--sizes must be >= 1, --minutes > 0, --seeds >= 1")
    overrides = parse_overrides(args.recipe)
    if "seed" in overrides:
        p.error("--recipe seed=...: use --seed and --seeds")
    from pipeline.paths import Warehouse
    from pipeline.snapshot import resolve_snapshot

    base = resolve_snapshot(args.snapshot, Warehouse.at(args.warehouse)).manifest
    ids = lambda split: [g.game_id for g in base.games_in(split)]  # noqa: E731
    plan = plan_sizes(game_order(ids("train"), args.order_seed), sorted(ids("validation")), sorted(ids("test")), sizes,
                      test_from_train=args.test_from_train, validation_from_train=args.validation_from_train)
    if not plan["validation"]:
        p.error(f"snapshot {base.snapshot_id} has no validation games: pass --validation-from-train K")
    if args.split == "test" and not plan["test"]:
        p.error(f"snapshot {base.snapshot_id} has no test games: pass --test-from-train K or --split validation")
    out = Path(args.out or Path(args.warehouse) / "bench" / f"learning_curve-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(args.seed, args.seed + args.seeds))
    arms = ("recipe", "plain") if args.plain else ("recipe",)
    print(f"split {args.split}: {len(plan['validation'])} validation and {len(plan['test'])} test games at every size, "
          f"pool of {len(plan['pool'])} (order seed {args.order_seed}); sizes {sizes}; seeds {seeds}; "
          f"{args.minutes} {args.clock}-minutes per trainer, {args.threads} thread(s); arms {', '.join(arms)}; "
          f"overrides {overrides or 'none'}", flush=True)
    rows, detail = [], []
    for k in sizes:
        t0 = time.perf_counter()
        summary = build_size(args.warehouse, plan["sizes"][k], plan["validation"], plan["test"], list(base.lookbacks))
        built = time.perf_counter() - t0
        t = train_arms(summary["snapshot_id"], args.warehouse, minutes=args.minutes, clock=args.clock,
                       threads=args.threads, seeds=seeds, out=out / f"n{k}", recipe_args=args.recipe, arms=arms)
        score = score_seeds(summary["snapshot_id"], args.warehouse, t["runs"], out / f"n{k}", split=args.split)
        rows.append(row(k, summary, score))
        detail.append({"train_games": k, "games": plan["sizes"][k], "build_s": built, "train_wall_s": t["wall_s"],
                       "snapshot": summary, "score": score})
        print(f"size {k}: snapshot {summary['snapshot_id']} ({built:.0f} s), trained in {t['wall_s']:.0f} s wall; "
              f"recipe {pct(score['gain_vs_last_seen']['recipe'])} over last-seen", flush=True)
    print()
    print(table(rows))
    covers = (rows[0]["recipe"]["gain_vs_last_seen"] or {}).get("covers", "-")
    print(f"\ngains: mean paired gain over last-seen at pos_count >= 3, 95 % interval over {covers}; "
          f"split {args.split}, the same {len(plan['test'] if args.split == 'test' else plan['validation'])} games at every size")
    if args.json:
        Path(args.json).write_text(json.dumps({"split": args.split, "base_snapshot": base.snapshot_id, "sizes": sizes,
                                               "seeds": seeds, "minutes": args.minutes, "clock": args.clock,
                                               "threads": args.threads, "overrides": overrides, "order": plan["pool"],
                                               "validation_games": plan["validation"], "test_games": plan["test"],
                                               "rows": rows, "detail": detail}, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
