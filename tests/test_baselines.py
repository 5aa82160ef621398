"""Last-seen and the kinematic baseline on hand-made windows."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.snapshot.features import feature_index, make_features_matrix
from training.baselines import kinematic, last_seen


def window(rows: list[dict], opp: str = "opp3") -> np.ndarray:
    raw = np.full((len(rows), 184), np.nan)
    for i, r in enumerate(rows):
        for k, v in r.items():
            raw[i, feature_index(opp, k)] = v
    return make_features_matrix(raw)[None]


def test_last_seen_is_the_noisy_position_and_has_no_answer_when_forgotten():
    x = window([{"x": 1.0, "y": 2.0, "pos_count": 0}, {"x": 3.0, "y": -4.0, "pos_count": 1}])
    p = last_seen(x)
    assert p[0, 4] == pytest.approx(3.0, abs=1e-5) and p[0, 5] == pytest.approx(-4.0, abs=1e-5)
    assert np.isnan(p[0, 0]) and np.isnan(p[0, 1])  # opp1 unknown


def test_kinematic_moves_on_with_decayed_velocity():
    # seen at row 0 with velocity (1, -0.5); the window ends 3 cycles later
    rows = [{"x": 10.0, "y": 0.0, "pos_count": 0, "vx": 1.0, "vy": -0.5, "vel_count": 0}] + \
           [{"x": 10.0, "y": 0.0, "pos_count": k, "vx": 1.0, "vy": -0.5, "vel_count": k} for k in (1, 2, 3)]
    p = kinematic(window(rows))
    f = 1 + 0.4 + 0.16
    assert p[0, 4] == pytest.approx(10.0 + f, abs=1e-4)
    assert p[0, 5] == pytest.approx(-0.5 * f, abs=1e-4)


def test_kinematic_velocity_from_two_sightings_when_the_world_model_has_none():
    rows = [{"x": 10.0, "y": 0.0, "pos_count": 0}, {"x": 11.0, "y": 1.0, "pos_count": 0},
            {"x": 11.0, "y": 1.0, "pos_count": 1}]
    p = kinematic(window(rows))
    assert p[0, 4] == pytest.approx(12.0, abs=1e-4) and p[0, 5] == pytest.approx(2.0, abs=1e-4)


def test_kinematic_answers_for_a_forgotten_opponent_seen_inside_the_window():
    rows = [{"x": 5.0, "y": 5.0, "pos_count": 0}, {}]
    p = kinematic(window(rows))
    assert p[0, 4] == pytest.approx(5.0, abs=1e-4)
    assert np.isnan(last_seen(window(rows))[0, 4])


def test_kinematic_without_a_sighting_is_last_seen():
    rows = [{"x": 5.0, "y": 5.0, "pos_count": 4}, {"x": 5.0, "y": 5.0, "pos_count": 5}]
    assert kinematic(window(rows))[0, 4] == pytest.approx(5.0, abs=1e-4)
