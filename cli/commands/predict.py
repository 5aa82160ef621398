"""``ss2d predict``: one model's predictions of one ingested game as an MCAP file for Foxglove,
beside the game's archive (``pipeline.viewing.predictions``), and the model's filled-in Foxglove layout
beside its predictions. The game is scored the way ``ss2d evaluate --batch`` scores a batch (a
snapshot of the game, ``evaluate_snapshot``), so the file holds the very positions an
evaluation scores; no metrics are stored."""

from __future__ import annotations

import json

from pipeline import options
from pipeline.errors import UsageError


def check_game(wh, game_id: str) -> None:
    """A ``UsageError`` unless the manifest stores ``game_id`` (in any batch): the lookup
    ``ss2d replay`` makes (``manifest.stored_game``)."""
    from pipeline import paths
    from pipeline.warehouse import db
    from pipeline.ingest import manifest

    paths.check_id("game id", game_id)
    if wh.database.is_file():
        con = db.connect(wh, read_only=True, copy_when_busy=True)
        try:
            if manifest.stored_game(con, game_id):
                return
        finally:
            con.close()
    raise UsageError(f"game {game_id!r} is not in the warehouse {wh.root}",
                     fix="give the game id of an ingested game (the ingest report lists them)")


def run(args) -> int:
    from pipeline.paths import Warehouse
    from pipeline.viewing.predictions import topics, write_layout
    from pipeline.snapshot import open_snapshot
    from training.evaluate import Method, evaluate_snapshot, game_snapshot
    from training.game_predictions import REFERENCE, write_game_predictions, write_layouts
    from training.registry import Registry

    from cli.commands.evaluate import model_methods

    wh = Warehouse.at(args.warehouse)
    check_game(wh, args.game)
    methods = [Method(REFERENCE, "baseline")] + model_methods(Registry(wh), [args.model])
    snap = open_snapshot(game_snapshot(wh, args.game))
    res = evaluate_snapshot(snap, methods, split="test", lookback=args.lookback, source_kind="game",
                            source_id=args.game)
    files = write_game_predictions(res, snap, wh, methods)
    model = methods[-1]
    out = {"model_id": model.run_id, "game_id": args.game, "snapshot_id": snap.snapshot_id, "lookback": res.lookback,
           "topics": topics(model.run_id), "files": files,
           "layouts": write_layouts(wh, [model.run_id])}
    if args.layout:
        out["layout"] = str(write_layout(args.layout, model.run_id))
    if args.json:
        print(json.dumps(out, indent=2, default=str))
    else:
        for f in files:
            print(f"{f['path']}: {f['messages'][out['topics']['denoised']]} scored cycles")
        print(f"Foxglove layout for {model.run_id}: {out['layouts'][0]['path']}")
        if args.layout:
            print(f"Foxglove layout for {model.run_id} (a copy): {args.layout}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("predict", help="one model's predictions of one game as an MCAP file for Foxglove")
    p.add_argument("--model", default="champion", help="run id, prefix, 'champion' (default) or 'latest'")
    p.add_argument("--game", required=True, help="a game id in the warehouse")
    p.add_argument("--lookback", type=options.LOOKBACK.arg(), default=None,
                   help="window set (default: the largest the model needs, >= 5, as ss2d evaluate)")
    p.add_argument("--layout", default=None,
                   help="also write a copy of the model's Foxglove layout (docs/foxglove/ss2d-layout.template.json "
                        "filled in with its topics; always written beside its predictions) to this file")
    p.add_argument("--warehouse", default=None)
    p.add_argument("--json", action="store_true", help="print the files written as JSON")
    p.set_defaults(func=run)
