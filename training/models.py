"""The paper's nine architectures, a small Transformer encoder, and the ``Denoiser`` wrapper.

Every network maps a window (B, L, 184) of scaled noisy features to 22 numbers in the scaled
target space; ``Denoiser`` turns those into metres (x, y of opponents 1..11). With
``target="residual"`` the network predicts the correction to the noisy position where the
observer holds the opponent, and the absolute position where it does not.

Examples
--------
>>> import torch
>>> m = build_model("lstm7", lookback=5)
>>> m(torch.zeros(2, 5, 184)).shape
torch.Size([2, 22])
>>> sorted(ARCHITECTURES)[:3]
['dnn1', 'dnn2', 'dnn3']
"""

from __future__ import annotations

import torch
from torch import nn

from pipeline import schema
from pipeline.features import feature_index

N_IN = len(schema.FEATURE_COLUMNS)  # 184
N_OUT = len(schema.TARGET_COLUMNS)  # 22
TARGETS = ("absolute", "residual")

#: name -> (kind, hidden sizes). The paper's table (FORMATS.md section 5), plus a Transformer.
ARCHITECTURES: dict[str, tuple[str, tuple[int, ...]]] = {
    "dnn1": ("dnn", (128, 64)),
    "dnn2": ("dnn", (256, 128)),
    "dnn3": ("dnn", (512, 256)),
    "dnn4": ("dnn", (256, 128, 64, 32)),
    "dnn5": ("dnn", (512, 256, 128, 64, 32)),
    "lstm6": ("lstm", (256, 128)),
    "lstm7": ("lstm", (512, 256)),
    "lstm8": ("lstm", (128, 64, 32)),
    "lstm9": ("lstm", (512, 256, 128, 32)),
    "transformer": ("transformer", (64,)),
}

#: feature positions of the opponents' noisy x, y (22) and the scale of each target column
OPP_XY_INDEX = [feature_index(o, f) for o in schema.OPPONENTS for f in ("x", "y")]
OPP_X_INDEX = [feature_index(o, "x") for o in schema.OPPONENTS]
TARGET_SCALE = [schema.SCALE[f] for _ in schema.OPPONENTS for f in ("x", "y")]
#: scaled x of an unknown slot is -2 (both sentinel variants use x = -105)
UNKNOWN_X_SCALED = schema.UNKNOWN_POSITION["paper"][0] / schema.SCALE["x"]


class DNN(nn.Module):
    """Fully connected, ReLU. ``window="flat"`` sees the flattened window, ``"last"`` one row."""

    def __init__(self, hidden: tuple[int, ...], lookback: int, *, window: str = "flat"):
        super().__init__()
        if window not in ("flat", "last"):
            raise ValueError(f"window must be 'flat' or 'last', got {window!r}")
        self.window, self.lookback = window, lookback
        layers, n = [], N_IN * (lookback if window == "flat" else 1)
        for h in hidden:
            layers += [nn.Linear(n, h), nn.ReLU()]
            n = h
        layers.append(nn.Linear(n, N_OUT))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 3:
            x = x.reshape(x.shape[0], -1) if self.window == "flat" else x[:, -1, :]
        return self.net(x)


class LSTM(nn.Module):
    """Stacked LSTM layers of the given sizes (one ``nn.LSTM`` each, as sizes differ), then a
    linear read-out of the last step."""

    def __init__(self, hidden: tuple[int, ...]):
        super().__init__()
        sizes = (N_IN,) + tuple(hidden)
        self.layers = nn.ModuleList(nn.LSTM(a, b, batch_first=True) for a, b in zip(sizes[:-1], sizes[1:]))
        self.head = nn.Linear(hidden[-1], N_OUT)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.layers:
            x, _ = layer(x)
        return self.head(x[:, -1, :])


