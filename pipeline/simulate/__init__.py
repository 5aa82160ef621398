"""Synthetic AutoTest batches that look like rcssserver output (``ss2d simulate``).

``simulate_game(seed, index, out_dir)`` plays one match and writes one Layout A file per
writing player; ``simulate_batch`` runs games in parallel processes. See docs/simulator.md.
"""

from pipeline.simulate.game import simulate_game
from pipeline.simulate.batch import simulate_batch

__all__ = ["simulate_game", "simulate_batch"]
