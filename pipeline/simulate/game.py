"""One simulated game: match -> observer world models -> Layout A files named like AutoTest's.

Everything is a pure function of ``(seed, index)``: the match draws from the seed sequence
``[seed, index]``, each writer's world model from ``[seed, index, unum]``, so a game's files do
not depend on the worker that made them or on which other writers were asked for.

Examples
--------
>>> from pipeline.simulate.game import game_name
>>> game_name(7, 3, unum=9).endswith("_9_E6030.csv")
True
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline import schema
from pipeline.atomic import write_bytes_atomic
from pipeline.formats import LayoutA, from_columns
from pipeline.ingest.gamefile import format_name
from pipeline.simulate import constants as K
from pipeline.simulate.match import Trajectory, simulate_match
from pipeline.simulate.observer import observe

#: noisy values are the world model's estimates: kept inside the schema's domains
_LIMITS = {"x": schema.DOMAINS["x"].hi - 0.5, "y": schema.DOMAINS["y"].hi - 0.5,
           "vx": schema.DOMAINS["vx"].hi - 0.5, "vy": schema.DOMAINS["vy"].hi - 0.5}


@dataclass(frozen=True)
class GameSpec:
    """Where and when AutoTest would have played game ``index`` of a batch."""

    seed: int
    index: int
    servers: int = K.DEFAULT_SERVERS

    @property
    def port(self) -> int:
        return K.BASE_PORT + K.PORT_STEP * (self.index % self.servers)

    def kickoff(self, first_playon_cycle: int = 0) -> dt.datetime:
        """Local time of the first PlayOn cycle: matches on one server follow each other."""
        rnd = self.index // self.servers
        jitter = np.random.default_rng([self.seed, self.index, 0xA7]).uniform(0.0, 30.0)
        epoch = K.BATCH_EPOCH + dt.timedelta(days=self.seed % 365)
        secs = rnd * (K.MATCH_WALL_SECONDS[1] + 30) + jitter + 0.02 * first_playon_cycle
        return (epoch + dt.timedelta(seconds=secs)).replace(microsecond=0)


def game_name(seed: int, index: int, *, unum: int, servers: int = K.DEFAULT_SERVERS,
              first_playon_cycle: int = 0) -> str:
    spec = GameSpec(seed, index, servers)
    return format_name(spec.kickoff(first_playon_cycle), unum, spec.port)


def frame_columns(tr: Trajectory, noisy: np.ndarray) -> tuple[dict[str, np.ndarray], int]:
    """Canonical columns (NaN = NULL) of the PlayOn cycles: the noisy block from ``noisy``
    (cycles, 23, 8), the accurate block from the exact state."""
    keep = tr.playon
    n = int(keep.sum())
    cols: dict[str, np.ndarray] = {"cycle": tr.cycles[keep].astype(np.float64)}
    nz = noisy[keep]
    for o, obj in enumerate(schema.OBJECTS):
        for f, field in enumerate(schema.FIELDS):
            v = nz[:, o, f]
            lim = _LIMITS.get(field)
            if lim is not None:
                v = np.clip(v, -lim, lim)
            cols[f"n_{obj}_{field}"] = v
    zeros = np.zeros(n)
    b, bv = tr.bpos[keep], tr.bvel[keep]
    acc = {"ball": (b[:, 0], b[:, 1], bv[:, 0], bv[:, 1], zeros)}
    p, pv, pb = tr.ppos[keep], tr.pvel[keep], tr.pbody[keep]
    for i in range(2 * schema.N_PLAYERS):
        obj = f"tm{i + 1}" if i < schema.N_PLAYERS else f"opp{i - schema.N_PLAYERS + 1}"
        acc[obj] = (p[:, i, 0], p[:, i, 1], pv[:, i, 0], pv[:, i, 1], pb[:, i])
    for obj, (x, y, vx, vy, body) in acc.items():
        for field, v in zip(("x", "y", "vx", "vy", "body"), (x, y, vx, vy, body)):
            cols[f"a_{obj}_{field}"] = v
        for field in schema.COUNT_FIELDS:
            cols[f"a_{obj}_{field}"] = zeros
    return cols, n


def game_bytes(tr: Trajectory, noisy: np.ndarray) -> bytes:
    """The Layout A bytes of one observer's file."""
    cols, n = frame_columns(tr, noisy)
    return LayoutA().write(from_columns(cols, n))


def simulate_game(seed: int, index: int, out_dir: str | Path | None = None, *, writers: tuple[int, ...] = (9,),
                  n_cycles: int = schema.CYCLES_PER_MATCH, servers: int = K.DEFAULT_SERVERS) -> dict:
    """Simulate game ``index`` of batch ``seed``; write one Layout A file per writer unum into
    ``out_dir`` (or keep the bytes in memory when ``out_dir`` is None).

    Returns a small summary: file names, rows, score, and (in memory) the bytes.
    """
    for u in writers:
        if not 1 <= u <= schema.N_PLAYERS:
            raise ValueError(f"writer unum must be 1..{schema.N_PLAYERS}, got {u}")
    tr = simulate_match(np.random.default_rng([seed, index]), n_cycles)
    first = int(tr.cycles[tr.playon][0]) if tr.playon.any() else 0
    files = []
    for u in writers:
        noisy = observe(tr, u - 1, np.random.default_rng([seed, index, u]))
        data = game_bytes(tr, noisy)
        name = game_name(seed, index, unum=u, servers=servers, first_playon_cycle=first)
        entry = {"name": name, "unum": u, "bytes": len(data)}
        if out_dir is None:
            entry["data"] = data
        else:
            write_bytes_atomic(Path(out_dir) / name, data)
            entry["path"] = str(Path(out_dir) / name)
        files.append(entry)
    return {"seed": seed, "index": index, "rows": int(tr.playon.sum()), "score": list(tr.score),
            "styles": list(tr.styles), "files": files}
