"""The compiled fast path (``pipeline.formats.fastcsv``) against pyarrow's general CSV reader.

Whenever ``fastcsv.parse`` returns a table it must be pyarrow's table bit for bit (float32
values compared as their bit patterns, so ``-0.0`` vs ``0.0`` counts, and the null masks); it
must take the well-formed files of the game dialect, and give up (``None``) on anything else,
after which ``Layout.parse`` gives exactly what ``Layout.parse_general`` gives (or raises the
same ``ParseFailure``).
"""

from __future__ import annotations

import decimal
import math
from fractions import Fraction

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from pipeline.formats import LAYOUTS, ParseFailure, fastcsv
from pipeline.formats.layout_c import CARRIED
from pipeline.ingest.gamefile import read_game_bytes

NULLS = list(fastcsv.NULL_TOKENS)
I32, I16, F32 = pa.int32(), pa.int16(), pa.float32()
LAYOUT_A = LAYOUTS["A"]


# ----------------------------------------------------------------------------------------
# helpers


def reference(data: bytes, names: tuple, types: tuple) -> pa.Table:
    """pyarrow's parse with the options of ``Layout.parse_general`` (``None`` fields dropped)."""
    cols = [f"_skip{j}" if n is None else n for j, n in enumerate(names)]
    read_opts = pacsv.ReadOptions(column_names=cols, use_threads=False)
    conv = pacsv.ConvertOptions(column_types={n: t for n, t in zip(names, types) if n is not None},
                                include_columns=[n for n in names if n is not None],
                                null_values=NULLS, strings_can_be_null=False, quoted_strings_can_be_null=False)
    return pacsv.read_csv(pa.py_buffer(data), read_options=read_opts, convert_options=conv).combine_chunks()


def has_non_finite(t: pa.Table) -> bool:
    return any(pa.types.is_floating(c.type) and not np.isfinite(c.drop_null().to_numpy(zero_copy_only=False)).all()
               for c in t.columns)


def check_parity(data: bytes, names: tuple, types: tuple) -> None:
    """The fast path equals pyarrow; it must take the file unless pyarrow rejects it (then it
    must give up too) or reads an infinity (an overflowing decimal: it may give up)."""
    want = reference_or_none(data, names, types)
    got = fastcsv.parse(data, names, types)
    if want is None:
        assert got is None, f"pyarrow rejects {data!r} but the fast path returned a table"
        return
    if got is None:
        assert has_non_finite(want), f"the fast path gave up on a well-formed file: {data!r}"
        return
    assert_same(got, want)


def reference_or_none(data: bytes, names: tuple, types: tuple) -> pa.Table | None:
    try:
        return reference(data, names, types)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return None


def assert_same(got: pa.Table, want: pa.Table) -> None:
    """Same schema, rows, null masks, and bit-identical valid values."""
    assert got is not None
    assert got.schema.equals(want.schema), (got.schema, want.schema)
    assert got.num_rows == want.num_rows
    for name in want.column_names:
        g, w = got.column(name), want.column(name)
        assert g.num_chunks <= 1 and w.num_chunks <= 1
        g = g.chunk(0) if g.num_chunks else pa.array([], g.type)
        w = w.chunk(0) if w.num_chunks else pa.array([], w.type)
        gv = g.is_valid().to_numpy(zero_copy_only=False)
        wv = w.is_valid().to_numpy(zero_copy_only=False)
        assert np.array_equal(gv, wv), f"null mask of {name}: {np.flatnonzero(gv != wv)[:5]}"
        assert g.null_count == w.null_count, name
        gn, wn = g.to_numpy(zero_copy_only=False), w.to_numpy(zero_copy_only=False)
        if pa.types.is_floating(w.type):
            # with nulls to_numpy gives float64 with NaN in the null slots; back to float32 exactly
            gb = gn.astype(np.float32).view(np.uint32)[gv]
            wb = wn.astype(np.float32).view(np.uint32)[wv]
        else:
            gb = g.fill_null(0).to_numpy(zero_copy_only=False)[gv]
            wb = w.fill_null(0).to_numpy(zero_copy_only=False)[wv]
        if not np.array_equal(gb, wb):
            bad = np.flatnonzero(gb != wb)[:5]
            raise AssertionError(f"values of {name} differ at valid positions {bad}: {gn[gv][bad]} vs {wn[wv][bad]}")


