"""The trainer: Adam, MSE, batch 64; validation every epoch; early stopping; best checkpoint
with the full config and the snapshot id; deterministic by seed; resumable.

Read top to bottom (after nanoGPT): ``TrainConfig`` -> ``get_batch`` -> ``estimate_loss`` ->
``train``. The loss is estimated over a fixed number of batches of train and validation (the
same batches every epoch).

Examples
--------
>>> cfg = TrainConfig(snapshot="warehouse/snapshots/s1", model="lstm7", lookback=5)   # doctest: +SKIP
>>> result = train(cfg)                                                              # doctest: +SKIP
>>> result.run_id, result.best_val_loss                                             # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from pipeline import paths
from pipeline.errors import UsageError
from pipeline.paths import Warehouse
from pipeline.snapshot import Snapshot, open_snapshot
from training.data import WindowDataset, epoch_order
from training.models import ARCHITECTURES, TARGETS, Denoiser, make_denoiser, n_parameters
from training.registry import Registry, new_run_id


@dataclass
class TrainConfig:
    """Everything a run depends on (stored in every checkpoint)."""

    snapshot: str  # snapshot directory or id (resolved under the warehouse's snapshots/)
    model: str = "lstm7"
    lookback: int = 5
    target: str = "residual"  # "residual": accurate - noisy where held, else absolute
    residual_scale: float | None = 1.0  # metres per unit of the residual output (None: the position scale)
    unknown_weight: float = 30.0  # loss weight of the forgotten opponents' slots (1: plain MSE)
    prefetch: str = "auto"  # read-ahead hints: "auto" (first epoch, or always if the features exceed half the RAM), "always", "never"
    dnn_window: str = "flat"  # DNNs: "flat" window or "last" row only
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 0.0
    epochs: int = 30
    patience: int = 4  # epochs without validation improvement before stopping
    min_delta: float = 0.0
    eval_batches: int = 50  # batches per split in estimate_loss
    max_steps_per_epoch: int | None = None
    max_minutes: float | None = None  # wall-clock budget (checked between steps)
    seed: int = 0
    device: str = "auto"  # "auto": CUDA when present, else CPU
    num_threads: int | None = None
    warehouse: str | None = None
    run_id: str | None = None
    snapshot_id: str | None = None  # filled in from the snapshot
    progress: bool = True

    def __post_init__(self) -> None:
        if self.model not in ARCHITECTURES:
            raise ValueError(f"unknown model {self.model!r}; choose one of {', '.join(ARCHITECTURES)}")
        if self.target not in TARGETS:
            raise ValueError(f"target must be one of {TARGETS}, got {self.target!r}")
        if self.lookback < 1 or self.batch_size < 1 or self.epochs < 0 or self.eval_batches < 1:
            raise ValueError("lookback, batch_size, eval_batches must be >= 1 and epochs >= 0")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class TrainResult:
    run_id: str
    run_dir: Path
    best_val_loss: float
    best_epoch: int
    epochs_run: int
    history: list[dict] = field(default_factory=list)
    stopped: str = ""


def resolve_snapshot(ref: str, warehouse: str | None = None) -> Snapshot:
    """A snapshot from its directory or its id (under the warehouse's ``snapshots/``); a reference
    that names neither is a ``UsageError``."""
    p = Path(ref)
    if not (p / paths.SNAPSHOT_MANIFEST).exists():
        wh = Warehouse.at(warehouse)
        if not paths.is_id(ref):
            raise UsageError(f"snapshot {ref!r}: no snapshot directory ({paths.SNAPSHOT_MANIFEST}) there, "
                             f"and not a snapshot id ({paths.ID_PATTERN})",
                             fix=f"give a snapshot id under {wh.snapshots} or a snapshot's directory")
        p = wh.snapshot_dir(ref)
        if not (p / paths.SNAPSHOT_MANIFEST).exists():
            raise UsageError(f"snapshot {ref!r}: no {paths.SNAPSHOT_MANIFEST} at {ref} or {p}",
                             fix="build one with `ss2d build-training`, or give a snapshot's directory")
    return open_snapshot(p)


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def use_prefetch(mode: str, epoch: int, features: np.ndarray) -> bool:
    """Whether to send read-ahead hints this epoch: they cost ~5 us a window, worth it only when the
    rows may not be in the page cache (the first epoch, or a snapshot larger than half the RAM)."""
    if mode in ("always", "never"):
        return mode == "always"
    if epoch == 0:
        return True
    try:
        ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return False
    return features.nbytes > ram // 2


def get_batch(ds: WindowDataset, idx: np.ndarray, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """Inputs (B, L, 184) and targets in metres (B, 22) of the windows ``idx``, on ``device``."""
    x, y = ds.batch(idx)
    if device.type == "cuda":
        return x.pin_memory().to(device, non_blocking=True), y.pin_memory().to(device, non_blocking=True)
    return x, y


def eval_indices(n: int, batch_size: int, n_batches: int, seed: int) -> list[np.ndarray]:
    """The fixed batches ``estimate_loss`` uses (same every epoch)."""
    order = np.random.default_rng([seed, 10**6]).permutation(n)[: batch_size * n_batches]
    return [order[i:i + batch_size] for i in range(0, len(order), batch_size)]


def compute_loss(model: Denoiser, x: torch.Tensor, y: torch.Tensor, unknown_weight: float = 1.0,
                 reduction: str = "mean") -> torch.Tensor:
    """MSE in the scaled target space; the forgotten opponents' slots weighted by ``unknown_weight``."""
    err = (model.raw(x) - model.encode(x, y)) ** 2
    if unknown_weight != 1.0:
        known = model._known(x)[1]
        err = err * (known + (1.0 - known) * unknown_weight)
    return err.sum() if reduction == "sum" else err.mean()


@torch.no_grad()
def estimate_loss(model: Denoiser, ds: WindowDataset, batches: list[np.ndarray], device: torch.device,
                  unknown_weight: float = 1.0) -> float:
    """Mean (weighted) MSE in the scaled target space over fixed batches."""
    model.eval()
    total, n = 0.0, 0
    for idx in batches:
        x, y = get_batch(ds, idx, device)
        total += float(compute_loss(model, x, y, unknown_weight, reduction="sum"))
        n += y.numel()
    model.train()
    return total / max(n, 1)


def save_checkpoint(path: Path, model: Denoiser, cfg: TrainConfig, *, epoch: int, val_loss: float,
                    optimizer=None, state: dict | None = None) -> None:
    ck = {"model": model.net.state_dict(), "config": cfg.to_dict(), "snapshot_id": cfg.snapshot_id,
          "epoch": epoch, "val_loss": val_loss, "n_parameters": n_parameters(model)}
    if optimizer is not None:
        ck["optimizer"] = optimizer.state_dict()
        ck["state"] = state or {}
        ck["rng"] = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    tmp = path.with_name(path.name + ".tmp")
    torch.save(ck, tmp)
    tmp.replace(path)


def train(cfg: TrainConfig, *, resume: bool = False, registry: Registry | None = None) -> TrainResult:
    """Train one model on ``cfg.snapshot``; the run lands in the registry (``cfg.warehouse``).

    ``resume=True`` continues run ``cfg.run_id`` from its ``last.pt`` (the epoch after the last
    finished one, with the optimizer, the early-stopping state and the RNG states)."""
    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    snap = resolve_snapshot(cfg.snapshot, cfg.warehouse)
    cfg.snapshot_id = snap.snapshot_id
    registry = registry or Registry(cfg.warehouse)
    if resume and not cfg.run_id:
        raise ValueError("resume needs the run id (--run-id)")
    cfg.run_id = cfg.run_id or new_run_id(cfg.model)
    run_dir = registry.run_dir(cfg.run_id)
    if not resume:
        registry.create_run(cfg.run_id, cfg.to_dict())
    device = pick_device(cfg.device)
    seed_everything(cfg.seed)

    train_ds = WindowDataset.from_snapshot(snap, "train", cfg.lookback)
    val_ds = WindowDataset.from_snapshot(snap, "validation", cfg.lookback)
    if len(train_ds) == 0:
        raise ValueError(f"snapshot {snap.snapshot_id}: no training windows of lookback {cfg.lookback}")
    if len(val_ds) == 0:
        val_ds = train_ds  # tiny snapshots: early stopping on the training estimate (stated in the history)
    model = make_denoiser(cfg.model, cfg.lookback, target=cfg.target, dnn_window=cfg.dnn_window,
                          residual_scale=cfg.residual_scale).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    train_eval = eval_indices(len(train_ds), cfg.batch_size, cfg.eval_batches, cfg.seed)
    val_eval = eval_indices(len(val_ds), cfg.batch_size, cfg.eval_batches, cfg.seed)

    state = {"epoch": -1, "best_val": math.inf, "best_epoch": -1, "bad_epochs": 0, "history": [], "elapsed_s": 0.0}
    if resume:
        ck = torch.load(registry.checkpoint(cfg.run_id, "last"), map_location=device, weights_only=False)
        model.net.load_state_dict(ck["model"])
        optimizer.load_state_dict(ck["optimizer"])
        state = ck["state"]
        torch.set_rng_state(ck["rng"]["torch"])
        np.random.set_state(ck["rng"]["numpy"])
        random.setstate(ck["rng"]["python"])
    if state["epoch"] < 0 and not resume:
        v0 = estimate_loss(model, val_ds, val_eval, device, cfg.unknown_weight)
        state["history"].append({"epoch": -1, "train_loss": estimate_loss(model, train_ds, train_eval, device, cfg.unknown_weight),
                                 "val_loss": v0, "samples_per_s": None})

    t_start = time.perf_counter() - state["elapsed_s"]
    stopped = "epochs"
    steps_per_epoch = -(-len(train_ds) // cfg.batch_size)
    if cfg.max_steps_per_epoch:
        steps_per_epoch = min(steps_per_epoch, cfg.max_steps_per_epoch)
    model.train()
    for epoch in range(state["epoch"] + 1, cfg.epochs):
        order = epoch_order(len(train_ds), cfg.seed, epoch)
        bar = tqdm(range(steps_per_epoch), desc=f"{cfg.model} epoch {epoch}", disable=not cfg.progress, leave=False)
        t0, seen, running = time.perf_counter(), 0, None
        hint = use_prefetch(cfg.prefetch, epoch, train_ds.features)
        out_of_time = False
        for step in bar:
            idx = order[step * cfg.batch_size:(step + 1) * cfg.batch_size]
            x, y = get_batch(train_ds, idx, device)
            if hint:
                train_ds.prefetch(order[(step + 1) * cfg.batch_size:(step + 2) * cfg.batch_size])
            loss = compute_loss(model, x, y, cfg.unknown_weight)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            seen += len(idx)
            lv = loss.item()
            running = lv if running is None else 0.95 * running + 0.05 * lv
            if step % 10 == 0:
                bar.set_postfix(loss=f"{running:.4g}", samples_s=f"{seen / max(time.perf_counter() - t0, 1e-9):.0f}")
            if cfg.max_minutes and time.perf_counter() - t_start > 60 * cfg.max_minutes:
                out_of_time = True
                break
        bar.close()
        rate = seen / max(time.perf_counter() - t0, 1e-9)
        tl = estimate_loss(model, train_ds, train_eval, device, cfg.unknown_weight)
        vl = estimate_loss(model, val_ds, val_eval, device, cfg.unknown_weight)
        state["history"].append({"epoch": epoch, "train_loss": tl, "val_loss": vl, "samples_per_s": rate,
                                 "steps": step + 1})
        if cfg.progress:
            tqdm.write(f"{cfg.model} epoch {epoch}: train {tl:.5f} val {vl:.5f} ({rate:.0f} samples/s)", file=sys.stderr)
        if vl < state["best_val"] - cfg.min_delta:
            state.update(best_val=vl, best_epoch=epoch, bad_epochs=0)
            save_checkpoint(run_dir / "best.pt", model, cfg, epoch=epoch, val_loss=vl)
        else:
            state["bad_epochs"] += 1
        state["epoch"] = epoch
        state["elapsed_s"] = time.perf_counter() - t_start
        save_checkpoint(run_dir / "last.pt", model, cfg, epoch=epoch, val_loss=vl, optimizer=optimizer, state=state)
        if state["bad_epochs"] >= cfg.patience:
            stopped = "early_stopping"
            break
        if out_of_time:
            stopped = "time_budget"
            break
    if not (run_dir / "best.pt").exists():  # epochs=0: keep the initial model as "best"
        save_checkpoint(run_dir / "best.pt", model, cfg, epoch=-1, val_loss=state["history"][0]["val_loss"])
        state["best_val"] = state["history"][0]["val_loss"]
    registry.write_metrics(cfg.run_id, {"training": {"history": state["history"], "best_val_loss": state["best_val"],
                                                     "best_epoch": state["best_epoch"], "stopped": stopped,
                                                     "validation_is_train": val_ds is train_ds,
                                                     "n_train_windows": len(train_ds), "n_val_windows": len(val_ds),
                                                     "device": str(device), "elapsed_s": state["elapsed_s"]}})
    return TrainResult(cfg.run_id, run_dir, state["best_val"], state["best_epoch"], state["epoch"] + 1,
                       state["history"], stopped)


def config_from_json(path: str | Path) -> TrainConfig:
    return TrainConfig(**json.loads(Path(path).read_text()))
