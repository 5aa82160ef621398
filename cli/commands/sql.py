"""``ss2d sql NAME``: run ``sql/analysis/NAME.sql`` (or ``--file F``) on the warehouse, print a table.

``NAME`` is one of ``ss2d sql --list`` (a name, never a path). Queries run on a read-only,
confined connection (the refresh before them writes; ``pipeline.warehouse.db.confine``): without
``--write`` no statement writes or deletes a file anywhere - only SELECT statements run (DuckDB's
parser says which kind each one is), and DuckDB's settings keep every file outside the lake's
frames and the snapshots out of reach (so a query reads the warehouse's own data, not other files
on the machine), install or load no extension, and are locked against ``SET``. A ``--file`` with
``--write`` runs as the DuckDB CLI would run it: it may write the database and any file.

The result streams: the rows shown are fetched (``--limit``, default 40), the rest neither fetched
nor counted unless ``--count`` asks; ``--all`` and ``--csv`` print every row as it comes. Memory
stays flat in the size of the result (``--plot`` reads the result whole: it draws every row).

The same files run in the plain DuckDB CLI (``duckdb warehouse/ss2d.duckdb < sql/analysis/NAME.sql``,
the ``duckdb`` binary of the venv, from the duckdb-cli package) straight after an ingest: every
ingest refreshes the derived tables.

``--plot out.png`` draws the figure the file's ``-- plot:`` line declares (``cli.sqlplot``).
"""

from __future__ import annotations

import csv
import sys
import time
from pathlib import Path

import duckdb

from cli.sqlplot import as_number
from pipeline import options
from pipeline.errors import UsageError, WarehouseBusy

def _cell(v) -> str:
    if v is None:
        return "NULL"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _line(cells: list[str], widths: list[int]) -> str:
    return "  ".join(c.rjust(w) if as_number(c) is not None else c.ljust(w) for c, w in zip(cells, widths))


def rows_of(batch) -> list[tuple]:
    """The rows of a record batch or table as tuples (two columns may share a name)."""
    return list(zip(*(c.to_pylist() for c in batch.columns)))


def format_table(table, limit: int | None) -> str:
    """A table's rows as aligned text, at most ``limit`` of them (None: all), then a line that
    says how many rows there were."""
    names = table.column_names
    body = [[_cell(v) for v in r] for r in rows_of(table if limit is None else table.slice(0, limit))]
    widths = [max([len(n)] + [len(b[i]) for b in body]) for i, n in enumerate(names)]
    lines = ["  ".join(n.ljust(w) for n, w in zip(names, widths)), "  ".join("-" * w for w in widths)]
    lines += [_line(b, widths) for b in body]
    if limit is not None and table.num_rows > limit:
        lines.append(f"... {table.num_rows - limit} more rows ({table.num_rows} in all; --all shows them)")
    else:
        lines.append(f"({table.num_rows} rows)")
    return "\n".join(lines)


def head(reader, n: int):
    """The first ``n`` rows of a record-batch stream (a table) and the rows read so far (more than
    ``n`` when more follow): reads batches only until it has ``n + 1`` rows, the rest is never
    fetched."""
    import pyarrow as pa

    got, have = [], 0
    for batch in reader:
        got.append(batch)
        have += batch.num_rows
        if have > n:
            break
    return pa.Table.from_batches(got, schema=reader.schema).slice(0, n), have


def print_stream(reader, out, *, limit: int | None, count: bool) -> int:
    """Print a result stream as aligned text: the first ``limit`` rows (None: every row, in
    blocks as they come; column widths from the first block), then the count line. Holds at
    most one block of rows. Returns the rows printed."""
    names = reader.schema.names
    if limit is not None:
        table, have = head(reader, limit)
        print(format_table(table, None).rsplit("\n", 1)[0], file=out)
        if have <= limit:
            print(f"({table.num_rows} rows)", file=out)
        elif count:
            total = have + sum(b.num_rows for b in reader)  # counted as they stream by, not kept
            print(f"... {total - limit} more rows ({total} in all; --all shows them)", file=out)
        else:
            print("... more rows (not counted: --count counts them, --all shows them)", file=out)
        return table.num_rows
    widths = None
    printed = 0
    for batch in reader:
        body = [[_cell(v) for v in row] for row in rows_of(batch)]
        if widths is None:
            widths = [max([len(n)] + [len(b[i]) for b in body]) for i, n in enumerate(names)]
            print("  ".join(n.ljust(w) for n, w in zip(names, widths)), file=out)
            print("  ".join("-" * w for w in widths), file=out)
        for b in body:
            print(_line(b, widths), file=out)
        printed += len(body)
    if widths is None:
        widths = [len(n) for n in names]
        print("  ".join(names), file=out)
        print("  ".join("-" * w for w in widths), file=out)
    print(f"({printed} rows)", file=out)
    return printed


