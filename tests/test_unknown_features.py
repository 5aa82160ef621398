"""One test of "unknown" in feature space (``pipeline.snapshot.features.held``), used by the feature
consumers alike: the baselines, the model's decoding and the pitch mirror."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline import schema
from pipeline.snapshot.features import UNKNOWN_X_SCALED, feature_index, held, make_features_matrix


@pytest.mark.parametrize("unknown", sorted(schema.UNKNOWN_POSITION))
def test_held_tells_imputed_fields_from_held_ones(unknown):
    raw = np.full((1, len(schema.FEATURE_COLUMNS)), np.nan)
    i = feature_index("opp3", "x")
    raw[0, i:i + 8] = [-52.0, -30.0, 1, -0.5, 0.2, 1, -179.0, 1]  # held, near the low ends of x, vx, body
    f = make_features_matrix(raw, unknown=unknown)[0]
    for field in ("x", "vx", "body"):
        assert bool(held(f[feature_index("opp3", field)], field)), field
        assert not bool(held(f[feature_index("opp4", field)], field)), field
    assert f[feature_index("opp4", "x")] == np.float32(UNKNOWN_X_SCALED)


def test_consumers_agree_with_the_predicate():
    from training.baselines import last_seen
    from training.models import make_denoiser

    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, size=(6, 3, len(schema.FEATURE_COLUMNS))).astype(np.float32)
    x[::2, -1, feature_index("opp1", "x")] = UNKNOWN_X_SCALED
    want = held(x[:, -1, [feature_index(o, "x") for o in schema.OPPONENTS]])
    assert want.any() and not want.all()
    assert np.array_equal(~np.isnan(last_seen(x)[:, 0::2]), want)
    d = make_denoiser("dnn1", 3)
    known = d.known_mask(torch.from_numpy(x))
    assert np.array_equal(known[:, 0::2].numpy() == 1.0, want)
