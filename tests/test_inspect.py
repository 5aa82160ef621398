"""`ss2d inspect` on the golden file and on a bad one, through the real console entry point."""

from __future__ import annotations

import json
import subprocess
import sys

from tests.badfiles import set_field


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "cli.main", *args], capture_output=True, text=True, timeout=120)


def test_inspect_golden(golden_path):
    r = run_cli("inspect", "--json", str(golden_path))
    assert r.returncode == 0, r.stderr
    (info,) = json.loads(r.stdout)
    cycles = [int(line.split(",", 1)[0]) for line in golden_path.read_text().splitlines()]
    gaps = sum(1 for a, b in zip(cycles, cycles[1:]) if b != a + 1)
    assert info["layout"] == "A" and info["rows"] == len(cycles) and info["valid"]
    assert (info["cycle_min"], info["cycle_max"]) == (min(cycles), max(cycles))
    assert info["sequences"] == gaps + 1
    assert 0 <= info["unknown_opponent_share"] < 0.2


def test_inspect_text_reports_reason(tmp_path, golden_bytes, golden_path):
    bad = tmp_path / "bad.csv"
    bad.write_bytes(set_field(golden_bytes, 10, 20, b"abc"))
    r = run_cli("inspect", str(golden_path), str(bad))
    assert r.returncode == 1
    assert "verdict     valid" in r.stdout and "INVALID" in r.stdout and "non_numeric" in r.stdout
    assert "row 10" in r.stdout
