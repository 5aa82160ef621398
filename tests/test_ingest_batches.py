"""Batches for the ingest tests, derived from the golden Layout A fixture: good copies whose
sha256 differ (a few rows fewer, one value nudged) and one bad file per reason code of the
validator. The tests here check each bad file gets its code; the flow tests import
``make_mixed_batch``."""

from __future__ import annotations

import gzip
from pathlib import Path

import pytest

from pipeline.ingest.gamefile import read_game_bytes
from pipeline.problems import Reason

GOLDEN = Path(__file__).parent / "data" / "golden" / "2026-12-12-10-30-15_9_E6000.csv"

# Layout A field indices (FORMATS.md section 2)
NOISY_BALL_X = 1
TM9 = 9 + 8 * 8  # teammate 9's block: x, y, pos_count, vx, vy, vel_count, body, body_count
CYCLE2 = 185
ACC_BALL_X = 186


def _lines() -> list[str]:
    return GOLDEN.read_text().splitlines()


def _set(lines: list[str], row: int, field: int, value: str) -> list[str]:
    out = list(lines)
    f = out[row].split(",")
    f[field] = value
    out[row] = ",".join(f)
    return out


def _join(lines: list[str]) -> bytes:
    return ("\n".join(lines) + "\n").encode()


def good_variant(i: int) -> bytes:
    """Golden with its last ``i`` rows dropped and (for i > 0) the ball's noisy x of row 5 nudged."""
    lines = _lines()
    if i:
        lines = lines[: len(lines) - i]
        f = lines[5].split(",")
        f[NOISY_BALL_X] = str(round(float(f[NOISY_BALL_X]) + 0.001 * i, 6))
        lines[5] = ",".join(f)
    return _join(lines)


def bad_files() -> dict[str, tuple[Reason, bytes]]:
    """One file per reason code: name -> (expected code, bytes)."""
    L = _lines()
    g = _join(L)
    t9 = L[40].split(",")
    assert t9[TM9] != "nan", "the observer (tm9) is known in row 41"
    wrong_count = list(L)
    f = wrong_count[50].split(",")
    del f[100]
    wrong_count[50] = ",".join(f)
    dup = L[:70] + [L[69]] + L[70:]
    truncated = g[: len(g) - 1 - len(L[-1]) // 2]  # the last row cut in half, no final newline
    cases = {
        "empty": (Reason.EMPTY_FILE, b""),
        "gzip": (Reason.NOT_TEXT, gzip.compress(g)),
        "binary": (Reason.NOT_TEXT, g[:2000] + b"\x00\x01\xfe\xff" + g[2000:]),
        "unknown_layout": (Reason.UNKNOWN_LAYOUT, _join([",".join(x.split(",")[:300]) for x in L])),
        "wrong_field_count": (Reason.WRONG_FIELD_COUNT, _join(wrong_count)),
        "non_numeric": (Reason.NON_NUMERIC, _join(_set(L, 10, 3, "abc"))),
        "truncated_last_row": (Reason.TRUNCATED_LAST_ROW, truncated),
        "nan_accurate": (Reason.MISSING_REQUIRED, _join(_set(L, 20, ACC_BALL_X, "nan"))),
        "inf": (Reason.NON_FINITE, _join(_set(L, 30, NOISY_BALL_X, "inf"))),
        "incomplete_object": (Reason.INCOMPLETE_OBJECT, _join(_set(L, 40, TM9 + 1, "nan"))),
        "cycle_mismatch": (Reason.CYCLE_MISMATCH, _join(_set(L, 60, CYCLE2, str(int(L[60].split(",")[0]) + 1)))),
        "duplicate_cycles": (Reason.CYCLE_ORDER, _join(dup)),
        "count_out_of_range": (Reason.COUNT_OUT_OF_RANGE, _join(_set(L, 80, TM9 + 2, "45"))),
        "out_of_domain": (Reason.OUT_OF_DOMAIN, _join(_set(L, 90, NOISY_BALL_X, "500"))),
        "cr_line_endings": (Reason.LINE_ENDINGS, g.replace(b"\n", b"\r")),
    }
    return {f"2026-12-12-11-00-{i:02d}_9_E7{i:03d}_{k}.csv": v for i, (k, v) in enumerate(cases.items())}


def good_name(i: int) -> str:
    return f"2026-12-12-10-{30 + i:02d}-15_9_E6{i:03d}.csv"


def make_mixed_batch(d: Path, n_good: int = 4, *, bad: bool = True, first: int = 0) -> dict[str, dict]:
    """Write ``n_good`` good files (variants ``first ..``: batches with different ``first`` hold
    different games, not duplicates) and (optionally) every bad one into ``d``.
    Returns name -> {"ok", "reason", "rows"} (rows = CSV data rows of a good file)."""
    d.mkdir(parents=True, exist_ok=True)
    expect = {}
    for i in range(first, first + n_good):
        data = good_variant(i)
        (d / good_name(i)).write_bytes(data)
        expect[good_name(i)] = {"ok": True, "reason": None, "rows": data.count(b"\n")}
    if bad:
        for name, (code, data) in bad_files().items():
            (d / name).write_bytes(data)
            expect[name] = {"ok": False, "reason": code.value, "rows": None}
    return expect


def test_every_reason_code_has_a_bad_file():
    codes = {code for code, _ in bad_files().values()}
    # not content: the name and the size have their own tests (tests/regressions/)
    assert codes == set(Reason) - {Reason.IO_ERROR, Reason.BAD_NAME, Reason.TOO_LARGE}


@pytest.mark.parametrize("name", sorted(bad_files()))
def test_bad_file_gets_its_code(name):
    code, data = bad_files()[name]
    gf = read_game_bytes(data, name)
    assert not gf.ok
    assert gf.report.reason == code, gf.report.summary()


def test_good_variants_are_valid_and_distinct():
    shas = set()
    for i in range(4):
        gf = read_game_bytes(good_variant(i), good_name(i))
        assert gf.ok, gf.report.summary()
        assert gf.table.num_rows == 400 - i
        shas.add(gf.sha256)
    assert len(shas) == 4
