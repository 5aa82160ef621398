"""The arithmetic of the multi-seed protocol (bench/train_recipe.py, bench/learning_curve.py):
the paired gain of one trainer over another when each was trained with several seeds and all
were scored on the same test games.

The data: ``sums_a[s, g]`` and ``sums_b[s, g]``, the error sums of arm ``a`` and arm ``b`` of
seed ``s`` over the slots of test game ``g`` that every scored model answers (the same slots for
every seed and both arms, so the counts cancel in a ratio). Each (seed, game) cell gives one
paired log-ratio ``y[s, g] = log(mean_b / mean_a)`` (positive: ``a`` is better); the point
estimate is the mean of ``y`` mapped back to a gain, ``1 - exp(-mean)``.

Two sources of noise move that mean: the test games drawn (some games favour one arm) and the
training runs (a seed shifts an arm's error on every game at once). An interval over games
alone (``training.promotion.paired_gain`` on the per-game mean over seeds) sees the first only:
a seed's shift is common to all games, so it does not show in the spread over games, and with
one seed per arm the run-to-run noise is not covered at all. ``seeds_games_gain`` adds both,
as in a two-way (game x seed) layout: the variance of the mean is estimated by
``var_g(mean over seeds) / G + var_s(mean over games) / S`` (each term also carries the
interaction once, so the sum errs wide by ``sigma_e^2 / (G S)``), with Welch-Satterthwaite
degrees of freedom and a Student-t quantile, so that 3 seeds give a wide interval when the seeds
disagree. With one seed the seed term cannot be estimated: the interval is then the one over
games only, and ``covers`` says so.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

from training.promotion import Ratio, paired_gain


@dataclass(frozen=True)
class SeedsGamesGain:
    """The mean paired gain of ``a`` over ``b`` with its interval over seeds and games."""

    value: float
    lo: float
    hi: float
    games: int
    seeds: int
    df: float
    #: what the interval covers: "seeds and games", or "games only (one seed)"
    covers: str
    #: the interval over games alone (``training.promotion.paired_gain`` of the seed-averaged
    #: per-game log-ratios), for comparison; None with fewer than two games
    games_only: Ratio | None
    #: each seed's gain over all its games (the mean over games of its log-ratios, mapped back)
    per_seed: tuple[float, ...]

    def as_dict(self) -> dict:
        d = asdict(self)
        d["per_seed"] = list(self.per_seed)
        return d


def _gain(v: float) -> float:
    return float(1.0 - np.exp(-v))


def seeds_games_gain(sums_a, sums_b, counts=None, *, confidence: float) -> SeedsGamesGain | None:
    """The gain of ``a`` over ``b`` (positive: ``a`` is better) from (S, G) per-seed, per-game
    error sums on the same slots (``counts``: the (G,) slot counts, only to drop games with no
    slot), with its ``confidence`` interval over seeds and games (module docstring). Games where
    some seed of either arm has no error sum are left out. None with fewer than two games."""
    a, b = np.atleast_2d(np.asarray(sums_a, np.float64)), np.atleast_2d(np.asarray(sums_b, np.float64))
    if a.shape != b.shape:
        raise ValueError(f"sums_a {a.shape} and sums_b {b.shape} differ in shape")
    keep = (a > 0).all(0) & (b > 0).all(0)
    if counts is not None:
        keep &= np.asarray(counts, np.float64) > 0
    a, b = a[:, keep], b[:, keep]
    S, G = a.shape
    if G < 2:
        return None
    y = np.log(b / a)  # (S, G)
    mean = float(y.mean())
    by_game, by_seed = y.mean(0), y.mean(1)
    v_games = by_game.var(ddof=1) / G
    v_seeds = by_seed.var(ddof=1) / S if S >= 2 else 0.0
    var = v_games + v_seeds
    if S >= 2 and var > 0:
        df = var ** 2 / (v_games ** 2 / (G - 1) + v_seeds ** 2 / (S - 1))
    else:
        df = float(G - 1)
    half = float(stats.t.ppf((1 + confidence) / 2, df) * np.sqrt(var))
    # the games-only interval: paired_gain of the geometric means over seeds (log of their ratio
    # = the mean over seeds of the log-ratios); the counts cancel, any positive value will do
    gm_a, gm_b = np.exp(np.log(a).mean(0)), np.exp(np.log(b).mean(0))
    games_only = paired_gain(np.ones(G), gm_a, gm_b, confidence=confidence)
    return SeedsGamesGain(_gain(mean), _gain(mean - half), _gain(mean + half), int(G), int(S), float(df),
                          "seeds and games" if S >= 2 else "games only (one seed)", games_only,
                          tuple(_gain(float(v)) for v in by_seed))


def simulate_seeds(rng: np.random.Generator, seeds: int, games: int, true_gain: float, *,
                   seed_sd: float = 0.03, wobble: float = 0.08) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A simulated protocol run (tests/test_protocol.py): per-game slot counts (G,) and the two
    arms' error sums (S, G). Games differ in size and difficulty; each trained model (arm, seed)
    is off its arm's true level by a factor common to all games (sd ``seed_sd``: the training
    noise) and wobbles per game (sd ``wobble``); arm ``a``'s true errors are ``1 - true_gain``
    of arm ``b``'s."""
    counts = rng.integers(40, 600, size=games).astype(np.float64)
    difficulty = np.exp(rng.normal(np.log(2.0), 0.4, size=games))

    def arm(level: float) -> np.ndarray:
        shift = np.exp(rng.normal(0.0, seed_sd, size=(seeds, 1)))
        return counts * difficulty * level * shift * np.exp(rng.normal(0.0, wobble, size=(seeds, games)))

    return counts, arm(1.0 - true_gain), arm(1.0)
