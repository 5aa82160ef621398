"""``ss2d build-training``: materialize a training snapshot of the warehouse.

The options make one ``pipeline.snapshot.spec.SnapshotSpec`` (checked, with the reads of
``pipeline.snapshot.plan.preflight``, before Prefect starts); it runs the ``build-training``
Prefect flow with it, or with ``--no-flow`` the flow's one step in this process, no Prefect
server: ``pipeline.snapshot.build.build_snapshot`` (the ``sql/tests`` assertions unless
``--no-check``, then the build).
"""

from __future__ import annotations

import argparse
import json
import sys

from pipeline import options
from pipeline.paths import ID_PATTERN, Warehouse
from pipeline.snapshot.plan import preflight
from pipeline.snapshot.spec import DEFAULT_LOOKBACKS, DEFAULTS, SnapshotSpec
from pipeline.snapshot.splits import METHODS


def _list(v: str | None) -> list[str]:
    return [x for x in (v or "").split(",") if x]


#: the command line's names of the options ``check_batch_ids`` checks
CLI_NAMES = {"batches": "--batches", "validation_batches": "--validation-batches", "test_batches": "--test-batches"}


#: the word ``--min-games`` takes for the retrain flow's floors (``training.promotion.RETRAIN_MIN_GAMES``)
RETRAIN_FLOORS = "retrain"


def min_games_arg(text: str) -> list[int]:
    """``--min-games``: three whole numbers (train, validation, test) or ``retrain``."""
    if text.strip() == RETRAIN_FLOORS:
        from training.promotion import RETRAIN_MIN_GAMES

        return list(RETRAIN_MIN_GAMES)
    words = [w.strip() for w in text.split(",")]
    if len(words) != 3 or not all(w.isdigit() for w in words):
        raise argparse.ArgumentTypeError(f"three whole numbers (train,validation,test) or {RETRAIN_FLOORS!r}, "
                                         f"got {text!r}")
    return [int(w) for w in words]


def run(args) -> int:
    # every check before any work (and before Prefect starts): the spec, then the reads
    wh = Warehouse.at(args.warehouse).check_root()
    spec = SnapshotSpec.from_parameters(
        lookbacks=args.lookbacks, split_method=args.split, fractions=args.fractions, salt=args.salt,
        validation_batches=_list(args.validation_batches), test_batches=_list(args.test_batches),
        validation_games=_list(args.validation_games), test_games=_list(args.test_games), min_games=args.min_games,
        unknown=args.unknown, batches=_list(args.batches) or None, games=_list(args.games) or None,
        snapshot_id=args.snapshot_id, row_targets=args.row_targets, check=not args.no_check)
    preflight(wh, spec, names=CLI_NAMES)
    if args.no_flow:  # the flow's one step, in this process
        from pipeline.snapshot.build import build_snapshot

        summary = build_snapshot(wh, spec).summary()
    else:
        from flows.build_training import build_training
        from cli.commands.server import flow_api

        with flow_api("ss2d build-training"):  # the project's server, else a temporary one given time to start
            summary = build_training(warehouse_root=args.warehouse, **spec.parameters(run=False))
    if args.json:
        json.dump(summary, sys.stdout, indent=2, default=str)
        print()
    else:
        print(f"snapshot {summary['snapshot_id']}  {summary['path']}")
        print(f"  rows     {summary['n_rows']}")
        print("  games    " + ", ".join(f"{k} {v}" for k, v in summary["games"].items()))
        for L, c in summary["windows"].items():
            print(f"  L={L:<3}    " + ", ".join(f"{k} {v}" for k, v in c.items()))
        print("  seconds  " + ", ".join(f"{k} {v}" for k, v in summary["seconds"].items()))
    return 0


def register(sub) -> None:
    p = sub.add_parser("build-training", help="materialize a training snapshot (features, windows, split manifest)")
    p.add_argument("--warehouse", help="warehouse root (default $SS2D_WAREHOUSE or <repo>/warehouse)")
    p.add_argument("--lookbacks", type=options.LOOKBACK.list_arg(), default=list(DEFAULT_LOOKBACKS),
                   help=f"window lengths, comma separated, each {options.LOOKBACK.describe()} "
                        f"(default {','.join(map(str, DEFAULT_LOOKBACKS))})")
    p.add_argument("--split", choices=list(METHODS), help="split method (default: hash, or batch/games "
                   "when hold-out lists are given)")
    p.add_argument("--fractions", type=options.FRACTION.list_arg(), default=list(DEFAULTS.split.fractions),
                   help="train,validation,test fractions of the hash split (each 0 to 1, summing to 1)")
    p.add_argument("--salt", default=DEFAULTS.split.salt, help="salt of the hash split")
    p.add_argument("--min-games", type=min_games_arg, default=[0, 0, 0], metavar="TRAIN,VALIDATION,TEST",
                   help="the fewest games per split (the hash split tops validation and test up from the games "
                        "ranked by hash; too few games are refused); "
                        f"{RETRAIN_FLOORS!r}: the retrain flow's floors (default 0,0,0: none)")
    p.add_argument("--validation-batches", help="batches held out for validation (comma separated)")
    p.add_argument("--test-batches", help="batches held out for test (comma separated)")
    p.add_argument("--validation-games", help="game ids for validation (comma separated)")
    p.add_argument("--test-games", help="game ids for test (comma separated)")
    p.add_argument("--unknown", choices=["paper", "code"], default="paper",
                   help="unknown positions: paper (-105, -68) or code (-105, -105)")
    p.add_argument("--batches", help="only these batches (comma separated)")
    p.add_argument("--games", help="only these game ids (comma separated)")
    p.add_argument("--snapshot-id", help=f"default: a hash of the parameters and the games' sha256; must match {ID_PATTERN}")
    p.add_argument("--row-targets", action="store_true", help="also write the 22 targets per row into rows.parquet")
    p.add_argument("--no-check", action="store_true", help="skip the sql/tests assertions before building")
    p.add_argument("--no-flow", action="store_true", help="run the builder directly, without Prefect")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)
