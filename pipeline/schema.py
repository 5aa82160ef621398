"""The one declaration of the canonical frame schema.

A *frame* is one PlayOn cycle of one game as seen by one observer: the cycle, then
the noisy world (what the observer's world model held) and the accurate world (the
server's full state), each with 23 objects (ball, teammates 1..11, opponents 1..11)
of 8 fields (x, y, pos_count, vx, vy, vel_count, body, body_count).

Everything else derives from this module: the readers' column maps, the validator's
domains, the SQL staging views, the MCAP schemas and the trainer's feature order.

Examples
--------
>>> from pipeline import schema
>>> schema.column_name("n", "opp", 5, "x")
'n_opp5_x'
>>> len(schema.NOISY_COLUMNS), len(schema.FRAME_COLUMNS)
(184, 369)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

PIPELINE_VERSION = "0.1.0"

#: Worlds in storage order: noisy (observer's world model), accurate (full state).
WORLDS: tuple[str, ...] = ("n", "a")
WORLD_LABELS = {"n": "noisy", "a": "accurate"}

#: Object kinds: ball, teammates (the observer's team, the tested left team), opponents.
N_PLAYERS = 11
OBJECTS: tuple[str, ...] = ("ball",) + tuple(f"tm{u}" for u in range(1, N_PLAYERS + 1)) + tuple(
    f"opp{u}" for u in range(1, N_PLAYERS + 1)
)
N_OBJECTS = len(OBJECTS)  # 23 per world, 46 in a frame

#: The 8 fields of every object, in file order.
FIELDS: tuple[str, ...] = ("x", "y", "pos_count", "vx", "vy", "vel_count", "body", "body_count")
VALUE_FIELDS = ("x", "y", "vx", "vy", "body")
COUNT_FIELDS = ("pos_count", "vel_count", "body_count")

#: Arrow dtypes of the canonical table: float32 values (lossless for 6 significant
#: digits), small ints for counts (1000 means "never known"), nullable everywhere.
CYCLE_TYPE = pa.int32()
VALUE_TYPE = pa.float32()
COUNT_TYPE = pa.int16()

#: Physical constants (metres, cycles) from rcssserver defaults.
PITCH_HALF_LENGTH = 52.5
PITCH_HALF_WIDTH = 34.0
CYCLES_PER_MATCH = 6000
CYCLES_PER_HALF = 3000
PLAYER_DECAY = 0.4
PLAYER_SPEED_MAX = 1.05
BALL_DECAY = 0.94
BALL_SPEED_MAX = 3.0
#: librcsc forgets a player when its pos_count reaches this value.
FORGET_COUNT = 30
#: A count of this value means "never known" (vel_count, body_count, the ball's pos_count).
NEVER_KNOWN = 1000

#: Sentinels of the training features (FORMATS.md section 5). Storage never holds them.
SCALE = {"x": PITCH_HALF_LENGTH, "y": PITCH_HALF_WIDTH, "vx": 3.0, "vy": 3.0, "body": 180.0,
         "pos_count": 30.0, "vel_count": 30.0, "body_count": 30.0}
UNKNOWN_POSITION = {"paper": (-105.0, -68.0), "code": (-105.0, -105.0)}
UNKNOWN_VELOCITY = (-6.0, -6.0)
UNKNOWN_BODY = -360.0
UNKNOWN_COUNT = 30


@dataclass(frozen=True)
class Domain:
    """Closed interval a stored value must lie in (NULL is always allowed where nullable)."""

    lo: float
    hi: float
    rule: str

    def describe(self) -> str:
        return f"{self.rule}: must lie in [{self.lo:g}, {self.hi:g}]"


#: Physical domains. Noisy estimates and out-of-play positions get margins around
#: the 105 x 68 pitch; velocities get a margin over the ball's speed cap.
POSITION_MARGIN = 12.5
DOMAINS: dict[str, Domain] = {
    "x": Domain(-(PITCH_HALF_LENGTH + POSITION_MARGIN), PITCH_HALF_LENGTH + POSITION_MARGIN,
                "x within the pitch length plus margin"),
    "y": Domain(-(PITCH_HALF_WIDTH + POSITION_MARGIN), PITCH_HALF_WIDTH + POSITION_MARGIN,
                "y within the pitch width plus margin"),
    "vx": Domain(-4.0, 4.0, "velocity component within the ball speed cap plus margin"),
    "vy": Domain(-4.0, 4.0, "velocity component within the ball speed cap plus margin"),
    "body": Domain(-180.0, 180.0, "body angle in degrees"),
    "cycle": Domain(0, 2 * CYCLES_PER_MATCH, "cycle within a match (extra time allowed)"),
}


def count_domain(world: str, obj: str, field: str) -> Domain:
    """Range of a count field: accurate counts are 0, a player's pos_count is below 30."""
    if world == "a":
        return Domain(0, 0, "accurate counts are always 0")
    if field == "pos_count" and obj != "ball":
        return Domain(0, FORGET_COUNT - 1, "a player's pos_count runs 0..29 (forgotten at 30)")
    return Domain(0, NEVER_KNOWN, "counts run 0..1000 (1000 = never known)")


