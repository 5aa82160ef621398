"""Model registry under ``warehouse/models/``: one folder per training run, one champion.

::

    models/
      runs/<run_id>/config.json       the full training config (incl. snapshot id)
      runs/<run_id>/status.json       running | finished | failed | cancelled, the process (pid, host)
      runs/<run_id>/best.pt           best checkpoint (model state + config + snapshot id; save_checkpoint)
      runs/<run_id>/last.pt           latest state for resuming (model, optimizer, epoch, ...)
      runs/<run_id>/metrics.json      training history and evaluation summary
      runs/<run_id>/model.onnx        ONNX export (when exported)
      runs/<run_id>/cpp/              C++ export (ss2d_denoiser.hpp + .weights, when exported)
      champion.json                   {"run_id", "promoted_at", "reason"}
      decisions.jsonl                 every promotion decision (retrain flow, manual)

A run's status (``run_status``): ``running`` while its trainer works (a ``running`` run whose
process is gone, SIGKILL or a crash of the machine, is shown as ``killed``), ``finished`` when it
wrote its metrics, ``failed`` when the trainer raised, ``cancelled`` when it was interrupted
(Ctrl-C, SIGTERM, a cancelled Prefect run). Only a finished run with its ``best.pt`` is a
*candidate*: ``latest`` and ``champion`` resolve to candidates only, ``promote`` takes only a
candidate, ``ss2d models list`` offers only candidates (``--all`` shows the others).

Paths in these files (an ONNX export, a report) are relative to the warehouse root
(``Registry.stored``), and config.json names the snapshot by its id: a copied or moved
warehouse's registry is its own.

Examples
--------
>>> import tempfile
>>> from pipeline.paths import Warehouse
>>> r = Registry(Warehouse(tempfile.mkdtemp()))
>>> r.champion() is None
True
"""

from __future__ import annotations

import datetime as dt
import json
import os
import socket
import uuid
from pathlib import Path

import torch

from pipeline.atomic import write_bytes_atomic
from pipeline.errors import UsageError
from pipeline.paths import Warehouse, check_id


class UnknownModel(UsageError, LookupError):
    """A model reference (run id, prefix, ``champion``, ``latest``) that names no run."""


class DamagedCheckpoint(UsageError):
    """A checkpoint file that is missing or cannot be read (truncated, not a checkpoint)."""


#: a run's statuses; ``killed`` is never written: it is a ``running`` run whose process is gone
STATUSES = ("running", "finished", "failed", "cancelled", "killed")
#: the runs that ``latest`` / ``champion`` / ``promote`` may name (with their weights)
CANDIDATE = "finished"
STATUS_FILE = "status.json"


def _process_start(pid: int) -> float | None:
    """When process ``pid`` started (seconds since the epoch), None when there is no such process."""
    try:
        import psutil
    except ImportError:  # pragma: no cover - psutil comes with distributed
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return None
        except PermissionError:
            return 0.0
        return 0.0
    try:
        return psutil.Process(pid).create_time()
    except (psutil.NoSuchProcess, psutil.ZombieProcess):
        return None
    except psutil.Error:
        return 0.0


def this_process() -> dict:
    """The fields that let another process tell whether this one is still running."""
    return {"pid": os.getpid(), "host": socket.gethostname(), "process_started": _process_start(os.getpid())}


def process_gone(rec: dict) -> bool:
    """Whether the process a status record names is gone: on this host, no process of that pid,
    or another one started since (a reused pid). A process on another host is not judged."""
    if rec.get("host") != socket.gethostname() or not rec.get("pid"):
        return False
    started = _process_start(int(rec["pid"]))
    if started is None:
        return True
    want = rec.get("process_started")
    return bool(want) and bool(started) and abs(started - float(want)) > 1.0


def _first(exc: BaseException) -> str:
    """The first sentence of an exception's message, at most 100 characters."""
    text = (str(exc).splitlines() or [""])[0].split(". ")[0]
    return text if len(text) <= 100 else text[:97] + "..."


def load_checkpoint(path: Path, map_location="cpu") -> dict:
    """A checkpoint's contents, or one line naming the file when it is missing or damaged."""
    try:
        ck = torch.load(path, map_location=map_location, weights_only=False)
    except FileNotFoundError:
        raise DamagedCheckpoint(f"no checkpoint at {path}", fix="see `ss2d models list` (train the run again)") from None
    except Exception as exc:  # torch raises OSError, RuntimeError, EOFError, UnpicklingError ... on bad bytes
        raise DamagedCheckpoint(f"damaged checkpoint {path} ({type(exc).__name__}: {_first(exc)})",
                                fix="restore the file or train the run again") from None
    if not isinstance(ck, dict) or "model" not in ck or "config" not in ck:
        raise DamagedCheckpoint(f"damaged checkpoint {path} (not a training checkpoint)",
                                fix="restore the file or train the run again")
    return ck


