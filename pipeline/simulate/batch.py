"""A batch of games in parallel worker processes (``concurrent.futures``).

Each worker runs :func:`pipeline.simulate.game.simulate_game` for one game index at a time and
returns a small summary; a worker holds one game in memory at a time, whatever the batch size.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from pathlib import Path
from typing import Callable, Iterator

from pipeline import schema
from pipeline.simulate import constants as K
from pipeline.simulate.game import simulate_game


def _one(args: tuple) -> dict:
    seed, index, out_dir, writers, n_cycles, servers = args
    c0 = time.process_time()
    s = simulate_game(seed, index, out_dir, writers=writers, n_cycles=n_cycles, servers=servers)
    s["cpu_s"] = time.process_time() - c0
    try:
        import resource
        s["max_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    except ImportError:  # pragma: no cover - not on Linux
        pass
    s["pid"] = os.getpid()
    return s


#: games a worker process plays before it is replaced (bounds its memory whatever the batch)
RECYCLE_AFTER = 50


def iter_batch(n_games: int, out_dir: str | Path, *, seed: int = 0, workers: int = 1, writers: tuple[int, ...] = (9,),
               n_cycles: int = schema.CYCLES_PER_MATCH, servers: int = K.DEFAULT_SERVERS,
               start: int = 0, recycle_after: int = RECYCLE_AFTER) -> Iterator[dict]:
    """Simulate games ``start .. start + n_games - 1`` of batch ``seed``; yields each game's
    summary in game order as it completes. A worker is replaced after ``recycle_after`` games."""
    if n_games < 0 or workers < 1 or recycle_after < 1:
        raise ValueError("n_games must be >= 0, workers >= 1 and recycle_after >= 1")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs = [(seed, i, str(out_dir), tuple(writers), n_cycles, servers) for i in range(start, start + n_games)]
    if workers == 1:
        for j in jobs:
            yield _one(j)
        return
    # spawn: workers start clean (no inherited threads or state) and are recycled now and then,
    # so that a worker's memory stays that of one game whatever the batch size
    # (multiprocessing.Pool, not ProcessPoolExecutor: the latter's max_tasks_per_child does not
    # replace a retired worker on Python 3.11 and the batch hangs - python/cpython#115634)
    ctx = mp.get_context("spawn")
    with ctx.Pool(processes=workers, maxtasksperchild=recycle_after) as pool:
        yield from pool.imap(_one, jobs, chunksize=1)


def simulate_batch(n_games: int, out_dir: str | Path, *, seed: int = 0, workers: int = 1,
                   writers: tuple[int, ...] = (9,), n_cycles: int = schema.CYCLES_PER_MATCH,
                   servers: int = K.DEFAULT_SERVERS, progress: Callable[[dict], None] | None = None) -> list[dict]:
    """Simulate a whole batch; returns the per-game summaries (file names, rows, score)."""
    out = []
    for s in iter_batch(n_games, out_dir, seed=seed, workers=workers, writers=writers, n_cycles=n_cycles,
                        servers=servers):
        out.append(s)
        if progress:
            progress(s)
    return out
