"""The trainer: Adam with a cosine learning rate over the budget, a loss in metres (Huber on the
Euclidean distance by default; the distance itself or MSE per coordinate; ``pc3_weight``), an
optional EMA of the weights (validated and saved), batch 256, the pitch mirrored at random;
validation every epoch on the quantity reported (mean error at pos_count >= 3 on the validation
games, forgotten opponents second); early stopping; best
checkpoint with the full config, the snapshot id and the served blend; deterministic by seed;
resumable.

Read top to bottom (after nanoGPT): ``TrainConfig`` (in ``training.config``, without torch) -> ``get_batch`` -> ``compute_loss`` ->
``validate`` -> ``train``. The history takes nothing extra from the budget: an epoch's training
loss is the mean of its steps' losses, its validation loss and errors come from the one
validation pass that selects the model (only the initial model's training loss is estimated, over
``eval_batches`` fixed batches). With ``mirror_swap="data"`` the mirror also swaps the unums that
are each other's mirror image (``training.data.MirrorPlan``, paired once per run from the training
windows, recorded in the metrics).

A run's status lives in the registry (``training.registry``): ``running`` from the moment it is
created, then ``finished``, ``failed`` (the trainer raised) or ``cancelled`` (interrupted: Ctrl-C,
SIGTERM, a cancelled flow run); a process killed outright stays ``running`` on disk and is shown
as ``killed``. ``on_epoch``, a callable given to ``train``, receives one ``EpochLog`` record per
epoch (and a ``progress`` record at most every ``PROGRESS_EVERY_S`` seconds inside a long epoch):
the retrain flow logs them through Prefect's logger; the trainer imports no Prefect.

The budget (``max_minutes``) is wall-clock time by default, or the process's CPU time with
``budget_clock="cpu"`` (fair when other jobs share the cores). The learning rate decays over
whichever runs out first, the epochs or the budget. The CPU thread count defaults to what does
not oversubscribe the machine (``default_threads``).

Examples
--------
>>> cfg = TrainConfig(snapshot="warehouse/snapshots/s1", model="lstm7", lookback=5)   # doctest: +SKIP
>>> result = train(cfg)                                                              # doctest: +SKIP
>>> result.run_id, result.best_val_loss                                             # doctest: +SKIP
"""

from __future__ import annotations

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

from pipeline import schema
from pipeline.errors import UsageError
from pipeline.paths import Warehouse
from pipeline.snapshot import resolve_snapshot
from training.data import NO_SWAP, MirrorPlan, WindowDataset, epoch_order, mirror_pitch
from training.config import TrainConfig  # noqa: F401  (training.train.TrainConfig, as before)
from training.models import N_IN, Denoiser, make_denoiser, n_parameters
from training.registry import Registry, load_checkpoint, new_run_id, this_process
from training.registry import now as registry_now_

#: the longest wait between two ``on_epoch`` records while an epoch runs (seconds, wall clock)
PROGRESS_EVERY_S = 50.0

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
    from training.evaluate import HEADLINE_POS_COUNT

    known = model._known(x)[1]
    w = known + (1.0 - known) * unknown_weight
    if pc3_weight != 1.0:
        last = x[:, -1, :] if x.dim() == 3 else x[:, -N_IN:]
        pc = torch.round(last.index_select(1, model.pc_index) * schema.SCALE["pos_count"]).repeat_interleave(2, dim=1)
        w = torch.where((known > 0) & (pc >= HEADLINE_POS_COUNT), w * pc3_weight, w)
    return w


