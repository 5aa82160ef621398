"""Train / validation / test assignment by game, never by row (DESIGN.md "Splits by game").

Three ways, each a pure function of its inputs:

- ``hash``: a game's split is decided by ``sha256(salt + ":" + game_id)`` mapped to [0, 1) and
  compared with the cumulative fractions (default 80/10/10). Adding games never moves the others.
- ``batch``: whole batches are held out (``validation_batches``, ``test_batches``), the rest train.
- ``games``: explicit lists (``validation_games``, ``test_games``), the rest train.

``min_games`` (train, validation, test; default none) is a floor per split. Under the hash
method the games are ranked by their hash, highest first: the test split is the
``max(min_test, hashed test)`` highest, validation the next ``max(min_validation, hashed
validation)``, the rest train, so that a small warehouse still gets enough games to decide on
and a large one is split by the plain hash. Adding games then only ever moves a game down the
chain test -> validation -> train, never a training game into validation or test (a model never
meets its training games in a later snapshot's test split). Under every method a split left
below its floor is refused (``check_min_games``: a ``UsageError``, one line), as is a selection
of fewer games than the floors together.

Examples
--------
>>> hash_split("g66e4c0517d4f9882")
'train'
>>> spec = SplitSpec(method="batch", test_batches=("b2",))
>>> assign_splits([("g1", "b1"), ("g2", "b2")], spec)
{'g1': 'train', 'g2': 'test'}
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field, replace

from pipeline.errors import UsageError
from pipeline.snapshot import SPLITS
METHODS = ("hash", "batch", "games")
DEFAULT_FRACTIONS = (0.8, 0.1, 0.1)
DEFAULT_SALT = "ss2d"
#: no floor on any split (the default; a spec without floors is stored as it always was)
NO_MIN_GAMES = (0, 0, 0)


def unit_hash(game_id: str, salt: str = DEFAULT_SALT) -> float:
    """A stable number in [0, 1) for a game (the first 64 bits of a sha256)."""
    digest = hashlib.sha256(f"{salt}:{game_id}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0 ** 64


def check_fractions(fractions: Iterable[float]) -> tuple[float, float, float]:
    f = tuple(float(x) for x in fractions)
    if len(f) != 3 or any(x < 0 for x in f) or abs(sum(f) - 1.0) > 1e-9:
        raise UsageError(f"split fractions must be three non-negative numbers summing to 1 "
                         f"(train, validation, test), got {f}")
    return f  # type: ignore[return-value]


def check_min_games(min_games: Iterable[int]) -> tuple[int, int, int]:
    m = tuple(min_games)
    if len(m) != 3 or any(isinstance(x, bool) or int(x) != x or x < 0 for x in m):
        raise UsageError(f"minimum games per split must be three non-negative whole numbers "
                         f"(train, validation, test), got {m}")
    return tuple(int(x) for x in m)  # type: ignore[return-value]


def hash_split(game_id: str, *, salt: str = DEFAULT_SALT, fractions: Iterable[float] = DEFAULT_FRACTIONS) -> str:
    """The split of one game under the hash method."""
    train, validation, _ = check_fractions(fractions)
    u = unit_hash(game_id, salt)
    if u < train:
        return "train"
    if u < train + validation:
        return "validation"
    return "test"


@dataclass(frozen=True)
class SplitSpec:
    """How games are assigned to splits; frozen into the snapshot manifest as ``asdict``."""

    method: str = "hash"
    fractions: tuple[float, float, float] = DEFAULT_FRACTIONS
    salt: str = DEFAULT_SALT
    validation_batches: tuple[str, ...] = ()
    test_batches: tuple[str, ...] = ()
    validation_games: tuple[str, ...] = ()
    test_games: tuple[str, ...] = ()
    #: the fewest games each split (train, validation, test) may get (the module's docstring)
    min_games: tuple[int, int, int] = NO_MIN_GAMES
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"split method must be one of {METHODS}, got {self.method!r}")
        object.__setattr__(self, "fractions", check_fractions(self.fractions))
        object.__setattr__(self, "min_games", check_min_games(self.min_games))
        for name in ("validation_batches", "test_batches", "validation_games", "test_games"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        for a, b in (("validation_batches", "test_batches"), ("validation_games", "test_games")):
            both = set(getattr(self, a)) & set(getattr(self, b))
            if both:
                raise ValueError(f"{sorted(both)} listed in both {a} and {b}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("extra")
        d["fractions"] = list(self.fractions)
        if self.min_games == NO_MIN_GAMES:  # as before floors existed: the same content id
            d.pop("min_games")
        else:
            d["min_games"] = list(self.min_games)
        for k in ("validation_batches", "test_batches", "validation_games", "test_games"):
            d[k] = list(d[k])
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SplitSpec":
        """The spec of ``to_dict`` (a stored manifest's, without ``min_games`` when it has none)."""
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})

    def with_floors(self, min_games: Iterable[int]) -> "SplitSpec":
        """This spec with each split's floor raised to at least ``min_games``."""
        return replace(self, min_games=tuple(max(a, b) for a, b in zip(self.min_games, check_min_games(min_games))))

    def describe_floors(self) -> str:
        return ", ".join(f"{n} {s}" for n, s in zip(self.min_games, SPLITS))