def assert_layout_parse_like_general(layout, data: bytes, src: str, **kw) -> None:
    """``Layout.parse`` gives what ``Layout.parse_general`` gives, or raises the same problem."""
    try:
        want = layout.parse_general(data, src, **kw)
    except ParseFailure as exc:
        with pytest.raises(ParseFailure) as got:
            layout.parse(data, src, **kw)
        assert got.value.problem == exc.problem
        return
    assert_same(layout.parse(data, src, **kw).combine_chunks(), want.combine_chunks())


def f32_exact(token: str) -> np.float32:
    """The correctly rounded (ties to even) float32 of a decimal token, from exact rationals."""
    x = Fraction(token)
    if x == 0:
        return np.float32(-0.0 if token.lstrip().startswith("-") else 0.0)
    sign, x = (-1 if x < 0 else 1), abs(x)
    e = x.numerator.bit_length() - x.denominator.bit_length()
    if Fraction(2) ** e > x:
        e -= 1  # now 2**e <= x < 2**(e+1)
    scale = Fraction(2) ** (max(e, -126) - 23)
    n = round(x / scale)  # Fraction rounding is half to even
    v = n * scale
    if v >= 2**128:
        return np.float32(sign * math.inf)
    return np.float32(sign * float(v))


def one_column(tokens: list[str], typ=F32) -> tuple[bytes, tuple, tuple]:
    return ("".join(t + "\n" for t in tokens)).encode(), ("a",), (typ,)


@pytest.fixture(scope="module")
def golden_table(golden_bytes):
    return read_game_bytes(golden_bytes, "golden.csv").table


@pytest.fixture(scope="module")
def golden_head(golden_bytes) -> list[str]:
    """The first 5 rows of the real file, the base of every malformed variant."""
    return golden_bytes.decode().splitlines()[:5]


# ----------------------------------------------------------------------------------------
# 1. the real file and the writers' output


def test_golden_fast_path_equals_general(golden_bytes):
    names, types = LAYOUT_A._fast_fields()
    fast = fastcsv.parse(golden_bytes, names, types)
    assert fast is not None, "the real file must take the fast path"
    assert fast.num_rows == 400
    assert all(fast.column(n).num_chunks == 1 for n in fast.column_names)
    want = LAYOUT_A.parse_general(golden_bytes, "golden.csv").combine_chunks()
    assert fast.column_names == want.column_names
    assert_same(fast, want)
    # the fixture holds nulls, negative zeros and float32 subnormals: the comparison above saw them
    assert sum(fast.column(n).null_count for n in fast.column_names) > 0
    f = np.concatenate([fast.column(n).to_numpy(zero_copy_only=False) for n, t in zip(names, types) if t == F32])
    f = f[~np.isnan(f)]
    assert (np.abs(f) < 1.1754944e-38).any() and (f != 0).any()


def test_golden_layout_parse_is_the_fast_table(golden_bytes):
    """``Layout.parse`` really takes the fast path for the real file (one chunk per column)."""
    t = LAYOUT_A.parse(golden_bytes, "golden.csv")
    assert_same(t, LAYOUT_A.parse_general(golden_bytes, "golden.csv").combine_chunks())
    assert t.equals(fastcsv.parse(golden_bytes, *LAYOUT_A._fast_fields()))


@pytest.mark.parametrize("layout,kw", [("A", {}), ("B", {}), ("C", {}), ("C", {"header": True}),
                                       ("C", {"header": True, "unknown": "code"})])
def test_writer_output_parse_equals_general(golden_table, layout, kw):
    lay = LAYOUTS[layout]
    data = lay.write(golden_table, **kw)
    skip = 1 if kw.get("header") else 0
    assert_layout_parse_like_general(lay, data, f"w_{layout}.csv", skip_rows=skip)
    t = lay.parse(data, f"w_{layout}.csv", skip_rows=skip)
    assert t.num_rows == 400


