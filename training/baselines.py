"""Baselines, scored by the same evaluation code as the models (``training.evaluate``).

Each baseline maps gathered windows (n, L, 184) of scaled features to positions in metres
(n, 22), NaN where it has no answer.

- ``last_seen``: the noisy world position at the window's last row as is (no answer where the
  observer has forgotten the opponent).
- ``kinematic``: from the last row inside the window where the opponent was seen (pos_count 0),
  move it on with its estimated velocity decayed by the player decay (0.4) per cycle; the
  velocity is the world model's where it holds one, else the difference of the last two
  sightings in the window, else zero. Where the opponent was not seen in the window but is held
  at the last row, it answers as last-seen.

Examples
--------
>>> import numpy as np
>>> from pipeline.snapshot.features import make_features_matrix, feature_index
>>> raw = np.full((3, 184), np.nan)
>>> raw[:, feature_index("opp1", "x")] = [10.0, 10.0, 10.0]
>>> raw[:, feature_index("opp1", "y")] = 0.0
>>> raw[:, feature_index("opp1", "pos_count")] = [0, 1, 2]
>>> raw[:, feature_index("opp1", "vx")] = 1.0; raw[:, feature_index("opp1", "vy")] = 0.0
>>> raw[:, feature_index("opp1", "vel_count")] = [0, 1, 2]
>>> x = make_features_matrix(raw)[None]
>>> round(float(kinematic(x)[0, 0]), 3)   # 10 + 1 * (1 + 0.4)
11.4
>>> round(float(last_seen(x)[0, 0]), 3)
10.0
"""

from __future__ import annotations

import numpy as np

from pipeline import schema
from pipeline.snapshot.features import feature_index, held

N_OPP = schema.N_PLAYERS


def _opp(x: np.ndarray, u: int, field: str) -> np.ndarray:
    return x[..., feature_index(f"opp{u}", field)].astype(np.float64)


def last_seen(x: np.ndarray) -> np.ndarray:
    """The noisy position at the last row (metres); NaN where the slot is unknown."""
    out = np.full((x.shape[0], 2 * N_OPP), np.nan)
    for u in range(1, N_OPP + 1):
        sx, sy = _opp(x[:, -1], u, "x"), _opp(x[:, -1], u, "y")
        known = held(sx)
        out[known, 2 * u - 2] = sx[known] * schema.SCALE["x"]
        out[known, 2 * u - 1] = sy[known] * schema.SCALE["y"]
    return out


def _decayed_steps(k: np.ndarray, decay: float) -> np.ndarray:
    """Distance factor of k cycles of free motion: 1 + d + ... + d^(k-1)."""
    return (1.0 - decay ** k) / (1.0 - decay)


def kinematic(x: np.ndarray, *, decay: float = schema.PLAYER_DECAY) -> np.ndarray:
    """Dead reckoning from the last sighting inside the window (see the module docstring)."""
    n, L, _ = x.shape
    out = last_seen(x)
    steps = np.arange(L)
    for u in range(1, N_OPP + 1):
        sx = _opp(x, u, "x")
        known = held(sx)
        pc = _opp(x, u, "pos_count") * schema.SCALE["pos_count"]
        seen = known & (pc < 0.5)
        has = seen.any(axis=1)
        if not has.any():
            continue
        r = np.where(seen, steps[None, :], -1).max(axis=1)  # last sighting (row in window)
        rows = np.arange(n)
        rr = np.maximum(r, 0)
        px = sx[rows, rr] * schema.SCALE["x"]
        py = _opp(x, u, "y")[rows, rr] * schema.SCALE["y"]
        vc = _opp(x, u, "vel_count")[rows, rr] * schema.SCALE["vel_count"]
        vx = _opp(x, u, "vx")[rows, rr] * schema.SCALE["vx"]
        vy = _opp(x, u, "vy")[rows, rr] * schema.SCALE["vy"]
        vel_known = vc < schema.UNKNOWN_COUNT - 0.5
        # previous sighting before r, for a velocity from two positions
        prev = np.where(seen & (steps[None, :] < r[:, None]), steps[None, :], -1).max(axis=1)
        has_prev = prev >= 0
        pp = np.maximum(prev, 0)
        dt = np.maximum(rr - pp, 1)
        dvx = (px - sx[rows, pp] * schema.SCALE["x"]) / dt
        dvy = (py - _opp(x, u, "y")[rows, pp] * schema.SCALE["y"]) / dt
        vx = np.where(vel_known, vx, np.where(has_prev, dvx, 0.0))
        vy = np.where(vel_known, vy, np.where(has_prev, dvy, 0.0))
        f = _decayed_steps((L - 1 - rr).astype(np.float64), decay)
        out[has, 2 * u - 2] = (px + vx * f)[has]
        out[has, 2 * u - 1] = (py + vy * f)[has]
    return out


BASELINES = {"last_seen": last_seen, "kinematic": kinematic}


def baseline(name: str):
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; choose one of {', '.join(BASELINES)}")
    return BASELINES[name]
