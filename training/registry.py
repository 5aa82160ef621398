"""Model registry under ``warehouse/models/``: one folder per training run, one champion.

::

    models/
      runs/<run_id>/config.json       the full training config (incl. snapshot id)
      runs/<run_id>/best.pt           best checkpoint (model state + config + snapshot id)
      runs/<run_id>/last.pt           latest state for resuming (model, optimizer, epoch, ...)
      runs/<run_id>/metrics.json      training history and evaluation summary
      runs/<run_id>/model.onnx        ONNX export (when exported)
      champion.json                   {"run_id", "promoted_at", "reason"}
      decisions.jsonl                 every promotion decision (retrain flow, manual)

Paths in these files (an ONNX export, a report) are relative to the warehouse root
(``Registry.stored``), and config.json names the snapshot by its id: a copied or moved
warehouse's registry is its own.

Examples
--------
>>> import tempfile
>>> r = Registry(tempfile.mkdtemp())
>>> r.champion() is None
True
"""

from __future__ import annotations

import datetime as dt
import json
import os
import uuid
from pathlib import Path

import torch

from pipeline.atomic import write_bytes_atomic
from pipeline.errors import UsageError
from pipeline.paths import Warehouse, check_id


class UnknownModel(UsageError, LookupError):
    """A model reference (run id, prefix, ``champion``, ``latest``) that names no run."""


def now() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


def new_run_id(model: str) -> str:
    return f"{dt.datetime.now(dt.timezone.utc):%Y%m%dT%H%M%S}-{model}-{uuid.uuid4().hex[:6]}"


def _write_json(path: Path, obj) -> None:
    write_bytes_atomic(path, (json.dumps(obj, indent=2, default=str) + "\n").encode())


class Registry:
    """The registry of one warehouse (``root`` is the warehouse root or its ``models`` dir)."""

    def __init__(self, root: str | Path | None = None, *, models_dir: str | Path | None = None):
        self.dir = Path(models_dir) if models_dir is not None else Warehouse.at(root).models
        self.runs_dir = self.dir / "runs"
        #: the warehouse the registry is in (``models/`` is a folder of its root)
        self.warehouse = Warehouse(self.dir.parent)

    def stored(self, path: str | Path) -> str:
        """How the registry writes a path into its files (metrics, decisions): relative to the
        warehouse root when inside it (issue 17: a copied or moved warehouse is its own), else
        as given (a file the user put elsewhere)."""
        inside = self.warehouse.inside(path)
        return str(path) if inside is None else inside

    def run_dir(self, run_id: str) -> Path:
        return self.runs_dir / check_id("run id", run_id)

    def create_run(self, run_id: str, config: dict) -> Path:
        d = self.run_dir(run_id)
        d.mkdir(parents=True, exist_ok=True)
        _write_json(d / "config.json", config)
        return d

    def runs(self) -> list[dict]:
        """Every run with its config and metrics (newest last)."""
        out = []
        if not self.runs_dir.exists():
            return out
        for d in sorted(self.runs_dir.iterdir()):
            if not (d / "config.json").exists():
                continue
            metrics = json.loads((d / "metrics.json").read_text()) if (d / "metrics.json").exists() else {}
            out.append({"run_id": d.name, "config": json.loads((d / "config.json").read_text()), "metrics": metrics,
                        "checkpoint": str(d / "best.pt") if (d / "best.pt").exists() else None})
        return out

    def write_metrics(self, run_id: str, metrics: dict) -> None:
        path = self.run_dir(run_id) / "metrics.json"
        old = json.loads(path.read_text()) if path.exists() else {}
        old.update(metrics)
        _write_json(path, old)

    def checkpoint(self, run_id: str, which: str = "best") -> Path:
        p = self.run_dir(run_id) / f"{which}.pt"
        if not p.exists():
            raise FileNotFoundError(f"run {run_id}: no {which} checkpoint at {p}")
        return p

    def resolve(self, ref: str) -> str:
        """A run id from ``ref``: a run id, a unique prefix, ``champion`` or ``latest``."""
        if ref == "champion":
            c = self.champion()
            if c is None:
                raise UnknownModel(f"no champion in {self.dir}", fix="promote one: ss2d models promote RUN")
            return c["run_id"]
        ids = [r["run_id"] for r in self.runs()]
        if ref == "latest":
            if not ids:
                raise UnknownModel(f"no runs in {self.dir}", fix="train one: ss2d train --snapshot ID")
            return ids[-1]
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
        ck = torch.load(self.checkpoint(run_id), map_location=map_location, weights_only=False)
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

    def promote(self, run_id: str, *, reason: str = "manual") -> dict:
        self.checkpoint(run_id)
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