def test_writer_output_retyped_float32_fast_equals_pyarrow(golden_table):
    """Layouts B and C are float64 (not the fast path's); read their writers' numbers
    (%.18e: 19 digits, all via Arrow; %.9g) as float32 to exercise the scanner on them."""
    c = LAYOUTS["C"].write(golden_table)
    names, types = CARRIED, (I32,) + (F32,) * (len(CARRIED) - 1)
    fast = fastcsv.parse(c, names, types)
    assert fast is not None
    assert_same(fast, reference(c, names, types))
    b_rows = LAYOUTS["B"].write(golden_table.slice(0, 10))  # 3690 long tokens < SLOW_CAP
    names = tuple(f"f{j}" for j in range(369))
    fast = fastcsv.parse(b_rows, names, (F32,) * 369)
    assert fast is not None
    assert_same(fast, reference(b_rows, names, (F32,) * 369))


# ----------------------------------------------------------------------------------------
# 2. property tests: random small files of the dialect

_FLT_MAX = float(np.finfo(np.float32).max)
_float64s = st.floats(min_value=-_FLT_MAX, max_value=_FLT_MAX, allow_nan=False, allow_infinity=False)
_float32s = st.floats(width=32, allow_nan=False, allow_infinity=False)
_subnormal32 = st.integers(1, 2**23 - 1).map(lambda k: k * 2.0**-149)
_sign = st.sampled_from(["", "-"])


def _fmt(v: float, how: str) -> str:
    return repr(v) if how == "repr" else how % v


def _exact_decimal(v: float) -> str:
    return format(decimal.Decimal(v), "f")


@st.composite
def _midpoint_tokens(draw) -> str:
    """Decimals at, just above and just below the midpoint of two adjacent float32s."""
    v = abs(draw(st.one_of(_float32s, _subnormal32)))
    v32 = np.float32(v)
    with np.errstate(over="ignore"):
        nxt = np.nextafter(v32, np.float32(np.inf))
    if not np.isfinite(nxt):
        v32, nxt = np.nextafter(v32, np.float32(0)), v32
    mid = (float(v32) + float(nxt)) / 2  # exact in float64
    exact = decimal.Decimal(mid)
    with decimal.localcontext() as ctx:
        ctx.prec = 2000
        tiny = exact * decimal.Decimal(10) ** -draw(st.integers(10, 40))
        how = draw(st.sampled_from(["exact", "above", "below", "%.17g", "%.9g", "repr"]))
        if how == "exact":
            s = format(exact, "f")
        elif how == "above":
            s = format(exact + tiny, "e")
        elif how == "below":
            s = format(exact - tiny, "e")
        else:
            s = _fmt(mid, how)
    return draw(_sign) + s


_long_mantissa = st.builds(
    lambda sign, digits, point, exp: sign + digits[:point] + "." + digits[point:] + exp,
    _sign, st.text("0123456789", min_size=25, max_size=45).filter(lambda d: d.strip("0")),
    st.integers(1, 24), st.sampled_from(["", "e-20", "e5", "E-30", "e+10", "e-45"]))

_exponent_tokens = st.builds(
    lambda sign, m, frac, e, esign, edigits: f"{sign}{m}{frac}{e}{esign}{edigits}",
    _sign, st.integers(0, 99999).map(str), st.sampled_from(["", ".", ".5", ".25", ".000001", ".123456789"]),
    st.sampled_from(["e", "E"]), st.sampled_from(["", "+", "-"]),
    st.sampled_from(["0", "00", "05", "10", "38", "39", "44", "45", "46", "50", "0038", "308", "330"]))

