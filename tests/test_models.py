"""Forward shapes of every architecture and the target coding of the Denoiser."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.snapshot.features import feature_index, make_features_matrix
from training.models import ARCHITECTURES, DNN, LSTM, Denoiser, build_network, make_denoiser, n_parameters

torch.set_num_threads(1)

PAPER = {"dnn1": (128, 64), "dnn2": (256, 128), "dnn3": (512, 256), "dnn4": (256, 128, 64, 32),
         "dnn5": (512, 256, 128, 64, 32), "lstm6": (256, 128), "lstm7": (512, 256), "lstm8": (128, 64, 32),
         "lstm9": (512, 256, 128, 32)}


def test_paper_table_exactly():
    for name, hidden in PAPER.items():
        assert ARCHITECTURES[name][1] == hidden
    m = build_network("dnn4", 1)
    sizes = [l.out_features for l in m.net if isinstance(l, torch.nn.Linear)]
    assert sizes == [256, 128, 64, 32, 22] and m.net[0].in_features == 184
    assert sum(isinstance(l, torch.nn.ReLU) for l in m.net) == 4
    lstm = build_network("lstm9", 5)
    assert [l.hidden_size for l in lstm.layers] == [512, 256, 128, 32] and lstm.layers[0].input_size == 184


@pytest.mark.parametrize("name", sorted(ARCHITECTURES))
@pytest.mark.parametrize("lookback", [1, 5])
def test_forward_shapes(name, lookback):
    m = build_network(name, lookback)
    out = m(torch.zeros(3, lookback, 184))
    assert out.shape == (3, 22)
    assert make_denoiser(name, lookback)(torch.zeros(3, lookback, 184)).shape == (3, 22)


def test_dnn_row_and_flat_inputs():
    flat = DNN((16,), 5, window="flat")
    assert flat(torch.zeros(2, 5 * 184)).shape == (2, 22) and flat(torch.zeros(2, 5, 184)).shape == (2, 22)
    last = DNN((16,), 5, window="last")
    assert last.net[0].in_features == 184 and last(torch.zeros(2, 5, 184)).shape == (2, 22)
    assert n_parameters(LSTM((8,))) > 0


def _window():
    raw = np.full((2, 184), np.nan)
    raw[:, feature_index("opp1", "x")] = [10.0, 20.0]
    raw[:, feature_index("opp1", "y")] = [-5.0, 5.0]
    raw[:, feature_index("opp1", "pos_count")] = [0, 1]
    return torch.from_numpy(make_features_matrix(raw))[None]  # (1, 2, 184): opp2..11 unknown


@pytest.mark.parametrize("target", ["residual", "absolute"])
def test_target_coding_round_trip(target):
    d = Denoiser(build_network("dnn1", 2), target=target)
    x = _window()
    y = torch.arange(22, dtype=torch.float32)[None]
    assert torch.allclose(d.decode(x, d.encode(x, y)), y, atol=1e-4)


def test_residual_is_the_correction_where_held():
    d = Denoiser(build_network("dnn1", 2), target="residual")
    x = _window()
    y = torch.zeros(1, 22)
    y[0, 0], y[0, 1] = 21.0, 6.7
    t = d.encode(x, y)
    assert t[0, 0].item() == pytest.approx(1.0 / 52.5, abs=1e-5)  # (21 - 20) / 52.5
    assert t[0, 1].item() == pytest.approx(1.7 / 34.0, abs=1e-5)
    assert t[0, 2].item() == 0.0  # opp2 unknown: the absolute target (0 here)
    with torch.no_grad():
        for p in d.net.parameters():
            p.zero_()
        out = d(x)
    assert out[0, 0].item() == pytest.approx(20.0, abs=1e-4)  # zero correction = the noisy position
    assert out[0, 2].item() == 0.0


def test_unknown_model_name():
    with pytest.raises(ValueError, match="unknown model"):
        build_network("dnn7", 5)


def test_residual_scale_in_metres():
    d = Denoiser(build_network("dnn1", 2), target="residual", residual_scale=1.0)
    x = _window()
    y = torch.zeros(1, 22)
    y[0, 0], y[0, 1] = 21.0, 6.7
    t = d.encode(x, y)
    assert t[0, 0].item() == pytest.approx(1.0, abs=1e-4) and t[0, 1].item() == pytest.approx(1.7, abs=1e-4)
    assert torch.allclose(d.decode(x, t), y, atol=1e-4)


def test_split_target_uses_the_correction_head_where_held_and_the_absolute_head_where_forgotten():
    from training.models import N_OUT, SPLIT_RESIDUAL_SCALE, n_outputs

    d = make_denoiser("dnn1", 2, target="split")
    assert n_outputs("split") == 2 * N_OUT and d.residual_scale == SPLIT_RESIDUAL_SCALE
    x = _window()  # opp1 held at (20, 5) at the last step, opp2..11 forgotten
    out = torch.zeros(1, 2 * N_OUT)
    out[0, 0], out[0, 1] = 1.0, -1.0  # correction head of opp1: +3 m, -3 m
    out[0, N_OUT + 2], out[0, N_OUT + 3] = 0.5, 0.5  # absolute head of opp2: (26.25, 17) m
    out[0, N_OUT + 0] = 9.0  # opp1's absolute head: ignored while it is held
    pos = d.decode(x, out)
    assert pos[0, :2].tolist() == pytest.approx([23.0, 2.0], abs=1e-4)
    assert pos[0, 2:4].tolist() == pytest.approx([26.25, 17.0], abs=1e-4)


def test_blend_pulls_held_opponents_towards_the_noisy_position_by_pos_count():
    d = make_denoiser("dnn1", 2, target="split")
    x = _window()  # opp1 held, pos_count 1 at the last step
    with torch.no_grad():
        bare = d(x)
        d.set_blend([1.0, 0.0] + [1.0] * 29)  # pos_count 1: last-seen
        served = d(x)
    assert served[0, :2].tolist() == pytest.approx([20.0, 5.0], abs=1e-4)  # the noisy position
    assert torch.allclose(served[0, 2:], bare[0, 2:])  # forgotten ones: the network's estimate
    with pytest.raises(ValueError):
        d.set_blend([1.0] * 5)


@pytest.mark.parametrize("shape", ["sequence", "flat"])
def test_known_mask_and_pos_count_read_the_last_row(shape):
    d = make_denoiser("dnn1", 2, target="split")
    x = _window()  # opp1 held at the last step (pos_count 1), opp2..11 forgotten
    x = x if shape == "sequence" else x.reshape(1, -1)
    want = torch.zeros(1, 22)
    want[0, :2] = 1.0
    assert torch.equal(d.known_mask(x), want)
    assert d.pos_count(x)[0, 0].item() == 1.0
    # the mask is the one the target coding uses: the correction head moves held slots only
    out = torch.zeros(1, 44)
    out[0, :22] = 1.0
    moved = d.decode(x, out) - d.decode(x, torch.zeros(1, 44))
    assert torch.equal(moved != 0, d.known_mask(x) > 0)