def save_checkpoint(path: Path, model, cfg, *, epoch: int, val_loss: float, val_metrics: dict | None = None,
                    resume: dict | None = None) -> None:
    """Write a checkpoint that ``load_checkpoint`` and ``Registry.load`` read: the weights of
    ``model`` (a ``Denoiser``) and its served blend, the stored config (``TrainConfig``, without
    the warehouse root), the snapshot id, the epoch and its validation figures; ``resume`` adds
    what ``last.pt`` needs to continue the run (``optimizer``, ``state``, ``rng``, ``ema``)."""
    from training.config import stored_config
    from training.models import n_parameters

    ck = {"model": model.net.state_dict(), "config": stored_config(cfg), "snapshot_id": cfg.snapshot_id,
          "epoch": epoch, "val_loss": val_loss, "n_parameters": n_parameters(model),
          "val_metrics": val_metrics, "blend": model.blend_weights()}
    write_checkpoint(path, {**ck, **(resume or {})})


def write_checkpoint(path: Path, ck: dict) -> None:
    """``torch.save`` under a temporary name, then renamed over ``path``: a reader sees the old
    checkpoint or the new one, never a part."""
    tmp = path.with_name(path.name + ".tmp")
    torch.save(ck, tmp)
    tmp.replace(path)


def now() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


def new_run_id(model: str) -> str:
    return f"{dt.datetime.now(dt.timezone.utc):%Y%m%dT%H%M%S}-{model}-{uuid.uuid4().hex[:6]}"


def _write_json(path: Path, obj) -> None:
    write_bytes_atomic(path, (json.dumps(obj, indent=2, default=str) + "\n").encode())