class WeightAverage:
    """An exponential moving average of a network's weights (``decay`` per step; buffers copied):
    ``update`` after every optimizer step; ``model`` is a ``Denoiser`` that holds the average."""

    def __init__(self, model: Denoiser, decay: float, updates: int = 0):
        import copy

        self.decay, self.updates = decay, updates
        self.model = copy.deepcopy(model)
        for p in self.model.parameters():
            p.requires_grad_(False)

    def rate(self) -> float:
        """This update's decay: ``decay``, less in the first steps ((1 + n) / (10 + n)), so that the
        average forgets the initial weights soon."""
        return min(self.decay, (1.0 + self.updates) / (10.0 + self.updates))

    @torch.no_grad()
    def update(self, model: Denoiser) -> None:
        r = self.rate()
        self.updates += 1
        for a, p in zip(self.model.net.parameters(), model.net.parameters()):
            a.lerp_(p.detach(), 1.0 - r)
        for a, b in zip(self.model.net.buffers(), model.net.buffers()):
            a.copy_(b)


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
def validate(model: Denoiser, ds: WindowDataset, idx: np.ndarray, device: torch.device) -> dict:
    """The quantities the model is selected on, in metres: mean error at pos_count >= 3 (held
    opponents), of the forgotten opponents, and of every held one."""
    return validation_pass(model, ds, idx, device)[0]


@torch.no_grad()
def validation_pass(model: Denoiser, ds: WindowDataset, idx: np.ndarray, device: torch.device,
                    unknown_weight: float = 1.0, batch_size: int = 2048, **loss_opts) -> tuple[dict, float]:
    """``validate``'s errors and the loss (``compute_loss``) of the windows ``idx``, from one
    forward pass of the network (no blend: the trainer fits it after training)."""
    from training.evaluate import HEADLINE_POS_COUNT, position_errors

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


def lr_at(cfg: TrainConfig, progress: float) -> float:
    """The learning rate at ``progress`` (0..1 of the epochs or the budget, whichever is further)."""
    if cfg.schedule == "constant":
        return cfg.lr
    p = min(max(progress, 0.0), 1.0)
    return cfg.lr * (0.02 + 0.98 * 0.5 * (1.0 + math.cos(math.pi * p)))


