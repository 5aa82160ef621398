"""Layout A: the Cyrus2D extractor's raw output (FORMATS.md section 2).

371 fields, every one followed by a comma (the last is empty), no header, C++ stream
default number formatting (``%g``: 6 significant digits), ``nan`` x 8 for an object the
world model does not hold. Field 185 repeats the cycle.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from pipeline import schema
from pipeline.formats.base import CYCLE_CHECK, TRAILING, FileColumn, Layout, format_rows, to_matrix
from pipeline.problems import Problem, Reason, make_problem


def _columns() -> tuple[FileColumn, ...]:
    cols = [FileColumn("cycle", schema.CYCLE_TYPE)]
    cols += [FileColumn(n, schema.COLUMN_BY_NAME[n].type) for n in schema.NOISY_COLUMNS]
    cols.append(FileColumn(CYCLE_CHECK, schema.CYCLE_TYPE))
    cols += [FileColumn(n, schema.COLUMN_BY_NAME[n].type) for n in schema.ACCURATE_COLUMNS]
    cols.append(FileColumn(TRAILING, pa.null()))
    return tuple(cols)


class LayoutA(Layout):
    name = "A"
    n_fields = 371
    description = "raw extractor output: 371 fields with trailing comma, %g numbers, nan blocks"
    file_columns = _columns()

    @classmethod
    def matches(cls, first_line: str) -> bool:
        return first_line.count(",") + 1 == cls.n_fields and first_line.rstrip().endswith(",")

    def read(self, data: bytes, source: str, *, use_threads: bool = False) -> tuple[pa.Table, list[Problem]]:
        t = self.parse(data, source, use_threads=use_threads)
        problems: list[Problem] = []
        c1, c2 = t.column("cycle"), t.column(CYCLE_CHECK)
        differ = pc.not_equal(c1, c2)
        if pc.any(differ).as_py():
            i = pc.index(differ, True).as_py()
            problems.append(make_problem(
                Reason.CYCLE_MISMATCH, source, f"second cycle column is {c2[i].as_py()}, first is {c1[i].as_py()}",
                row=i + 1, cycle=c1[i].as_py(), column="cycle (second)", column_index=185, value=c2[i].as_py()))
        t = t.drop_columns([CYCLE_CHECK])
        # the ball has no body: Layout A writes placeholder zeros there, which are stored as they are
        return t.select(list(schema.FRAME_COLUMNS)), problems

    def write(self, table: pa.Table) -> bytes:
        m = to_matrix(table)
        m = np.concatenate([m[:, :1 + 184], m[:, :1], m[:, 1 + 184:]], axis=1)
        fmt = "%d," + "%g," * 184 + "%d," + "%g," * 184 + "\n"
        return format_rows(m, fmt)
