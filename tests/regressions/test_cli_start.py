"""The command line starts without importing torch (it cost about a second on every ``ss2d``
call, ``ss2d replay`` and ``ss2d sql`` included): its parser takes the training options'
names and defaults from ``training.config``, and the commands import torch when they run."""

from __future__ import annotations

import subprocess
import sys


def test_building_the_parser_imports_no_torch():
    code = ("import sys; from cli.main import build_parser; p = build_parser(); "
            "p.parse_args(['train', '--snapshot', 's1']); "
            "print(sorted(m for m in ('torch', 'prefect', 'distributed') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "torch" not in out, out

