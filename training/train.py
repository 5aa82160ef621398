"""The trainer: Adam with a cosine learning rate over the budget, a loss in metres (Huber on the
Euclidean distance by default; the distance itself or MSE per coordinate; ``pc3_weight``), an
optional EMA of the weights (validated and saved), batch 256, the pitch mirrored at random;
validation every epoch on the quantity reported (mean error at pos_count >= 3 on the validation
games, forgotten opponents second); early stopping; best
checkpoint with the full config, the snapshot id and the served blend; deterministic by seed;
resumable.

Read top to bottom (after nanoGPT's ``train.py``): the config (``TrainConfig``, in
``training.config``, without torch) -> the batch (``get_batch``) -> the loss (``compute_loss``)
-> the loss estimate and the validation pass (``estimate_loss``, ``validation_pass``) -> the
model kept (``better``) -> the schedule (``lr_at``) -> what the loop carries (``LoopState``)
and the history row (``history_row``) -> ``train`` and its one loop (``train_loop``). What the
trainer asks of the machine (device, threads, load, random states, read-ahead, the budget's
clock) is ``training.host``; the checkpoint files are ``training.registry``'s, the served blend
``training.serve``'s, the mirror pairs ``training.data``'s. The module stays one (past 400
lines): it is the one story of a run, read in the order it runs.

The history takes nothing extra from the budget: an epoch's training loss is the mean of its
steps' losses, its validation loss and errors come from the one validation pass that selects
the model (only the initial model's training loss is estimated, over ``eval_batches`` fixed
batches). With ``mirror_swap="data"`` the mirror also swaps the unums that are each other's
mirror image (``training.data.MirrorPlan``, paired once per run from the training windows,
recorded in the metrics).

A run's status lives in the registry (``training.registry``): ``running`` from the moment it is
created, then ``finished``, ``failed`` (the trainer raised) or ``cancelled`` (interrupted: Ctrl-C,
SIGTERM, a cancelled flow run); a process killed outright stays ``running`` on disk and is shown
as ``killed``. ``on_epoch``, a callable given to ``train``, receives one record (a dict) per
epoch (``"event": "epoch"``, and a ``"progress"`` record at most every ``PROGRESS_EVERY_S``
seconds inside a long epoch): the retrain flow logs them through Prefect's logger
(``epoch_line``); the trainer imports no Prefect.

The budget (``max_minutes``) is wall-clock time by default, or the process's CPU time with
``budget_clock="cpu"`` (fair when other jobs share the cores). The learning rate decays over
whichever runs out first, the epochs or the budget. The CPU thread count defaults to what does
not oversubscribe the machine (``training.host.default_threads``).

Examples
--------
>>> cfg = TrainConfig(snapshot="warehouse/snapshots/s1", model="lstm7", lookback=5)   # doctest: +SKIP
>>> result = train(cfg)                                                              # doctest: +SKIP
>>> result.run_id, result.best_val_loss                                             # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from pipeline.errors import UsageError
from pipeline.paths import Warehouse
from pipeline.snapshot import resolve_snapshot
from training import host
from training.config import TrainConfig, portable_snapshot, stored_config
from training.config import resume_config  # noqa: F401  (training.train.resume_config, as before)
from training.data import MirrorPlan, WindowDataset, epoch_order, mirror_pitch, mirror_plan
from training.evaluate import HEADLINE_POS_COUNT, position_errors
from training.models import Denoiser, WeightAverage, make_denoiser
from training.serve import fit_served_blend
from training.registry import Registry, load_checkpoint, new_run_id, save_checkpoint, this_process
from training.registry import now as registry_now_

#: the longest wait between two ``on_epoch`` records while an epoch runs (seconds, wall clock)
PROGRESS_EVERY_S = 50.0


# --- the batch -------------------------------------------------------------------------------

def get_batch(ds: WindowDataset, idx: np.ndarray, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """Inputs (B, L, 184) and targets in metres (B, 22) of the windows ``idx``, on ``device``."""
    x, y = ds.batch(idx)
    if device.type == "cuda":
        return x.pin_memory().to(device, non_blocking=True), y.pin_memory().to(device, non_blocking=True)
    return x, y


# --- the loss --------------------------------------------------------------------------------

def loss_options(cfg: TrainConfig) -> dict:
    """The keyword arguments of ``compute_loss`` that ``cfg`` sets."""
    return {"unknown_weight": cfg.unknown_weight, "loss": cfg.loss, "huber_delta": cfg.huber_delta,
            "pc3_weight": cfg.pc3_weight}


def compute_loss(model: Denoiser, x: torch.Tensor, y: torch.Tensor, unknown_weight: float = 1.0,
                 reduction: str = "mean", out: torch.Tensor | None = None, *, loss: str = "mse",
                 huber_delta: float = 1.0, pc3_weight: float = 1.0) -> torch.Tensor:
    """The training loss of ``model`` on ``x`` against positions ``y`` (metres), one term per
    target slot (B, 22) so that ``"sum"`` over ``y.numel()`` is the mean.

    ``loss="mse"``: squared error, in metres on the decoded positions for the ``split`` target,
    else in the scaled target space. ``"distance"``: the Euclidean distance in metres between the
    decoded and the true position of each opponent (the quantity evaluated); ``"huber"``: Huber
    on that distance (quadratic below ``huber_delta`` metres, linear above). The forgotten
    opponents' terms are weighted by ``unknown_weight``, the held ones at pos_count >= 3 by
    ``pc3_weight`` (``out``: the network's outputs for ``x`` when already computed)."""
    out = model.raw(x) if out is None else out
    if loss == "mse":
        err = (model.decode(x, out) - y) ** 2 if model.target == "split" else (out - model.encode(x, y)) ** 2
    elif loss in ("distance", "huber"):
        d2 = ((model.decode(x, out) - y) ** 2).reshape(len(y), -1, 2).sum(2)
        dist = torch.sqrt(d2 + 1e-6)
        if loss == "huber":
            dist = torch.where(dist < huber_delta, 0.5 * dist ** 2 / huber_delta, dist - 0.5 * huber_delta)
        err = dist.repeat_interleave(2, dim=1)
    else:
        raise ValueError(f"unknown loss {loss!r}")
    if unknown_weight != 1.0 or pc3_weight != 1.0:
        err = err * slot_weights(model, x, unknown_weight, pc3_weight)
    return err.sum() if reduction == "sum" else err.mean()


def slot_weights(model: Denoiser, x: torch.Tensor, unknown_weight: float, pc3_weight: float) -> torch.Tensor:
    """(B, 22) loss weights: ``unknown_weight`` where forgotten, ``pc3_weight`` where held at
    pos_count >= 3 (the headline's slots), 1 elsewhere."""
    known = model.known_mask(x)
    w = known + (1.0 - known) * unknown_weight
    if pc3_weight != 1.0:
        pc = model.pos_count(x).repeat_interleave(2, dim=1)
        w = torch.where((known > 0) & (pc >= HEADLINE_POS_COUNT), w * pc3_weight, w)
    return w


# --- the loss estimate and the validation pass -----------------------------------------------

def eval_indices(n: int, batch_size: int, n_batches: int, seed: int) -> list[np.ndarray]:
    """The fixed batches ``estimate_loss`` uses (same every epoch)."""
    order = np.random.default_rng([seed, 10**6]).permutation(n)[: batch_size * n_batches]
    return [order[i:i + batch_size] for i in range(0, len(order), batch_size)]


@torch.no_grad()
def estimate_loss(model: Denoiser, ds: WindowDataset, batches: list[np.ndarray], device: torch.device,
                  unknown_weight: float = 1.0, **loss_opts) -> float:
    """Mean loss (``compute_loss``, with ``loss_opts``) over fixed batches."""
    model.eval()
    total, n = 0.0, 0
    for idx in batches:
        x, y = get_batch(ds, idx, device)
        total += float(compute_loss(model, x, y, unknown_weight, reduction="sum", **loss_opts))
        n += y.numel()
    model.train()
    return total / max(n, 1)


def validation_subset(n: int, limit: int, seed: int) -> np.ndarray:
    """The validation windows scored every epoch: all, or a fixed sorted sample of ``limit``."""
    if n <= limit:
        return np.arange(n)
    return np.sort(np.random.default_rng([seed, 2 * 10**6]).choice(n, limit, replace=False))


@torch.no_grad()
def validation_pass(model: Denoiser, ds: WindowDataset, idx: np.ndarray, device: torch.device,
                    unknown_weight: float = 1.0, batch_size: int = 2048, **loss_opts) -> tuple[dict, float]:
    """The quantities the model is selected on, in metres - mean error at pos_count >= 3 (held
    opponents), of the forgotten opponents, and of every held one - and the loss
    (``compute_loss``) of the windows ``idx``, from one forward pass of the network (no blend: the
    trainer fits it after training)."""
    windows = ds.windows.subset(idx)
    was_training = model.training
    model.eval()
    pred = np.empty((len(windows), windows.targets.shape[1]), dtype=np.float64)
    total = 0.0
    for i in range(0, len(idx), batch_size):
        x, y = get_batch(ds, idx[i:i + batch_size], device)
        out = model.raw(x)
        p = model.decode(x, out)
        pred[i:i + batch_size] = (model.apply_blend(x, p) if model.blended else p).cpu().numpy()
        total += float(compute_loss(model, x, y, unknown_weight, reduction="sum", out=out, **loss_opts))
    model.train(was_training)
    loss = total / max(windows.targets.size, 1)
    err = position_errors(pred, windows.targets)
    pc = windows.pos_count
    known = ~np.isnan(pc)
    ge3 = known & (np.where(known, pc, -1) >= HEADLINE_POS_COUNT)
    mean = lambda m: float(err[m].mean()) if m.any() else None  # noqa: E731
    return {"pc_ge3": mean(ge3), "forgotten": mean(~known), "known": mean(known)}, loss


def better(new: dict, best: dict | None, rel_tol: float) -> bool:
    """Model selection: a lower validation error at pos_count >= 3 (by more than ``rel_tol`` of
    it); within that tolerance, fewer metres on the forgotten opponents."""
    if best is None:
        return True
    a, b = new["pc_ge3"], best["pc_ge3"]
    if a is None or b is None:  # no slot at pos_count >= 3 in the validation games: the held ones
        a, b = new["known"], best["known"]
    if a < b * (1.0 - rel_tol):
        return True
    if a <= b * (1.0 + rel_tol) and new.get("forgotten") is not None and best.get("forgotten") is not None:
        return new["forgotten"] < best["forgotten"] and a <= b
    return False


# --- the schedule ----------------------------------------------------------------------------

def lr_at(cfg: TrainConfig, progress: float) -> float:
    """The learning rate at ``progress`` (0..1 of the epochs or the budget, whichever is further)."""
    if cfg.schedule == "constant":
        return cfg.lr
    p = min(max(progress, 0.0), 1.0)
    return cfg.lr * (0.02 + 0.98 * 0.5 * (1.0 + math.cos(math.pi * p)))


# --- what the loop carries -------------------------------------------------------------------

@dataclass
class LoopState:
    """What the loop carries from epoch to epoch; ``last.pt`` keeps it (``as_dict``) for a resume."""

    epoch: int = -1  # the last finished epoch (-1: none yet)
    step: int = 0  # optimizer steps so far, over the whole run
    best_val: float = math.inf  # the validation loss of the epoch kept
    best_metrics: dict | None = None  # its validation errors (``validation_pass``)
    best_epoch: int = -1
    bad_epochs: int = 0  # epochs since the last one kept (early stopping)
    elapsed_s: float = 0.0  # the budget spent at the end of the last epoch (``budget_clock``)
    history: list[dict] = field(default_factory=list)  # one ``history_row`` per epoch, the initial model's first
    mirror: dict | None = None  # the run's mirror pairs (``mirror_plan``), fixed once per run

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> LoopState:
        """The state a checkpoint holds (a field it lacks keeps its default)."""
        return cls(**{f.name: d[f.name] for f in dataclasses.fields(cls) if f.name in d})

    def end_epoch(self, row: dict, metrics: dict, kept: bool, elapsed_s: float) -> None:
        """Record a finished epoch: its history row, the kept model's figures, the budget spent."""
        self.history.append(row)
        if kept:
            self.best_val, self.best_metrics, self.best_epoch, self.bad_epochs = row["val_loss"], metrics, row["epoch"], 0
        else:
            self.bad_epochs += 1
        self.epoch, self.elapsed_s = row["epoch"], elapsed_s


def history_row(epoch: int, train_loss: float, val_loss: float, val_metrics: dict, *,
                samples_per_s: float | None = None, steps: int | None = None, lr: float | None = None) -> dict:
    """One row of the run's history (epoch -1: the initial model, no steps and no rate)."""
    return {"epoch": epoch, "train_loss": train_loss, "val_loss": val_loss,
            **{f"val_{k}": v for k, v in val_metrics.items()}, "samples_per_s": samples_per_s, "steps": steps, "lr": lr}


@dataclass
class TrainResult:
    run_id: str
    run_dir: Path
    best_val_loss: float
    best_epoch: int
    epochs_run: int
    history: list[dict] = field(default_factory=list)
    stopped: str = ""
    best_val_metrics: dict | None = None


# --- the run ---------------------------------------------------------------------------------

def train(cfg: TrainConfig, *, resume: bool = False, registry: Registry | None = None,
          on_epoch=None, run_info: dict | None = None) -> TrainResult:
    """Train one model on ``cfg.snapshot``; the run lands in the registry (``cfg.warehouse``).

    ``resume=True`` continues run ``cfg.run_id`` from its ``last.pt`` (the epoch after the last
    finished one, with the optimizer, the early-stopping state and the RNG states).
    ``on_epoch(record)`` is called after every epoch (``record["event"] == "epoch"``) and inside
    a long one (``"progress"``); ``run_info`` is recorded in the run's status (e.g. the flow run)."""
    threads, warning = host.claim_threads(cfg.num_threads, cfg.device, say=cfg.progress)
    wh = Warehouse.at(cfg.warehouse)  # the config names a root (None: the default one)
    snap = resolve_snapshot(cfg.snapshot, wh)
    cfg.snapshot_id = snap.snapshot_id
    cfg.snapshot = portable_snapshot(snap, wh, given=cfg.snapshot)
    registry = registry or Registry(wh)
    if resume and not cfg.run_id:
        raise ValueError("resume needs the run id (--run-id)")
    have = sorted(int(L) for L in snap.manifest.lookbacks)
    if have and cfg.lookback not in have:  # checked before a run is created
        raise UsageError(f"snapshot {snap.snapshot_id} has no windows of lookback {cfg.lookback} (it has "
                         f"{', '.join(map(str, have))})",
                         fix=f"pass --lookback {' or '.join(map(str, have))}, or build a snapshot with it: "
                             f"ss2d build-training --lookbacks {','.join(map(str, sorted({*have, cfg.lookback})))}")
    train_ds = WindowDataset.from_snapshot(snap, "train", cfg.lookback)
    val_ds = WindowDataset.from_snapshot(snap, "validation", cfg.lookback)
    if len(train_ds) == 0:
        raise UsageError(f"snapshot {snap.snapshot_id}: no training windows of lookback {cfg.lookback}",
                         fix="build a snapshot with training games")
    if len(val_ds) == 0:
        val_ds = train_ds  # tiny snapshots: selection on the training windows (stated in the metrics)
    cfg.run_id = cfg.run_id or new_run_id(cfg.model)
    run_dir = registry.run_dir(cfg.run_id)
    if resume:
        registry.set_status(cfg.run_id, "running", resumed_at=registry_now_(), **this_process(), **(run_info or {}))
    else:
        registry.create_run(cfg.run_id, stored_config(cfg), **(run_info or {}))
    try:
        result = train_loop(cfg, registry, run_dir, train_ds, val_ds, resume=resume, on_epoch=on_epoch,
                            host_info={"threads": threads, "load_warning": warning})
    except Exception as exc:
        registry.set_status(cfg.run_id, "failed", error=f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"[:300])
        raise
    except BaseException as exc:  # Ctrl-C, SIGTERM (Prefect's cancellation), SystemExit
        registry.set_status(cfg.run_id, "cancelled", error=type(exc).__name__)
        raise
    registry.set_status(cfg.run_id, "finished", stopped=result.stopped, best_epoch=result.best_epoch,
                        epochs_run=result.epochs_run)
    return result


def train_loop(cfg: TrainConfig, registry: Registry, run_dir: Path, train_ds: WindowDataset, val_ds: WindowDataset,
               *, resume: bool, on_epoch, host_info: dict) -> TrainResult:
    """The model, the optimizer and the one loop of ``train`` (its run created, its datasets
    loaded); ``host_info`` (threads, load warning) goes into the metrics."""
    device = host.pick_device(cfg.device)
    host.seed_everything(cfg.seed)
    model = make_denoiser(cfg.model, cfg.lookback, target=cfg.target, dnn_window=cfg.dnn_window,
                          residual_scale=cfg.residual_scale).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    val_idx = validation_subset(len(val_ds), cfg.val_windows, cfg.seed)
    lo = loss_options(cfg)

    state, ck = LoopState(), None
    if resume:
        ck = load_checkpoint(registry.checkpoint(cfg.run_id, "last"), device)
        model.net.load_state_dict(ck["model"])
        optimizer.load_state_dict(ck["optimizer"])
        state = LoopState.from_dict(ck["state"])
        host.restore_rng_states(ck["rng"])
    ema = WeightAverage(model, cfg.ema) if cfg.ema > 0 else None
    if ema is not None and ck is not None and ck.get("ema") is not None:
        ema.load_state_dict(ck["ema"])
    judged = model if ema is None else ema.model  # the weights validated and saved
    if state.mirror is None:  # the pairs are fixed once per run (a resume keeps them)
        state.mirror = mirror_plan(cfg, train_ds)
    plan = MirrorPlan.from_dict(state.mirror)
    if state.epoch < 0 and not resume:
        vm, vl = validation_pass(model, val_ds, val_idx, device, **lo)
        train_eval = eval_indices(len(train_ds), cfg.batch_size, cfg.eval_batches, cfg.seed)
        state.history.append(history_row(-1, estimate_loss(model, train_ds, train_eval, device, **lo), vl, vm))

    budget = host.Budget(cfg.budget_clock, cfg.max_minutes, state.elapsed_s)
    stopped = "epochs"
    steps_per_epoch = -(-len(train_ds) // cfg.batch_size)
    if cfg.max_steps_per_epoch:
        steps_per_epoch = min(steps_per_epoch, cfg.max_steps_per_epoch)
    total_steps = max(1, steps_per_epoch * cfg.epochs)
    mirror_rng = torch.Generator().manual_seed(cfg.seed + 1)
    model.train()
    for epoch in range(state.epoch + 1, cfg.epochs):
        order = epoch_order(len(train_ds), cfg.seed, epoch)
        bar = tqdm(range(steps_per_epoch), desc=f"{cfg.model} epoch {epoch}", disable=not cfg.progress, leave=False)
        t0, seen, running, loss_sum = time.perf_counter(), 0, None, 0.0
        said = t0
        hint = host.use_prefetch(cfg.prefetch, epoch, train_ds.features)
        out_of_time = False
        mirror_rng.manual_seed(cfg.seed * 100003 + epoch)  # the flips are a pure function of (seed, epoch)
        for step in bar:
            idx = order[step * cfg.batch_size:(step + 1) * cfg.batch_size]
            x, y = get_batch(train_ds, idx, device)
            if hint:
                train_ds.prefetch(order[(step + 1) * cfg.batch_size:(step + 2) * cfg.batch_size])
            if cfg.mirror:
                flip = torch.rand(len(idx), generator=mirror_rng) < 0.5
                x, y = mirror_pitch(x, y, flip.to(x.device), plan)
            lr = lr_at(cfg, max(state.step / total_steps, budget.fraction()))
            for group in optimizer.param_groups:
                group["lr"] = lr
            loss = compute_loss(model, x, y, **lo)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            if ema is not None:
                ema.update(model)
            state.step += 1
            seen += len(idx)
            lv = loss.item()
            loss_sum += lv
            running = lv if running is None else 0.95 * running + 0.05 * lv
            if step % 10 == 0:
                bar.set_postfix(loss=f"{running:.4g}", lr=f"{lr:.2g}",
                                samples_s=f"{seen / max(time.perf_counter() - t0, 1e-9):.0f}")
            if on_epoch is not None and time.perf_counter() - said >= PROGRESS_EVERY_S:
                said = time.perf_counter()
                on_epoch({"event": "progress", "run_id": cfg.run_id, "epoch": epoch, "step": step + 1,
                          "steps": steps_per_epoch, "train_loss": running, **budget.fields()})
            if budget.out():
                out_of_time = True
                break
        bar.close()
        rate = seen / max(time.perf_counter() - t0, 1e-9)
        tl = loss_sum / (step + 1)  # the mean of the epoch's steps (the weights moving, half the batch mirrored)
        vm, vl = validation_pass(judged, val_ds, val_idx, device, **lo)
        row = history_row(epoch, tl, vl, vm, samples_per_s=rate, steps=step + 1, lr=lr)
        if cfg.progress:
            tqdm.write(f"{cfg.model} epoch {epoch}: train {tl:.4f} val {vl:.4f}, validation error pc>=3 "
                       f"{_m(vm['pc_ge3'])} forgotten {_m(vm['forgotten'])} ({rate:.0f} samples/s)", file=sys.stderr)
        kept = better(vm, state.best_metrics, cfg.min_delta)
        state.end_epoch(row, vm, kept, budget.spent())
        if kept:
            save_checkpoint(run_dir / "best.pt", judged, cfg, epoch=epoch, val_loss=vl, val_metrics=vm)
        save_checkpoint(run_dir / "last.pt", model, cfg, epoch=epoch, val_loss=vl,
                        resume={"optimizer": optimizer.state_dict(), "state": state.as_dict(), "rng": host.rng_states(),
                                "ema": None if ema is None else ema.state_dict()})
        if on_epoch is not None:
            on_epoch({"event": "epoch", "run_id": cfg.run_id, "epochs": cfg.epochs, "best": kept,
                      **{k: row[k] for k in ("epoch", "train_loss", "val_loss", "val_pc_ge3", "val_forgotten",
                                             "steps", "samples_per_s")},
                      **budget.fields(state.elapsed_s)})
        if state.bad_epochs >= cfg.patience:
            stopped = "early_stopping"
            break
        if out_of_time:
            stopped = "time_budget"
            break
    if not (run_dir / "best.pt").exists():  # epochs=0: keep the initial model as "best"
        save_checkpoint(run_dir / "best.pt", model, cfg, epoch=-1, val_loss=state.history[0]["val_loss"])
        state.best_val = state.history[0]["val_loss"]
    serve = fit_served_blend(run_dir / "best.pt", model, val_ds, device) if cfg.serve == "blend" else None
    registry.write_metrics(cfg.run_id, {"training": {"history": state.history, "best_val_loss": state.best_val,
                                                     "best_val_metrics": state.best_metrics,
                                                     "best_epoch": state.best_epoch, "stopped": stopped,
                                                     "validation_is_train": val_ds is train_ds,
                                                     "n_train_windows": len(train_ds), "n_val_windows": len(val_ds),
                                                     "device": str(device), "threads": host_info["threads"],
                                                     "budget_clock": cfg.budget_clock, "elapsed_s": state.elapsed_s,
                                                     "load_warning": host_info["load_warning"], "serve": serve,
                                                     "mirror": state.mirror if cfg.mirror else None}})
    return TrainResult(cfg.run_id, run_dir, state.best_val, state.best_epoch, state.epoch + 1,
                       state.history, stopped, state.best_metrics)


# --- the records of a run -------------------------------------------------------------------

def epoch_line(rec: dict) -> str:
    """One line of an ``on_epoch`` record, as the retrain flow logs it."""
    left = rec.get("budget_left_s")
    budget = "no budget" if left is None else f"budget left {left:.0f} s ({rec.get('clock')})"
    if rec.get("event") == "progress":
        return (f"{rec['run_id']} epoch {rec['epoch']}: step {rec['step']}/{rec['steps']}, train loss "
                f"{rec['train_loss']:.4g} (running), elapsed {rec['elapsed_s']:.0f} s, {budget}")
    return (f"{rec['run_id']} epoch {rec['epoch']}/{rec['epochs']}: train loss {rec['train_loss']:.4g}, "
            f"validation loss {rec['val_loss']:.4g}, validation error pc>=3 {_m(rec['val_pc_ge3'])}"
            f"{' (best)' if rec.get('best') else ''}, elapsed {rec['elapsed_s']:.0f} s, {budget}")


def _m(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f} m"