class Transformer(nn.Module):
    """A small Transformer encoder over the window (learned positions), read out at the last step."""

    def __init__(self, lookback: int, *, d_model: int = 64, heads: int = 4, layers: int = 2, ff: int = 128):
        super().__init__()
        self.inp = nn.Linear(N_IN, d_model)
        self.pos = nn.Parameter(torch.zeros(1, lookback, d_model))
        layer = nn.TransformerEncoderLayer(d_model, heads, ff, dropout=0.0, batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.head = nn.Linear(d_model, N_OUT)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.inp(x) + self.pos[:, -x.shape[1]:, :]
        return self.head(self.encoder(h)[:, -1, :])


def build_network(name: str, lookback: int, *, dnn_window: str = "flat") -> nn.Module:
    if name not in ARCHITECTURES:
        raise ValueError(f"unknown model {name!r}; choose one of {', '.join(ARCHITECTURES)}")
    kind, hidden = ARCHITECTURES[name]
    if kind == "dnn":
        return DNN(hidden, lookback, window=dnn_window)
    if kind == "lstm":
        return LSTM(hidden)
    return Transformer(lookback, d_model=hidden[0])


def build_model(name: str, lookback: int, *, dnn_window: str = "flat") -> nn.Module:
    """The bare network by name (output in the scaled target space)."""
    return build_network(name, lookback, dnn_window=dnn_window)


def model_kind(name: str) -> str:
    return ARCHITECTURES[name][0]


class Denoiser(nn.Module):
    """A network plus the target coding: ``forward`` gives positions in metres (B, 22).

    ``target="absolute"``: the network predicts x / 52.5, y / 34. ``target="residual"``: where
    the observer holds the opponent at the last step, it predicts the correction
    (accurate - noisy) / ``residual_scale`` (metres; None: the position scale), elsewhere the
    absolute position. A residual scale of about a metre puts the corrections on the scale of
    the absolute targets, so the loss is not dominated by the forgotten opponents."""

    def __init__(self, net: nn.Module, *, target: str = "residual", residual_scale: float | None = None):
        super().__init__()
        if target not in TARGETS:
            raise ValueError(f"target must be one of {TARGETS}, got {target!r}")
        if residual_scale is not None and residual_scale <= 0:
            raise ValueError(f"residual_scale must be positive, got {residual_scale}")
        self.net, self.target, self.residual_scale = net, target, residual_scale
        self.register_buffer("xy_index", torch.tensor(OPP_XY_INDEX, dtype=torch.long), persistent=False)
        self.register_buffer("scale", torch.tensor(TARGET_SCALE, dtype=torch.float32), persistent=False)
        rs = self.scale if residual_scale is None else torch.full((N_OUT,), float(residual_scale))
        self.register_buffer("rscale", rs.clone(), persistent=False)

    def _known(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(noisy x, y of the opponents at the last step in metres, 1.0 where held else 0.0), (B, 22) each."""
        last = x[:, -1, :] if x.dim() == 3 else x[:, -N_IN:]
        noisy = last.index_select(1, self.xy_index)
        known = (noisy[:, 0::2] > UNKNOWN_X_SCALED + 1e-3).to(noisy.dtype).repeat_interleave(2, dim=1)
        return noisy * self.scale * known, known

    def encode(self, x: torch.Tensor, y_metres: torch.Tensor) -> torch.Tensor:
        """The training target of ``y_metres`` (B, 22) for inputs ``x``."""
        if self.target == "absolute":
            return y_metres / self.scale
        noisy, known = self._known(x)
        return known * (y_metres - noisy) / self.rscale + (1.0 - known) * y_metres / self.scale

    def raw(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)

    def decode(self, x: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
        if self.target == "absolute":
            return out * self.scale
        noisy, known = self._known(x)
        return known * (noisy + out * self.rscale) + (1.0 - known) * out * self.scale

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.decode(x, self.net(x))


def make_denoiser(name: str, lookback: int, *, target: str = "residual", dnn_window: str = "flat",
                  residual_scale: float | None = None) -> Denoiser:
    return Denoiser(build_network(name, lookback, dnn_window=dnn_window), target=target, residual_scale=residual_scale)


def n_parameters(m: nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())
