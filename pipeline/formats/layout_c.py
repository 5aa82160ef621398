"""Layout C: the paper's description (FORMATS.md section 4).

275 fields: cycle, then per world the ball (x, y, vx, vy, pos_count) and 22 players
(x, y, vx, vy, body, pos_count), left team (teammates) first. An unknown object sits at
(-105, -68) (or the code's (-105, -105)) with pos count 30. Velocity and body counts are
not carried. An optional header row names the canonical columns.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from pipeline import schema
from pipeline.formats.base import check_integers, FileColumn, Layout, format_rows, from_columns, to_matrix
from pipeline.problems import Problem

BALL_FIELDS = ("x", "y", "vx", "vy", "pos_count")
PLAYER_FIELDS = ("x", "y", "vx", "vy", "body", "pos_count")
U = schema.UNKNOWN_COUNT
UNKNOWN_XS = {schema.UNKNOWN_POSITION["paper"][0]}
UNKNOWN_YS = {schema.UNKNOWN_POSITION["paper"][1], schema.UNKNOWN_POSITION["code"][1]}


def carried_columns() -> tuple[str, ...]:
    out = ["cycle"]
    for w in schema.WORLDS:
        for o in schema.OBJECTS:
            fields = BALL_FIELDS if o == "ball" else PLAYER_FIELDS
            out += [f"{w}_{o}_{f}" for f in fields]
    return tuple(out)


CARRIED = carried_columns()


class LayoutC(Layout):
    name = "C"
    n_fields = 275
    description = "paper order: 275 fields, optional header, (-105, -68) for unknowns"
    header_allowed = True
    file_columns = tuple(FileColumn(n, pa.float64()) for n in CARRIED)

    @staticmethod
    def has_header(first_line: str) -> bool:
        return first_line.split(",", 1)[0].strip().lstrip("\ufeff") == "cycle"

    def read(self, data: bytes, source: str, *, use_threads: bool = False) -> tuple[pa.Table, list[Problem]]:
        first = data[:data.find(b"\n")].decode("ascii", "replace") if b"\n" in data else data.decode("ascii", "replace")
        header = 1 if self.has_header(first) else 0
        t = self.parse(data, source, use_threads=use_threads, skip_rows=header)
        m = {n: t.column(n).to_numpy(zero_copy_only=False).astype(np.float64) for n in CARRIED}
        n_rows = t.num_rows
        for w in schema.WORLDS:
            for o in schema.OBJECTS:
                x, y, p = m[f"{w}_{o}_x"], m[f"{w}_{o}_y"], m[f"{w}_{o}_pos_count"]
                unknown = np.isin(x, list(UNKNOWN_XS)) & np.isin(y, list(UNKNOWN_YS)) & (p == U)
                fields = BALL_FIELDS if o == "ball" else PLAYER_FIELDS
                for f in fields:
                    m[f"{w}_{o}_{f}"] = np.where(unknown, np.nan, m[f"{w}_{o}_{f}"])
                if o != "ball":
                    v_unknown = (m[f"{w}_{o}_vx"] == schema.UNKNOWN_VELOCITY[0]) & (m[f"{w}_{o}_vy"] == schema.UNKNOWN_VELOCITY[1])
                    b_unknown = m[f"{w}_{o}_body"] == schema.UNKNOWN_BODY
                    for f in ("vx", "vy"):
                        m[f"{w}_{o}_{f}"] = np.where(v_unknown, np.nan, m[f"{w}_{o}_{f}"])
                    m[f"{w}_{o}_body"] = np.where(b_unknown, np.nan, m[f"{w}_{o}_body"])
                _fill_constants(m, w, o, ~unknown, n_rows)
        check_integers(m, source, row_offset=header)
        return from_columns(m, n_rows), []

    def normalize(self, table: pa.Table) -> pa.Table:
        m = dict(zip(schema.FRAME_COLUMNS, to_matrix(table).T))
        out = {n: m[n] for n in CARRIED}
        for w in schema.WORLDS:
            for o in schema.OBJECTS:
                present = ~np.isnan(m[f"{w}_{o}_x"])
                for f in (BALL_FIELDS if o == "ball" else PLAYER_FIELDS):
                    out[f"{w}_{o}_{f}"] = np.where(present, out[f"{w}_{o}_{f}"], np.nan)
                if o != "ball":
                    unknown_v = np.isnan(out[f"{w}_{o}_vx"]) | np.isnan(out[f"{w}_{o}_vy"])
                    for f in ("vx", "vy"):
                        out[f"{w}_{o}_{f}"] = np.where(unknown_v, np.nan, out[f"{w}_{o}_{f}"])
                _fill_constants(out, w, o, present, table.num_rows)
        return from_columns(out, table.num_rows)

    def write(self, table: pa.Table, *, header: bool = False, unknown: str = "paper") -> bytes:
        m = to_matrix(self.normalize(table), CARRIED)
        idx = {n: j for j, n in enumerate(CARRIED)}
        ux, uy = schema.UNKNOWN_POSITION[unknown]
        for w in schema.WORLDS:
            for o in schema.OBJECTS:
                j = idx[f"{w}_{o}_x"]
                width = len(BALL_FIELDS if o == "ball" else PLAYER_FIELDS)
                block = m[:, j:j + width]
                missing = np.isnan(block[:, 0])
                block[missing] = 0.0
                block[missing, 0], block[missing, 1], block[missing, -1] = ux, uy, U
                if o != "ball":
                    vel = np.isnan(block[:, 2])
                    block[vel, 2:4] = schema.UNKNOWN_VELOCITY
                    block[np.isnan(block[:, 4]), 4] = schema.UNKNOWN_BODY
        body = format_rows(m, "%d," + ",".join(["%.9g"] * (len(CARRIED) - 1)) + "\n")
        return ((",".join(CARRIED) + "\n").encode() if header else b"") + body


def _fill_constants(m: dict, world: str, obj: str, present: np.ndarray, n_rows: int) -> None:
    """Fields Layout C does not carry but whose value is fixed: accurate counts are 0, the
    ball's body placeholders are 0 (as Layout A writes them); noisy player counts stay NULL."""
    zero_or_null = np.where(present, 0.0, np.nan)
    if world == "a":
        m[f"{world}_{obj}_vel_count"] = zero_or_null
        m[f"{world}_{obj}_body_count"] = zero_or_null
    if obj == "ball":
        m[f"{world}_{obj}_body"] = zero_or_null
        m[f"{world}_{obj}_body_count"] = zero_or_null
