"""``ss2d doctor``: check a warehouse against its manifest (see ``pipeline.ingest.doctor``).

One line per problem (``missing``, ``damaged``, ``orphaned``, ``dangling``, ``invalid``), exit 1
when there is any, 0 when the warehouse is sound, 2 when there is no warehouse to check. Notes
(``kept``: a stored game's new version was rejected; ``running``: an ingest writes a batch now,
whose fresh outputs are then not judged) are printed too, and leave the exit code alone.
"""

from __future__ import annotations

import sys


def run(args) -> int:
    from pipeline.ingest.doctor import check_warehouse, problems_of
    from pipeline.paths import Warehouse

    wh = Warehouse.at(args.warehouse).check_root()  # a file given as the warehouse: one line saying so
    try:
        findings = check_warehouse(wh, full=not args.quick)
    except FileNotFoundError as exc:
        print(f"ss2d doctor: {exc} (pass --warehouse DIR)", file=sys.stderr)
        return 2
    for f in findings:
        print(f.line(wh.root))
    problems = problems_of(findings)
    running = [f for f in findings if f.kind == "running"]
    if running:
        print(f"ss2d doctor: an ingest is running ({', '.join(f.path for f in running)}): its fresh outputs are "
              f"not orphans; check again when it has finished", file=sys.stderr)
    if problems:
        print(f"ss2d doctor: {len(problems)} problems in {wh.root}; `ss2d ingest` of a batch repairs its "
              f"damaged or missing outputs and removes its orphans", file=sys.stderr)
        return 1
    print(f"ss2d doctor: {wh.root} matches its manifest" + (", apart from what the running ingest writes"
                                                            if running else ""), file=sys.stderr)
    return 0


def register(sub) -> None:
    p = sub.add_parser("doctor", help="check a warehouse's files against its manifest (missing, damaged, orphaned)")
    p.add_argument("--warehouse", help="warehouse root (default $SS2D_WAREHOUSE or <repo>/warehouse)")
    p.add_argument("--quick", action="store_true",
                   help="sizes and magic bytes only (what a re-ingest checks), no CRC-32 / sha256 read")
    p.set_defaults(func=run)