float_tokens = st.one_of(
    st.builds(_fmt, _float64s, st.sampled_from(["%g", "%.9g", "%.17g", "repr", "%.6e", "%.18e", "%f"])),
    st.builds(_fmt, _float32s, st.sampled_from(["%g", "%.9g", "%.17g", "repr"])),
    st.builds(lambda s, v, how: s + _fmt(v, how), _sign, _subnormal32, st.sampled_from(["%g", "%.9g", "%.17g", "repr"])),
    st.builds(lambda s, v: s + _fmt(v, "%.9g"), _sign, st.floats(1e-45, 1.2e-38)),
    st.builds(lambda s, v: s + _exact_decimal(v), _sign, _subnormal32),
    _midpoint_tokens(),
    _long_mantissa,
    _exponent_tokens,
    st.sampled_from(["0", "-0", "0.0", "-0.0", "0e0", "-0.000e-5", "000", "-000.000", ".0", "-.0", "0.",
                     "000.5", ".5", "-.5", "5.", "-5.", "5.e3", ".5e-3", "0000001.2500000", "1.5e-05", "2E+10",
                     "1.5E-45", "1e-45", "7e-46", "1e-300", "-1e-50", "3.4028235e38", "-3.40282347e+38",
                     "16777217", "16777216.999999999", "1.00000005960464477539062500001"]),
)

_int_range = {I32: (-2**31, 2**31 - 1), I16: (-2**15, 2**15 - 1)}


def int_tokens(typ):
    lo, hi = _int_range[typ]
    return st.one_of(
        st.integers(lo, hi).map(str),
        st.builds(lambda v, z: ("-" if v < 0 else "") + "0" * z + str(abs(v)), st.integers(lo, hi), st.integers(1, 12)),
        st.sampled_from(["0", "-0", "007", "-007", str(lo), str(hi), "00000000000000000000001"]),
    )


def cell(typ):
    values = float_tokens if typ == F32 else int_tokens(typ)
    return st.one_of(values, values, values, st.sampled_from(NULLS))


@st.composite
def small_files(draw):
    types = draw(st.lists(st.sampled_from([I32, I16, F32]), min_size=1, max_size=5))
    trailing = draw(st.booleans())
    n = draw(st.integers(1, 30))
    eol = draw(st.sampled_from(["\n", "\r\n"]))
    rows = []
    for _ in range(n):
        fields = [draw(cell(t)) for t in types]
        rows.append(",".join(fields + ([""] if trailing else [])))
    text = eol.join(rows) + (eol if draw(st.booleans()) else "")
    names = tuple(f"c{j}" for j in range(len(types))) + ((None,) if trailing else ())
    return text.encode(), names, tuple(types) + ((None,) if trailing else ())


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(small_files())
@example((b"1,0.5,nan,\n2,-1.25e-3,7,\n", ("a", "b", "c", None), (I32, F32, I16, None)))
@example((b"-0,-0,-0\r\n007,000.5,007", ("a", "b", "c"), (I32, F32, I16)))
def test_small_files_fast_equals_pyarrow(case):
    check_parity(*case)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(float_tokens, min_size=1, max_size=30))
def test_float_tokens_fast_equals_pyarrow(tokens):
    """Many float tokens per file, one column: every value bit for bit as pyarrow's."""
    check_parity(*one_column(tokens))


# ----------------------------------------------------------------------------------------
# 3. float32 rounding traps

