"""The per-opponent weight-shared network (``perop``) and the trainer's loss and EMA options."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest
import torch

from pipeline import schema
from pipeline.paths import Warehouse
from pipeline.snapshot.features import UNKNOWN_X_SCALED, feature_index
from pipeline.snapshot import open_snapshot
from tests.helpers_snapshot import golden_snapshot
from training.config import ARCHITECTURES, TrainConfig
from training.models import (N_OUT, OBSERVER, Denoiser, PerOpponent, WeightAverage, build_network, make_denoiser,
                             n_parameters)
from training.train import compute_loss, train

torch.set_num_threads(1)
L = 5


def _windows(n: int = 6, seed: int = 0) -> torch.Tensor:
    """Random scaled windows with some opponents forgotten (the sentinel) at the last rows."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, L, 184, generator=g) * 2 - 1
    for u in (2, 7):
        x[: n // 2, -3:, feature_index(f"opp{u}", "x")] = UNKNOWN_X_SCALED
        x[: n // 2, -3:, feature_index(f"opp{u}", "y")] = -2.0
    return x


def _permute_opponents(x: torch.Tensor, perm: list[int]) -> torch.Tensor:
    """``x`` with opponent ``perm[j]`` moved into slot ``j`` (all 8 fields, every row)."""
    o = x.reshape(x.shape[0], x.shape[1], schema.N_OBJECTS, 8).clone()
    first = schema.OBJECTS.index("opp1")
    o[:, :, first:] = o[:, :, first:][:, :, perm]
    return o.reshape(x.shape)


def test_perop_is_registered_and_cheap():
    assert ARCHITECTURES["perop"][0] == "perop"
    net = build_network("perop", 10, n_out=44)
    assert isinstance(net, PerOpponent) and net(torch.zeros(3, 10, 184)).shape == (3, 44)
    assert net(torch.zeros(3, 10 * 184)).shape == (3, 44)  # a flat window too
    assert build_network("perop", 10)(torch.zeros(2, 10, 184)).shape == (2, N_OUT)
    # one network shared by the 11 opponents: far fewer weights than the paper's LSTM
    assert n_parameters(net) * 5 < n_parameters(build_network("lstm6", 10, n_out=44))
    with pytest.raises(ValueError):
        PerOpponent(5, n_out=23)
    assert OBSERVER in schema.OBJECTS


def test_output_layout_is_the_split_targets():
    """Opponent j's correction lands at outputs 2j, 2j+1 and its absolute position at 22+2j, 22+2j+1,
    which is what ``Denoiser`` decodes: so the decoded position of opponent j depends on head j only."""
    torch.manual_seed(0)
    net = build_network("perop", L, n_out=44)
    d = Denoiser(net, target="split")
    x = _windows()
    base = net(x)
    last = net.head[-1]
    with torch.no_grad():
        last.bias[2] += 1.0  # the third number of every opponent: its absolute x
    moved = net(x) - base
    want = torch.zeros(44)
    want[N_OUT::2] = 1.0
    assert torch.allclose(moved, want.expand_as(moved), atol=1e-5)
    with torch.no_grad():
        last.bias[2] -= 1.0
        last.bias[1] += 1.0  # the correction's y
    pos = d(x) - d.decode(x, base)
    held_ = d.known_mask(x)
    # held opponents move by residual_scale metres in y, forgotten ones not at all
    assert torch.allclose(pos[:, 1::2], held_[:, 1::2] * d.rscale[1], atol=1e-4)
    assert torch.allclose(pos[:, 0::2], torch.zeros_like(pos[:, 0::2]), atol=1e-4)


def test_equivariant_over_opponents_without_the_unum_embedding():
    torch.manual_seed(1)
    net = build_network("perop", L, n_out=44).eval()
    x = _windows()
    perm = [3, 0, 10, 1, 2, 9, 4, 8, 5, 7, 6]
    with torch.no_grad():
        net.unum.weight.zero_()
        out, out_p = net(x), net(_permute_opponents(x, perm))
        idx = torch.tensor(perm)
        for head in (slice(0, N_OUT), slice(N_OUT, 2 * N_OUT)):
            a = out[:, head].reshape(len(x), 11, 2)
            b = out_p[:, head].reshape(len(x), 11, 2)
            assert torch.allclose(b, a[:, idx], atol=1e-5)
        net.unum.weight.normal_()  # with the unum embedding the roles differ
        assert not torch.allclose(net(_permute_opponents(x, perm))[:, :N_OUT].reshape(len(x), 11, 2),
                                  net(x)[:, :N_OUT].reshape(len(x), 11, 2)[:, idx], atol=1e-4)


def test_onnx_export_matches_torch(tmp_path):
    from training.export import check_onnx, export_onnx

    torch.manual_seed(2)
    d = make_denoiser("perop", L, target="split", blend=np.linspace(0.1, 1.0, 31)).eval()
    path = export_onnx(d, L, tmp_path / "perop.onnx")
    check = check_onnx(d, path, L, n=16)
    assert check["ok"], check


def test_loss_options():
    torch.manual_seed(3)
    d = make_denoiser("perop", L, target="split")
    x, y = _windows(8), torch.randn(8, 22) * 10
    out = d.raw(x)
    err = (d.decode(x, out) - y).detach()
    dist = torch.sqrt((err.reshape(8, 11, 2) ** 2).sum(2))
    assert torch.isclose(compute_loss(d, x, y, out=out), (err ** 2).mean())
    assert torch.isclose(compute_loss(d, x, y, out=out, loss="distance"), dist.mean(), rtol=1e-4)
    delta = float(dist.median())
    hub = torch.where(dist < delta, 0.5 * dist ** 2 / delta, dist - 0.5 * delta)
    assert torch.isclose(compute_loss(d, x, y, out=out, loss="huber", huber_delta=delta), hub.mean(), rtol=1e-4)
    # "sum" over the 22 slots is the mean times y.numel()
    assert torch.isclose(compute_loss(d, x, y, out=out, loss="distance", reduction="sum") / y.numel(), dist.mean(), rtol=1e-4)
    # pc3_weight multiplies the held slots at pos_count >= 3 only
    pc = x[:, -1, [feature_index(f"opp{u}", "pos_count") for u in range(1, 12)]] * 30
    held_ = d.known_mask(x)[:, 0::2] > 0
    ge3 = held_ & (torch.round(pc) >= 3)
    assert ge3.any() and (~ge3).any()
    w = torch.where(ge3, 4.0, 1.0)
    assert torch.isclose(compute_loss(d, x, y, out=out, loss="distance", pc3_weight=4.0), (dist * w).mean(), rtol=1e-4)
    with pytest.raises(ValueError):
        compute_loss(d, x, y, out=out, loss="l7")
    with pytest.raises(ValueError):
        TrainConfig(snapshot="s", loss="l7")
    with pytest.raises(ValueError):
        TrainConfig(snapshot="s", ema=1.0)


def test_weight_average():
    torch.manual_seed(4)
    d = make_denoiser("perop", L)
    avg = WeightAverage(d, 0.9)
    p0 = [p.detach().clone() for p in d.net.parameters()]
    with torch.no_grad():
        for p in d.net.parameters():
            p.add_(1.0)
    rates = []
    for _ in range(3):
        rates.append(avg.rate())
        avg.update(d)
    # the warm-up: decays (1+n)/(10+n) below 0.9, so the average moves most in the first steps
    assert rates == pytest.approx([0.1, 2 / 11, 3 / 12])
    kept = np.prod(rates)
    for a, p, q in zip(avg.model.net.parameters(), d.net.parameters(), p0):
        assert torch.allclose(a, q + (1.0 - kept), atol=1e-5) and not a.requires_grad
        assert torch.allclose(p, q + 1.0)


@pytest.fixture(scope="module")
def snap(tmp_path_factory):
    return open_snapshot(golden_snapshot(tmp_path_factory.mktemp("snap"), lookbacks=(5,)))


def test_short_perop_training_with_distance_loss_and_ema(snap, tmp_path):
    cfg = TrainConfig(snapshot=str(snap.path), model="perop", lookback=L, epochs=5, patience=100, eval_batches=4,
                      batch_size=64, warehouse=str(tmp_path / "wh"), progress=False, seed=0, loss="huber",
                      pc3_weight=2.0, ema=0.9)
    r = train(cfg)
    h = r.history
    assert h[-1]["train_loss"] < 0.9 * h[0]["train_loss"]
    assert r.best_val_metrics["pc_ge3"] < h[0]["val_pc_ge3"]
    # the saved model is the average of the weights (validated as such), not the last step's
    from training.registry import Registry, load_checkpoint

    reg = Registry(Warehouse(tmp_path / "wh"))
    best = load_checkpoint(reg.checkpoint(r.run_id), "cpu")
    last = load_checkpoint(reg.checkpoint(r.run_id, "last"), "cpu")
    assert last["ema"] is not None and last["ema"]["updates"] > 0
    if best["epoch"] == last["epoch"]:
        for k, v in best["model"].items():
            assert torch.equal(v, last["ema"]["weights"][k])
        assert any(not torch.equal(v, last["model"][k]) for k, v in best["model"].items())
    model, c = reg.load(r.run_id)
    assert c["model"] == "perop" and c["loss"] == "huber" and model(torch.zeros(2, L, 184)).shape == (2, 22)
    # ONNX and the C++ header export it, each checked against torch by the export itself
    rc, out, err = cli("models", "export", r.run_id, "--warehouse", str(tmp_path / "wh"))
    assert rc == 0 and json.loads(out)["ok"]
    rc, out, err = cli("models", "export", r.run_id, "--format", "cpp", "--warehouse", str(tmp_path / "wh"))
    assert rc == 0 and json.loads(out)["ok"], err


def cli(*argv) -> tuple[int, str, str]:
    from cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(list(argv))
        except SystemExit as e:  # argparse
            rc = e.code
    return rc, out.getvalue(), err.getvalue()


def test_cli_options_build_the_config():
    from cli.commands.train import TRAIN_FIELDS

    assert {"loss", "huber_delta", "pc3_weight", "ema"} <= TRAIN_FIELDS
    rc, out, _ = cli("train", "--help")
    assert rc == 0
    for opt in ("--loss", "--huber-delta", "--pc3-weight", "--ema", "perop"):
        assert opt in out
    rc, _, err = cli("train", "--snapshot", "s", "--ema", "1.5")
    assert rc == 2 and "--ema" in err
