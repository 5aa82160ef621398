"""The promotion rule by simulation: how often equal models are promoted (false promotions) and
how often a better one is, at 1, 3, 6 and 12 test games, for the older rule (a 95 %
percentile bootstrap over test games of the pooled gain, no minimum of games) and the rule now
(``training.promotion``: at least MIN_TEST_GAMES games, a t interval over per-game log ratios).
Both judge the same simulated splits (``training.promotion.simulate_split``) in the same run.

    .venv/bin/python bench/promotion_rule.py [--replicates 2000]

Prints one row per (tails, games, true gain): the promotion rate of each rule. The nominal rate
of false promotion is 2.5 % (the lower end of a 95 % interval above zero).
"""

from __future__ import annotations

import argparse

import numpy as np

from training.evaluate import BOOTSTRAP_SAMPLES, CONFIDENCE
from training.promotion import GAIN_TOLERANCE, MIN_TEST_GAMES, decide, paired_gain, simulate_split


def old_rule(rng, counts, sums_a, sums_b, samples: int = BOOTSTRAP_SAMPLES) -> bool:
    """The older rule (training.evaluate.bootstrap's percentile interval of the pooled
    gain, promoted when its lower end lies above 0; one game gives a point)."""
    g = len(counts)
    draws = rng.multinomial(g, np.full(g, 1.0 / g), size=samples).astype(np.float64)
    gain = 1.0 - (draws @ sums_a) / (draws @ sums_b)
    lo = np.percentile(gain, (1 - CONFIDENCE) / 2 * 100)
    return bool(lo > GAIN_TOLERANCE)


def new_rule(counts, sums_a, sums_b) -> bool:
    gain = paired_gain(counts, sums_a, sums_b, confidence=CONFIDENCE)
    return decide(champion=True, gain=gain, games=len(counts), worse_bins=[],
                  challenger_mean=sums_a.sum() / counts.sum(), champion_mean=sums_b.sum() / counts.sum())[0]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--replicates", type=int, default=2000)
    args = ap.parse_args(argv)
    print(f"promotion rate over {args.replicates} simulated test splits per row "
          f"(nominal false-promotion rate {100 * (1 - CONFIDENCE) / 2:.1f} %; minimum {MIN_TEST_GAMES} games now)")
    print(f"{'tails':>7} {'games':>5} {'true gain':>9} {'before':>8} {'now':>8}")
    for tails in ("normal", "heavy"):
        for true_gain in (0.0, 0.15, 0.30):
            for games in (1, 3, 6, 12):
                rng = np.random.default_rng(hash((tails, true_gain, games)) % 2**32)
                old = new = 0
                for _ in range(args.replicates):
                    split = simulate_split(rng, games, true_gain, tails=tails)
                    old += old_rule(rng, *split)
                    new += new_rule(*split)
                print(f"{tails:>7} {games:>5} {100 * true_gain:>8.0f}% {100 * old / args.replicates:>7.1f}% "
                      f"{100 * new / args.replicates:>7.1f}%")


if __name__ == "__main__":
    main()