TRAPS = {
    "16777217": 16777216.0,  # halfway between two float32s: ties to even
    "16777217.000000001": 16777218.0,  # a float64 rounds these two to the midpoint
    "16777216.999999999": 16777216.0,
    "16777219": 16777220.0,  # halfway, ties to even upward
    "1.00000005960464477539062500001": 1.0000001192092896,  # just above 1 + 2**-24
    "1.00000005960464477539062499999": 1.0,
    "1.0000000596046447753906250": 1.0,  # exactly 1 + 2**-24: ties to even
    "7.006492321624085e-46": 0.0,  # just below 2**-150, the smallest subnormal's half
    "7.0064923216240854e-46": 2.0**-149,  # just above it
    "7.00649232162408535461864791644958065640130970938257885878534141944895541342930300743319094181060791015625e-46": 0.0,
    "2.1019476964872256e-45": 2.0**-149,  # the float64 nearest 1.5 * 2**-149 lies just below it
    "2.101947696487225606385594374934874196920392912814773657635602425834686624028790902229957282543182373046875e-45": 2.0**-148,  # exactly 1.5 * 2**-149: ties to even upward
    "1.401298464324817e-45": 2.0**-149,
    "1e-45": 2.0**-149,
    "3.4028235e38": float(np.finfo(np.float32).max),
    "3.4028235677973362e38": float(np.finfo(np.float32).max),  # just below the overflow midpoint
    "1.1754942e-38": float(np.float32(1.1754942e-38)),
    "1.17549435e-38": 2.0**-126,
    "-0": -0.0,
    "-0.0e-5": -0.0,
    "-1e-50": -0.0,
    "0.1": float(np.float32(0.1)),
    "0.30000001192092896": float(np.float32(0.3)),
    "1.5e-05": float(np.float32(1.5e-05)),
    "2E+10": 2e10,
    "33554435": 33554436.0,
    "33554434.0000000000000000000001": 33554436.0,
    "8388608.5": 8388608.0,  # 2**23 + 1/2: ties to even
    "8388609.5": 8388610.0,
    "0.000000000000000000000000000000000000000000001": 2.0**-149,
}


@pytest.mark.parametrize("token", list(TRAPS))
def test_float32_rounding_trap(token):
    data, names, types = one_column([token, "-" + token.lstrip("-"), "1"])
    want = reference(data, names, types)
    got = fastcsv.parse(data, names, types)
    assert got is not None, token
    assert_same(got, want)
    expected = np.float32(TRAPS[token])
    assert f32_exact(token).view(np.uint32) == expected.view(np.uint32)  # the table above is right
    v = got.column("a").to_numpy(zero_copy_only=False)
    assert np.float32(v[0]).view(np.uint32) == expected.view(np.uint32), (token, v[0], float(expected))
    assert np.float32(v[1]).view(np.uint32) == (-abs(expected)).view(np.uint32)


def test_float32_midpoints_of_every_binade():
    """The exact midpoint above a float32 of each binade, and a hair either side of it."""
    tokens, expected = [], []
    with decimal.localcontext() as ctx:
        ctx.prec = 400
        for e in range(-149, 128):
            for mant in (0, 1, 3, 2**22 + 1, 2**23 - 1) if e >= -126 else (0,):
                lo = np.float32((2**23 + mant) * 2.0**(e - 23) if e >= -126 else 2.0**e)
                with np.errstate(over="ignore"):
                    hi = np.nextafter(lo, np.float32(np.inf))
                if not np.isfinite(hi):
                    continue
                mid = decimal.Decimal((float(lo) + float(hi)) / 2)
                tiny = mid * decimal.Decimal("1e-30")
                for s in (format(mid, "e"), format(mid + tiny, "e"), format(mid - tiny, "e"), repr((float(lo) + float(hi)) / 2)):
                    tokens.append(s)
                    expected.append(f32_exact(s))
    for start in range(0, len(tokens), 2000):
        chunk = tokens[start:start + 2000]
        data, names, types = one_column(chunk)
        got = fastcsv.parse(data, names, types)
        assert got is not None
        assert_same(got, reference(data, names, types))
        v = got.column("a").to_numpy(zero_copy_only=False).astype(np.float32).view(np.uint32)
        want = np.array(expected[start:start + 2000], dtype=np.float32).view(np.uint32)
        assert np.array_equal(v, want), [chunk[i] for i in np.flatnonzero(v != want)[:5]]


# ----------------------------------------------------------------------------------------
# 4. what the fast path takes and what it leaves to the general path


def _cols(kind):
    names, types = LAYOUT_A._fast_fields()
    return [j for j, t in enumerate(types) if t == kind and names[j] is not None]


def _replace(lines: list[str], row: int, field: int, token: str) -> list[str]:
    out = list(lines)
    tok = out[row].split(",")
    tok[field] = token
    out[row] = ",".join(tok)
    return out


def _join(lines: list[str], eol: str = "\n", final: bool = True) -> bytes:
    return (eol.join(lines) + (eol if final else "")).encode()


