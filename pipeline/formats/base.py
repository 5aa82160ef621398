"""What every layout reader/writer shares: the file-column map, typed parsing through
pyarrow, the slow diagnostic pass that locates a parse failure, and the frame <-> matrix
conversions the writers use.

A layout is a class with a column map (file field index -> canonical column) and three
methods: ``read`` (bytes -> canonical Arrow table), ``write`` (canonical table -> bytes)
and ``normalize`` (the canonical table reduced to what the layout can carry, which is what
``read(write(t))`` returns).
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from pipeline import schema
from pipeline.formats import fastcsv
from pipeline.problems import Problem, Reason, make_problem

#: Name of a file field that is not a canonical column (second cycle, trailing empty field).
CYCLE_CHECK = "_cycle2"
TRAILING = "_end"
BLOCK_SIZE = 1 << 20  # 1 MB blocks: a 10 MB file parses in several blocks, threads can help


class ParseFailure(Exception):
    """Raised by a reader when the bytes do not parse; carries the located problem."""

    def __init__(self, problem: Problem):
        super().__init__(problem.message)
        self.problem = problem


@dataclass(frozen=True)
class FileColumn:
    """One field of a file: its canonical column (or a marker) and its parse type."""

    name: str
    type: pa.DataType


class Layout:
    """Base of the per-layout readers and writers."""

    name: str = "?"
    n_fields: int = 0
    description: str = ""
    header_allowed: bool = False

    #: file fields in order
    file_columns: tuple[FileColumn, ...] = ()

    # -- sniffing ---------------------------------------------------------------------------
    @classmethod
    def matches(cls, first_line: str) -> bool:
        return first_line.count(",") + 1 == cls.n_fields

    # -- reading ----------------------------------------------------------------------------
    def parse(self, data: bytes, source: str, *, use_threads: bool = False, skip_rows: int = 0) -> pa.Table:
        """Typed parse of the whole file: the compiled fast path (``fastcsv``) for well-formed
        bytes, else pyarrow, whose failure is located and raised."""
        if skip_rows and not _skip_lines(data, skip_rows).strip():
            # a header line alone (the caller rejects a table of no rows: ``empty_file``)
            return pa.table({c.name: pa.array([], c.type) for c in self.file_columns if c.name != TRAILING})
        fields = self._fast_fields()
        if fields is not None:
            fast = fastcsv.parse(_skip_lines(data, skip_rows), *fields)
            if fast is not None:
                return fast
        return self.parse_general(data, source, use_threads=use_threads, skip_rows=skip_rows)

    @functools.cache
    def _fast_fields(self) -> tuple[tuple, tuple] | None:
        """Names and types for ``fastcsv.parse``, or None when this layout's types are outside
        the fast path (B and C: float64 columns)."""
        types = tuple(None if c.name == TRAILING else c.type for c in self.file_columns)
        if not fastcsv.supports(types):
            return None
        return tuple(None if c.name == TRAILING else c.name for c in self.file_columns), types

    def parse_general(self, data: bytes, source: str, *, use_threads: bool = False, skip_rows: int = 0) -> pa.Table:
        """Typed parse of the whole file with pyarrow; a failure is located and raised."""
        names = [c.name for c in self.file_columns]
        read_opts = pacsv.ReadOptions(column_names=names, use_threads=use_threads, block_size=BLOCK_SIZE,
                                      skip_rows=skip_rows)
        conv = pacsv.ConvertOptions(column_types={c.name: c.type for c in self.file_columns},
                                    include_columns=[n for n in names if n != TRAILING],
                                    null_values=list(fastcsv.NULL_TOKENS), strings_can_be_null=False,
                                    quoted_strings_can_be_null=False)
        try:
            return pacsv.read_csv(pa.py_buffer(data), read_options=read_opts, convert_options=conv)
        except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
            raise ParseFailure(self.diagnose(data, source, skip_rows, str(exc))) from None

    def diagnose(self, data: bytes, source: str, skip_rows: int, arrow_message: str) -> Problem:
        """Slow pass over the text, only for files that failed: find the first bad row/field."""
        text = data.decode("ascii", errors="replace")
        lines = text.splitlines()
        ends_with_newline = text.endswith(("\n", "\r"))
        int_fields = {i for i, c in enumerate(self.file_columns) if pa.types.is_integer(c.type)}
        for i, line in enumerate(lines[skip_rows:], start=skip_rows + 1):
            tokens = line.split(",")
            if len(tokens) != self.n_fields:
                last = i == len(lines)
                if last and len(tokens) < self.n_fields and not ends_with_newline:
                    return make_problem(Reason.TRUNCATED_LAST_ROW, source,
                                        f"last row has {len(tokens)} of {self.n_fields} fields and no final newline",
                                        row=i, value=len(tokens))
                return make_problem(Reason.WRONG_FIELD_COUNT, source,
                                    f"row has {len(tokens)} fields, layout {self.name} needs {self.n_fields}",
                                    row=i, value=len(tokens))
            for j, tok in enumerate(tokens):
                col = self.file_columns[j]
                if col.name == TRAILING:
                    if tok.strip():
                        return make_problem(Reason.NON_NUMERIC, source, f"trailing field must be empty, got {tok!r}",
                                            row=i, column_index=j, value=tok)
                    continue
                if not _token_ok(tok, j in int_fields):
                    kind = "an integer count" if j in int_fields else "a number"
                    return make_problem(Reason.NON_NUMERIC, source, f"token {tok!r} is not {kind}",
                                        row=i, column=_public(col.name), column_index=j, value=tok)
                if j in int_fields and (p := range_problem(col.name, int(tok) if tok.strip().lstrip("+-").isdigit()
                                                           else None, source, row=i, column_index=j)):
                    return p
        return make_problem(Reason.NON_NUMERIC, source, f"unparsable content ({arrow_message})")

    def read(self, data: bytes, source: str, *, use_threads: bool = False) -> tuple[pa.Table, list[Problem]]:
        """Parse ``data`` into a canonical table; layout-level problems are returned, not raised."""
        raise NotImplementedError

    # -- writing ----------------------------------------------------------------------------
    def normalize(self, table: pa.Table) -> pa.Table:
        """The canonical table reduced to what this layout can carry."""
        return table

    def write(self, table: pa.Table) -> bytes:
        raise NotImplementedError


def _skip_lines(data: bytes, n: int) -> bytes:
    """``data`` after its first ``n`` lines."""
    pos = 0
    for _ in range(n):
        pos = data.find(b"\n", pos) + 1
        if pos == 0:
            return b""
    return data[pos:] if pos else data


_NUM = re.compile(r"^\s*[-+]?(\d+\.?\d*([eE][-+]?\d+)?|\.\d+([eE][-+]?\d+)?|inf|infinity|nan)\s*$", re.I)
_INT = re.compile(r"^\s*[-+]?\d+\s*$|^\s*[-+]?nan\s*$", re.I)


def _column(name: str) -> schema.Column:
    """The canonical column a file field holds (the second cycle column: the cycle's)."""
    return schema.COLUMN_BY_NAME["cycle" if name == CYCLE_CHECK else name]


def range_problem(name: str, value: float | None, source: str, *, row: int, column_index: int | None = None
                  ) -> Problem | None:
    """A number that its integer column's storage type cannot hold (a cycle of 10**12, a pos_count
    of 70000) breaks the column's domain, which lies well inside the type: ``count_out_of_range``
    or ``out_of_domain``, naming the domain - not a parse error, and never a wrapped value."""
    col = _column(name)
    info = np.iinfo(col.type.to_pandas_dtype())
    if value is None or info.min <= value <= info.max:
        return None
    code = Reason.COUNT_OUT_OF_RANGE if col.is_count else Reason.OUT_OF_DOMAIN
    shown = f"{value:.0f}" if abs(value) < 1e30 else f"{value:g}"
    return make_problem(code, source, f"{col.domain.describe()}; got {shown} (beyond even the {col.type} it is "
                                      f"stored as)", row=row, column=_public(name), column_index=column_index,
                        value=shown)


def check_integers(arrays: dict[str, np.ndarray], source: str, *, row_offset: int = 0) -> None:
    """Raise ``ParseFailure`` when a float-parsed value of an integer column (Layouts B and C
    parse every field as float64) is not a whole number, or lies beyond the column's integer
    type: cast as it is, 1.5 would become 1 and 65537 a pos_count of 1 - a silent wrong value.
    ``row_offset``: header lines before the first data row."""
    for c in schema.COLUMNS:
        a = arrays.get(c.name)
        if a is None or not pa.types.is_integer(c.type):
            continue
        info = np.iinfo(c.type.to_pandas_dtype())
        bad = ~np.isnan(a) & ((a < info.min) | (a > info.max) | (a != np.floor(a)))
        if not bad.any():
            continue
        i = int(np.argmax(bad))
        v = float(a[i])
        problem = range_problem(c.name, v, source, row=i + 1 + row_offset)
        if problem is None:
            problem = make_problem(Reason.NON_NUMERIC, source, f"{v!r} is not a whole number ({c.name} is an "
                                                               f"integer {'count' if c.is_count else 'column'})",
                                   row=i + 1 + row_offset, column=c.name, value=v)
        raise ParseFailure(problem)


def _token_ok(tok: str, integer: bool) -> bool:
    return bool((_INT if integer else _NUM).match(tok))


def _public(name: str) -> str:
    return {CYCLE_CHECK: "cycle (second)"}.get(name, name)


# ----------------------------------------------------------------------------------------
# frame <-> matrix


def to_matrix(table: pa.Table, columns: tuple[str, ...] = schema.FRAME_COLUMNS) -> np.ndarray:
    """float64 matrix of the given columns, NULL as NaN."""
    out = np.empty((table.num_rows, len(columns)), dtype=np.float64)
    for j, name in enumerate(columns):
        col = table.column(name)
        out[:, j] = col.to_numpy(zero_copy_only=False) if col.null_count == 0 else \
            col.cast(pa.float64()).fill_null(np.nan).to_numpy(zero_copy_only=False)
    return out


def from_columns(arrays: dict[str, np.ndarray], n_rows: int) -> pa.Table:
    """Canonical table from float arrays (NaN = NULL), any missing column NULL."""
    cols = []
    for c in schema.COLUMNS:
        a = arrays.get(c.name)
        if a is None:
            cols.append(pa.nulls(n_rows, c.type))
            continue
        a = np.asarray(a, dtype=np.float64)
        mask = np.isnan(a)
        if pa.types.is_integer(c.type):
            vals = np.where(mask, 0, a).astype(c.type.to_pandas_dtype())
        else:
            vals = a.astype(np.float32)
        cols.append(pa.array(vals, type=c.type, mask=mask if mask.any() else None))
    return pa.Table.from_arrays(cols, schema=schema.FRAME_SCHEMA)


def format_rows(matrix: np.ndarray, fmt: str) -> bytes:
    """Format every row of ``matrix`` with the printf-style row format ``fmt``."""
    return "".join([fmt % tuple(r) for r in matrix.tolist()]).encode("ascii")
