"""The promotion rule tested by simulation (issue 21): on equal models it promotes at most at its
nominal rate at the split sizes retraining meets (3, 6 and 12 test games), and a clearly better
challenger almost always; the interval keeps its coverage with few games."""

from __future__ import annotations

import numpy as np
import pytest

from training.evaluate import CONFIDENCE
from training.promotion import (MIN_TEST_GAMES, decide, never_worse_bins, paired_gain, ratio_interval,
                                simulate_split)

REPLICATES = 4000
NOMINAL = (1 - CONFIDENCE) / 2  # one-sided: promotion needs the whole interval above the bar
#: three binomial standard errors above the nominal rate at REPLICATES draws
SLACK = 3 * np.sqrt(NOMINAL * (1 - NOMINAL) / REPLICATES)


def promoted(rng, games: int, true_gain: float, **kw) -> bool:
    counts, sums_a, sums_b = simulate_split(rng, games, true_gain, **kw)
    gain = paired_gain(counts, sums_a, sums_b, confidence=CONFIDENCE)
    return decide(champion=True, gain=gain, games=int((counts > 0).sum()), worse_bins=[],
                  challenger_mean=sums_a.sum() / counts.sum(), champion_mean=sums_b.sum() / counts.sum())[0]


@pytest.mark.parametrize("tails", ["normal", "heavy"])
@pytest.mark.parametrize("games", [3, 6, 12])
def test_equal_models_are_promoted_at_most_at_the_nominal_rate(games, tails):
    rng = np.random.default_rng(games)
    rate = np.mean([promoted(rng, games, 0.0, tails=tails) for _ in range(REPLICATES)])
    assert rate <= NOMINAL + SLACK, (games, tails, rate)
    if games < MIN_TEST_GAMES:
        assert rate == 0.0


@pytest.mark.parametrize("games, true_gain", [(6, 0.35), (12, 0.25)])
def test_a_clearly_better_challenger_is_almost_always_promoted(games, true_gain):
    """Clearly: a gain over twice the per-game wobble of one model (12 %)."""
    rng = np.random.default_rng(100 + games)
    rate = np.mean([promoted(rng, games, true_gain) for _ in range(1000)])
    assert rate >= 0.95, (games, rate)


@pytest.mark.parametrize("games", [3, 6, 12])
def test_the_gain_interval_keeps_its_coverage_with_few_games(games):
    rng = np.random.default_rng(7 + games)
    true_gain, hits = 0.1, 0
    for _ in range(REPLICATES):
        counts, sums_a, sums_b = simulate_split(rng, games, true_gain)
        g = paired_gain(counts, sums_a, sums_b, confidence=CONFIDENCE)
        hits += g.lo <= true_gain <= g.hi
    # the ratio of expectations differs from true_gain only by the wobble's second order
    assert hits / REPLICATES >= CONFIDENCE - 0.02, hits / REPLICATES


def test_no_interval_and_too_few_games_keep_the_champion():
    assert decide(champion=False, gain=None, games=0, worse_bins=[]) == (True, "no champion yet")
    ok, why = decide(champion=True, gain=None, games=MIN_TEST_GAMES - 1, worse_bins=[],
                     challenger_mean=1.0, champion_mean=2.0)
    assert not ok and f"fewer than {MIN_TEST_GAMES}" in why
    ok, why = decide(champion=True, gain=None, games=MIN_TEST_GAMES, worse_bins=[], challenger_mean=1.0, champion_mean=2.0)
    assert not ok and "no interval" in why
    assert ratio_interval(np.array([1.0]), np.array([2.0]), confidence=CONFIDENCE) is None  # one game


def test_a_bin_worse_than_last_seen_with_evidence_blocks_promotion():
    rng = np.random.default_rng(3)
    counts = rng.integers(50, 100, 8).astype(float)
    ref = counts * rng.uniform(0.5, 0.6, 8)
    per_bin = {"0": (counts, ref + counts * 0.2, ref),  # 0.2 m worse in every game
               "1-2": (counts, ref + counts * rng.normal(0, 0.05, 8), ref),  # noise only
               "30+": (np.zeros(8), np.zeros(8), np.zeros(8))}  # no slot: no interval
    rows = {r["pos_count_bin"]: r for r in never_worse_bins(per_bin, confidence=CONFIDENCE)}
    assert rows["0"]["ok"] is False and rows["0"]["diff"]["lo"] > 0.15
    assert rows["1-2"]["ok"] is True and rows["30+"]["ok"] is None
    gain = paired_gain(counts, counts * 1.0, counts * 2.0 * rng.uniform(0.95, 1.05, 8), confidence=CONFIDENCE)
    ok, why = decide(champion=True, gain=gain, games=8, worse_bins=[rows["0"]], challenger_mean=1.0, champion_mean=2.0)
    assert not ok and "worse than last-seen in pos_count bin(s) 0" in why
    assert decide(champion=True, gain=gain, games=8, worse_bins=[], challenger_mean=1.0, champion_mean=2.0)[0]
