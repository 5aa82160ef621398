"""What the trainer asks of the machine it runs on, kept out of the training story
(``training.train``): the device, the CPU threads that do not oversubscribe the cores (and a
warning when other jobs already hold them), the process's random states, whether read-ahead
hints are worth sending, and the time budget on the wall or the CPU clock.

Examples
--------
>>> b = Budget("cpu", None)
>>> b.out(), b.fraction(), b.left()
(False, 0.0, None)
>>> default_threads() >= 1
True
"""

from __future__ import annotations

import os
import random
import sys
import time

import numpy as np
import torch


def pick_device(name: str) -> torch.device:
    """``"auto"``: CUDA where there is one, else the CPU; any other name as torch spells it."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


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


def claim_threads(num_threads: int | None, device: str, *, say: bool) -> tuple[int, str | None]:
    """Set torch's CPU threads (``num_threads``, else ``default_threads``); returns them and the
    load warning on a CPU device (``check_load``), printed to stderr when ``say``."""
    threads = num_threads or default_threads()
    torch.set_num_threads(threads)
    warning = check_load(threads) if pick_device(device).type == "cpu" else None
    if warning and say:
        print(f"warning: {warning}", file=sys.stderr)
    return threads, warning


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def rng_states() -> dict:
    """The process's random states (torch, numpy, Python), as a checkpoint keeps them for a resume."""
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def restore_rng_states(states: dict) -> None:
    """Put back what ``rng_states`` gave."""
    torch.set_rng_state(states["torch"])
    np.random.set_state(states["numpy"])
    random.setstate(states["python"])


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


class Budget:
    """Seconds spent on ``clock`` ("wall" or "cpu": this process's CPU time), carried over a resume."""

    def __init__(self, clock: str, minutes: float | None, spent: float = 0.0):
        self.clock = clock
        self._now = time.perf_counter if clock == "wall" else time.process_time
        self.seconds = 60.0 * minutes if minutes else None
        self._t0 = self._now() - spent

    def spent(self) -> float:
        return self._now() - self._t0

    def fraction(self) -> float:
        return self.spent() / self.seconds if self.seconds else 0.0

    def out(self) -> bool:
        return self.seconds is not None and self.spent() > self.seconds

    def left(self, spent: float | None = None) -> float | None:
        """Seconds left (of ``spent``, default: now); None without a budget."""
        spent = self.spent() if spent is None else spent
        return None if self.seconds is None else max(0.0, self.seconds - spent)

    def fields(self, spent: float | None = None) -> dict:
        """The budget's part of an ``on_epoch`` record, at ``spent`` seconds (default: now)."""
        spent = self.spent() if spent is None else spent
        return {"elapsed_s": spent, "budget_s": self.seconds, "budget_left_s": self.left(spent), "clock": self.clock}
