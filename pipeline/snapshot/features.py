"""Training features from canonical frames (FORMATS.md section 5): scale, then impute.

Storage holds NULL for unknowns; the paper's sentinels are applied only here. The feature
order is ``schema.FEATURE_COLUMNS`` (184 noisy fields).

Examples
--------
>>> import numpy as np
>>> from pipeline import schema
>>> m = np.full((1, len(schema.FEATURE_COLUMNS)), np.nan)
>>> f = make_features_matrix(m)
>>> float(f[0, schema.FEATURE_COLUMNS.index("n_opp5_x")]), float(f[0, schema.FEATURE_COLUMNS.index("n_opp5_y")])
(-2.0, -2.0)
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from pipeline import schema
from pipeline.formats.base import to_matrix

UNKNOWN_VARIANTS = tuple(schema.UNKNOWN_POSITION)  # "paper" (-105, -68), "code" (-105, -105)
_FIELD_INDEX = {f: i for i, f in enumerate(schema.FIELDS)}


def make_features_matrix(noisy: np.ndarray, *, unknown: str = "paper") -> np.ndarray:
    """Scaled, imputed float32 features from the raw noisy matrix (rows x 184, NaN = NULL)."""
    if unknown not in schema.UNKNOWN_POSITION:
        raise ValueError(f"unknown must be one of {UNKNOWN_VARIANTS}, got {unknown!r}")
    n = noisy.shape[0]
    blocks = noisy.reshape(n, schema.N_OBJECTS, len(schema.FIELDS)).astype(np.float64, copy=True)
    x, y, pc_, vx, vy, vc, b, bc = (blocks[:, :, i] for i in range(8))
    cap = schema.UNKNOWN_COUNT
    missing = np.isnan(x) | np.isnan(y)
    vel_unknown = missing | np.isnan(vx) | np.isnan(vy) | ~(vc <= cap)
    body_unknown = missing | np.isnan(b) | ~(bc <= cap)
    ux, uy = schema.UNKNOWN_POSITION[unknown]
    out = np.empty_like(blocks, dtype=np.float32)
    out[:, :, 0] = np.where(missing, ux, x) / schema.SCALE["x"]
    out[:, :, 1] = np.where(missing, uy, y) / schema.SCALE["y"]
    out[:, :, 2] = np.where(missing | np.isnan(pc_), cap, np.minimum(pc_, cap)) / schema.SCALE["pos_count"]
    out[:, :, 3] = np.where(vel_unknown, schema.UNKNOWN_VELOCITY[0], vx) / schema.SCALE["vx"]
    out[:, :, 4] = np.where(vel_unknown, schema.UNKNOWN_VELOCITY[1], vy) / schema.SCALE["vy"]
    out[:, :, 5] = np.where(vel_unknown, cap, vc) / schema.SCALE["vel_count"]
    out[:, :, 6] = np.where(body_unknown, schema.UNKNOWN_BODY, b) / schema.SCALE["body"]
    out[:, :, 7] = np.where(body_unknown, cap, bc) / schema.SCALE["body_count"]
    return out.reshape(n, len(schema.FEATURE_COLUMNS))


def make_features(table: pa.Table, *, unknown: str = "paper") -> np.ndarray:
    """Features of a canonical table, rows in table order."""
    return make_features_matrix(to_matrix(table, schema.FEATURE_COLUMNS), unknown=unknown)


def feature_index(obj: str, field: str) -> int:
    """Position of ``n_<obj>_<field>`` in the feature vector."""
    return schema.OBJECTS.index(obj) * len(schema.FIELDS) + _FIELD_INDEX[field]


#: The scaled sentinel an unknown field is imputed with: x for a position (both variants use
#: x = -105, so -2), vx for a velocity, body for a body angle.
UNKNOWN_SCALED = {"x": schema.UNKNOWN_POSITION["paper"][0] / schema.SCALE["x"],
                  "vx": schema.UNKNOWN_VELOCITY[0] / schema.SCALE["vx"],
                  "body": schema.UNKNOWN_BODY / schema.SCALE["body"]}
UNKNOWN_X_SCALED = UNKNOWN_SCALED["x"]
#: a held value lies this far above the sentinel at least (features are float32)
_HELD_MARGIN = 1e-3


def held(values, field: str = "x"):
    """True where scaled features of ``field`` (``"x"``: the position, ``"vx"``: the velocity,
    ``"body"``: the body angle) are held by the world model, False where they are the sentinel
    of an unknown. The one test of "unknown" in feature space, for numpy arrays and torch
    tensors alike.

    >>> m = np.full((1, len(schema.FEATURE_COLUMNS)), np.nan); i = feature_index("opp1", "x")
    >>> m[0, i:i + 2] = [3.0, 1.0]  # opp1 held at (3, 1), opp2 unknown
    >>> f = make_features_matrix(m)
    >>> bool(held(f[0, feature_index("opp1", "x")])), bool(held(f[0, feature_index("opp2", "x")]))
    (True, False)
    """
    return values > UNKNOWN_SCALED[field] + _HELD_MARGIN
