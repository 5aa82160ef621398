"""The agent loop (``training.agent``): one raw row pushed a cycle into the ring buffer gives the
snapshot's own windows (the trainer's ``gather``) on the golden real game, a new window only L - 1
rows after every PlayOn sequence start, and the exported ONNX model on those windows gives the
offline model's estimates (served blend included)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline import schema
from pipeline.formats.base import to_matrix
from pipeline.ingest.gamefile import read_game

torch.set_num_threads(1)
LOOKBACKS = (1, 5, 10)


@pytest.fixture(scope="module")
def snap(tmp_path_factory):
    from pipeline.snapshot import open_snapshot
    from tests.helpers_snapshot import golden_snapshot

    tmp = tmp_path_factory.mktemp("agent")
    return open_snapshot(golden_snapshot(tmp, lookbacks=LOOKBACKS)), tmp / "csv"


def game_rows(csv_dir, snapshot, game):
    """(raw noisy rows n x 184, NaN = unknown; cycles) of a snapshot game as an agent sees them:
    read from the game's CSV file, in cycle order."""
    g = read_game(csv_dir / game.source_name)
    assert g.ok
    cycles = g.table.column("cycle").to_numpy()
    order = np.argsort(cycles, kind="stable")
    return to_matrix(g.table, schema.FEATURE_COLUMNS)[order], cycles[order]


def pushed(buf, raw, cycles):
    """The windows the buffer gives, by row of the game (copies: the views move on)."""
    out = {}
    for i, (row, c) in enumerate(zip(raw, cycles)):
        w = buf.push(row, cycle=int(c))
        if w is not None:
            assert w.shape == (1, buf.lookback, 184) and w.dtype == np.float32 and w.flags["C_CONTIGUOUS"]
            out[i] = w[0].copy()
    return out


@pytest.mark.parametrize("L", LOOKBACKS)
def test_windows_equal_the_snapshots_with_resets_at_sequence_starts(snap, L):
    from training.agent import WindowBuffer
    from training.data import gather, load_windows

    snapshot, csv_dir = snap
    win = load_windows(snapshot, None, L)
    rows = snapshot.rows()
    all_seq, all_cycles = rows.column("sequence_id").to_numpy(), rows.column("cycle").to_numpy()
    resets = 0
    for game in snapshot.manifest.games:
        raw, cycles = game_rows(csv_dir, snapshot, game)
        assert len(raw) == game.rows
        seq = all_seq[game.row_start:game.row_start + game.rows]
        assert np.array_equal(cycles, all_cycles[game.row_start:game.row_start + game.rows])
        resets += int(np.sum(np.diff(seq) != 0))
        buf = WindowBuffer(L)
        got = pushed(buf, raw, cycles)
        ends = win.end_rows[(win.end_rows >= game.row_start) & (win.end_rows < game.row_start + game.rows)]
        # a window exactly where the snapshot has one: none for a sequence's first L - 1 rows
        assert sorted(got) == list(ends - game.row_start)
        if len(ends):
            want = gather(snapshot.features, ends, L)
            assert np.array_equal(np.stack([got[e - game.row_start] for e in ends]), want)
    assert resets >= 1  # a PlayOn sequence starts inside a game: the reset is exercised
    assert len(win.end_rows) > 50


def test_the_whole_golden_game_through_one_buffer():
    """The uncut golden game (one buffer, several sequence starts): the windows of
    ``sequence_ids`` (rows L - 1 .. of every sequence) and the trainer's gather of its features."""
    from pipeline.snapshot.features import make_features_matrix
    from pipeline.schema import sequence_ids
    from tests.helpers_snapshot import GOLDEN
    from training.agent import WindowBuffer
    from training.data import gather

    g = read_game(GOLDEN)
    cycles = g.table.column("cycle").to_numpy()
    order = np.argsort(cycles, kind="stable")
    raw, cycles = to_matrix(g.table, schema.FEATURE_COLUMNS)[order], cycles[order]
    seq = sequence_ids(cycles)
    assert seq.max() >= 1  # a PlayOn sequence starts inside the game
    first = np.flatnonzero(np.r_[True, np.diff(seq) != 0])[seq]
    for L in (5, 10):
        ends = np.flatnonzero(np.arange(len(seq)) - first >= L - 1)
        got = pushed(WindowBuffer(L), raw, cycles)
        assert sorted(got) == list(ends) and len(ends) > 300
        assert np.array_equal(np.stack([got[e] for e in ends]), gather(make_features_matrix(raw), ends, L))


def test_reset_by_hand_and_a_repeated_cycle(snap):
    from training.agent import WindowBuffer

    snapshot, csv_dir = snap
    raw, cycles = game_rows(csv_dir, snapshot, snapshot.manifest.games[0])
    buf = WindowBuffer(3)
    assert [buf.push(r) is None for r in raw[:4]] == [True, True, False, False]
    buf.reset()
    assert buf.push(raw[4]) is None and len(buf) == 1
    buf = WindowBuffer(3)
    for c in (5, 6, 7):
        w = buf.push(raw[c], cycle=c)
    assert w is not None
    assert buf.push(raw[7], cycle=7) is None  # the same cycle again is no continuation: a new sequence
    with pytest.raises(ValueError):
        WindowBuffer(0)
    with pytest.raises(ValueError, match="184 values"):
        buf.push(raw[0][:-1], cycle=8)


def test_estimates_equal_the_offline_models(snap, tmp_path):
    from training.agent import OnnxAgent
    from training.data import gather, load_windows
    from training.export import export_onnx
    from training.models import N_BLEND, make_denoiser

    snapshot, csv_dir = snap
    L = 5
    torch.manual_seed(0)
    model = make_denoiser("lstm8", L, target="split", blend=np.linspace(0.05, 1.0, N_BLEND)).eval()
    agent = OnnxAgent(export_onnx(model, L, tmp_path / "model.onnx"), L)
    win = load_windows(snapshot, None, L)
    n = 0
    for game in snapshot.manifest.games:
        raw, cycles = game_rows(csv_dir, snapshot, game)
        got = {i: xy for i, (r, c) in enumerate(zip(raw, cycles)) if (xy := agent.step(r, int(c))) is not None}
        ends = win.end_rows[(win.end_rows >= game.row_start) & (win.end_rows < game.row_start + game.rows)]
        assert sorted(got) == list(ends - game.row_start)
        x = torch.from_numpy(gather(snapshot.features, ends, L))
        with torch.no_grad():
            want = model(x).numpy().reshape(-1, 11, 2)
            bare = model.decode(x, model.net(x)).numpy().reshape(-1, 11, 2)
        have = np.stack([got[e - game.row_start] for e in ends])
        assert np.abs(have - want).max() < 1e-3
        assert np.abs(want - bare).max() > 0.05  # the blend moves estimates: the agent's graph applies it
        n += len(ends)
    assert n > 50