FLOAT_FIELD = 9  # n_ball ... x: a float32 field holding a value in the real file
INT16_FIELD = 3
INT32_FIELD = 0

FALLBACKS = {
    "non-numeric": lambda ls: _join(_replace(ls, 2, FLOAT_FIELD, "abc")),
    "quoted": lambda ls: _join(_replace(ls, 2, FLOAT_FIELD, '"1.5"')),
    "space before a number": lambda ls: _join(_replace(ls, 2, FLOAT_FIELD, " 1.5")),
    "space after a number": lambda ls: _join(_replace(ls, 2, FLOAT_FIELD, "1.5 ")),
    "inf": lambda ls: _join(_replace(ls, 2, FLOAT_FIELD, "inf")),
    "-inf": lambda ls: _join(_replace(ls, 2, FLOAT_FIELD, "-inf")),
    "plus sign": lambda ls: _join(_replace(ls, 2, FLOAT_FIELD, "+1.5")),
    "plus sign int": lambda ls: _join(_replace(ls, 2, INT16_FIELD, "+1")),
    "one field too many": lambda ls: _join(ls[:2] + [ls[2] + "0,"] + ls[3:]),
    "one field too few": lambda ls: _join(ls[:2] + [ls[2][:ls[2].rindex(",", 0, -1) + 1]] + ls[3:]),
    "truncated last row": lambda ls: _join(ls[:4] + [ls[4][:200]], final=False),
    "empty line in the middle": lambda ls: _join(ls[:2] + [""] + ls[2:]),
    "empty line at the end": lambda ls: _join(ls + [""]),
    "int16 out of range": lambda ls: _join(_replace(ls, 1, INT16_FIELD, "40000")),
    "int16 below range": lambda ls: _join(_replace(ls, 1, INT16_FIELD, "-32769")),
    "int32 out of range": lambda ls: _join(_replace(ls, 1, INT32_FIELD, "3000000000")),
    "decimal in an int column": lambda ls: _join(_replace(ls, 1, INT16_FIELD, "1.5")),
    "exponent in an int column": lambda ls: _join(_replace(ls, 1, INT16_FIELD, "1e2")),
    "non-empty trailing field": lambda ls: _join(_replace(ls, 3, 370, "0")),
    "nan in the trailing field": lambda ls: _join(_replace(ls, 3, 370, "nan")),
    "empty numeric field": lambda ls: _join(_replace(ls, 3, FLOAT_FIELD, "")),
    "+nan followed by a digit": lambda ls: _join(_replace(ls, 3, FLOAT_FIELD, "+nan1")),
    "+n": lambda ls: _join(_replace(ls, 3, FLOAT_FIELD, "+n")),
    "lone CR line ends": lambda ls: _join(ls, "\r"),
    "BOM": lambda ls: "\ufeff".encode() + _join(ls),
    "five exponent digits": lambda ls: _join(_replace(ls, 3, FLOAT_FIELD, "1e00001")),
    "empty input": lambda ls: b"",
}

TAKEN = {
    "as is": lambda ls: _join(ls),
    "CRLF": lambda ls: _join(ls, "\r\n"),
    "missing final newline": lambda ls: _join(ls, final=False),
    "CRLF, missing final newline": lambda ls: _join(ls, "\r\n", final=False),
    "one row": lambda ls: _join(ls[:1]),
    "one row, no newline": lambda ls: _join(ls[:1], final=False),
    "-0 and 007 ints": lambda ls: _join(_replace(_replace(ls, 1, INT16_FIELD, "-0"), 2, INT32_FIELD, "007")),
    "int extremes": lambda ls: _join(_replace(_replace(_replace(ls, 1, INT16_FIELD, "-32768"), 2, INT16_FIELD, "32767"),
                                              3, INT32_FIELD, "-2147483648")),
    "nulls everywhere": lambda ls: _join([",".join(["nan", "-nan", "NaN"][j % 3] for j in range(370)) + ","] * 3),
    "int nulls": lambda ls: _join(_replace(_replace(ls, 1, INT16_FIELD, "-nan"), 2, INT32_FIELD, "NaN")),
    # every spelling of nan (any case, any sign) is NULL on both paths (issue 13)
    "-NaN": lambda ls: _join(_replace(ls, 3, FLOAT_FIELD, "-NaN")),
    "NAN": lambda ls: _join(_replace(ls, 3, FLOAT_FIELD, "NAN")),
    "every nan spelling": lambda ls: _join([",".join(NULLS[j % len(NULLS)] for j in range(370)) + ","] * 3),
    "+nan in int columns": lambda ls: _join(_replace(_replace(ls, 1, INT16_FIELD, "+nan"), 2, INT32_FIELD, "-NAN")),
}


