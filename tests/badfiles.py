"""Malformed variants of the golden Layout A file, one per reason code (shared by the
validation tests and the ingest tests)."""

from __future__ import annotations

import gzip

from pipeline.problems import Reason


def set_field(data: bytes, row: int, field: int, token: bytes) -> bytes:
    """Replace field ``field`` (0-based) of line ``row`` (1-based)."""
    lines = data.split(b"\n")
    toks = lines[row - 1].split(b",")
    toks[field] = token
    lines[row - 1] = b",".join(toks)
    return b"\n".join(lines)


def drop_field(data: bytes, row: int, field: int) -> bytes:
    lines = data.split(b"\n")
    toks = lines[row - 1].split(b",")
    del toks[field]
    lines[row - 1] = b",".join(toks)
    return b"\n".join(lines)


def duplicate_row(data: bytes, row: int) -> bytes:
    lines = data.split(b"\n")
    lines.insert(row, lines[row - 1])
    return b"\n".join(lines)


def truncate_last_row(data: bytes) -> bytes:
    body = data.rstrip(b"\n")
    return body[: body.rfind(b"\n") + 1 + 500]


#: code -> (bytes factory from golden bytes, expected row, expected column or None)
BAD_FILES = {
    Reason.EMPTY_FILE: (lambda d: b"", None, None),
    Reason.NOT_TEXT: (lambda d: gzip.compress(d[:5000]), None, None),
    Reason.UNKNOWN_LAYOUT: (lambda d: b"1,2,3,4\n5,6,7,8\n", 1, None),
    Reason.LINE_ENDINGS: (lambda d: d.replace(b"\n", b"\r"), 1, None),
    Reason.WRONG_FIELD_COUNT: (lambda d: drop_field(d, 50, 20), 50, None),
    Reason.NON_NUMERIC: (lambda d: set_field(d, 10, 20, b"abc"), 10, "n_tm2_vx"),
    Reason.TRUNCATED_LAST_ROW: (truncate_last_row, 400, None),
    Reason.MISSING_REQUIRED: (lambda d: set_field(d, 5, 190, b"nan"), 5, "a_ball_vy"),
    Reason.NON_FINITE: (lambda d: set_field(d, 7, 97, b"inf"), 7, "n_opp1_x"),
    Reason.INCOMPLETE_OBJECT: (lambda d: set_field(d, 8, 98, b"nan"), 8, "n_opp1_x"),
    Reason.CYCLE_MISMATCH: (lambda d: set_field(d, 12, 185, b"99999"), 12, "cycle (second)"),
    Reason.CYCLE_ORDER: (lambda d: duplicate_row(d, 30), 31, "cycle"),
    Reason.COUNT_OUT_OF_RANGE: (lambda d: set_field(d, 15, 99, b"45"), 15, "n_opp1_pos_count"),
    Reason.OUT_OF_DOMAIN: (lambda d: set_field(d, 20, 186, b"300"), 20, "a_ball_x"),
}
