"""The options of a snapshot build, declared once: ``SnapshotSpec``, frozen, checked when made.

``pipeline.snapshot.build.build_snapshot(wh, spec)`` is the one front door of the build;
the ``build-training`` flow's parameters, ``ss2d build-training`` (with or without ``--no-flow``),
the retrain flow and the evaluation snapshots of ``training.evaluate`` all make one
``SnapshotSpec`` and pass it there. Making one checks every value (lookbacks, ids, the split),
so that a bad value from the command line, a deployment's ``--param`` or a Python call is one
``UsageError`` line before any work starts.

The flat form (``parameters`` / ``from_parameters``) is the flow's: the split's fields side by
side with the others, the split's method named ``split_method`` (None: ``hash``, or ``batch`` /
``games`` when held-out batches / games are given).

Examples
--------
>>> SnapshotSpec().lookbacks
(5, 10, 15)
>>> SnapshotSpec(lookbacks=[15, 5, 5]).lookbacks
(5, 15)
>>> SnapshotSpec.from_parameters(test_batches=["b2"]).split.method
'batch'
>>> SnapshotSpec(lookbacks=[0])
Traceback (most recent call last):
...
pipeline.errors.UsageError: lookbacks must be an integer from 1 to 1000, got 0
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field

from pipeline import options
from pipeline.warehouse.db import DEFAULT_MEMORY_LIMIT
from pipeline.errors import UsageError
from pipeline.snapshot.features import UNKNOWN_VARIANTS
from pipeline.paths import check_id
from pipeline.snapshot.splits import SplitSpec

#: the window lengths of a snapshot unless asked otherwise (the trainer's and the evaluation's)
DEFAULT_LOOKBACKS = (5, 10, 15)
#: the ``SplitSpec`` fields a flat parameter set carries (``split_method`` is its ``method``)
SPLIT_FIELDS = tuple(f.name for f in dataclasses.fields(SplitSpec) if f.name not in ("method", "extra"))
#: the fields that say how the build runs, not what it holds (the flow keeps their defaults)
RUN_FIELDS = ("workers", "memory_limit", "overlap")


def _ids(kind: str, values) -> tuple[str, ...] | None:
    return None if values is None else tuple(check_id(kind, v) for v in values)


@dataclass(frozen=True, kw_only=True)
class SnapshotSpec:
    """What a snapshot holds (the first six, recorded in its manifest's ``parameters``) and how
    the build runs (the others)."""

    #: window lengths L (sorted, distinct); one ``windows.parquet`` row per (L, window)
    lookbacks: tuple[int, ...] = DEFAULT_LOOKBACKS
    #: train / validation / test by game (``pipeline.snapshot.splits``; a dict is taken as ``SplitSpec.to_dict``)
    split: SplitSpec = field(default_factory=SplitSpec)
    #: "paper" (-105, -68) or "code" (-105, -105) for unknown positions
    unknown: str = "paper"
    #: only these batch ids / game ids (None: every stored game)
    batches: tuple[str, ...] | None = None
    games: tuple[str, ...] | None = None
    #: also write the 22 targets per row into ``rows.parquet``
    row_targets: bool = False
    #: default: a content hash of the parameters and the games' sha256 (``pipeline.snapshot.plan.content_id``)
    snapshot_id: str | None = None
    #: run the ``sql/tests`` assertions on the build's connection first (False only when asked:
    #: ``--no-check``, ``check=False``)
    check: bool = True
    #: processes that compute and write the features (1: in the building process)
    workers: int = min(2, os.cpu_count() or 1)
    #: DuckDB's memory limit of the build's connection (None: DuckDB's default)
    memory_limit: str | None = DEFAULT_MEMORY_LIMIT
    #: build the window index while the features are written (timings then overlap)
    overlap: bool = True

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: the checked values, normalized
        lbs = tuple(sorted({options.LOOKBACK.check(L, label="lookbacks") for L in self.lookbacks}))
        if not lbs:
            raise UsageError(f"lookbacks needs at least one window length, got {self.lookbacks!r}")
        set_(self, "lookbacks", lbs)
        if self.unknown not in UNKNOWN_VARIANTS:
            raise UsageError(f"unknown must be one of {', '.join(UNKNOWN_VARIANTS)}, got {self.unknown!r}")
        split = self.split
        try:
            split = SplitSpec.from_dict(dict(split)) if isinstance(split, dict) else split or SplitSpec()
        except UsageError:
            raise
        except (TypeError, ValueError) as exc:
            raise UsageError(f"split: {exc}") from None
        for b in (*split.validation_batches, *split.test_batches):
            check_id("batch id", b)
        set_(self, "split", split)
        set_(self, "batches", _ids("batch id", self.batches))
        set_(self, "games", None if self.games is None else tuple(self.games))
        if self.snapshot_id is not None:
            check_id("snapshot id", self.snapshot_id, fix="pass a --snapshot-id (snapshot_id=) that matches it")
        set_(self, "workers", options.WORKERS.check(self.workers, label="workers"))
        for name in ("row_targets", "check", "overlap"):
            if not isinstance(getattr(self, name), bool):
                raise UsageError(f"{name} must be true or false, got {getattr(self, name)!r}")

    @classmethod
    def from_parameters(cls, *, split_method: str | None = None, **values) -> "SnapshotSpec":
        """The spec of the flat parameters (the ``build-training`` flow's); unknown keys are an error."""
        split = {k: values.pop(k) for k in SPLIT_FIELDS if k in values}
        if split_method is None:
            split_method = ("batch" if split.get("validation_batches") or split.get("test_batches") else
                            "games" if split.get("validation_games") or split.get("test_games") else "hash")
        try:
            spec = SplitSpec(method=split_method, **{k: tuple(v) if isinstance(v, list) else v for k, v in split.items()})
        except UsageError:
            raise
        except (TypeError, ValueError) as exc:
            raise UsageError(f"split: {exc}") from None
        return cls(split=spec, **values)

    def parameters(self, *, run: bool = True) -> dict:
        """The spec as flat, JSON-able parameters (``from_parameters`` gives it back); without
        ``run``, the ``build-training`` flow's (no ``RUN_FIELDS``)."""
        d = self.split.to_dict()
        out = {"split_method": d.pop("method"), **d, "min_games": list(self.split.min_games)}
        for f in dataclasses.fields(self):
            if f.name != "split" and (run or f.name not in RUN_FIELDS):
                v = getattr(self, f.name)
                out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    def replace(self, **changes) -> "SnapshotSpec":
        return dataclasses.replace(self, **changes)


#: the defaults, for signatures that must spell each option (the Prefect flow's parameters)
DEFAULTS = SnapshotSpec()
