"""The paired bootstrap over test games and the per-bin check of the served model."""

from __future__ import annotations

import numpy as np
import pytest

from training.data import Windows
from training.evaluate import EvalResult, bootstrap, never_worse, summarize


def _result(errors: dict[str, np.ndarray], games: np.ndarray, pc: np.ndarray) -> EvalResult:
    n = len(games)
    w = Windows(np.arange(n), 1, np.zeros((n, 22), np.float32), pc.astype(np.float32), np.ones((n, 11), np.float32),
                games.astype(object), np.arange(n))
    return EvalResult("e", "snapshot", "s", "s", "test", 1, w, errors, summarize(errors, w, scopes=("all",)))


def test_paired_bootstrap_resamples_games_and_sees_a_real_gain():
    rng = np.random.default_rng(0)
    games = np.repeat([f"g{i}" for i in range(8)], 50)
    pc = np.full((len(games), 11), 5.0)
    game_level = np.repeat(rng.uniform(1.0, 4.0, 8), 50)[:, None]  # games differ a lot: the noise
    a = game_level + rng.normal(0, 0.1, pc.shape)
    res = _result({"a": a, "b": a * 0.8, "c": a + rng.normal(0, 0.01, pc.shape)}, games, pc)
    boot = bootstrap(res, ["a", "b", "c"], n_samples=500)
    assert boot["games"] == 8 and boot["slots"] == pc.size
    ma = boot["mean"]["a"]
    assert ma.value == pytest.approx(a.mean()) and ma.lo < ma.value < ma.hi
    assert ma.hi - ma.lo > 0.3  # wide: a whole game's level moves the mean
    g = boot["gain"][("b", "a")]  # paired: b is 20 % below a in every game -> a tight interval
    assert g.value == pytest.approx(0.2) and g.lo > 0.19 and g.hi < 0.21
    same = boot["gain"][("c", "a")]
    assert same.lo < 0.0 < same.hi  # equal up to noise: the interval holds zero


def test_bootstrap_compares_on_slots_every_method_answers():
    games = np.repeat(["g0", "g1"], 10)
    pc = np.full((20, 11), 4.0)
    a = np.ones((20, 11))
    b = np.ones((20, 11)) * 2
    b[:, 0] = np.nan  # no answer for opponent 1
    boot = bootstrap(_result({"a": a, "b": b}, games, pc), ["a", "b"], n_samples=50)
    assert boot["slots"] == 20 * 10


def test_never_worse_flags_the_bins_where_a_method_loses():
    games = np.repeat(["g0"], 4)
    pc = np.array([[0.0] * 11, [0.0] * 11, [5.0] * 11, [5.0] * 11])
    last = np.ones((4, 11))
    model = np.where(pc == 0, 1.5, 0.5)
    rows = {r["pos_count_bin"]: r for r in never_worse(_result({"last_seen": last, "m": model}, games, pc), "m")}
    assert rows["0"]["ok"] is False and rows["5"]["ok"] is True and rows["1"]["ok"] is None
