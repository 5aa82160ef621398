"""Layout B: the authors' processed files (FORMATS.md section 3).

369 fields (Layout A without the second cycle and the trailing field), no header, every
value as ``%.18e``. Unknown objects are the sentinel block -105, -105, 30, -6, -6, 30, -360,
30; an unknown velocity (vel_count 1000 or > 30) is -6, -6, 30; an unknown body -360, 30.
Sentinels become NULL when read.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from pipeline import schema
from pipeline.formats.base import check_integers, FileColumn, Layout, format_rows, from_columns, to_matrix
from pipeline.problems import Problem

U = schema.UNKNOWN_COUNT
MISSING_BLOCK = (schema.UNKNOWN_POSITION["code"][0], schema.UNKNOWN_POSITION["code"][1], U,
                 schema.UNKNOWN_VELOCITY[0], schema.UNKNOWN_VELOCITY[1], U, schema.UNKNOWN_BODY, U)


class LayoutB(Layout):
    name = "B"
    n_fields = 369
    description = "processed: 369 fields, %.18e, sentinel blocks for unknowns"
    file_columns = tuple(FileColumn(n, pa.float64()) for n in schema.FRAME_COLUMNS)

    @classmethod
    def matches(cls, first_line: str) -> bool:
        return first_line.count(",") + 1 == cls.n_fields and "e+" in first_line.split(",", 1)[0]

    def read(self, data: bytes, source: str, *, use_threads: bool = False) -> tuple[pa.Table, list[Problem]]:
        t = self.parse(data, source, use_threads=use_threads)
        m = {n: t.column(n).to_numpy(zero_copy_only=False).astype(np.float64) for n in schema.FRAME_COLUMNS}
        for o in schema.OBJECTS:
            cols = schema.object_columns("n", o)
            x, y, pc_, vx, vy, vc, b, bc = (m[c] for c in cols)
            missing = (x == MISSING_BLOCK[0]) & (y == MISSING_BLOCK[1]) & (pc_ == U)
            vel_unknown = (vx == MISSING_BLOCK[3]) & (vy == MISSING_BLOCK[4]) & (vc == U)
            body_unknown = (b == MISSING_BLOCK[6]) & (bc == U)
            for c in cols:
                m[c] = np.where(missing, np.nan, m[c])
            for c in (cols[3], cols[4], cols[5]):
                m[c] = np.where(vel_unknown, np.nan, m[c])
            for c in (cols[6], cols[7]):
                m[c] = np.where(body_unknown, np.nan, m[c])
        check_integers(m, source)
        return from_columns(m, t.num_rows), []

    def normalize(self, table: pa.Table) -> pa.Table:
        m = dict(zip(schema.FRAME_COLUMNS, to_matrix(table).T))
        for o in schema.OBJECTS:
            cols = schema.object_columns("n", o)
            missing = np.isnan(m[cols[0]])
            vel_unknown = missing | np.isnan(m[cols[3]]) | ~(m[cols[5]] <= U)
            body_unknown = missing | np.isnan(m[cols[6]]) | ~(m[cols[7]] <= U)
            for c in cols:
                m[c] = np.where(missing, np.nan, m[c])
            for c in cols[3:6]:
                m[c] = np.where(vel_unknown, np.nan, m[c])
            for c in cols[6:8]:
                m[c] = np.where(body_unknown, np.nan, m[c])
        return from_columns(m, table.num_rows)

    def write(self, table: pa.Table) -> bytes:
        m = to_matrix(self.normalize(table))
        for k, o in enumerate(schema.OBJECTS):
            j = 1 + 8 * k
            block = m[:, j:j + 8]
            missing = np.isnan(block[:, 0])
            block[missing] = MISSING_BLOCK
            vel = np.isnan(block[:, 3])
            block[vel, 3:6] = MISSING_BLOCK[3:6]
            body = np.isnan(block[:, 6])
            block[body, 6:8] = MISSING_BLOCK[6:8]
        return format_rows(m, ",".join(["%.18e"] * 369) + "\n")
