"""The paper's nine architectures, a small Transformer encoder, the per-opponent weight-shared
network (``PerOpponent``), the ``Denoiser`` wrapper and ``WeightAverage`` (an EMA of a
``Denoiser``'s weights).

Every network maps a window (B, L, 184) of scaled noisy features to numbers in the scaled
target space (22, or 44 for ``target="split"``); ``Denoiser`` turns those into metres (x, y of
opponents 1..11). With ``target="split"`` (the default) the first 22 outputs are the correction
to the noisy position, used where the observer holds the opponent, and the other 22 the absolute
position, used where it has forgotten it: two heads, so that forgotten opponents are learned as
easily as held ones. ``"residual"`` shares one output per coordinate between the two cases.

A ``Denoiser`` may carry a *blend* per pos_count (``set_blend``): where the observer holds an
opponent with pos_count c, the served estimate is ``noisy + w[c] * (model - noisy)``; weights
fitted on the validation games (``training.serve``) keep the served model from being worse than
last-seen where the network is not better.

Examples
--------
>>> import torch
>>> m = build_network("lstm7", lookback=5)
>>> m(torch.zeros(2, 5, 184)).shape
torch.Size([2, 22])
>>> sorted(ARCHITECTURES)[:3]
['dnn1', 'dnn2', 'dnn3']
"""

from __future__ import annotations

import torch
from torch import nn

from pipeline import schema
from pipeline.snapshot.features import feature_index, held
from training.config import ARCHITECTURES, SPLIT_RESIDUAL_SCALE, TARGETS  # noqa: F401  (the models' names)

N_IN = len(schema.FEATURE_COLUMNS)  # 184
N_OUT = len(schema.TARGET_COLUMNS)  # 22
#: feature positions of the opponents' noisy x, y (22) and the scale of each target column
OPP_XY_INDEX = [feature_index(o, f) for o in schema.OPPONENTS for f in ("x", "y")]
OPP_X_INDEX = [feature_index(o, "x") for o in schema.OPPONENTS]
TARGET_SCALE = [schema.SCALE[f] for _ in schema.OPPONENTS for f in ("x", "y")]
OPP_PC_INDEX = [feature_index(o, "pos_count") for o in schema.OPPONENTS]
#: blend weights are indexed by pos_count 0 .. UNKNOWN_COUNT (the features cap the count there)
N_BLEND = schema.UNKNOWN_COUNT + 1


def n_outputs(target: str) -> int:
    """Network outputs for a target coding: 44 for ``split`` (two heads), else 22."""
    return 2 * N_OUT if target == "split" else N_OUT


class DNN(nn.Module):
    """Fully connected, ReLU. ``window="flat"`` sees the flattened window, ``"last"`` one row."""

    def __init__(self, hidden: tuple[int, ...], lookback: int, *, window: str = "flat", n_out: int = N_OUT):
        super().__init__()
        if window not in ("flat", "last"):
            raise ValueError(f"window must be 'flat' or 'last', got {window!r}")
        self.window, self.lookback = window, lookback
        layers, n = [], N_IN * (lookback if window == "flat" else 1)
        for h in hidden:
            layers += [nn.Linear(n, h), nn.ReLU()]
            n = h
        layers.append(nn.Linear(n, n_out))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 3:
            x = x.reshape(x.shape[0], -1) if self.window == "flat" else x[:, -1, :]
        return self.net(x)


