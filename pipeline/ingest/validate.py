"""Row-level validation of a canonical frame table, vectorised with pyarrow.compute.

Each rule reports its first violation (row, cycle, column, value) and how many rows
break it, so that the message points at a place to look.
"""

from __future__ import annotations

import math

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from pipeline import schema
from pipeline.problems import Problem, Reason, make_problem


def _fmt(v: object) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _first(mask: pa.Array) -> int:
    return pc.index(mask, True).as_py()


def _raw_ranges(table: pa.Table) -> dict[str, tuple]:
    """``name -> (min, max)`` of each numeric column's value buffer, NULL slots included, with
    one numpy pass per column (``pc.min_max`` per column cost ~25 us each, 369 of them).

    Only a fast pre-check: a NULL slot holds some value, which can only widen the range (so a
    column inside its domain here is inside it for sure; NaN or anything outside sends the
    column to the exact check)."""
    out: dict[str, tuple] = {}
    if table.num_rows == 0:
        return out
    for name, col in zip(table.column_names, table.combine_chunks().columns):
        if col.num_chunks != 1 or not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
            continue
        arr = col.chunk(0)
        buf = arr.buffers()[1]
        if buf is None:
            continue
        v = np.frombuffer(buf, dtype=arr.type.to_pandas_dtype(), count=len(arr) + arr.offset)[arr.offset:]
        out[name] = (v.min(), v.max())
    return out


def validate_table(table: pa.Table, source: str, *, carried: tuple[str, ...] | None = None,
                   row_offset: int = 0) -> list[Problem]:
    """All rule violations of ``table``; ``carried`` limits the required-field rule to the
    columns the file's layout carries; ``row_offset`` is the number of header lines."""
    problems: list[Problem] = []
    cycles = table.column("cycle").combine_chunks()
    n = table.num_rows

    def where(i: int) -> dict:
        c = cycles[i].as_py()
        return {"row": i + 1 + row_offset, "cycle": c}

    def emit(code: Reason, name: str, mask: pa.Array, detail: str) -> None:
        mask = pc.fill_null(mask, False)
        bad = pc.sum(mask).as_py() or 0
        if bad:
            i = _first(mask)
            v = table.column(name)[i].as_py()
            problems.append(make_problem(code, source, f"{detail}; got {_fmt(v)} ({bad} of {n} rows)",
                                         column=name, value=v, **where(i)))

    required = [c for c in schema.COLUMNS if not c.nullable and (carried is None or c.name in carried)]
    for col in required:
        arr = table.column(col.name)
        if arr.null_count:
            mask = pc.is_null(arr)
            i = _first(mask)
            problems.append(make_problem(Reason.MISSING_REQUIRED, source,
                                         f"value missing (nan, in any spelling) where the accurate block is always complete "
                                         f"({arr.null_count} of {n} rows)", column=col.name,
                                         row=i + 1 + row_offset, cycle=cycles[i].as_py() if col.name != "cycle" else None,
                                         value="nan"))
            if col.name == "cycle":
                return problems
    raw = _raw_ranges(table)
    for col in schema.COLUMNS:
        if col.name == "cycle":
            continue
        d = col.domain
        if col.name in raw:
            lo, hi = raw[col.name]
            if lo >= d.lo and hi <= d.hi:  # False for NaN: such a column gets the exact check
                continue
        arr = table.column(col.name)
        # one min/max per column; infinities and out-of-domain values both show here,
        # and only a failing column is looked at row by row
        mn, mx = (v.as_py() for v in pc.min_max(arr).values())
        has_nan = pa.types.is_floating(arr.type) and pc.any(pc.is_nan(arr)).as_py()
        if not has_nan and (mn is None or (mn >= d.lo and mx <= d.hi)):
            continue
        finite = arr
        if has_nan:
            # every spelling of nan parses to NULL (fastcsv.NULL_TOKENS); a float NaN that a
            # parse let through would pass every range check (min/max skip NaN) and poison
            # every query and training target, so it is rejected here whatever made it
            emit(Reason.NON_FINITE, col.name, pc.is_nan(arr), "value is NaN (not NULL) after parsing")
            finite = pc.if_else(pc.is_nan(arr), None, arr)
            if mn is None or (mn >= d.lo and mx <= d.hi):
                continue
        if pa.types.is_floating(arr.type) and (math.isinf(mn) or math.isinf(mx)):
            emit(Reason.NON_FINITE, col.name, pc.is_inf(arr), "value is infinite")
            finite = pc.if_else(pc.is_inf(arr), None, arr)
        code = Reason.COUNT_OUT_OF_RANGE if col.is_count else Reason.OUT_OF_DOMAIN
        emit(code, col.name, pc.or_(pc.less(finite, d.lo), pc.greater(finite, d.hi)), d.describe())
    # an object's x, y and pos_count are known or unknown together
    for o in schema.OBJECTS:
        x, y, p = (f"n_{o}_{f}" for f in ("x", "y", "pos_count"))
        if carried is not None and p not in carried:
            continue
        if table.column(x).null_count == table.column(y).null_count == table.column(p).null_count == 0:
            continue
        nx = pc.is_null(table.column(x))
        partial = pc.or_(pc.xor(nx, pc.is_null(table.column(y))), pc.xor(nx, pc.is_null(table.column(p))))
        if pc.any(partial).as_py():
            i = _first(partial)
            problems.append(make_problem(Reason.INCOMPLETE_OBJECT, source,
                                         f"object {o}: x={_fmt(table.column(x)[i].as_py())}, y={_fmt(table.column(y)[i].as_py())}, "
                                         f"pos_count={_fmt(table.column(p)[i].as_py())}", column=x, **where(i)))
    if n > 1:
        d = pc.pairwise_diff(cycles)
        bad = pc.fill_null(pc.less_equal(d, 0), False)
        if pc.any(bad).as_py():
            i = _first(bad)
            step = d[i].as_py()
            kind = "duplicate" if step == 0 else "decreasing"
            problems.append(make_problem(Reason.CYCLE_ORDER, source,
                                         f"{kind} cycle: {cycles[i - 1].as_py()} then {cycles[i].as_py()}",
                                         column="cycle", value=cycles[i].as_py(), **where(i)))
    dmn, dmx = pc.min_max(cycles).values()
    dom = schema.DOMAINS["cycle"]
    if dmn.as_py() is not None and (dmn.as_py() < dom.lo or dmx.as_py() > dom.hi):
        emit(Reason.OUT_OF_DOMAIN, "cycle", pc.or_(pc.less(cycles, dom.lo), pc.greater(cycles, dom.hi)), dom.describe())
    return problems
