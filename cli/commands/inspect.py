"""``ss2d inspect FILE...``: layout, rows, cycle range, PlayOn sequences, unknown opponents, verdict."""

from __future__ import annotations

import json
import sys


from pipeline import schema
from pipeline.ingest.gamefile import playon_sequences, read_game


def inspect_file(path: str) -> dict:
    gf = read_game(path)
    out = {"file": path, "layout": gf.layout, "sha256": gf.sha256, "game_id": gf.game_id, "rows": 0,
           "cycle_min": None, "cycle_max": None, "sequences": 0, "unknown_opponent_share": None,
           "observer_unum": gf.observer_unum, "valid": gf.ok, "problems": [p.to_dict() for p in gf.report.problems]}
    t = gf.table
    if t is not None and t.num_rows:
        cycles = t.column("cycle").to_numpy()
        unknown = sum(t.column(f"n_{o}_x").null_count for o in schema.OPPONENTS)
        out.update(rows=t.num_rows, cycle_min=int(cycles.min()), cycle_max=int(cycles.max()),
                   sequences=playon_sequences(cycles),
                   unknown_opponent_share=unknown / (t.num_rows * schema.N_PLAYERS))
    return out


def format_text(info: dict) -> str:
    lines = [info["file"]]
    lines.append(f"  layout      {info['layout'] or '-'}")
    lines.append(f"  rows        {info['rows']}")
    if info["rows"]:
        lines.append(f"  cycles      {info['cycle_min']}..{info['cycle_max']}")
        lines.append(f"  sequences   {info['sequences']} PlayOn")
        lines.append(f"  unknown opp {100 * info['unknown_opponent_share']:.1f} % of opponent slots")
        lines.append(f"  observer    {info['observer_unum']}")
    lines.append(f"  game_id     {info['game_id']}")
    lines.append(f"  verdict     {'valid' if info['valid'] else 'INVALID'}")
    for p in info["problems"]:
        lines.append(f"    - {p['message']}")
    return "\n".join(lines)


def run(args) -> int:
    infos = [inspect_file(f) for f in args.files]
    if args.json:
        json.dump(infos, sys.stdout, indent=2)
        print()
    else:
        print("\n".join(format_text(i) for i in infos))
    return 0 if all(i["valid"] for i in infos) else 1


def register(sub) -> None:
    p = sub.add_parser("inspect", help="inspect match files: layout, rows, sequences, verdict")
    p.add_argument("files", nargs="+", help="CSV files (layout A, B or C)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=run)
