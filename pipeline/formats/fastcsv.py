"""A compiled fast path for parsing well-formed game files: one pass over the bytes straight
into Arrow buffers, about 1.7x cheaper than pyarrow's or polars' general CSV readers.

Game files are a narrow dialect: fields separated by ``,``, rows by ``\\n`` (or ``\\r\\n``),
integers and decimal numbers (``%g`` and friends), ``nan`` (any case, any sign) for unknown. ``parse`` handles
exactly that and gives up (returns ``None``) on anything else: an unexpected byte (``inf``,
``+1``, a space, a quote), a field count that differs, an empty line, an integer out of its
type's range, a ``.`` or exponent in an integer column. The caller then takes the general
path (``Layout.parse`` with pyarrow), which also locates and reports what is wrong, so this
module never decides whether a file is good - it only makes the common case cheap.

Values are the same, bit for bit, as pyarrow's (correctly rounded float32). The mantissa is
read as an integer (exact up to 18 digits; integer and fraction digits eight bytes at a time
with SWAR arithmetic), multiplied by a correctly rounded power of ten in float64 - two
roundings, so within two units of the last place - and then rounded to float32. That last
rounding can only go wrong when the float64 lies within a few units of a point halfway
between two float32s (or in the float32 subnormal range, between two multiples of 2**-149);
such values, and the rare ones outside this path (more than 18 digits, exponents beyond
+-300, overflow), are collected and converted by Arrow afterwards (``SLOW_CAP`` of them per
file at most, else the whole file takes the general path). A decimal beyond float32's range
becomes ``inf`` either way, as in pyarrow, and the validator rejects it.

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

import itertools

import numpy as np
import pyarrow as pa
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic
from numba.cpython.unsafe.numbers import trailing_zeros

#: The tokens that mean "unknown" (NULL), in every layout's parse: ``nan`` in any case, with or
#: without a sign (``nan``, ``-nan``, ``NaN``, ``NAN``, ``+nan``, ``-NaN``, ...: 24 spellings).
#: ``Layout.parse_general`` gives them to pyarrow (which would otherwise read the ones outside
#: its defaults as a float NaN that passes every range check), and the compiled scanner compares
#: bytes case-insensitively after an optional sign (``tests/test_fastcsv.py`` checks that both
#: paths agree on them and on their near misses). After parsing no NaN remains in any column.
NULL_TOKENS = tuple(sign + "".join(t) for sign in ("", "-", "+") for t in itertools.product("nN", "aA", "nN"))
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


_U = np.uint64
_u = np.uintp  # an unsigned index: numba skips the negative-index wraparound (~10 % of the scan)
# SWAR constants: eight ASCII bytes in one uint64, the first byte the lowest
_ASCII0 = _U(0x3030303030303030)
_HI = _U(0xF0F0F0F0F0F0F0F0)
_LO = _U(0x0F0F0F0F0F0F0F0F)
_SIX = _U(0x0606060606060606)
_BIT4 = _U(0x1010101010101010)
_INT10 = np.array([10 ** k for k in range(19)], dtype=np.int64)


@intrinsic
def _load8(typingctx, arr, idx):  # pragma: no cover - compiled
    """Bytes ``idx..idx+7`` of a uint8 array as one little-endian uint64: a single unaligned
    load (the caller keeps ``idx + 8 <= size``)."""
    sig = types.uint64(arr, types.intp)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = builder.gep(ary.data, [args[1]])
        return builder.load(builder.bitcast(ptr, ir.IntType(64).as_pointer()), align=1)

    return sig, codegen


@njit(inline="always")
def _leading_digits(w):  # pragma: no cover - compiled
    """How many of the eight bytes of ``w``, from the first, are ASCII digits (no branch per
    digit: a byte is a digit iff its high nibble is 3 and its low nibble plus 6 stays below 16)."""
    y = w ^ _ASCII0
    t = (y & _HI) | (((y & _LO) + _SIX) & _BIT4)
    if t == _U(0):
        return 8
    return np.int64(trailing_zeros(t)) >> 3


@njit(inline="always")
def _digits_value(w, k):  # pragma: no cover - compiled
    """The number the first ``k`` (1..7) bytes of ``w`` spell: shifted so that they are the last
    ``k`` of eight digits, then the usual three multiply-and-shift steps."""
    v = (w << _U(8 * (8 - k))) & _LO
    v = (v * _U(2561)) >> _U(8)
    v = ((v & _U(0x00FF00FF00FF00FF)) * _U(6553601)) >> _U(16)
    return np.int64(((v & _U(0x0000FFFF0000FFFF)) * _U(42949672960001)) >> _U(32))


@njit(inline="always", boundscheck=False)
def _digit_run(buf, pos, n, m, nd, digits, too_long, fraction):  # pragma: no cover - compiled
    """The digits from ``pos`` taken into the mantissa ``m`` (``nd`` significant digits, at most
    18; one more sets ``too_long``), counted in ``digits``. Returns ``(pos, m, nd, digits,
    too_long, e10)``: ``e10`` is minus the digits taken after the point (``fraction``), leading
    zeros included."""
    e10 = 0
    while pos < n:
        c = buf[_u(pos)]
        if c < 48 or c > 57:
            break
        digits += 1
        if m != 0 or c != 48:
            if nd < 18:
                m = m * 10 + (c - 48)
                nd += 1
                if fraction:
                    e10 -= 1
            else:
                too_long = True
        elif fraction:
            e10 -= 1
        pos += 1
    return pos, m, nd, digits, too_long, e10


@njit(inline="always", boundscheck=False)
def _number_bytewise(buf, pos, n, is_float):  # pragma: no cover - compiled
    """Mantissa digits of a token at ``pos`` (after the sign), byte by byte: the path for
    long tokens and the end of the buffer. Returns ``(status, pos, m, e10, too_long)``."""
    pos, m, nd, digits, too_long, e10 = _digit_run(buf, pos, n, 0, 0, 0, False, False)
    if pos < n and buf[_u(pos)] == 46:
        if not is_float:
            return BAD_INT, pos, m, e10, too_long
        pos, m, nd, digits, too_long, e10 = _digit_run(buf, pos + 1, n, m, nd, digits, too_long, True)
    if digits == 0:
        return BAD_BYTE, pos, m, e10, too_long
    return OK, pos, m, e10, too_long


def _compiled(fn):
    """``njit`` with numba's on-disk cache (~2 s of compiling once, ~0.2 s to load after);
    without it where no cache directory is writable (numba raises at decoration then)."""
    opts = dict(nogil=True, boundscheck=False)
    try:
        return njit(cache=True, **opts)(fn)
    except RuntimeError:
        return njit(**opts)(fn)


@_compiled
def _scan(buf, kinds, slots, nrows, i32, i16, f32, valid, slow, p10):  # pragma: no cover - compiled
    """Parse the rows of ``buf`` (uint8), at most ``nrows``. ``kinds[j]``/``slots[j]``: kind of
    field ``j`` and its row in the output matrix of that kind (``valid`` is indexed by output
    column, which is the slot order of non-SKIP fields). Returns ``(status, n_slow, rows)``."""
    n = buf.size
    nf = kinds.size
    pos = 0
    nslow = 0
    tmp = np.empty(1, dtype=np.float64)
    bits = tmp.view(np.uint64)
    for r in range(nrows):
        if pos >= n:
            return OK, nslow, r
        if buf[_u(pos)] == 10 or buf[_u(pos)] == 13:
            return EMPTY_LINE, nslow, r
        out = 0
        for j in range(nf):
            k = kinds[_u(j)]
            start = pos
            if k == SKIP:
                end = pos
            else:
                neg = pos < n and buf[_u(pos)] == 45
                plus = pos < n and buf[_u(pos)] == 43
                pos += 1 if neg or plus else 0
                is_float = k == FLOAT32
                is_null = False
                m = 0
                e10 = 0
                too_long = False
                # exactly NULL_TOKENS: ``nan`` in any case (a byte | 32 is its lower case), after
                # an optional sign
                if pos + 2 < n and ((buf[_u(pos)] | 32) == 110 and (buf[_u(pos + 1)] | 32) == 97
                                    and (buf[_u(pos + 2)] | 32) == 110):
                    is_null = True
                    pos += 3
                elif plus:
                    # ``+1`` and friends: the general path's business
                    return BAD_BYTE, nslow, r
                else:
                    st = OK
                    done = False
                    if pos + 17 <= n:
                        # up to 7 integer and 7 fraction digits, eight bytes at a time
                        ki = _leading_digits(_load8(buf, pos))
                        if ki < 8:
                            m = _digits_value(_load8(buf, pos), ki) if ki else 0
                            q = pos + ki
                            if buf[_u(q)] != 46:
                                if ki:
                                    pos = q
                                    done = True
                            elif is_float:
                                w = _load8(buf, q + 1)
                                kf = _leading_digits(w)
                                if kf < 8 and ki + kf > 0:
                                    if kf:
                                        m = m * _INT10[kf] + _digits_value(w, kf)
                                    e10 = -kf
                                    pos = q + 1 + kf
                                    done = True
                    if not done:
                        st, pos, m, e10, too_long = _number_bytewise(buf, pos, n, is_float)
                        if st != OK:
                            return st, nslow, r
                    if pos < n and (buf[_u(pos)] == 101 or buf[_u(pos)] == 69):
                        if not is_float:
                            return BAD_INT, nslow, r
                        pos += 1
                        eneg = False
                        if pos < n and (buf[_u(pos)] == 45 or buf[_u(pos)] == 43):
                            eneg = buf[_u(pos)] == 45
                            pos += 1
                        ed = 0
                        ev = 0
                        while pos < n and 48 <= buf[_u(pos)] <= 57:
                            if ed < 5:
                                ev = ev * 10 + (buf[_u(pos)] - 48)
                            ed += 1
                            pos += 1
                        if ed == 0 or ed > 4:
                            return BAD_BYTE, nslow, r
                        e10 += -ev if eneg else ev
                end = pos
            # the delimiter
            if j < nf - 1:
                if pos >= n or buf[_u(pos)] != 44:
                    return BAD_FIELDS if pos >= n or buf[_u(pos)] == 10 or buf[_u(pos)] == 13 else BAD_BYTE, nslow, r
                pos += 1
            elif pos < n:
                if buf[_u(pos)] == 13 and pos + 1 < n and buf[_u(pos + 1)] == 10:
                    pos += 2
                elif buf[_u(pos)] == 10:
                    pos += 1
                else:
                    return BAD_FIELDS if buf[_u(pos)] == 44 else BAD_BYTE, nslow, r
            if k == SKIP:
                continue
            s = slots[_u(j)]
            if is_null:
                valid[_u(out), _u(r)] = 0
                if k == FLOAT32:
                    f32[_u(s), _u(r)] = 0.0
                elif k == INT16:
                    i16[_u(s), _u(r)] = 0
                else:
                    i32[_u(s), _u(r)] = 0
                out += 1
                continue
            valid[_u(out), _u(r)] = 1
            if not is_float:
                if too_long or m > 2147483648:
                    return BAD_INT, nslow, r
                v = -m if neg else m
                if k == INT16:
                    if v < -32768 or v > 32767:
                        return BAD_INT, nslow, r
                    i16[_u(s), _u(r)] = v
                else:
                    if v < -2147483648 or v > 2147483647:
                        return BAD_INT, nslow, r
                    i32[_u(s), _u(r)] = v
                out += 1
                continue
            if m == 0:
                f32[_u(s), _u(r)] = -0.0 if neg else 0.0
                out += 1
                continue
            fast = not too_long and -300 < e10 < 300
            if fast:
                d = np.float64(m) * p10[_u(e10 + 300)]
                tmp[0] = d
                b = bits[0]
                ex = (b >> np.uint64(52)) & np.uint64(0x7FF)
                # |d - exact| is under 3 units of d's last place (the power of ten and the
                # product each rounded once at most, and m itself beyond 15 digits): d rounds to the right float32
                # unless it lies within a few units of a float32 midpoint (low 29 bits
                # 0x10000000) or overflows float32. Below the float32 normal range (float32
                # subnormals, common in real files: decaying velocities) the float32s are the
                # multiples of 2**-149, and so are the midpoints: d * 2**149 must not end near .5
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
                f32[_u(s), _u(r)] = -d if neg else d
            else:
                if nslow >= slow.shape[0]:
                    return TOO_MANY_SLOW, nslow, r
                f32[_u(s), _u(r)] = 0.0
                slow[nslow, 0] = s
                slow[nslow, 1] = r
                slow[nslow, 2] = start
                slow[nslow, 3] = end
                nslow += 1
            out += 1
    if pos < n:
        return BAD_FIELDS, nslow, nrows
    return OK, nslow, nrows


def supports(types: tuple) -> bool:
    """Whether the fast path can parse fields of these types (``None``: an empty field)."""
    return all(t is None or t in _KIND for t in types)


def parse(data: bytes, names: tuple, types: tuple) -> pa.Table | None:
    """Parse ``data`` (no header, the fields ``names``/``types``; a ``None`` name is an empty
    field that is dropped) into a one-chunk Arrow table, or ``None`` when the bytes are not of
    the narrow dialect this handles (see the module docstring)."""
    if not supports(tuple(t for n, t in zip(names, types) if n is not None)):
        return None
    kinds = np.array([SKIP if n is None else _KIND[t] for n, t in zip(names, types)], dtype=np.int8)
    slots = np.zeros(len(kinds), dtype=np.int32)
    counters = {INT32: 0, INT16: 0, FLOAT32: 0}
    for j, k in enumerate(kinds):
        if k != SKIP:
            slots[j] = counters[int(k)]
            counters[int(k)] += 1
    nout = sum(counters.values())
    if not data or nout == 0:
        return None
    # room for as many rows as the bytes could hold (every field one byte): the scan says how
    # many there are, and only the pages it writes are ever touched (counting the newlines
    # first would cost a pass over the file)
    bound = len(data) // (len(kinds) + nout) + 1
    buf = np.frombuffer(data, dtype=np.uint8)
    i32 = np.empty((counters[INT32], bound), dtype=np.int32)
    i16 = np.empty((counters[INT16], bound), dtype=np.int16)
    f32 = np.empty((counters[FLOAT32], bound), dtype=np.float32)
    valid = np.empty((nout, bound), dtype=np.uint8)
    slow = np.empty((SLOW_CAP, 4), dtype=np.int64)
    status, nslow, nrows = _scan(buf, kinds, slots, bound, i32, i16, f32, valid, slow, _P10)
    if status != OK or nrows == 0:
        return None
    i32, i16, f32, valid = i32[:, :nrows], i16[:, :nrows], f32[:, :nrows], valid[:, :nrows]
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