def split_of(game_id: str, batch_id: str, spec: SplitSpec) -> str:
    """The split of one game (``batch_id`` is used by the batch method only)."""
    if spec.method == "hash":
        return hash_split(game_id, salt=spec.salt, fractions=spec.fractions)
    if spec.method == "batch":
        if batch_id in spec.test_batches:
            return "test"
        return "validation" if batch_id in spec.validation_batches else "train"
    if game_id in spec.test_games:
        return "test"
    return "validation" if game_id in spec.validation_games else "train"


def assign_splits(games: Iterable[tuple[str, str]], spec: SplitSpec = SplitSpec(), *,
                  where: str = "the selection") -> dict[str, str]:
    """``{game_id: split}`` for ``(game_id, batch_id)`` pairs. A game in two batches must get
    one split (it can under the batch method only if the batches disagree: that is an error).
    A split below its floor (``min_games``) is refused, naming ``where`` the games are."""
    out: dict[str, str] = {}
    for game_id, batch_id in games:
        s = split_of(game_id, batch_id, spec)
        if out.setdefault(game_id, s) != s:
            raise ValueError(f"game {game_id} is in batches assigned to different splits "
                             f"({out[game_id]} and {s}); a game must have one split")
    if spec.method == "hash":
        if spec.min_games == NO_MIN_GAMES:
            _fill_empty_splits(out, spec)
        else:
            _rank_with_floors(out, spec)
    check_split_counts(out, spec, where)
    return out


def split_counts(splits: dict[str, str]) -> dict[str, int]:
    values = list(splits.values())
    return {s: values.count(s) for s in SPLITS}


def check_split_counts(splits: dict[str, str], spec: SplitSpec, where: str = "the selection") -> None:
    """A ``UsageError`` (one line) when a split of ``{game_id: split}`` holds fewer games than
    the spec's floor for it: too few games for the floors together, or a held-out list too short."""
    if spec.min_games == NO_MIN_GAMES:
        return
    counts, need = split_counts(splits), sum(spec.min_games)
    short = [s for s, m in zip(SPLITS, spec.min_games) if counts[s] < m]
    if not short:
        return
    got = ", ".join(f"{counts[s]} {s}" for s in SPLITS)
    if len(splits) < need:
        raise UsageError(f"{where} holds {len(splits)} game{'s' if len(splits) != 1 else ''}, fewer than the "
                         f"{need} the split needs (at least {spec.describe_floors()})",
                         fix="ingest more games, or build with lower minimums (min_games)")
    raise UsageError(f"the {spec.method} split of {where} gives {got} games, below its minimum of "
                     f"{spec.describe_floors()} (short: {', '.join(short)})",
                     fix="hold out more games or batches, or build with lower minimums (min_games)")


def _rank_with_floors(out: dict[str, str], spec: SplitSpec) -> None:
    """The hash split with floors: games ranked by hash (highest first, ties by id), the test
    split the first ``max(min, hashed)``, validation the next ``max(min, hashed)``, train the
    rest (see the module's docstring). With fewer games than the floors, ``check_split_counts``
    refuses what is left."""
    counts = split_counts(out)
    ranked = sorted(out, key=lambda g: (unit_hash(g, spec.salt), g), reverse=True)
    n_test = max(spec.min_games[2], counts["test"])
    n_validation = max(spec.min_games[1], counts["validation"])
    for i, g in enumerate(ranked):
        out[g] = "test" if i < n_test else "validation" if i < n_test + n_validation else "train"


def _fill_empty_splits(out: dict[str, str], spec: SplitSpec) -> None:
    """Small sets: a split with a non-zero fraction that the hash left empty takes the game whose
    hash lies nearest to its interval, from the largest split, so that a handful of games still
    gets validation and test games. Deterministic; with enough games it never applies."""
    train, validation, _ = spec.fractions
    bounds = {"train": (0.0, train), "validation": (train, train + validation), "test": (train + validation, 1.0)}
    for split, frac in zip(SPLITS, spec.fractions):
        if frac <= 0 or split in out.values():
            continue
        counts = {s: list(out.values()).count(s) for s in SPLITS}
        donor = max(counts, key=counts.get)
        if counts[donor] < 2:
            continue
        lo, hi = bounds[split]
        candidates = [g for g, s in out.items() if s == donor]
        nearest = min(candidates, key=lambda g: (min(abs(unit_hash(g, spec.salt) - lo),
                                                     abs(unit_hash(g, spec.salt) - hi)), g))
        out[nearest] = split