@pytest.mark.parametrize("case", list(FALLBACKS))
def test_fallback_returns_none_and_layout_parse_is_general(golden_head, case):
    data = FALLBACKS[case](golden_head)
    assert fastcsv.parse(data, *LAYOUT_A._fast_fields()) is None, case
    assert_layout_parse_like_general(LAYOUT_A, data, f"{case}.csv")


def test_fallbacks_reach_both_outcomes(golden_head):
    """The fallback cases above include files pyarrow reads and files it rejects."""
    ok = bad = 0
    for make in FALLBACKS.values():
        try:
            LAYOUT_A.parse_general(make(golden_head), "x.csv")
            ok += 1
        except ParseFailure:
            bad += 1
    assert ok >= 5 and bad >= 5


@pytest.mark.parametrize("case", list(TAKEN))
def test_taken_by_fast_path(golden_head, case):
    data = TAKEN[case](golden_head)
    names, types = LAYOUT_A._fast_fields()
    got = fastcsv.parse(data, names, types)
    assert got is not None, case
    want = LAYOUT_A.parse_general(data, f"{case}.csv").combine_chunks()
    assert_same(got, want)
    assert_same(LAYOUT_A.parse(data, f"{case}.csv"), want)


@pytest.mark.parametrize("data,names,types", [
    (b"1,2\n3,x\n", ("a", "b"), (I32, F32)),
    (b"1,2\n3\n", ("a", "b"), (I32, F32)),
    (b"1,2\n3,4,5\n", ("a", "b"), (I32, F32)),
    (b"1,2,\n3,4,5\n", ("a", "b", None), (I32, F32, None)),
    (b"1,2\n\n3,4\n", ("a", "b"), (I32, F32)),
    (b"\n1,2\n", ("a", "b"), (I32, F32)),
    (b"1,2\n3,", ("a", "b"), (I32, F32)),
    (b"1,2\n3,-\n", ("a", "b"), (I32, F32)),
    (b"1,2\n3,.\n", ("a", "b"), (I32, F32)),
    (b"1,2\n3,1e\n", ("a", "b"), (I32, F32)),
    (b"1,2\n3,1e+\n", ("a", "b"), (I32, F32)),
    (b"1,inf\n", ("a", "b"), (I32, F32)),
    (b"1,1e39\n", ("a", "b"), (I32, F32)),
    (b"1,-1e39\n", ("a", "b"), (I32, F32)),
    (b"1,1e400\n", ("a", "b"), (I32, F32)),
    (b"40000,2\n", ("a", "b"), (I16, F32)),
    (b"3000000000,2\n", ("a", "b"), (I32, F32)),
    (b"99999999999999999999,2\n", ("a", "b"), (I32, F32)),
    (b"1.5,2\n", ("a", "b"), (I32, F32)),
    (b"0x10,2\n", ("a", "b"), (I16, F32)),
    (b"1,2\r", ("a", "b"), (I32, F32)),
    (b"", ("a", "b"), (I32, F32)),
    (b"1,2\n", ("a", "b"), (I32, pa.float64())),  # a type the fast path does not do
])
def test_small_fallbacks(data, names, types):
    assert fastcsv.parse(data, names, types) is None
    # the same bytes followed by good rows: the bad token is then read eight bytes at a time
    if data:
        assert fastcsv.parse(data + b"1,2\n" * 8, names, types) is None


