"""What a training run is configured by, without torch: ``TrainConfig`` (stored in every
checkpoint), the architectures' names and sizes, the targets, schedules, budget clocks and
serving modes; and the config as a run stores it and reads it back (``stored_config``,
``resume_config``: no warehouse root in what is stored). The command line builds its options
from here, so ``ss2d`` starts without importing torch; ``training.models`` and
``training.train`` import it.

Examples
--------
>>> TrainConfig(snapshot="s1").model in ARCHITECTURES
True
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from pipeline import paths
from pipeline.paths import Warehouse

TARGETS = ("absolute", "residual", "split")
#: metres per unit of the correction head of the split target (the trainer's default)
SPLIT_RESIDUAL_SCALE = 3.0

#: name -> (kind, hidden sizes). The paper's table (FORMATS.md section 5), plus a Transformer.
ARCHITECTURES: dict[str, tuple[str, tuple[int, ...]]] = {
    "dnn1": ("dnn", (128, 64)),
    "dnn2": ("dnn", (256, 128)),
    "dnn3": ("dnn", (512, 256)),
    "dnn4": ("dnn", (256, 128, 64, 32)),
    "dnn5": ("dnn", (512, 256, 128, 64, 32)),
    "lstm6": ("lstm", (256, 128)),
    "lstm7": ("lstm", (512, 256)),
    "lstm8": ("lstm", (128, 64, 32)),
    "lstm9": ("lstm", (512, 256, 128, 32)),
    "transformer": ("transformer", (64,)),
    "perop": ("perop", (128, 128)),  # one network shared by the 11 opponents (training.models.PerOpponent)
}


SCHEDULES = ("cosine", "constant")
BUDGET_CLOCKS = ("wall", "cpu")
MIRROR_SWAPS = ("data", "none")  # how the mirror pairs unums: derived from the training windows, or no swap
SERVE_MODES = ("blend", "model")
#: the training loss: squared error per coordinate, the Euclidean distance in metres, or Huber on it
LOSSES = ("mse", "distance", "huber")


@dataclass
class TrainConfig:
    """Everything a run depends on (stored in every checkpoint). The defaults are the recipe
    that won on the validation games (docs/results.md): the per-opponent network ``perop``
    with a Huber loss on the distance (its trials: "The per-opponent model"), the
    rest as ``bench/train_recipe.py`` kept it."""

    snapshot: str  # snapshot directory or id (resolved under the warehouse's snapshots/)
    model: str = "perop"
    lookback: int = 10
    target: str = "split"  # "split": correction where held, absolute where forgotten (two heads)
    residual_scale: float | None = None  # metres per unit of the correction (None: 3 m for split, the position scale otherwise)
    unknown_weight: float = 1.0  # loss weight of the forgotten opponents' slots (1: plain MSE)
    loss: str = "huber"  # "huber" (Huber on the Euclidean distance in metres), "distance" or "mse" per coordinate
    huber_delta: float = 1.0  # metres where the Huber loss turns from quadratic to linear
    pc3_weight: float = 1.0  # loss weight of held opponents at pos_count >= 3 (the headline's slots)
    ema: float = 0.0  # decay of an exponential moving average of the weights per step (0: none); validated and saved
    mirror: bool = True  # mirror the pitch (y -> -y) for a random half of every training batch
    mirror_swap: str = "none"  # the mirror's unum pairs: "data" (paired by mean y of the training windows) or "none" (see docs/results.md)
    prefetch: str = "auto"  # read-ahead hints: "auto" (first epoch, or always if the features exceed half the RAM), "always", "never"
    dnn_window: str = "flat"  # DNNs: "flat" window or "last" row only
    batch_size: int = 256
    lr: float = 2e-3
    schedule: str = "cosine"  # learning rate over the budget (or the epochs): "cosine" decay or "constant"
    weight_decay: float = 0.0
    epochs: int = 60
    patience: int = 10  # epochs without validation improvement before stopping
    min_delta: float = 0.0  # relative gain of the validation error that counts as an improvement
    eval_batches: int = 50  # training batches estimate_loss reads for the initial model's loss (history epoch -1)
    val_windows: int = 20000  # validation windows scored each epoch (all when fewer)
    max_steps_per_epoch: int | None = None
    max_minutes: float | None = None  # budget (checked between steps), on ``budget_clock``
    budget_clock: str = "wall"  # "wall" or "cpu" (this process's CPU time)
    serve: str = "blend"  # "blend": per pos_count blend with the noisy position fitted on validation; "model"
    seed: int = 0
    device: str = "auto"  # "auto": CUDA when present, else CPU
    num_threads: int | None = None  # None: training.host.default_threads()
    warehouse: str | None = None
    run_id: str | None = None
    snapshot_id: str | None = None  # filled in from the snapshot
    progress: bool = True

    def __post_init__(self) -> None:
        if self.model not in ARCHITECTURES:
            raise ValueError(f"unknown model {self.model!r}; choose one of {', '.join(ARCHITECTURES)}")
        if self.target not in TARGETS:
            raise ValueError(f"target must be one of {TARGETS}, got {self.target!r}")
        for name, allowed in (("loss", LOSSES), ("mirror_swap", MIRROR_SWAPS), ("schedule", SCHEDULES), ("budget_clock", BUDGET_CLOCKS), ("serve", SERVE_MODES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if self.lookback < 1 or self.batch_size < 1 or self.epochs < 0 or self.eval_batches < 1 or self.val_windows < 1:
            raise ValueError("lookback, batch_size, eval_batches, val_windows must be >= 1 and epochs >= 0")
        if self.num_threads is not None and self.num_threads < 1:
            raise ValueError(f"num_threads must be >= 1, got {self.num_threads}")
        if not 0.0 <= self.ema < 1.0:
            raise ValueError(f"ema must lie in [0, 1), got {self.ema}")
        if self.huber_delta <= 0 or self.pc3_weight < 0 or self.unknown_weight < 0:
            raise ValueError("huber_delta must be > 0, pc3_weight and unknown_weight >= 0")
        if self.max_minutes is not None and self.max_minutes <= 0:
            raise ValueError(f"max_minutes must be > 0, got {self.max_minutes}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def stored_config(cfg: TrainConfig) -> dict:
    """The config as config.json and the checkpoints hold it: without the warehouse root (the
    run lives in it; a copied or moved warehouse is its own) - ``resume_config`` puts the
    current one back."""
    return {**cfg.to_dict(), "warehouse": None}


def config_from_json(path: str | Path) -> TrainConfig:
    return TrainConfig(**json.loads(Path(path).read_text()))


def portable_snapshot(snap, wh: Warehouse, *, given: str) -> str:
    """How a run names its snapshot (a ``pipeline.snapshot.Snapshot``) in what the registry
    stores (nothing inside the warehouse absolute): its id when it is this warehouse's
    ``snapshots/<id>``, its path relative to the root when elsewhere inside it, else (a
    snapshot outside the warehouse) what the user gave."""
    inside = wh.inside(snap.path)
    if inside is None:
        return given
    return snap.snapshot_id if inside == wh.stored(wh.snapshot_dir(snap.snapshot_id)) else inside


def resume_config(path: str | Path, wh: Warehouse) -> TrainConfig:
    """The config of a run to resume (its ``config.json``), in the warehouse it is in now: the
    snapshot by its id where this warehouse holds it, a stored relative path against this root
    - never a root the run was stored under (a config written before runs were portable names one)."""
    cfg = config_from_json(path)
    cfg.warehouse = str(wh.root)
    if cfg.snapshot_id and paths.is_id(cfg.snapshot_id) and \
            (wh.snapshot_dir(cfg.snapshot_id) / paths.SNAPSHOT_MANIFEST).exists():
        cfg.snapshot = cfg.snapshot_id
    elif not Path(cfg.snapshot).is_absolute() and not paths.is_id(cfg.snapshot):
        cfg.snapshot = str(wh.root / cfg.snapshot)
    return cfg
