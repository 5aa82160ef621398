"""The read side of the warehouse: the analyses by name, and running a SQL text that only reads
(``ss2d sql``): DuckDB's parser says which statements a text holds, anything but a SELECT is
refused before it runs (``check_reads_only``, beside the connection's own confinement,
``pipeline.warehouse.db.confine``), and the last statement's result streams in batches
(``open_query``) rather than arriving whole."""

from __future__ import annotations

from pathlib import Path

import duckdb
import pyarrow as pa

from pipeline.errors import UsageError
from pipeline.paths import SQL_DIR
from pipeline.warehouse import sql_files


def analysis_path(name: str, sql_dir: Path = SQL_DIR) -> Path:
    """The file of analysis ``name``, one of ``analysis_names()`` (a name, never a path)."""
    names = analysis_names(sql_dir)
    if name not in names:
        raise UsageError(f"no analysis named {name!r}",
                         fix=f"use one of `ss2d sql --list` ({', '.join(names)}), or --file PATH for another file")
    return sql_dir / "analysis" / f"{name}.sql"


def analysis_names(sql_dir: Path = SQL_DIR) -> list[str]:
    return [p.stem for p in sql_files("analysis", sql_dir)]


#: the statements a read-only run may hold (DuckDB's parser says which kind each one is): a
#: SELECT (with, from, values, show, describe, summarize, a pragma that reads). Any other kind
#: (COPY, EXPORT, INSTALL/LOAD, ATTACH, CREATE, SET, EXPLAIN ANALYZE of one, CALL...) may write.
READ_ONLY_STATEMENTS = (duckdb.StatementType.SELECT,)


def statements(text: str) -> list:
    """The statements of a SQL text, by DuckDB's own parser (a ``duckdb.ParserException`` for a
    text it cannot parse); comments-only texts have none."""
    return list(duckdb.extract_statements(text))


def check_reads_only(text: str, where: str) -> None:
    """A ``UsageError`` naming the first statement of ``text`` that is not a SELECT (it could
    write a file or the database). The second guard of a read-only run, beside the connection's
    DuckDB settings (``pipeline.warehouse.db.confine``): those stop any file access outside the lake and
    the snapshots; this stops a ``COPY``/``EXPORT`` into them."""
    for i, st in enumerate(statements(text), 1):
        if st.type not in READ_ONLY_STATEMENTS:
            first = " ".join(st.query.split())[:60]
            raise UsageError(f"{where}: statement {i} ({st.type.name}: {first!r}) may write, and queries run read-only",
                             fix="only SELECT statements run without --write; pass --write to run the file as it is")


def open_query(con: duckdb.DuckDBPyConnection, text: str, *, batch_rows: int = 2048) -> pa.RecordBatchReader:
    """Run a SQL text (several statements allowed) and stream the last one's result: its rows
    come as DuckDB produces them (``batch_rows`` at a time), never all at once, so a caller that
    reads a few rows of a huge result holds only those."""
    sts = statements(text)
    if not sts:
        return pa.RecordBatchReader.from_batches(pa.schema([]), [])
    for st in sts[:-1]:
        con.execute(st)
    return con.execute(sts[-1]).to_arrow_reader(batch_rows)


def run_query(con: duckdb.DuckDBPyConnection, text: str) -> pa.Table:
    """Run a SQL text (several statements allowed); the last one's result, whole."""
    return open_query(con, text).read_all()
