"""The options of an ingest, declared once: ``IngestOptions``, frozen, checked when made.

The ingest flow's parameters (``flows.ingest.ingest``), the ``ss2d ingest`` command line and
the per-file worker (``pipeline.ingest.worker.ingest_file``) all take their defaults from here
and pass one ``IngestOptions`` along. Making one checks every value (the ranges of
``pipeline.options``), so that a bad value - from the command line, a deployment's
``--param`` or a Python call - is one ``UsageError`` line before any work starts, never a
Dask cluster that then fails every file.

Examples
--------
>>> IngestOptions().scene_every == archive.SCENE_EVERY
True
>>> IngestOptions(scene_every=0)
Traceback (most recent call last):
...
pipeline.errors.UsageError: scene_every (--scene-every) must be an integer from 1 to 10000, got 0
>>> IngestOptions(scene_every=4.0).scene_every  # a whole number is taken as an int
4
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from pipeline import archive, lake, options
from pipeline.errors import UsageError
from pipeline.ingest.gamefile import MAX_FILE_BYTES


@dataclass(frozen=True, kw_only=True)
class IngestOptions:
    """How a batch is ingested. The first five say what each file's worker writes; the others
    how the flow runs (where, with how many workers, what it shows)."""

    #: write the MCAP archive, and its Foxglove scene topic
    mcap: bool = True
    scene: bool = True
    #: a scene message every k cycles (1: every cycle)
    scene_every: int = archive.SCENE_EVERY
    #: Parquet compression of the lake partitions (one of ``lake.COMPRESSIONS``)
    compression: str = lake.COMPRESSION
    #: a larger file is quarantined (``too_large``) before it is read
    max_file_bytes: int = MAX_FILE_BYTES
    #: ``tcp://host:8786`` of an existing Dask scheduler; None: a LocalCluster of ``workers``
    #: process workers (None: one per CPU)
    dask_address: str | None = None
    workers: int | None = None
    #: serve the LocalCluster's Dask dashboard on 127.0.0.1 (it has no authentication)
    dashboard: bool = False
    #: a progress bar on stderr
    progress: bool = False
    #: move the batch id to this directory when it is bound to another one
    replace_batch: bool = False

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.type == "bool" and not isinstance(getattr(self, f.name), bool):
                raise UsageError(f"{f.name} must be true or false, got {getattr(self, f.name)!r}")
        set_ = object.__setattr__  # frozen: the checked values, normalized (4.0 -> 4)
        set_(self, "workers", options.WORKERS.check_optional(self.workers, label=_label("workers")))
        set_(self, "scene_every", options.SCENE_EVERY.check(self.scene_every, label=_label("scene_every")))
        set_(self, "max_file_bytes", options.FILE_BYTES.check(self.max_file_bytes,
                                                               label="max_file_bytes (--max-file-mb x 10^6)"))
        if self.compression not in lake.COMPRESSIONS:
            raise UsageError(f"compression {self.compression!r} is not one of {', '.join(lake.COMPRESSIONS)}")
        if self.dask_address is not None and not (isinstance(self.dask_address, str) and self.dask_address):
            raise UsageError(f"dask_address (--dask-address) must be a scheduler address such as "
                             f"tcp://host:8786, got {self.dask_address!r}")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def of(cls, values: dict) -> "IngestOptions":
        """The options among ``values`` (e.g. a flow's parameters), the other keys ignored."""
        return cls(**{k: values[k] for k in cls.names() if k in values})

    def parameters(self) -> dict:
        """The options as the ingest flow's keyword parameters."""
        return dataclasses.asdict(self)


def _label(name: str) -> str:
    """``scene_every (--scene-every)``: the parameter and its command-line option."""
    return f"{name} (--{name.replace('_', '-')})"


#: the defaults, for signatures that must spell each option (the Prefect flow's parameters)
DEFAULTS = IngestOptions()