def run(args) -> int:
    from pipeline.warehouse import db
    from pipeline import warehouse as W
    from pipeline.warehouse import queries
    from pipeline.snapshot.view import renew_windows_view
    from pipeline.paths import Warehouse

    if args.list:
        for n in queries.analysis_names():
            print(n)
        return 0
    if not args.name and not args.file and not args.tests:
        raise UsageError("nothing to run", fix="give an analysis NAME (see --list), --file PATH or --tests")
    if args.name and args.file:
        raise UsageError("give an analysis NAME or --file PATH, not both")
    if args.write and not args.file:
        raise UsageError("--write is for --file only", fix="the analyses and the tests run read-only")
    # what to run is settled before the database is opened
    path = None if args.tests else Path(args.file) if args.file else queries.analysis_path(args.name)
    if path is not None and not path.is_file():
        raise UsageError(f"no SQL file at {path}", fix="give the path of a .sql file to --file")
    text = path.read_text() if path is not None else None
    if text is not None and not args.write:
        try:
            # no statement that could write runs read-only (the connection's settings are the
            # first guard: pipeline.warehouse.db.confine)
            queries.check_reads_only(text, str(path))
        except duckdb.ParserException as exc:
            raise UsageError(f"{path}: {str(exc).splitlines()[0]}",
                             fix="fix the query (the warehouse's tables: docs/data-dictionary.md)") from None
    wh = Warehouse.at(args.warehouse)
    busy = False
    if not args.no_refresh:
        # the refresh writes (views, the incremental tables): a writer's turn, a short wait (without
        # it the query reads the last committed state)
        try:
            con = db.connect(wh, wait_s=None if args.write else min(db.lock_wait_s(), db.READER_WAIT_S))
        except WarehouseBusy as exc:
            if args.write:
                raise
            print(f"ss2d sql: {exc.cause}; querying its last committed state, not refreshed", file=sys.stderr)
            busy = True
        else:
            try:
                W.refresh(con, wh)
                renew_windows_view(con, wh)  # fct_windows over the snapshots there now
            finally:
                con.close()
    # queries read: read-only and confined (a copy of the last committed state while another
    # process writes), unless --write was asked for a --file
    con = db.connect(wh) if args.write else db.connect(wh, read_only=True, copy_when_busy=True, confined=True,
                                                       wait_s=0 if busy else None)
    try:
        if args.tests:
            results = W.run_sql_tests(con)
            for r in results:
                print(f"{'ok  ' if r.ok else 'FAIL'} {r.name} ({r.failures} rows, {r.seconds:.2f} s)")
                for s in r.sample:
                    print(f"       {s}")
            return 0 if all(r.ok for r in results) else 1
        t0 = time.perf_counter()
        try:
            reader = queries.open_query(con, text)
            if args.plot:
                table = reader.read_all()  # the figure draws every row
            elif args.csv:
                w = csv.writer(sys.stdout)
                w.writerow(reader.schema.names)
                for batch in reader:
                    w.writerows(rows_of(batch))
            else:
                print_stream(reader, sys.stdout, limit=None if args.all else args.limit, count=args.count)
        except duckdb.Error as exc:
            _query_error(exc, args, path, wh)
            raise
        seconds = time.perf_counter() - t0
    finally:
        con.close()
    if not args.csv:
        print(f"{path.stem}: {seconds:.2f} s", file=sys.stderr)
    if args.plot:
        print(format_table(table, None if args.all else args.limit))
        from cli.sqlplot import parse_plot, plot_table

        spec = parse_plot(text)
        if spec is None:
            print(f"{path}: no '-- plot:' line, nothing to draw", file=sys.stderr)
            return 1
        plot_table(table, spec, args.plot, path.stem)
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0


def _query_error(exc: Exception, args, path: Path, wh) -> None:
    """One line for the query errors a user can fix (raises), else nothing (the caller re-raises)."""
    from pipeline import warehouse as W

    first = str(exc).splitlines()[0]
    if isinstance(exc, duckdb.PermissionException):
        # a file outside the lake and the snapshots (pipeline.warehouse.db.confine)
        raise UsageError(f"{path}: {first}",
                         fix="without --write a query reads only the warehouse's lake and snapshots and "
                             "writes no file; pass --write to run it as it is") from None
    if args.file and not args.write and "read-only" in str(exc):
        raise UsageError(f"{path} writes to the warehouse ({first})",
                         fix="files run read-only; pass --write to let it write") from None
    W.raise_if_damaged(wh)
    if args.file and not isinstance(exc, duckdb.InternalException):
        # the user's own query: its mistake is one line, DuckDB's first
        raise UsageError(f"{path}: {first}",
                         fix="fix the query (the warehouse's tables: docs/data-dictionary.md)") from None


def register(sub) -> None:
    p = sub.add_parser("sql", help="run an analysis query (sql/analysis/NAME.sql) on the warehouse")
    p.add_argument("name", nargs="?", help="analysis name, one of --list")
    p.add_argument("--file", metavar="PATH", help="run this SQL file instead (read-only unless --write)")
    p.add_argument("--write", action="store_true",
                   help="let the --file statements write: the database, and files (COPY, EXPORT...) anywhere "
                        "(default: SELECT statements only, on the warehouse's lake and snapshots, no file written)")
    p.add_argument("--warehouse", help="warehouse root (default $SS2D_WAREHOUSE or <repo>/warehouse)")
    p.add_argument("--plot", metavar="PNG", help="draw the file's figure into PNG")
    p.add_argument("--limit", type=options.ROW_LIMIT.arg(), default=40, help="rows to print (default 40)")
    p.add_argument("--all", action="store_true", help="print every row")
    p.add_argument("--count", action="store_true",
                   help="count the rows beyond --limit (they stream past, not kept); default: say only that more follow")
    p.add_argument("--csv", action="store_true", help="CSV on stdout")
    p.add_argument("--list", action="store_true", help="list the analyses")
    p.add_argument("--tests", action="store_true", help="run the sql/tests assertions")
    p.add_argument("--no-refresh", action="store_true",
                   help="do not refresh the views and intermediate tables first (opens read-only)")
    p.set_defaults(func=run)