class LSTM(nn.Module):
    """Stacked LSTM layers of the given sizes (one ``nn.LSTM`` each, as sizes differ), then a
    linear read-out of the last step."""

    def __init__(self, hidden: tuple[int, ...], *, n_out: int = N_OUT):
        super().__init__()
        sizes = (N_IN,) + tuple(hidden)
        self.layers = nn.ModuleList(nn.LSTM(a, b, batch_first=True) for a, b in zip(sizes[:-1], sizes[1:]))
        self.head = nn.Linear(hidden[-1], n_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.layers:
            x, _ = layer(x)
        return self.head(x[:, -1, :])


class Transformer(nn.Module):
    """A small Transformer encoder over the window (learned positions), read out at the last step."""

    def __init__(self, lookback: int, *, d_model: int = 64, heads: int = 4, layers: int = 2, ff: int = 128,
                 n_out: int = N_OUT):
        super().__init__()
        self.inp = nn.Linear(N_IN, d_model)
        self.pos = nn.Parameter(torch.zeros(1, lookback, d_model))
        layer = nn.TransformerEncoderLayer(d_model, heads, ff, dropout=0.0, batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.head = nn.Linear(d_model, n_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.inp(x) + self.pos[:, -x.shape[1]:, :]
        return self.head(self.encoder(h)[:, -1, :])


#: the observer's teammate block (the extractor is player 9 of the left team, FORMATS.md section 1)
OBSERVER = "tm9"
_F = len(schema.FIELDS)  # 8 fields per object
_OBS = schema.OBJECTS.index(OBSERVER)
_TM = [schema.OBJECTS.index(f"tm{u}") for u in range(1, schema.N_PLAYERS + 1)]
_OPP0 = schema.OBJECTS.index("opp1")


class PerOpponent(nn.Module):
    """One weight-shared network applied to each of the 11 opponents (``kind="perop"``).

    For opponent ``i`` it sees: its own 8 fields over the window and its position relative to the
    observer (opponent minus observer, 0 where not held); a context shared by all opponents (the
    ball and the observer over the window, the ball relative to the observer, and a DeepSets
    summary - mean and max of a small per-player encoder - of the opponents and of the teammates
    at the last row); and a learned embedding of its unum. A shared MLP maps that to ``k`` numbers
    per opponent (``n_out / 11``: 4 for the split target, correction x, y then absolute x, y), laid
    out as ``Denoiser`` expects: for split the 11 corrections (opp1 x, opp1 y, ...) then the 11
    absolute positions. Without the unum embedding the outputs are equivariant under a permutation
    of the opponents. The context and the embedding enter the first layer as a bias computed once
    per window (or per unum), so a window costs about 11 small MLP rows."""

    def __init__(self, lookback: int, hidden: tuple[int, ...] = (128, 128), *, n_out: int = N_OUT,
                 context: int = 64, player: int = 32, embed: int = 8):
        super().__init__()
        if n_out % schema.N_PLAYERS:
            raise ValueError(f"n_out must be a multiple of {schema.N_PLAYERS}, got {n_out}")
        self.lookback, self.k = lookback, n_out // schema.N_PLAYERS
        own = lookback * (_F + 2)  # own fields + relative position, every row
        self.player = nn.Sequential(nn.Linear(_F + 2, player), nn.ReLU())  # the DeepSets encoder (last row)
        self.context = nn.Sequential(nn.Linear(lookback * 2 * _F + 2 + 4 * player, context), nn.ReLU())
        self.unum = nn.Embedding(schema.N_PLAYERS, embed)
        self.own = nn.Linear(own, hidden[0])
        self.ctx_in = nn.Linear(context + embed, hidden[0], bias=False)
        layers, n = [], hidden[0]
        for h in hidden[1:]:
            layers += [nn.Linear(n, h), nn.ReLU()]
            n = h
        layers.append(nn.Linear(n, self.k))
        self.head = nn.Sequential(*layers)
        self.register_buffer("unums", torch.arange(schema.N_PLAYERS), persistent=False)

    @staticmethod
    def _relative(xy: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """``xy`` minus the observer's position (scaled units), 0 where ``xy`` is not held."""
        return (xy - obs) * held(xy[..., :1]).to(xy.dtype)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 2:  # a flat window
            x = x.reshape(x.shape[0], -1, N_IN)
        b, L = x.shape[0], x.shape[1]
        o = x.reshape(b, L, schema.N_OBJECTS, _F)
        obs_xy = o[:, :, _OBS:_OBS + 1, 0:2]  # (B, L, 1, 2)
        opp = o[:, :, _OPP0:, :]  # (B, L, 11, 8)
        opp_in = torch.cat([opp, self._relative(opp[..., 0:2], obs_xy)], dim=3)  # (B, L, 11, 10)
        own = opp_in.permute(0, 2, 1, 3).reshape(b, schema.N_PLAYERS, L * (_F + 2))
        tm = o[:, -1, _TM[0]:_TM[-1] + 1, :]  # (B, 11, 8)
        tm_in = torch.cat([tm, self._relative(tm[..., 0:2], obs_xy[:, -1])], dim=2)
        e_opp, e_tm = self.player(opp_in[:, -1]), self.player(tm_in)  # (B, 11, P)
        ball, me = o[:, :, 0, :], o[:, :, _OBS, :]
        ctx = self.context(torch.cat([ball.reshape(b, -1), me.reshape(b, -1),
                                      self._relative(ball[:, -1, 0:2], obs_xy[:, -1, 0]),
                                      e_opp.mean(1), e_opp.amax(1), e_tm.mean(1), e_tm.amax(1)], dim=1))  # (B, C)
        c = self.ctx_in.weight  # (H, C + E): the context part once per window, the unum part once per unum
        n_ctx = ctx.shape[1]
        bias = (ctx @ c[:, :n_ctx].T).unsqueeze(1) + (self.unum(self.unums) @ c[:, n_ctx:].T).unsqueeze(0)
        h = torch.relu(self.own(own) + bias)  # (B, 11, H)
        out = self.head(h)  # (B, 11, k)
        if self.k == 2:
            return out.reshape(b, N_OUT)
        return torch.cat([out[..., 2 * j:2 * j + 2].reshape(b, N_OUT) for j in range(self.k // 2)], dim=1)


def build_network(name: str, lookback: int, *, dnn_window: str = "flat", n_out: int = N_OUT) -> nn.Module:
    """The bare network by name (output in the scaled target space)."""
    if name not in ARCHITECTURES:
        raise ValueError(f"unknown model {name!r}; choose one of {', '.join(ARCHITECTURES)}")
    kind, hidden = ARCHITECTURES[name]
    if kind == "dnn":
        return DNN(hidden, lookback, window=dnn_window, n_out=n_out)
    if kind == "lstm":
        return LSTM(hidden, n_out=n_out)
    if kind == "perop":
        return PerOpponent(lookback, hidden, n_out=n_out)
    return Transformer(lookback, d_model=hidden[0], n_out=n_out)


class Denoiser(nn.Module):
    """A network plus the target coding: ``forward`` gives positions in metres (B, 22).

    ``target="absolute"``: the network predicts x / 52.5, y / 34. ``target="residual"``: where
    the observer holds the opponent at the last step, it predicts the correction
    (accurate - noisy) / ``residual_scale`` (metres; None: the position scale), elsewhere the
    absolute position. ``target="split"``: 44 outputs, the correction (first 22, in units of
    ``residual_scale`` metres, default ``SPLIT_RESIDUAL_SCALE``) where held, the absolute
    position (last 22) where forgotten."""

    def __init__(self, net: nn.Module, *, target: str = "split", residual_scale: float | None = None):
        super().__init__()
        if target not in TARGETS:
            raise ValueError(f"target must be one of {TARGETS}, got {target!r}")
        if residual_scale is not None and residual_scale <= 0:
            raise ValueError(f"residual_scale must be positive, got {residual_scale}")
        if target == "split" and residual_scale is None:
            residual_scale = SPLIT_RESIDUAL_SCALE
        self.net, self.target, self.residual_scale = net, target, residual_scale
        self.register_buffer("xy_index", torch.tensor(OPP_XY_INDEX, dtype=torch.long), persistent=False)
        self.register_buffer("pc_index", torch.tensor(OPP_PC_INDEX, dtype=torch.long), persistent=False)
        self.register_buffer("scale", torch.tensor(TARGET_SCALE, dtype=torch.float32), persistent=False)
        rs = self.scale if residual_scale is None else torch.full((N_OUT,), float(residual_scale))
        self.register_buffer("rscale", rs.clone(), persistent=False)
        self.register_buffer("blend", torch.ones(N_BLEND), persistent=False)
        self.blended = False

    @staticmethod
    def _last(x: torch.Tensor) -> torch.Tensor:
        """The window's last row (B, 184), of a sequence (B, L, 184) or a flat window."""
        return x[:, -1, :] if x.dim() == 3 else x[:, -N_IN:]

    def _known(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(noisy x, y of the opponents at the last step in metres, ``known_mask``), (B, 22) each."""
        noisy = self._last(x).index_select(1, self.xy_index)
        known = self._held(noisy)
        return noisy * self.scale * known, known

    @staticmethod
    def _held(noisy_xy: torch.Tensor) -> torch.Tensor:
        return held(noisy_xy[:, 0::2]).to(noisy_xy.dtype).repeat_interleave(2, dim=1)

    def known_mask(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 22): 1.0 on both coordinates of an opponent the observer holds at the window's last
        row (``pipeline.features.held``), 0.0 where it has forgotten it."""
        return self._held(self._last(x).index_select(1, self.xy_index))

    def pos_count(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 11): the opponents' pos_count at the window's last row (a whole number of cycles)."""
        return torch.round(self._last(x).index_select(1, self.pc_index) * schema.SCALE["pos_count"])

    def encode(self, x: torch.Tensor, y_metres: torch.Tensor) -> torch.Tensor:
        """The training target of ``y_metres`` (B, 22) for inputs ``x`` (not for ``split``, whose
        loss is taken on the decoded positions in metres)."""
        if self.target == "absolute":
            return y_metres / self.scale
        if self.target == "split":
            raise ValueError("the split target is trained on decoded positions (compute_loss), not encoded targets")
        noisy, known = self._known(x)
        return known * (y_metres - noisy) / self.rscale + (1.0 - known) * y_metres / self.scale

    def raw(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)

    def decode(self, x: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
        """Network outputs -> positions in metres (B, 22), without the blend."""
        if self.target == "absolute":
            return out * self.scale
        noisy, known = self._known(x)
        if self.target == "split":
            return known * (noisy + out[:, :N_OUT] * self.rscale) + (1.0 - known) * out[:, N_OUT:] * self.scale
        return known * (noisy + out * self.rscale) + (1.0 - known) * out * self.scale

    def set_blend(self, weights) -> None:
        """Serve ``noisy + w[pos_count] * (model - noisy)`` for held opponents (``weights``: one per
        pos_count 0 .. UNKNOWN_COUNT); ``None`` serves the network as is."""
        if weights is None:
            self.blend.fill_(1.0)
            self.blended = False
            return
        w = torch.as_tensor(weights, dtype=torch.float32).reshape(-1)
        if w.numel() != N_BLEND:
            raise ValueError(f"blend needs {N_BLEND} weights (pos_count 0..{N_BLEND - 1}), got {w.numel()}")
        self.blend.copy_(w)
        self.blended = True

    def blend_weights(self) -> list[float] | None:
        return [float(v) for v in self.blend] if self.blended else None

    def apply_blend(self, x: torch.Tensor, pred: torch.Tensor) -> torch.Tensor:
        """Positions ``pred`` (B, 22) pulled towards the noisy ones by the per-pos_count blend."""
        noisy, known = self._known(x)
        w = self.blend[self.pos_count(x).clamp(0, N_BLEND - 1).long()].repeat_interleave(2, dim=1)
        return pred + known * (1.0 - w) * (noisy - pred)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pred = self.decode(x, self.net(x))
        return self.apply_blend(x, pred) if self.blended else pred


def make_denoiser(name: str, lookback: int, *, target: str = "split", dnn_window: str = "flat",
                  residual_scale: float | None = None, blend=None) -> Denoiser:
    d = Denoiser(build_network(name, lookback, dnn_window=dnn_window, n_out=n_outputs(target)), target=target,
                 residual_scale=residual_scale)
    d.set_blend(blend)
    return d


def n_parameters(m: nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())


class WeightAverage:
    """An exponential moving average of a network's weights (``decay`` per step; buffers copied):
    ``update`` after every optimizer step; ``model`` is a ``Denoiser`` that holds the average."""

    def __init__(self, model: Denoiser, decay: float, updates: int = 0):
        import copy

        self.decay, self.updates = decay, updates
        self.model = copy.deepcopy(model)
        for p in self.model.parameters():
            p.requires_grad_(False)

    def rate(self) -> float:
        """This update's decay: ``decay``, less in the first steps ((1 + n) / (10 + n)), so that the
        average forgets the initial weights soon."""
        return min(self.decay, (1.0 + self.updates) / (10.0 + self.updates))

    @torch.no_grad()
    def update(self, model: Denoiser) -> None:
        r = self.rate()
        self.updates += 1
        for a, p in zip(self.model.net.parameters(), model.net.parameters()):
            a.lerp_(p.detach(), 1.0 - r)
        for a, b in zip(self.model.net.buffers(), model.net.buffers()):
            a.copy_(b)

    def state_dict(self) -> dict:
        """What a checkpoint keeps of the average (``load_state_dict`` puts it back)."""
        return {"weights": self.model.net.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.model.net.load_state_dict(state["weights"])
        self.updates = int(state["updates"])
