"""Evaluation: every model and every baseline scored by the same code on the same windows.

Error = distance (metres) between a method's predicted position and the accurate one, per
(window, opponent). Metrics (n, coverage, mean, median, p90) are given for all 11 opponents and
for the paper's case (opponent 5; the observer is the file's writer, player 9 in the real
data), over these slices:

- ``overall``: every slot the method answers; ``coverage`` says which share that is;
- ``known``: slots the observer holds at the window's last row;
- ``unknown``: slots it has forgotten (last-seen has no answer; a model and the kinematic
  baseline may have);
- ``pos_count_ge3``: known slots with pos_count >= 3 (the paper's best use, the promotion rule);
- ``pos_count``: known slots by pos_count bin; ``distance``: known slots by observer distance;
- ``cell``: known slots by (pos_count bin, distance bin), for the heatmaps.

Metrics land in the warehouse table ``eval_metrics`` (``store_metrics``).

The package, one concern a module: ``scoring`` (predictions and errors, ``Method``,
``EvalResult``, ``evaluate_snapshot``), ``slices`` (the bins and the metrics rows), ``noise``
(bootstrap intervals over whole games, ``noise_summary``), ``storage`` (the ``eval_metrics``
rows), ``snapshots`` (evaluation snapshots of one batch or one game), ``headlines`` (the
headline table, never worse per pos_count bin). Callers import the names from here.

Examples
--------
>>> HEADLINE_POS_COUNT, PC_LABELS[HEADLINE_POS_COUNT:HEADLINE_POS_COUNT + 2]
(3, ['3', '4'])
"""

from __future__ import annotations

from training.evaluate.headlines import headline, never_worse
from training.evaluate.noise import BOOTSTRAP_SAMPLES, CONFIDENCE, Interval, bootstrap, game_sums, noise_summary
from training.evaluate.scoring import (EvalResult, Method, evaluate_snapshot, position_errors, predict_baseline,
                                       predict_model, predict_windows, window_observers)
from training.evaluate.slices import (DIST_LABELS, DISTANCE_EDGES, HEADLINE_POS_COUNT, MIN_CELL_SAMPLES, N_OPP,
                                      PAPER_OBSERVER, PAPER_OPPONENT, PC_LABELS, POS_COUNT_BINS, slice_masks,
                                      summarize)
from training.evaluate.snapshots import batch_snapshot, game_snapshot
from training.evaluate.storage import METRICS_SCHEMA, TABLE, metrics_table, read_metrics, store_metrics

__all__ = [
    "BOOTSTRAP_SAMPLES", "CONFIDENCE", "DISTANCE_EDGES", "DIST_LABELS", "HEADLINE_POS_COUNT", "METRICS_SCHEMA",
    "MIN_CELL_SAMPLES", "N_OPP", "PAPER_OBSERVER", "PAPER_OPPONENT", "PC_LABELS", "POS_COUNT_BINS", "TABLE",
    "EvalResult", "Interval", "Method", "batch_snapshot", "bootstrap", "evaluate_snapshot", "game_snapshot",
    "game_sums", "headline", "metrics_table", "never_worse", "noise_summary", "position_errors", "predict_baseline",
    "predict_model", "predict_windows", "read_metrics", "slice_masks", "store_metrics", "summarize",
    "window_observers",
]
