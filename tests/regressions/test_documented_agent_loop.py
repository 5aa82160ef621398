"""Issue 21: the agent loop docs/results.md shows ("In an agent: ONNX on one CPU thread") rebuilt
the window from the last L raw rows every cycle and padded a sequence's start with its first row
(estimates where training has no window). The documented loop, run as written against an exported
model, now gives no estimate for a PlayOn sequence's first L - 1 cycles and the offline model's
estimates on the snapshot windows everywhere else."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import torch

from pipeline import schema
from pipeline.snapshot.features import make_features_matrix
from pipeline.formats.base import to_matrix
from pipeline.ingest.gamefile import read_game
from pipeline.schema import sequence_ids
from tests.helpers_snapshot import GOLDEN

RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results.md"


def documented_loop() -> str:
    text = RESULTS.read_text()
    section = text[text.index("### In an agent: ONNX on one CPU thread"):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_documented_agent_loop_runs_as_written(tmp_path, monkeypatch):
    from training.data import gather
    from training.export import export_onnx
    from training.models import N_BLEND, make_denoiser

    code = documented_loop()
    L = int(re.search(r"^L = (\d+)", code, re.M).group(1))
    torch.manual_seed(0)
    model = make_denoiser("lstm8", L, target="split", blend=np.linspace(0.05, 1.0, N_BLEND)).eval()
    export_onnx(model, L, tmp_path / "model.onnx")
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(code, str(RESULTS), "exec"), ns)

    g = read_game(GOLDEN)
    cycles = g.table.column("cycle").to_numpy()
    order = np.argsort(cycles, kind="stable")
    raw, cycles = to_matrix(g.table, schema.FEATURE_COLUMNS)[order], cycles[order]
    got = [ns["on_cycle"](int(c), row) for c, row in zip(cycles, raw)]

    seq = sequence_ids(cycles)
    first = np.flatnonzero(np.r_[True, np.diff(seq) != 0])[seq]
    ends = np.flatnonzero(np.arange(len(seq)) - first >= L - 1)
    assert seq.max() >= 1 and [i for i, xy in enumerate(got) if xy is not None] == list(ends)
    with torch.no_grad():
        want = model(torch.from_numpy(gather(make_features_matrix(raw), ends, L))).numpy().reshape(-1, 11, 2)
    assert np.abs(np.stack([got[e] for e in ends]) - want).max() < 1e-3
