"""A compiled fast path for parsing well-formed game files: one pass over the bytes straight
into Arrow buffers, about twice as fast as pyarrow's or polars' general CSV readers.

Game files are a narrow dialect: fields separated by ``,``, rows by ``\\n`` (or ``\\r\\n``),
integers and decimal numbers (``%g`` and friends), ``nan`` for unknown. ``parse`` handles
exactly that and gives up (returns ``None``) on anything else: an unexpected byte, a field
count that differs, an empty line, an integer out of its type's range, an infinity. The
caller then takes the general path (``Layout.parse`` with pyarrow), which also locates and
reports what is wrong, so this module never decides whether a file is good - it only makes
the common case cheap.

Values are the same, bit for bit, as pyarrow's (correctly rounded float32): a decimal of at
most 15 significant digits and a power of ten up to 22 is converted with one correctly
rounded float64 operation (Clinger's fast path), then rounded to float32; that second
rounding can differ from a direct one only when the float64 lies exactly halfway between two
float32s, so such values - and the rare ones outside the fast path (long mantissas, huge
exponents, float32 subnormals) - are collected and converted by Arrow afterwards
(``SLOW_CAP`` of them per file at most, else the whole file takes the general path).

Examples
--------
>>> import pyarrow as pa
>>> t = parse(b"1,0.5,nan,\\n2,-1.25e-3,7,\\n", ("a", "b", "c", None), (pa.int32(), pa.float32(), pa.int16(), None))
>>> t.column("b").to_pylist(), t.column("c").to_pylist()
([0.5, -0.0012499999720603228], [None, 7])
>>> parse(b"1,x,2,\\n", ("a", "b", "c", None), (pa.int32(), pa.float32(), pa.int16(), None)) is None
True
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
from numba import njit

#: Field kinds of the compiled scanner.
SKIP, INT32, INT16, FLOAT32 = 0, 1, 2, 3
_KIND = {pa.int32(): INT32, pa.int16(): INT16, pa.float32(): FLOAT32}
#: Most values per file handed to Arrow after the scan (see the module docstring).
SLOW_CAP = 4096
#: Outcomes of the scan; anything but OK sends the file to the general path.
OK, BAD_BYTE, BAD_FIELDS, BAD_INT, NON_FINITE, TOO_MANY_SLOW, EMPTY_LINE = range(7)

#: Correctly rounded powers of ten 1e-300..1e299 (Python's float() of a decimal literal is):
#: index ``k + 300`` holds 10**k; multiplying by 1e-k instead of dividing by 1e+k is 3x cheaper
#: and within the same error bound.
_P10 = np.array([float(f"1e{k}") for k in range(-300, 300)], dtype=np.float64)
#: Units of the last place (float64) around a float32 midpoint that go to Arrow.
MARGIN = 8


@njit(cache=True, nogil=True, boundscheck=False)
def _scan(buf, kinds, slots, nrows, i32, i16, f32, valid, slow, p10):  # pragma: no cover - compiled
    """Parse ``nrows`` rows of ``buf`` (uint8). ``kinds[j]``/``slots[j]``: kind of field ``j`` and
    its row in the output matrix of that kind (``valid`` is indexed by output column, which is
    the slot order of non-SKIP fields). Returns ``(status, n_slow, row)``."""
    n = buf.size
    nf = kinds.size
    pos = 0
    nslow = 0
    tmp = np.empty(1, dtype=np.float64)
    bits = tmp.view(np.uint64)
    for r in range(nrows):
        if pos < n and (buf[pos] == 10 or buf[pos] == 13):
            return EMPTY_LINE, nslow, r
        out = 0
        for j in range(nf):
            k = kinds[j]
            start = pos
            neg = False
            if pos < n and buf[pos] == 45:
                neg = True
                pos += 1
            is_null = False
            m = 0
            nd = 0
            e10 = 0
            digits = 0
            too_long = False
            # the null tokens are exactly ``nan``, ``-nan`` and ``NaN`` (Layout.parse's null_values)
            if pos + 2 < n and ((buf[pos] == 110 and buf[pos + 1] == 97 and buf[pos + 2] == 110)
                                or (not neg and buf[pos] == 78 and buf[pos + 1] == 97 and buf[pos + 2] == 78)):
                is_null = True
                pos += 3
            else:
                while pos < n:
                    c = buf[pos]
                    if c < 48 or c > 57:
                        break
                    digits += 1
                    if m != 0 or c != 48:
                        if nd < 18:
                            m = m * 10 + (c - 48)
                            nd += 1
                        else:
                            too_long = True
                    pos += 1
                if pos < n and buf[pos] == 46:
                    if k != FLOAT32:
                        return BAD_INT, nslow, r
                    pos += 1
                    while pos < n:
                        c = buf[pos]
                        if c < 48 or c > 57:
                            break
                        digits += 1
                        if m != 0 or c != 48:
                            if nd < 18:
                                m = m * 10 + (c - 48)
                                nd += 1
                                e10 -= 1
                            else:
                                too_long = True
                        else:
                            e10 -= 1
                        pos += 1
                if digits == 0:
                    if k == SKIP and pos == start:
                        pass  # the empty trailing field
                    else:
                        return BAD_BYTE, nslow, r
                elif pos < n and (buf[pos] == 101 or buf[pos] == 69):
                    if k != FLOAT32:
                        return BAD_INT, nslow, r
                    pos += 1
                    eneg = False
                    if pos < n and (buf[pos] == 45 or buf[pos] == 43):
                        eneg = buf[pos] == 45
                        pos += 1
                    ed = 0
                    ev = 0
                    while pos < n and 48 <= buf[pos] <= 57:
                        if ed < 5:
                            ev = ev * 10 + (buf[pos] - 48)
                        ed += 1
                        pos += 1
                    if ed == 0 or ed > 4:
                        return BAD_BYTE, nslow, r
                    e10 += -ev if eneg else ev
            # the delimiter
            if j < nf - 1:
                if pos >= n or buf[pos] != 44:
                    return BAD_FIELDS if pos >= n or buf[pos] == 10 or buf[pos] == 13 else BAD_BYTE, nslow, r
                end = pos
                pos += 1
            else:
                end = pos
                if pos < n:
                    if buf[pos] == 13 and pos + 1 < n and buf[pos + 1] == 10:
                        pos += 2
                    elif buf[pos] == 10:
                        pos += 1
                    else:
                        return BAD_FIELDS if buf[pos] == 44 else BAD_BYTE, nslow, r
            if k == SKIP:
                if end != start:
                    return BAD_BYTE, nslow, r
                continue
            s = slots[j]
            if is_null:
                valid[out, r] = 0
                if k == FLOAT32:
                    f32[s, r] = 0.0
                elif k == INT16:
                    i16[s, r] = 0
                else:
                    i32[s, r] = 0
                out += 1
                continue
            valid[out, r] = 1
            if k != FLOAT32:
                if too_long or e10 != 0 or nd > 10:
                    return BAD_INT, nslow, r
                v = m
                if neg:
                    v = -v
                if k == INT16:
                    if v < -32768 or v > 32767:
                        return BAD_INT, nslow, r
                    i16[s, r] = v
                else:
                    if v < -2147483648 or v > 2147483647:
                        return BAD_INT, nslow, r
                    i32[s, r] = v
                out += 1
                continue
            if m == 0:
                f32[s, r] = -0.0 if neg else 0.0
                out += 1
                continue
            fast = not too_long and -300 < e10 < 300
            if fast:
                d = np.float64(m) * p10[e10 + 300]
                tmp[0] = d
                b = bits[0]
                ex = (b >> np.uint64(52)) & np.uint64(0x7FF)
                # |d - exact| is under 2 units of d's last place (the power of ten and the
                # product each rounded once at most; m is exact): d rounds to the right float32 unless it
                # lies within a few units of a float32 midpoint (low 29 bits 0x10000000), or
                # outside the float32 normal range
                # outside the float32 normal range (it overflows).
                # Below it (float32 subnormals, common in real files: decaying
                # velocities) the float32s are the multiples of 2**-149, and the same holds
                # for the midpoints between them: d * 2**149 must not end near .5
                if ex < np.uint64(1023 - 126):
                    t = abs(d) * 7.1362384635297994e44  # 2.0 ** 149, exact scaling
                    if abs(t - np.floor(t) - 0.5) <= 1e-6:
                        fast = False
                elif ex > np.uint64(1023 + 127):
                    fast = False
                else:
                    low = np.int64(b & np.uint64(0x1FFFFFFF)) - 0x10000000
                    if -MARGIN <= low <= MARGIN:
                        fast = False
            if fast:
                f32[s, r] = -d if neg else d
            else:
                if nslow >= slow.shape[0]:
                    return TOO_MANY_SLOW, nslow, r
                f32[s, r] = 0.0
                slow[nslow, 0] = s
                slow[nslow, 1] = r
                slow[nslow, 2] = start
                slow[nslow, 3] = end
                nslow += 1
            out += 1
    if pos < n:
        return BAD_FIELDS, nslow, nrows
    return OK, nslow, nrows


@njit(cache=True, nogil=True, boundscheck=False)
def _newlines(buf):  # pragma: no cover - compiled
    c = 0
    for i in range(buf.size):
        if buf[i] == 10:
            c += 1
    return c


def count_rows(data: bytes) -> int:
    """Rows of a file: its newlines, plus one for a last row without a final newline (a
    compiled loop: ``bytes.count`` takes 5x longer)."""
    n = _newlines(np.frombuffer(data, dtype=np.uint8)) if data else 0
    return n + (1 if data and not data.endswith(b"\n") else 0)


def parse(data: bytes, names: tuple, types: tuple, *, rows: int | None = None) -> pa.Table | None:
    """Parse ``data`` (no header, the fields ``names``/``types``; a ``None`` name is an empty
    field that is dropped) into a one-chunk Arrow table, or ``None`` when the bytes are not of
    the narrow dialect this handles (see the module docstring)."""
    if any(n is not None and t not in _KIND for n, t in zip(names, types)):
        return None
    kinds = np.array([SKIP if n is None else _KIND[t] for n, t in zip(names, types)], dtype=np.int8)
    slots = np.zeros(len(kinds), dtype=np.int32)
    counters = {INT32: 0, INT16: 0, FLOAT32: 0}
    for j, k in enumerate(kinds):
        if k != SKIP:
            slots[j] = counters[int(k)]
            counters[int(k)] += 1
    nrows = count_rows(data) if rows is None else rows
    if nrows == 0:
        return None
    buf = np.frombuffer(data, dtype=np.uint8)
    i32 = np.empty((counters[INT32], nrows), dtype=np.int32)
    i16 = np.empty((counters[INT16], nrows), dtype=np.int16)
    f32 = np.empty((counters[FLOAT32], nrows), dtype=np.float32)
    nout = sum(counters.values())
    valid = np.empty((nout, nrows), dtype=np.uint8)
    slow = np.empty((SLOW_CAP, 4), dtype=np.int64)
    status, nslow, _row = _scan(buf, kinds, slots, nrows, i32, i16, f32, valid, slow, _P10)
    if status != OK:
        return None
    if nslow:
        s = slow[:nslow]
        tokens = pa.array([data[a:b] for a, b in zip(s[:, 2].tolist(), s[:, 3].tolist())], pa.binary())
        try:
            values = tokens.cast(pa.string()).cast(pa.float32()).to_numpy(zero_copy_only=False)
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            return None
        if not np.isfinite(values).all():
            return None
        f32[s[:, 0], s[:, 1]] = values
    nulls = nrows - valid.sum(axis=1, dtype=np.int64)
    bitmaps = np.packbits(valid, axis=1, bitorder="little")
    mats = {INT32: i32, INT16: i16, FLOAT32: f32}
    arrays, out_names, o = [], [], 0
    for j, (name, typ) in enumerate(zip(names, types)):
        k = int(kinds[j])
        if k == SKIP:
            continue
        values = mats[k][slots[j]]
        nc = int(nulls[o])
        vb = pa.py_buffer(bitmaps[o]) if nc else None
        arrays.append(pa.Array.from_buffers(typ, nrows, [vb, pa.py_buffer(values)], null_count=nc))
        out_names.append(name)
        o += 1
    return pa.Table.from_arrays(arrays, names=out_names)