class Registry:
    """The registry of one warehouse (under its ``models/``)."""

    def __init__(self, wh: Warehouse):
        self.dir = wh.models
        self.runs_dir = self.dir / "runs"
        #: the warehouse the registry is in (``models/`` is a folder of its root)
        self.warehouse = wh

    def stored(self, path: str | Path) -> str:
        """How the registry writes a path into its files (metrics, decisions): relative to the
        warehouse root when inside it (a copied or moved warehouse is its own), else
        as given (a file the user put elsewhere)."""
        inside = self.warehouse.inside(path)
        return str(path) if inside is None else inside

    def run_dir(self, run_id: str) -> Path:
        return self.runs_dir / check_id("run id", run_id)

    def create_run(self, run_id: str, config: dict, **status) -> Path:
        d = self.run_dir(run_id)
        d.mkdir(parents=True, exist_ok=True)
        self.set_status(run_id, "running", started_at=now(), **this_process(), **status)
        _write_json(d / "config.json", config)
        return d

    def set_status(self, run_id: str, status: str, **fields) -> dict:
        """Record a run's status (``STATUSES`` but ``killed``), keeping the fields recorded before."""
        if status not in STATUSES or status == "killed":
            raise ValueError(f"a run's recorded status is one of {STATUSES[:-1]}, got {status!r}")
        path = self.run_dir(run_id) / STATUS_FILE
        rec = self._status_file(path) or {}
        rec.update(fields, status=status, updated_at=now())
        if status == "running":
            rec.pop("finished_at", None)
            rec.pop("error", None)
        else:
            rec["finished_at"] = rec["updated_at"]
        _write_json(path, rec)
        return rec

    @staticmethod
    def _status_file(path: Path) -> dict | None:
        try:
            rec = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        return rec if isinstance(rec, dict) else None

    def run_status(self, run_id: str) -> dict:
        """A run's status record with its effective ``status``: a ``running`` run whose process is
        gone is ``killed``. A run of an older version (no status file) is ``finished`` when it wrote
        its training metrics and its best checkpoint, else ``killed``."""
        d = self.run_dir(run_id)
        rec = self._status_file(d / STATUS_FILE)
        if rec is None:
            metrics = self._metrics(d)
            done = "training" in metrics and (d / "best.pt").exists()
            return {"status": "finished" if done else "killed", "recorded": None}
        rec = {**rec, "recorded": rec.get("status")}
        if rec.get("status") == "running" and process_gone(rec):
            rec["status"] = "killed"
        return rec

    @staticmethod
    def _metrics(d: Path) -> dict:
        try:
            return json.loads((d / "metrics.json").read_text()) if (d / "metrics.json").exists() else {}
        except ValueError:
            return {}

    def runs(self, *, candidates_only: bool = False) -> list[dict]:
        """Every run with its config, metrics and status (newest last); ``candidate``: finished with
        its best checkpoint (the runs ``latest``, ``champion`` and ``promote`` may name)."""
        out = []
        if not self.runs_dir.exists():
            return out
        for d in sorted(self.runs_dir.iterdir()):
            if not (d / "config.json").exists():
                continue
            try:
                config = json.loads((d / "config.json").read_text())
            except ValueError:
                continue
            status = self.run_status(d.name)
            best = d / "best.pt"
            r = {"run_id": d.name, "config": config, "metrics": self._metrics(d),
                 "checkpoint": str(best) if best.exists() else None, "status": status["status"],
                 "error": status.get("error"),
                 "candidate": status["status"] == CANDIDATE and best.exists()}
            if r["candidate"] or not candidates_only:
                out.append(r)
        return out

    def write_metrics(self, run_id: str, metrics: dict) -> None:
        path = self.run_dir(run_id) / "metrics.json"
        old = json.loads(path.read_text()) if path.exists() else {}
        old.update(metrics)
        _write_json(path, old)

    def checkpoint(self, run_id: str, which: str = "best") -> Path:
        p = self.run_dir(run_id) / f"{which}.pt"
        if not p.exists():
            st = self.run_status(run_id)["status"] if self.run_dir(run_id).exists() else "unknown"
            raise DamagedCheckpoint(f"run {run_id} ({st}): no {which} checkpoint at {p}",
                                    fix="see `ss2d models list` (train the run again)")
        return p

    def resolve(self, ref: str) -> str:
        """A run id from ``ref``: a run id, a unique prefix, ``champion`` or ``latest``."""
        if ref == "champion":
            c = self.champion()
            if c is None:
                raise UnknownModel(f"no champion in {self.dir}", fix="promote one: ss2d models promote RUN")
            self._candidate(c["run_id"], "the champion")
            return c["run_id"]
        runs = self.runs()
        ids = [r["run_id"] for r in runs]
        if ref == "latest":
            done = [r["run_id"] for r in runs if r["candidate"]]
            if not done:
                raise UnknownModel(f"no finished run with weights in {self.dir}"
                                   + (f" ({len(ids)} not finished)" if ids else ""),
                                   fix="train one: ss2d train --snapshot ID")
            return done[-1]
        if ref in ids:
            return ref
        hits = [i for i in ids if i.startswith(ref)]
        if len(hits) == 1:
            return hits[0]
        raise UnknownModel(f"model {ref!r}: {'ambiguous' if hits else 'not found'} in {self.runs_dir}",
                           fix="see `ss2d models list`")

    def load(self, ref: str, *, map_location: str = "cpu", served: bool = True):
        """(Denoiser in eval mode, config dict) of a run's best checkpoint; ``served=True`` applies the
        checkpoint's per-pos_count blend (``training.serve``) where it has one, ``False`` gives the
        bare network."""
        from training.models import make_denoiser

        run_id = self.resolve(ref)
        ck = load_checkpoint(self.checkpoint(run_id), map_location)
        cfg = ck["config"]
        model = make_denoiser(cfg["model"], cfg["lookback"], target=cfg["target"], dnn_window=cfg.get("dnn_window", "flat"),
                              residual_scale=cfg.get("residual_scale"), blend=ck.get("blend") if served else None)
        model.net.load_state_dict(ck["model"])
        model.eval()
        return model, {**cfg, "run_id": run_id, "snapshot_id": ck.get("snapshot_id"), "epoch": ck.get("epoch")}

    # champion -------------------------------------------------------------------------
    def champion(self) -> dict | None:
        p = self.dir / "champion.json"
        return json.loads(p.read_text()) if p.exists() else None

    def _candidate(self, run_id: str, what: str) -> None:
        """A ``UsageError`` unless run ``run_id`` is finished with its best checkpoint."""
        if not self.run_dir(run_id).exists():
            raise UnknownModel(f"{what} {run_id} is not in {self.runs_dir}", fix="see `ss2d models list`")
        st = self.run_status(run_id)
        if st["status"] != CANDIDATE:
            raise UnknownModel(f"{what} {run_id} is {st['status']}, not finished"
                               + (f" ({st['error']})" if st.get("error") else ""), fix="see `ss2d models list`")
        self.checkpoint(run_id)

    def promote(self, run_id: str, *, reason: str = "manual") -> dict:
        self._candidate(run_id, "run")
        rec = {"run_id": run_id, "promoted_at": now(), "reason": reason}
        self.dir.mkdir(parents=True, exist_ok=True)
        _write_json(self.dir / "champion.json", rec)
        return rec

    def record_decision(self, decision: dict) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        line = json.dumps({"at": now(), **decision}, default=str) + "\n"
        fd = os.open(self.dir / "decisions.jsonl", os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        try:
            os.write(fd, line.encode())
            os.fsync(fd)
        finally:
            os.close(fd)

    def decisions(self) -> list[dict]:
        p = self.dir / "decisions.jsonl"
        return [json.loads(l) for l in p.read_text().splitlines() if l.strip()] if p.exists() else []
