"""Benchmark: the project's default training recipe against a plain torch loop, an honest
protocol: several seeds per arm, both arms scored the same way, the split named.

    python bench/train_recipe.py --snapshot SNAPSHOT --warehouse WAREHOUSE --minutes 8 --seeds 3 --split test
    python bench/train_recipe.py ... --split validation --recipe lookback=5     # a choice: validation only

Choices (a recipe field, a default) are made on ``--split validation``; ``--split test`` (the
default) is the final figure of a choice, run once per choice. The split is printed in the
output's first line and stored in the JSON.

Per seed ``s`` of ``--seed``, ..., ``--seed + --seeds - 1`` (default 0, 1, 2) the recipe
(``TrainConfig(seed=s)`` with the ``--recipe FIELD=VALUE`` overrides) and the plain loop (seed
``s``) train side by side: two processes, one torch thread each (``--threads``), the same budget
each, on each process's CPU clock (``--clock cpu``, the default: the machine is shared, and a
CPU-minute is the same work whatever else runs) or the wall clock (``--clock wall``). The seeds
run one after another.

The plain loop is the project's reference loop, written out here in plain torch so that nothing of
the project's trainer is shared with it: LSTM(184 -> 256) over the window, its last state ->
128 -> ReLU -> 44 outputs; for a held opponent the estimate is the noisy position plus 3 m x the
first two outputs of its slot, for a forgotten one (52.5, 34) m x the other two; MSE in metres
over the 22 coordinates, equal weights; Adam 1e-3 with a cosine decay over the budget; batch
256; the epoch kept is the one with the lowest validation error at pos_count >= 3.

Scoring: every trained model and the baselines in one ``training.evaluate.evaluate_snapshot``
call on the split's games, so every method is scored on the same (window, opponent) slots. The
headline comparison is **bare against bare**: the recipe's network without its per-pos_count
blend (``serve=model``) against the plain loop (which has none). The recipe's served (blended)
figure is shown beside it, labelled "served".

Printed: per seed, each arm's mean error at pos_count >= 3, its gain over last-seen, the
forgotten opponents' error, epochs and training samples per CPU-second; then the mean paired
gain of the recipe over the plain loop with its 95 % interval, and the seed-to-seed standard
deviation of each arm's error and gain. The interval (``bench.protocol.seeds_games_gain``)
covers **both the training noise and the games drawn**: each (seed, game) gives a paired
log-ratio of the two arms' mean errors on that game's slots; the variance of their mean is the
spread over games of the per-game mean over seeds plus the spread over seeds of the per-seed
mean over games, with a Welch-Satterthwaite Student-t quantile. The interval over games alone
(``training.promotion.paired_gain`` of the seed-averaged log-ratios) is printed beside it: it
does not see a seed's shift, common to every game. With ``--seeds 1`` only the games are covered,
and the output says so. ``--json PATH`` writes everything (per seed, per arm, the intervals, the
served model's per-bin check against last-seen).

The full runs (the merger's; on real games held out by batch, with test games):

    python bench/train_recipe.py --snapshot S --warehouse W --minutes 8 --seeds 3 --split validation --json val8.json
    python bench/train_recipe.py --snapshot S --warehouse W --minutes 8 --seeds 3 --split test --json test8.json
    python bench/train_recipe.py --snapshot S --warehouse W --minutes 30 --seeds 3 --split test --json test30.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402

from pipeline.paths import Warehouse  # noqa: E402
from pipeline.snapshot.features import held  # noqa: E402


# ---------------------------------------------------------------------------------------------
# the plain loop (reference)

class PlainLSTM(nn.Module):
    """The reference network; ``forward`` gives positions in metres (B, 22)."""

    def __init__(self):
        super().__init__()
        from training.models import OPP_XY_INDEX, TARGET_SCALE

        self.register_buffer("xy", torch.tensor(OPP_XY_INDEX))
        self.register_buffer("scale", torch.tensor(TARGET_SCALE))  # (52.5, 34) m per opponent
        self.lstm = nn.LSTM(184, 256, batch_first=True)
        self.head = nn.Sequential(nn.Linear(256, 128), nn.ReLU(), nn.Linear(128, 44))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, _ = self.lstm(x)
        out = self.head(h[:, -1])
        noisy = x[:, -1].index_select(1, self.xy)
        h = held(noisy[:, 0::2]).float().repeat_interleave(2, dim=1)
        return h * (noisy * self.scale + 3.0 * out[:, :22]) + (1 - h) * self.scale * out[:, 22:]


def plain_loop(snapshot: str, warehouse: str, lookback: int, minutes: float, clock: str, out: Path, seed: int) -> dict:
    from training.data import WindowDataset
    from training.evaluate import HEADLINE_POS_COUNT, position_errors, predict_model
    from pipeline.snapshot import resolve_snapshot

    torch.manual_seed(seed)
    snap = resolve_snapshot(snapshot, Warehouse.at(warehouse))
    tr = WindowDataset.from_snapshot(snap, "train", lookback)
    va = WindowDataset.from_snapshot(snap, "validation", lookback)
    model = PlainLSTM()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    now = time.process_time if clock == "cpu" else time.perf_counter
    t0, budget = now(), 60.0 * minutes
    best, epochs, history = math.inf, 0, []
    rng = np.random.default_rng(seed)
    pc = va.windows.pos_count
    ge3 = ~np.isnan(pc) & (np.nan_to_num(pc, nan=-1) >= HEADLINE_POS_COUNT)
    done, samples = False, 0
    while not done:
        order = rng.permutation(len(tr))
        model.train()
        for i in range(0, len(order), 256):
            frac = (now() - t0) / budget
            if frac >= 1:
                done = True
                break
            for g in opt.param_groups:
                g["lr"] = 1e-3 * 0.5 * (1 + math.cos(math.pi * frac))
            x, y = tr.batch(order[i:i + 256])
            loss = ((model(x) - y) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            samples += len(y)
        epochs += 1
        err = position_errors(predict_model(model, va.features, va.windows), va.windows.targets)
        v = float(err[ge3].mean())
        history.append({"epoch": epochs - 1, "val_pc_ge3": v, "val_forgotten": float(err[np.isnan(pc)].mean())})
        if v < best:
            best = v
            torch.save(model.state_dict(), out / "plain.pt")
    res = {"epochs": epochs, "best_val_pc_ge3": best, "history": history, "cpu_s": time.process_time(),
           "samples": samples, "train_cpu_s": now() - t0 if clock == "cpu" else None}
    (out / "plain.json").write_text(json.dumps(res))
    return res


def recipe(snapshot: str, warehouse: str, minutes: float, clock: str, threads: int, overrides: dict, out: Path,
           seed: int = 0) -> dict:
    from training.train import TrainConfig, train

    cfg = TrainConfig(snapshot=snapshot, warehouse=warehouse, max_minutes=minutes, budget_clock=clock,
                      num_threads=threads, progress=False, **{"seed": seed, **overrides})
    r = train(cfg)
    tr = json.loads((r.run_dir / "metrics.json").read_text())["training"]
    steps = sum(h.get("steps", 0) for h in r.history if h["epoch"] >= 0)
    res = {"run_id": r.run_id, "epochs": r.epochs_run, "best_epoch": r.best_epoch, "stopped": r.stopped,
           "best_val_metrics": r.best_val_metrics, "config": cfg.to_dict(), "cpu_s": time.process_time(),
           "samples": min(steps * cfg.batch_size, r.epochs_run * tr["n_train_windows"]),
           "train_cpu_s": tr["elapsed_s"] if clock == "cpu" else None, "mirror": tr.get("mirror")}
    (out / "recipe.json").write_text(json.dumps(res, default=str))
    return res


def parse_overrides(items: list[str]) -> dict:
    from training.train import TrainConfig

    fields = {f.name: f for f in TrainConfig.__dataclass_fields__.values()}
    out = {}
    for item in items:
        k, _, v = item.partition("=")
        if k not in fields:
            raise SystemExit(f"--recipe {item}: no TrainConfig field {k!r}")
        out[k] = json.loads(v) if v.lower() not in ("none",) else None
        if isinstance(fields[k].default, str) and not isinstance(out[k], str) and out[k] is not None:
            out[k] = v
    return out


# ---------------------------------------------------------------------------------------------
# the protocol: seeds x arms trained, then all scored together

ARMS = ("recipe", "plain")


def default_lookback(overrides: dict) -> int:
    from training.train import TrainConfig

    return int(overrides.get("lookback", TrainConfig.__dataclass_fields__["lookback"].default))


def train_arms(snapshot: str, warehouse: str, *, minutes: float, clock: str, threads: int, seeds: list[int],
               out: Path, recipe_args: list[str] = (), lookback_plain: int | None = None, arms=ARMS,
               parallel: int = 2) -> dict:
    """Train every (seed, arm) as its own process (``--worker``), ``parallel`` at a time in the
    order seed by seed, so that with both arms a seed's recipe and plain loop train side by side.
    ``recipe_args``: the ``--recipe FIELD=VALUE`` strings, passed on as given. Returns
    ``{"runs": {seed: {arm: the worker's JSON}}, "wall_s": ...}``; each seed's files are in
    ``out/seed<s>/``."""
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    running: list[tuple[int, str, subprocess.Popen]] = []
    t0 = time.perf_counter()

    def cmd(seed: int, arm: str) -> list[str]:
        c = [sys.executable, str(Path(__file__).resolve()), "--worker", arm, "--snapshot", str(snapshot),
             "--warehouse", str(warehouse), "--minutes", str(minutes), "--clock", clock, "--threads", str(threads),
             "--seed", str(seed), "--out", str(out / f"seed{seed}")]
        for r in recipe_args:
            c += ["--recipe", r]
        if lookback_plain:
            c += ["--lookback-plain", str(lookback_plain)]
        return c

    def wait_first() -> None:
        s, a, pr = running.pop(0)
        if pr.wait() != 0:
            for _, _, other in running:
                other.kill()
            raise SystemExit(f"{a} trainer of seed {s} failed (exit {pr.returncode})")

    for s in seeds:
        (out / f"seed{s}").mkdir(parents=True, exist_ok=True)
        for a in arms:
            if len(running) >= parallel:
                wait_first()
            running.append((s, a, subprocess.Popen(cmd(s, a), env=env)))
    while running:
        wait_first()
    runs = {s: {a: json.loads((out / f"seed{s}" / f"{a}.json").read_text()) for a in arms} for s in seeds}
    return {"runs": runs, "wall_s": time.perf_counter() - t0}


def method_names(seed: int) -> dict:
    return {"recipe": f"recipe s{seed}", "served": f"recipe s{seed} served", "plain": f"plain s{seed}"}


def samples_per_cpu_s(d: dict) -> float | None:
    """Training samples per CPU-second of a trainer's budget (its evaluation between epochs included)."""
    return d["samples"] / d["train_cpu_s"] if d.get("train_cpu_s") else None


def score_seeds(snapshot: str, warehouse: str, runs: dict, out: Path, *, split: str,
                lookback_plain: int | None = None) -> dict:
    """Score every seed's models (the recipe bare and served, the plain loop where trained) and
    the baselines on ``split`` in one evaluation (the same slots for all); per-seed figures, the
    mean paired gains with their interval over seeds and games (``bench.protocol.seeds_games_gain``)
    and the seed-to-seed standard deviations."""
    from bench.protocol import seeds_games_gain
    from pipeline.snapshot import resolve_snapshot
    from training.evaluate import CONFIDENCE, PC_LABELS, Method, evaluate_snapshot, game_sums, headline
    from training.promotion import never_worse_bins
    from training.registry import Registry

    wh = Warehouse.at(warehouse)
    snap = resolve_snapshot(snapshot, wh)
    reg = Registry(wh)
    seeds = sorted(runs)
    has_plain = all("plain" in runs[s] for s in seeds)
    methods = [Method("last_seen", "baseline"), Method("kinematic", "baseline")]
    for s in seeds:
        n = method_names(s)
        rid = runs[s]["recipe"]["run_id"]
        bare, cfg = reg.load(rid, served=False)
        served, _ = reg.load(rid)
        L = int(cfg["lookback"])
        methods += [Method(n["recipe"], "model", bare, L, rid), Method(n["served"], "model", served, L, rid)]
        if has_plain:
            pm = PlainLSTM()
            pm.load_state_dict(torch.load(out / f"seed{s}" / "plain.pt"))
            pm.eval()
            methods.append(Method(n["plain"], "model", pm, lookback_plain or L))
    res = evaluate_snapshot(snap, methods, split=split)
    rows = {r["method"]: r for r in headline(res)}
    ls = rows["last_seen"]["mean_pc_ge3"]
    names = [m.name for m in methods if m.name != "kinematic"]  # the slots last-seen and every model answer
    games, counts, sums = game_sums(res, names)
    col = dict(zip(names, sums))
    arms = ["recipe", "served"] + (["plain"] if has_plain else [])
    stack = {a: np.stack([col[method_names(s)[a]] for s in seeds]) for a in arms}
    ls_rows = np.tile(col["last_seen"], (len(seeds), 1))

    def gain(a, b):
        g = seeds_games_gain(a, b, counts, confidence=CONFIDENCE)
        return None if g is None else g.as_dict()

    per_seed = []
    for s in seeds:
        n = method_names(s)
        fig = {}
        for a in arms:
            r, run = rows[n[a]], runs[s]["plain" if a == "plain" else "recipe"]
            fig[a] = {"mean_pc_ge3": r["mean_pc_ge3"], "gain_vs_last_seen": 1 - r["mean_pc_ge3"] / ls,
                      "forgotten": r["mean_unknown"], "known": r["mean_known"], "epochs": run["epochs"],
                      "samples_per_cpu_s": samples_per_cpu_s(run)}
        per_bin = {}
        for label in PC_LABELS:
            _, c, sb = game_sums(res, [n["served"], "last_seen"], "pos_count", pos_count_bin=label)
            per_bin[label] = (c, sb[0], sb[1])
        fig["served_never_worse"] = never_worse_bins(per_bin, confidence=CONFIDENCE)
        per_seed.append({"seed": s, "run_id": runs[s]["recipe"]["run_id"], **fig})

    def spread(a, key):
        v = np.array([p[a][key] for p in per_seed], np.float64)
        return {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if len(v) > 1 else None}

    r = {"snapshot": snap.snapshot_id, "split": split, "seeds": seeds, "windows": len(res.windows),
         "lookback_scored": res.lookback, "games": int(len(games)), "games_scored": int((counts > 0).sum()),
         "slots_pc_ge3": int(counts.sum()), "confidence": CONFIDENCE,
         "baselines": {b: {"mean_pc_ge3": rows[b]["mean_pc_ge3"], "known": rows[b]["mean_known"],
                           "forgotten": rows[b]["mean_unknown"]} for b in ("last_seen", "kinematic")},
         "per_seed": per_seed,
         "over_seeds": {a: {k: spread(a, k) for k in ("mean_pc_ge3", "gain_vs_last_seen", "forgotten", "epochs")}
                        for a in arms},
         "gain_vs_last_seen": {a: gain(stack[a], ls_rows) for a in arms}}
    if has_plain:
        r["gain_recipe_vs_plain"] = gain(stack["recipe"], stack["plain"])
        r["gain_served_vs_plain"] = gain(stack["served"], stack["plain"])
    return r


ARM_LABELS = {"recipe": "recipe (network only)", "served": "recipe served (blend)", "plain": "plain loop"}


def pct(g: dict | None) -> str:
    if g is None:
        return "- (fewer than two games)"
    return f"{100 * g['value']:.1f} % [{100 * g['lo']:.1f}, {100 * g['hi']:.1f}]"


def report(r: dict) -> str:
    f = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    arms = list(r["over_seeds"])
    lines = [f"split {r['split'].upper()} of snapshot {r['snapshot']}: {r['games_scored']} games scored, "
             f"{r['windows']} windows (lookback {r['lookback_scored']}), {r['slots_pc_ge3']} slots at pos_count >= 3; "
             f"seeds {', '.join(map(str, r['seeds']))}",
             f"last-seen {f(r['baselines']['last_seen']['mean_pc_ge3'])} m, kinematic "
             f"{f(r['baselines']['kinematic']['mean_pc_ge3'])} m at pos_count >= 3", "",
             "| seed | arm | mean pc>=3 (m) | vs last-seen | forgotten (m) | epochs | samples/CPU-s |",
             "|---|---|---|---|---|---|---|"]
    for p in r["per_seed"]:
        for a in arms:
            d = p[a]
            sps = "-" if d["samples_per_cpu_s"] is None else f"{d['samples_per_cpu_s']:.0f}"
            lines.append(f"| {p['seed']} | {ARM_LABELS[a]} | {f(d['mean_pc_ge3'])} | {100 * d['gain_vs_last_seen']:.1f} % | "
                         f"{f(d['forgotten'])} | {d['epochs']} | {sps} |")
    lines += ["", "over seeds: mean (seed-to-seed sd)"]
    for a in arms:
        o = r["over_seeds"][a]
        sd = lambda k, scale=1.0, fmt=".3f": "-" if o[k]["sd"] is None else format(scale * o[k]["sd"], fmt)  # noqa: E731
        lines.append(f"  {ARM_LABELS[a]}: {o['mean_pc_ge3']['mean']:.3f} m ({sd('mean_pc_ge3')}), "
                     f"{100 * o['gain_vs_last_seen']['mean']:.1f} % over last-seen ({sd('gain_vs_last_seen', 100, '.1f')} "
                     f"points), forgotten {o['forgotten']['mean']:.2f} m ({sd('forgotten', 1.0, '.2f')})")
    g = r.get("gain_recipe_vs_plain")
    first = g or next((v for v in r["gain_vs_last_seen"].values() if v), None) or {}
    lines += ["", f"mean paired gain, {round(100 * r['confidence'])} % interval over {first.get('covers', '-')}:"]
    for a in arms:
        lines.append(f"  {ARM_LABELS[a]} vs last-seen: {pct(r['gain_vs_last_seen'][a])}")
    if "gain_recipe_vs_plain" in r:
        go = (g or {}).get("games_only")
        lines.append(f"  HEADLINE recipe (network only) vs plain loop: {pct(g)}"
                     + ("" if not go else f"   (over games only: {pct(go)})"))
        lines.append(f"  recipe served (blend) vs plain loop: {pct(r['gain_served_vs_plain'])}")
    worse = [(p["seed"], b["pos_count_bin"]) for p in r["per_seed"] for b in p["served_never_worse"] if b["ok"] is False]
    lines += ["", "served recipe against last-seen per pos_count bin (t interval over games, 1 cm tolerance): "
              + ("never worse in any bin, every seed" if not worse else
                 "WORSE in " + ", ".join(f"seed {s} bin {b}" for s, b in worse))]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--snapshot", required=True, help="snapshot id or directory")
    p.add_argument("--warehouse", required=True)
    p.add_argument("--minutes", type=float, default=8.0, help="budget per trainer (default 8)")
    p.add_argument("--clock", choices=("cpu", "wall"), default="cpu")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seeds", type=int, default=3, help="seeds per arm (default 3)")
    p.add_argument("--seed", type=int, default=0, help="the first seed (default 0): seeds SEED .. SEED+SEEDS-1")
    p.add_argument("--split", choices=("validation", "test"), default="test",
                   help="the split that scores (default test: a choice's final figure; make choices on validation)")
    p.add_argument("--recipe", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a TrainConfig field of the recipe (repeatable)")
    p.add_argument("--lookback-plain", type=int, default=None, help="plain loop lookback (default: the recipe's)")
    p.add_argument("--out", default=None, help="work folder (default <warehouse>/bench/train_recipe-<time>)")
    p.add_argument("--json", default=None, help="write the figures here")
    p.add_argument("--validation-only", action="store_true",
                   help="score nothing: print each trainer's best validation error (its own selection figure) and throughput")
    p.add_argument("--worker", choices=ARMS, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.minutes <= 0 or args.threads < 1 or args.seeds < 1:
        p.error("--minutes must be > 0, --threads >= 1 and --seeds >= 1")
    overrides = parse_overrides(args.recipe)
    if "seed" in overrides:
        p.error("--recipe seed=...: use --seed (the first seed) and --seeds")
    out = Path(args.out or Path(args.warehouse) / "bench" / f"train_recipe-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    if args.worker:
        torch.set_num_threads(args.threads)
        if args.worker == "plain":
            L = args.lookback_plain or default_lookback(overrides)
            plain_loop(args.snapshot, args.warehouse, L, args.minutes, args.clock, out, args.seed)
        else:
            recipe(args.snapshot, args.warehouse, args.minutes, args.clock, args.threads, overrides, out, args.seed)
        return 0
    seeds = list(range(args.seed, args.seed + args.seeds))
    if args.seeds < 3:
        print(f"note: {args.seeds} seed(s) per arm, fewer than the protocol's 3: "
              + ("the interval covers the games only, not the training noise" if args.seeds == 1 else
                 "the seed term of the interval rests on 2 seeds (1 degree of freedom): wide"), flush=True)
    print(f"split {args.split}; seeds {', '.join(map(str, seeds))}; {args.minutes} {args.clock}-minutes per trainer, "
          f"{args.threads} thread(s) each, recipe and plain loop side by side; overrides {overrides or 'none'}", flush=True)
    t = train_arms(args.snapshot, args.warehouse, minutes=args.minutes, clock=args.clock, threads=args.threads,
                   seeds=seeds, out=out, recipe_args=args.recipe, lookback_plain=args.lookback_plain)
    runs = t["runs"]
    if args.validation_only:
        f = lambda d: "-" if samples_per_cpu_s(d) is None else f"{samples_per_cpu_s(d):.0f}"  # noqa: E731
        for s in seeds:
            rec, plain = runs[s]["recipe"], runs[s]["plain"]
            v = (rec.get("best_val_metrics") or {}).get("pc_ge3")
            print(f"seed {s}: validation error pc>=3 (best epoch): recipe {'-' if v is None else f'{v:.3f} m'} "
                  f"({rec['epochs']} epochs, {f(rec)} samples/CPU-s), plain {plain['best_val_pc_ge3']:.3f} m "
                  f"({plain['epochs']} epochs, {f(plain)} samples/CPU-s); mirror pairs {rec.get('mirror')}")
        if args.json:
            Path(args.json).write_text(json.dumps({"split": "validation", "runs": runs, "overrides": overrides},
                                                  indent=2, default=str))
        return 0
    r = score_seeds(args.snapshot, args.warehouse, runs, out, split=args.split, lookback_plain=args.lookback_plain)
    r.update(minutes=args.minutes, clock=args.clock, threads=args.threads, wall_s=t["wall_s"],
             load_average=os.getloadavg(), overrides=overrides,
             runs={s: {a: {k: v for k, v in d.items() if k != "history"} for a, d in runs[s].items()} for s in seeds})
    print(report(r))
    print(f"\n{t['wall_s']:.0f} s wall for {len(seeds)} seed(s); overrides {overrides or 'none'}")
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