def default_threads() -> int:
    """Torch CPU threads that do not oversubscribe the machine: half the cores (at least 1, at
    most 4: an LSTM step on a small batch gains little beyond), fewer when the load average says
    other jobs hold the cores."""
    cores = os.cpu_count() or 1
    n = max(1, min(4, cores // 2))
    try:
        free = cores - os.getloadavg()[0]
    except OSError:
        return n
    return max(1, min(n, int(free))) if free >= 1 else 1


def check_load(threads: int) -> str | None:
    """A warning when the load average says other jobs already use the cores ``threads`` would take."""
    cores = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
    except OSError:
        return None
    if load + threads > cores + 0.5:
        return (f"load average {load:.1f} on {cores} cores: {threads} torch thread(s) will compete with other jobs "
                f"(threads spinning against each other cost far more CPU per step); consider --threads 1 or a quieter time")
    return None


def save_checkpoint(path: Path, model: Denoiser, cfg: TrainConfig, *, epoch: int, val_loss: float,
                    optimizer=None, state: dict | None = None, val_metrics: dict | None = None,
                    ema: dict | None = None) -> None:
    ck = {"model": model.net.state_dict(), "config": stored_config(cfg), "snapshot_id": cfg.snapshot_id,
          "epoch": epoch, "val_loss": val_loss, "n_parameters": n_parameters(model),
          "val_metrics": val_metrics, "blend": model.blend_weights()}
    if optimizer is not None:
        ck["optimizer"] = optimizer.state_dict()
        ck["state"] = state or {}
        ck["rng"] = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
        ck["ema"] = ema
    tmp = path.with_name(path.name + ".tmp")
    torch.save(ck, tmp)
    tmp.replace(path)


class Budget:
    """Seconds spent on ``clock`` ("wall" or "cpu": this process's CPU time), carried over a resume."""

    def __init__(self, clock: str, minutes: float | None, spent: float = 0.0):
        self._now = time.perf_counter if clock == "wall" else time.process_time
        self.seconds = 60.0 * minutes if minutes else None
        self._t0 = self._now() - spent

    def spent(self) -> float:
        return self._now() - self._t0

    def fraction(self) -> float:
        return self.spent() / self.seconds if self.seconds else 0.0

    def out(self) -> bool:
        return self.seconds is not None and self.spent() > self.seconds

    def left(self) -> float | None:
        return None if self.seconds is None else max(0.0, self.seconds - self.spent())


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


def train(cfg: TrainConfig, *, resume: bool = False, registry: Registry | None = None,
          on_epoch=None, run_info: dict | None = None) -> TrainResult:
    """Train one model on ``cfg.snapshot``; the run lands in the registry (``cfg.warehouse``).

    ``resume=True`` continues run ``cfg.run_id`` from its ``last.pt`` (the epoch after the last
    finished one, with the optimizer, the early-stopping state and the RNG states).
    ``on_epoch(record)`` is called after every epoch (``record["event"] == "epoch"``) and inside
    a long one (``"progress"``); ``run_info`` is recorded in the run's status (e.g. the flow run)."""
    threads = cfg.num_threads or default_threads()
    torch.set_num_threads(threads)
    warning = check_load(threads) if pick_device(cfg.device).type == "cpu" else None
    if warning and cfg.progress:
        print(f"warning: {warning}", file=sys.stderr)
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
        result = _train(cfg, snap, registry, run_dir, train_ds, val_ds, threads, warning, resume, on_epoch)
    except Exception as exc:
        registry.set_status(cfg.run_id, "failed", error=f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"[:300])
        raise
    except BaseException as exc:  # Ctrl-C, SIGTERM (Prefect's cancellation), SystemExit
        registry.set_status(cfg.run_id, "cancelled", error=type(exc).__name__)
        raise
    registry.set_status(cfg.run_id, "finished", stopped=result.stopped, best_epoch=result.best_epoch,
                        epochs_run=result.epochs_run)
    return result


def _train(cfg: TrainConfig, snap, registry: Registry, run_dir: Path, train_ds: WindowDataset, val_ds: WindowDataset,
           threads: int, warning: str | None, resume: bool, on_epoch) -> TrainResult:
    """The training loop of ``train`` (its run created, its datasets loaded)."""
    device = pick_device(cfg.device)
    seed_everything(cfg.seed)
    model = make_denoiser(cfg.model, cfg.lookback, target=cfg.target, dnn_window=cfg.dnn_window,
                          residual_scale=cfg.residual_scale).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    val_idx = validation_subset(len(val_ds), cfg.val_windows, cfg.seed)
    lo = loss_options(cfg)

    state = {"epoch": -1, "best_val": math.inf, "best_metrics": None, "best_epoch": -1, "bad_epochs": 0,
             "history": [], "elapsed_s": 0.0, "step": 0}
    if resume:
        ck = load_checkpoint(registry.checkpoint(cfg.run_id, "last"), device)
        model.net.load_state_dict(ck["model"])
        optimizer.load_state_dict(ck["optimizer"])
        state = {**state, **ck["state"]}
        torch.set_rng_state(ck["rng"]["torch"])
        np.random.set_state(ck["rng"]["numpy"])
        random.setstate(ck["rng"]["python"])
    ema = WeightAverage(model, cfg.ema) if cfg.ema > 0 else None
    if ema is not None and resume and ck.get("ema") is not None:
        ema.model.net.load_state_dict(ck["ema"]["weights"])
        ema.updates = int(ck["ema"]["updates"])
    judged = model if ema is None else ema.model  # the weights validated and saved
    if "mirror" not in state:  # the pairs are fixed once per run (a resume keeps them)
        state["mirror"] = mirror_plan(cfg, train_ds)
    plan = MirrorPlan.from_dict(state["mirror"])
    if state["epoch"] < 0 and not resume:
        vm, vl = validation_pass(model, val_ds, val_idx, device, **lo)
        train_eval = eval_indices(len(train_ds), cfg.batch_size, cfg.eval_batches, cfg.seed)
        state["history"].append({"epoch": -1, "train_loss": estimate_loss(model, train_ds, train_eval, device, **lo),
                                 "val_loss": vl, **{f"val_{k}": v for k, v in vm.items()}, "samples_per_s": None})

    budget = Budget(cfg.budget_clock, cfg.max_minutes, state["elapsed_s"])
    stopped = "epochs"
    steps_per_epoch = -(-len(train_ds) // cfg.batch_size)
    if cfg.max_steps_per_epoch:
        steps_per_epoch = min(steps_per_epoch, cfg.max_steps_per_epoch)
    total_steps = max(1, steps_per_epoch * cfg.epochs)
    mirror_rng = torch.Generator().manual_seed(cfg.seed + 1)
    model.train()
    for epoch in range(state["epoch"] + 1, cfg.epochs):
        order = epoch_order(len(train_ds), cfg.seed, epoch)
        bar = tqdm(range(steps_per_epoch), desc=f"{cfg.model} epoch {epoch}", disable=not cfg.progress, leave=False)
        t0, seen, running, loss_sum = time.perf_counter(), 0, None, 0.0
        said = t0
        hint = use_prefetch(cfg.prefetch, epoch, train_ds.features)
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
            lr = lr_at(cfg, max(state["step"] / total_steps, budget.fraction()))
            for group in optimizer.param_groups:
                group["lr"] = lr
            loss = compute_loss(model, x, y, **lo)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            if ema is not None:
                ema.update(model)
            state["step"] += 1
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
                          "steps": steps_per_epoch, "train_loss": running, "elapsed_s": budget.spent(),
                          "budget_s": budget.seconds, "budget_left_s": budget.left(), "clock": cfg.budget_clock})
            if budget.out():
                out_of_time = True
                break
        bar.close()
        rate = seen / max(time.perf_counter() - t0, 1e-9)
        tl = loss_sum / (step + 1)  # the mean of the epoch's steps (the weights moving, half the batch mirrored)
        vm, vl = validation_pass(judged, val_ds, val_idx, device, **lo)
        state["history"].append({"epoch": epoch, "train_loss": tl, "val_loss": vl,
                                 **{f"val_{k}": v for k, v in vm.items()}, "samples_per_s": rate,
                                 "steps": step + 1, "lr": lr})
        if cfg.progress:
            tqdm.write(f"{cfg.model} epoch {epoch}: train {tl:.4f} val {vl:.4f}, validation error pc>=3 "
                       f"{_m(vm['pc_ge3'])} forgotten {_m(vm['forgotten'])} ({rate:.0f} samples/s)", file=sys.stderr)
        is_best = better(vm, state["best_metrics"], cfg.min_delta)
        if is_best:
            state.update(best_val=vl, best_metrics=vm, best_epoch=epoch, bad_epochs=0)
            save_checkpoint(run_dir / "best.pt", judged, cfg, epoch=epoch, val_loss=vl, val_metrics=vm)
        else:
            state["bad_epochs"] += 1
        state["epoch"] = epoch
        state["elapsed_s"] = budget.spent()
        save_checkpoint(run_dir / "last.pt", model, cfg, epoch=epoch, val_loss=vl, optimizer=optimizer, state=state,
                        ema=None if ema is None else {"weights": ema.model.net.state_dict(), "updates": ema.updates})
        if on_epoch is not None:
            on_epoch({"event": "epoch", "run_id": cfg.run_id, "epoch": epoch, "epochs": cfg.epochs, "train_loss": tl,
                      "val_loss": vl, "val_pc_ge3": vm["pc_ge3"], "val_forgotten": vm["forgotten"], "best": is_best,
                      "steps": step + 1, "samples_per_s": rate, "elapsed_s": state["elapsed_s"],
                      "budget_s": budget.seconds, "budget_left_s": budget.left(), "clock": cfg.budget_clock})
        if state["bad_epochs"] >= cfg.patience:
            stopped = "early_stopping"
            break
        if out_of_time:
            stopped = "time_budget"
            break
    if not (run_dir / "best.pt").exists():  # epochs=0: keep the initial model as "best"
        save_checkpoint(run_dir / "best.pt", model, cfg, epoch=-1, val_loss=state["history"][0]["val_loss"])
        state["best_val"] = state["history"][0]["val_loss"]
    serve = fit_served_blend(run_dir / "best.pt", model, val_ds, device) if cfg.serve == "blend" else None
    registry.write_metrics(cfg.run_id, {"training": {"history": state["history"], "best_val_loss": state["best_val"],
                                                     "best_val_metrics": state["best_metrics"],
                                                     "best_epoch": state["best_epoch"], "stopped": stopped,
                                                     "validation_is_train": val_ds is train_ds,
                                                     "n_train_windows": len(train_ds), "n_val_windows": len(val_ds),
                                                     "device": str(device), "threads": threads,
                                                     "budget_clock": cfg.budget_clock, "elapsed_s": state["elapsed_s"],
                                                     "load_warning": warning, "serve": serve,
                                                     "mirror": state["mirror"] if cfg.mirror else None}})
    return TrainResult(cfg.run_id, run_dir, state["best_val"], state["best_epoch"], state["epoch"] + 1,
                       state["history"], stopped, state["best_metrics"])


def mirror_plan(cfg: TrainConfig, train_ds: WindowDataset) -> dict:
    """The run's mirror pairs (``MirrorPlan.as_dict`` with the mean y per unum they came from):
    derived from the training windows for ``mirror_swap="data"``, none for ``"none"``."""
    if not cfg.mirror or cfg.mirror_swap == "none":
        return {**NO_SWAP.as_dict(), "swap": cfg.mirror_swap if cfg.mirror else None}
    plan, mean_y = MirrorPlan.from_data(train_ds.features, train_ds.windows, seed=cfg.seed)
    return {**plan.as_dict(), "swap": "data", "mean_y_m": mean_y}


def _m(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f} m"


def fit_served_blend(best: Path, model: Denoiser, val_ds: WindowDataset, device: torch.device) -> dict:
    """Fit the per-pos_count blend of the best checkpoint on every validation window and store it
    in the checkpoint (``training.serve``); returns the fitted weights with their validation errors."""
    from training.serve import fit_blend

    ck = load_checkpoint(best, device)
    model.net.load_state_dict(ck["model"])
    model.set_blend(None)
    fit = fit_blend(model, val_ds.features, val_ds.windows, device=str(device))
    model.set_blend(fit["weights"])
    ck["blend"] = model.blend_weights()
    tmp = best.with_name(best.name + ".tmp")
    torch.save(ck, tmp)
    tmp.replace(best)
    return fit


def config_from_json(path: str | Path) -> TrainConfig:
    return TrainConfig(**json.loads(Path(path).read_text()))


def portable_snapshot(snap, wh: Warehouse, *, given: str) -> str:
    """How a run names its snapshot in what the registry stores (issue 17: nothing inside the
    warehouse absolute): its id when it is this warehouse's ``snapshots/<id>``, its path
    relative to the root when elsewhere inside it, else (a snapshot outside the warehouse)
    what the user gave."""
    inside = wh.inside(snap.path)
    if inside is None:
        return given
    return snap.snapshot_id if inside == wh.stored(wh.snapshot_dir(snap.snapshot_id)) else inside


def stored_config(cfg: TrainConfig) -> dict:
    """The config as config.json and the checkpoints hold it: without the warehouse root (the
    run lives in it; a copied or moved warehouse is its own) - ``resume_config`` puts the
    current one back."""
    return {**cfg.to_dict(), "warehouse": None}


def resume_config(path: str | Path, wh: Warehouse) -> TrainConfig:
    """The config of a run to resume (its ``config.json``), in the warehouse it is in now: the
    snapshot by its id where this warehouse holds it, a stored relative path against this root
    - never a root the run was stored under (a config written before issue 17 names one)."""
    from pipeline import paths

    cfg = config_from_json(path)
    cfg.warehouse = str(wh.root)
    if cfg.snapshot_id and paths.is_id(cfg.snapshot_id) and \
            (wh.snapshot_dir(cfg.snapshot_id) / paths.SNAPSHOT_MANIFEST).exists():
        cfg.snapshot = cfg.snapshot_id
    elif not Path(cfg.snapshot).is_absolute() and not paths.is_id(cfg.snapshot):
        cfg.snapshot = str(wh.root / cfg.snapshot)
    return cfg
