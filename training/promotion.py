"""The promotion rule of retraining: when a challenger replaces the champion.

Pure numpy and scipy over per-game sums, so that the rule itself can be tested by simulation
(tests/test_promotion.py): equal models must be promoted at most at the nominal rate, at the
split sizes retraining meets (3, 6, 12 test games), and a clearly better one almost always.

The unit is the test game: the errors of one game are correlated, so the interval is over
games, not slots. The gain of ``a`` over ``b`` is taken per game (``paired_gain``: the
geometric mean over games of ``mean_b / mean_a``, as a gain) with a Student-t interval over the
games. Unlike a percentile bootstrap, which covered the true gain in 73 % of replicates at 3
games and 86 % at 6 (its width shrinks with the few values it resamples), the t interval widens
as the games get few and keeps its coverage (bench/promotion_rule.py, docs/results.md).

Rule (``decide``):

1. no champion: promote (something must be served);
2. fewer than ``MIN_TEST_GAMES`` test games with scored slots: keep, and say so;
3. no interval (no slots every method answers, or one game): keep;
4. the gain's lower bound must lie above ``min_improvement``;
5. never worse: in no pos_count bin may the challenger be worse than last-seen with evidence,
   i.e. the lower bound of its per-bin mean error minus last-seen's exceeds
   ``NEVER_WORSE_TOLERANCE_M`` (1 cm).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

#: Below this many test games the champion is kept: with fewer, no interval says much.
MIN_TEST_GAMES = 5
#: The retrain flow's floors on its snapshot's splits (``pipeline.snapshot.splits.SplitSpec.min_games``):
#: enough test games for the rule, two validation games so that the challenger's best epoch is
#: not chosen on one game, and a few games to train on. A warehouse with fewer games is refused.
MIN_VALIDATION_GAMES = 2
MIN_TRAIN_GAMES = 3
RETRAIN_MIN_GAMES = (MIN_TRAIN_GAMES, MIN_VALIDATION_GAMES, MIN_TEST_GAMES)
#: A gain's lower bound must pass the bar by more than this (float noise of equal models' means).
GAIN_TOLERANCE = 1e-6
#: A pos_count bin fails the never-worse check when the challenger's mean error exceeds
#: last-seen's by more than this, with the whole interval (metres): 1 cm, far below the
#: server's own noise, and above the float noise of a blend that serves last-seen in a bin.
NEVER_WORSE_TOLERANCE_M = 0.01


@dataclass(frozen=True)
class Ratio:
    """A ratio estimate ``value = D / B`` over games with its t interval ``[lo, hi]``."""

    value: float
    lo: float
    hi: float
    games: int

    def as_dict(self) -> dict:
        return asdict(self)


def ratio_interval(num: np.ndarray, den: np.ndarray, *, confidence: float) -> Ratio | None:
    """``sum(num) / sum(den)`` over games with its ``confidence`` Student-t interval (delta
    method on the per-game residuals ``num_g - R den_g``, ``n - 1`` degrees of freedom).
    None when fewer than two games have ``den > 0``."""
    num, den = np.asarray(num, np.float64), np.asarray(den, np.float64)
    keep = den > 0
    num, den = num[keep], den[keep]
    n = len(den)
    if n < 2:
        return None
    r = num.sum() / den.sum()
    resid = num - r * den
    se = np.sqrt((resid ** 2).sum() / (n * (n - 1))) / den.mean()
    half = float(stats.t.ppf((1 + confidence) / 2, n - 1) * se)
    return Ratio(float(r), float(r - half), float(r + half), int(n))


def paired_gain(counts: np.ndarray, sums_a: np.ndarray, sums_b: np.ndarray, *, confidence: float) -> Ratio | None:
    """The gain of ``a`` over ``b`` (positive: ``a`` is better) from per-game slot counts and
    error sums on the same slots, with its ``confidence`` interval: each test game is one vote,
    ``y_g = log(mean_b,g / mean_a,g)``, a Student-t interval on the mean of ``y`` (``n - 1``
    degrees of freedom), mapped back as ``1 - exp(-y)``. Under equal models each ``y_g`` is
    symmetric around 0 whatever the game's difficulty or size, which is what keeps the rate of
    false promotions at its nominal value with few games (a count-weighted ratio estimator
    promoted equal models twice as often at 6 games). None with fewer than two scored games."""
    counts, sums_a, sums_b = (np.asarray(x, np.float64) for x in (counts, sums_a, sums_b))
    keep = (counts > 0) & (sums_a > 0) & (sums_b > 0)
    n = int(keep.sum())
    if n < 2:
        return None
    y = np.log(sums_b[keep] / sums_a[keep])  # the counts cancel: log of the ratio of the game's means
    mean = y.mean()
    half = float(stats.t.ppf((1 + confidence) / 2, n - 1) * y.std(ddof=1) / np.sqrt(n))
    gain = lambda v: float(1.0 - np.exp(-v))  # noqa: E731
    return Ratio(gain(mean), gain(mean - half), gain(mean + half), n)


def mean_difference(counts: np.ndarray, sums_a: np.ndarray, sums_b: np.ndarray, *, confidence: float) -> Ratio | None:
    """``a``'s mean error minus ``b``'s (metres; positive: ``a`` is worse) over the same slots,
    with its t interval over games."""
    counts, sums_a, sums_b = (np.asarray(x, np.float64) for x in (counts, sums_a, sums_b))
    return ratio_interval(sums_a - sums_b, counts, confidence=confidence)


def decide(*, champion: bool, gain: Ratio | None, games: int, worse_bins: list[dict],
           min_improvement: float = 0.0, min_test_games: int = MIN_TEST_GAMES,
           challenger_mean: float | None = None, champion_mean: float | None = None) -> tuple[bool, str]:
    """(promote?, why). ``worse_bins``: the pos_count bins where the challenger is worse than
    last-seen with evidence (``never_worse_bins``)."""
    if not champion:
        return True, "no champion yet"
    if challenger_mean is None:
        return False, "challenger has no score at pos_count >= 3"
    if games < min_test_games:
        return False, (f"only {games} test game{'s' if games != 1 else ''} scored, fewer than {min_test_games}: "
                       "champion kept (too few games to tell a gain from noise; ingest more or hold out more test games)")
    if gain is None:
        return False, "no interval on the gain (no slots both models answer in two or more games): champion kept"
    what = (f"challenger {challenger_mean:.3f} m vs champion {champion_mean:.3f} m: gain {100 * gain.value:.1f} % "
            f"[{100 * gain.lo:.1f}, {100 * gain.hi:.1f}] over {gain.games} test games")
    if not gain.lo > min_improvement + GAIN_TOLERANCE:
        return False, f"{what} does not lie above {100 * min_improvement:g} % (inside the noise or worse)"
    if worse_bins:
        bins = ", ".join(f"{b['pos_count_bin']} (+{b['diff']['lo']:.3f} m or more)" for b in worse_bins)
        return False, f"{what}, but worse than last-seen in pos_count bin(s) {bins}: champion kept"
    return True, f"{what} lies above {100 * min_improvement:g} %, and never worse than last-seen in any bin"


def never_worse_bins(per_bin: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]], *, confidence: float,
                     tolerance: float = NEVER_WORSE_TOLERANCE_M) -> list[dict]:
    """Per pos_count bin (``label -> (counts, challenger sums, last-seen sums)`` per game): the
    challenger's mean error minus last-seen's with its interval, and ``ok`` (False when the
    whole interval lies above ``tolerance``; None when the bin has no interval)."""
    rows = []
    for label, (counts, sums_a, sums_ref) in per_bin.items():
        diff = mean_difference(counts, sums_a, sums_ref, confidence=confidence)
        rows.append({"pos_count_bin": label, "diff": None if diff is None else diff.as_dict(),
                     "ok": None if diff is None else bool(diff.lo <= tolerance)})
    return rows


def simulate_split(rng: np.random.Generator, games: int, true_gain: float, *, tails: str = "normal",
                   wobble: float = 0.12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A simulated test split, the model the rule is checked against (tests/test_promotion.py,
    bench/promotion_rule.py): per-game (slot counts, challenger error sums, champion error sums).
    Games differ in size and difficulty (log-normal mean error around 2 m); each model's
    per-game mean wobbles around the game's difficulty, normal with sd ``wobble`` or heavy-tailed
    (t with 3 degrees of freedom); the challenger's errors are ``1 - true_gain`` of the champion's."""
    counts = rng.integers(40, 600, size=games).astype(np.float64)
    difficulty = np.exp(rng.normal(np.log(2.0), 0.4, size=games))
    if tails == "normal":
        draw = lambda: rng.normal(0.0, wobble, games)  # noqa: E731
    elif tails == "heavy":
        draw = lambda: wobble / np.sqrt(3.0) * rng.standard_t(3, games)  # noqa: E731  (same sd)
    else:
        raise ValueError(f"tails must be 'normal' or 'heavy', got {tails!r}")
    champion = difficulty * np.maximum(1 + draw(), 0.05)
    challenger = difficulty * (1 - true_gain) * np.maximum(1 + draw(), 0.05)
    return counts, counts * challenger, counts * champion