BAD_TOKENS = ["abc", "1.2.3", "1e", "1e+", "1.e", ".e5", "--1", "-", ".", "-.", "1-", "1e5e5", "nanx", "nan5", "0x",
              "0x10", "1,", "1d", "+1", "+.5", " 1", "1 ", '"1"', "inf", "-inf", "NAN", "-NaN", "1e00001", "",
              "12345678.1.2", "1234567.", "1234567.x", "1234567.12345678x", "1.1234567,"]


@pytest.mark.parametrize("typ", [F32, I16, I32])
@pytest.mark.parametrize("where", ["last", "first"])
def test_fast_path_never_accepts_what_pyarrow_rejects(typ, where):
    """A token pyarrow rejects never becomes a table, whether it is read byte by byte (near the
    end of the bytes) or eight bytes at a time (followed by more rows)."""
    checked = 0
    for tok in BAD_TOKENS:
        data = (f"1\n{tok}\n" if where == "last" else f"{tok}\n" + "1\n" * 20).encode()
        want = reference_or_none(data, ("a",), (typ,))
        got = fastcsv.parse(data, ("a",), (typ,))
        if want is None:
            assert got is None, (typ, tok)
            checked += 1
        elif got is not None:
            assert_same(got, want)
    assert checked >= 15


@pytest.mark.parametrize("typ", [F32, I16, I32])
def test_digit_run_lengths(typ):
    """Integer and fraction parts of 0..10 digits (the scanner reads up to 7 of each in one
    eight-byte load), signed and not, inside a file and at its end."""
    digits = "9876543210"
    tokens = []
    for ki in range(11):
        if typ != F32:
            if ki:
                tokens += [digits[:ki], "-" + digits[:ki], "0" * ki, "1" + "0" * (ki - 1)]
            continue
        for kf in range(11):
            if ki + kf:
                body = digits[:ki] + "." + digits[::-1][:kf]
                tokens += [body, "-" + body, body + "e-3", body + "E+2", "0" * ki + "." + "0" * kf]
    for place in ("inside", "end"):
        for tok in tokens:
            data = (f"{tok}\n7\n" + ("1\n" * 10 if place == "inside" else "")).encode()
            want = reference_or_none(data, ("a",), (typ,))
            got = fastcsv.parse(data, ("a",), (typ,))
            if want is None:  # out of the int type's range
                assert got is None, tok
                continue
            assert got is not None, tok
            assert_same(got, want)


# ----------------------------------------------------------------------------------------
# 5. row counting


@pytest.mark.parametrize("data,n", [(b"", None), (b"1\n", 1), (b"1\n2", 2), (b"1\r\n2\r\n", 2), (b"1\r\n2", 2),
                                    (b"1\n2\n3\n", 3), (b"\n", None), (b"1\n\n", None), (b"1\n2\n\n", None)])
def test_rows_of_a_parse(data, n):
    """The scanner's row count: one per line end, plus a last row without one; no empty line."""
    t = fastcsv.parse(data, ("a",), (I32,))
    assert (None if t is None else t.num_rows) == n
    if n is not None:
        assert_same(t, reference(data, ("a",), (I32,)))


@pytest.mark.parametrize("row,names,types", [
    ("1", ("a",), (I32,)),
    ("1,", ("a", None), (I16, None)),
    ("1,2", ("a", "b"), (I16, F32)),
    ("1,,2", ("a", None, "b"), (I16, None, F32)),
    ("nan,", ("a", None), (F32, None)),
    ("-0,.5,", ("a", "b", None), (I32, F32, None)),
])
@pytest.mark.parametrize("k", [1, 2, 3, 7, 8, 9, 16, 17, 63, 64, 65, 1000])
@pytest.mark.parametrize("eol,final", [("\n", True), ("\n", False), ("\r\n", True), ("\r\n", False)])
def test_rows_of_the_shortest_lines(row, names, types, k, eol, final):
    """The densest files (fields of one byte) parse into all their rows, no more, no less."""
    data = (eol.join([row] * k) + (eol if final else "")).encode()
    t = fastcsv.parse(data, names, types)
    assert t is not None and t.num_rows == k
    assert_same(t, reference(data, names, types))