def column_name(world: str, obj: str | int, unum_or_field: int | str, field: str | None = None) -> str:
    """Canonical column name: ``column_name("n", "ball", "x")`` or ``column_name("a", "opp", 5, "y")``."""
    if field is None:
        return f"{world}_{obj}_{unum_or_field}"
    return f"{world}_{obj}{unum_or_field}_{field}"


@dataclass(frozen=True)
class Column:
    """One column of the canonical frame table."""

    name: str
    world: str | None  # None for cycle
    obj: str | None
    field: str | None
    type: pa.DataType

    @property
    def is_count(self) -> bool:
        return self.field in COUNT_FIELDS

    @property
    def domain(self) -> Domain:
        if self.field is None:
            return DOMAINS["cycle"]
        if self.is_count:
            return count_domain(self.world, self.obj, self.field)
        return DOMAINS[self.field]

    @property
    def nullable(self) -> bool:
        # The accurate block is the server's full state: always complete.
        return self.world == "n"


def _build_columns() -> tuple[Column, ...]:
    cols = [Column("cycle", None, None, None, CYCLE_TYPE)]
    for w in WORLDS:
        for o in OBJECTS:
            for f in FIELDS:
                cols.append(Column(f"{w}_{o}_{f}", w, o, f, COUNT_TYPE if f in COUNT_FIELDS else VALUE_TYPE))
    return tuple(cols)


COLUMNS: tuple[Column, ...] = _build_columns()
COLUMN_BY_NAME: dict[str, Column] = {c.name: c for c in COLUMNS}
FRAME_COLUMNS: tuple[str, ...] = tuple(c.name for c in COLUMNS)
DATA_COLUMNS: tuple[str, ...] = FRAME_COLUMNS[1:]
NOISY_COLUMNS: tuple[str, ...] = tuple(c.name for c in COLUMNS if c.world == "n")
ACCURATE_COLUMNS: tuple[str, ...] = tuple(c.name for c in COLUMNS if c.world == "a")

FRAME_SCHEMA = pa.schema(
    [pa.field(c.name, c.type, nullable=True) for c in COLUMNS],
    metadata={b"ss2d.schema": b"frame", b"ss2d.pipeline_version": PIPELINE_VERSION.encode()},
)

#: Trainer's feature order: the 184 noisy fields (ball + 22 players x 8), in storage order.
FEATURE_COLUMNS: tuple[str, ...] = NOISY_COLUMNS
#: Targets: accurate x, y of opponents 1..11.
OPPONENTS: tuple[str, ...] = tuple(f"opp{u}" for u in range(1, N_PLAYERS + 1))
TEAMMATES: tuple[str, ...] = tuple(f"tm{u}" for u in range(1, N_PLAYERS + 1))
TARGET_COLUMNS: tuple[str, ...] = tuple(f"a_{o}_{f}" for o in OPPONENTS for f in ("x", "y"))


def object_columns(world: str, obj: str) -> tuple[str, ...]:
    """The 8 column names of one object in one world, in file order."""
    return tuple(f"{world}_{obj}_{f}" for f in FIELDS)


def object_class(obj: str) -> str:
    """'ball', 'teammate' or 'opponent'."""
    return "ball" if obj == "ball" else ("teammate" if obj.startswith("tm") else "opponent")


def empty_table() -> pa.Table:
    return FRAME_SCHEMA.empty_table()


def sequence_ids(cycles: np.ndarray) -> np.ndarray:
    """0-based PlayOn sequence number of each row of a game whose rows are in cycle order: a new
    sequence starts at every jump in the cycle column (the Python twin of
    ``sql/intermediate/int_playon_sequences.sql``; the snapshot builder checks they agree).
    Here, at the bottom, because the ingest counts sequences and the snapshot cuts windows by them.

    >>> sequence_ids(np.array([3, 4, 5, 9, 10, 12])).tolist()
    [0, 0, 0, 1, 1, 2]
    """
    cycles = np.asarray(cycles)
    if len(cycles) == 0:
        return np.zeros(0, np.int32)
    return np.concatenate([[0], np.cumsum(np.diff(cycles) != 1)]).astype(np.int32)
