"""Every reason code is triggered by a file; every harmless variation is read."""

from __future__ import annotations

import pytest

from pipeline.ingest.gamefile import read_game, read_game_bytes
from pipeline.problems import Reason
from tests.badfiles import BAD_FILES, set_field


def test_golden_is_valid(golden_bytes):
    gf = read_game_bytes(golden_bytes, "golden.csv")
    assert gf.ok, gf.report.summary()
    assert gf.layout == "A" and gf.table.num_rows == 400


@pytest.mark.parametrize("code", list(BAD_FILES), ids=lambda c: c.value)
def test_reason_code(golden_bytes, code):
    make, row, column = BAD_FILES[code]
    name = f"bad_{code.value}.csv"
    gf = read_game_bytes(make(golden_bytes), name)
    assert not gf.ok
    p = gf.report.problems[0]
    assert p.code == code, gf.report.summary()
    assert name in p.message and code.value in p.message and "rule:" in p.message
    if row is not None:
        assert p.row == row and f"row {row}" in p.message
    if column is not None:
        assert p.column == column and column in p.message


def test_non_numeric_names_the_token(golden_bytes):
    gf = read_game_bytes(set_field(golden_bytes, 10, 20, b"abc"), "x.csv")
    p = gf.report.problems[0]
    assert p.value == "abc" and p.column_index == 20 and "'abc'" in p.message


def test_cycle_order_decreasing(golden_bytes):
    lines = golden_bytes.split(b"\n")
    lines[40], lines[41] = lines[41], lines[40]
    gf = read_game_bytes(b"\n".join(lines), "swapped.csv")
    assert gf.report.reason == Reason.CYCLE_ORDER and "decreasing" in gf.report.problems[0].message


def test_not_text_binary_bytes(golden_bytes):
    gf = read_game_bytes(golden_bytes[:1000] + b"\x00\xff" + golden_bytes[1000:], "bin.csv")
    assert gf.report.reason == Reason.NOT_TEXT


def test_blank_file_is_empty():
    assert read_game_bytes(b"\n\n", "blank.csv").report.reason == Reason.EMPTY_FILE


def test_io_error(tmp_path):
    gf = read_game(tmp_path / "missing.csv")
    assert gf.report.reason == Reason.IO_ERROR and "missing.csv" in gf.report.problems[0].message


@pytest.mark.parametrize("variant", ["crlf", "bom", "no_final_newline", "all_three"])
def test_harmless_variations(golden_bytes, variant):
    data = golden_bytes
    if variant in ("crlf", "all_three"):
        data = data.replace(b"\n", b"\r\n")
    if variant in ("bom", "all_three"):
        data = b"\xef\xbb\xbf" + data
    if variant in ("no_final_newline", "all_three"):
        data = data.rstrip(b"\r\n")
    gf = read_game_bytes(data, f"{variant}.csv")
    assert gf.ok, gf.report.summary()
    assert gf.table.equals(read_game_bytes(golden_bytes, "golden.csv").table)


def test_game_id_from_content_not_name(golden_bytes):
    a = read_game_bytes(golden_bytes, "2026-12-12-10-30-15_9_E6000.csv")
    b = read_game_bytes(set_field(golden_bytes, 3, 1, b"1.5"), "2026-12-12-10-30-15_9_E6000.csv")
    c = read_game_bytes(golden_bytes, "other/2026-12-12-10-30-15_9_E6000.csv")
    assert a.game_id != b.game_id and a.game_id == c.game_id


def test_name_metadata_and_observer_inference(golden_bytes):
    gf = read_game_bytes(golden_bytes, "2026-12-12-10-30-15_9_E6000.csv")
    assert gf.name_info.observer_unum == 9 and gf.name_info.server_port == 6000
    assert gf.name_info.kickoff_time.isoformat() == "2026-12-12T10:30:15"
    anon = read_game_bytes(golden_bytes, "renamed.csv")
    assert anon.name_info.observer_unum is None and anon.observer_unum == 9  # inferred from the data
