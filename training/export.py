"""Export a registered model to ONNX, checked against the torch outputs.

The exported graph is the whole ``Denoiser`` (network + target decoding): input ``window``
(batch, L, 184) float32 scaled features, output ``positions`` (batch, 22) metres. The check runs
onnxruntime when installed, else the ONNX reference evaluator (``onnx.reference``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from pipeline.snapshot.features import UNKNOWN_X_SCALED, feature_index
from training.registry import Registry


def export_onnx(model, lookback: int, path: str | Path, *, opset: int = 18) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = model.eval().cpu()
    example = torch.zeros(2, lookback, 184)
    tmp = path.with_name(path.name + ".tmp")
    try:
        torch.onnx.export(model, (example,), str(tmp), input_names=["window"], output_names=["positions"],
                          dynamic_axes={"window": {0: "batch"}, "positions": {0: "batch"}}, opset_version=opset,
                          dynamo=False)
    except TypeError:  # an older torch without the dynamo switch
        torch.onnx.export(model, (example,), str(tmp), input_names=["window"], output_names=["positions"],
                          dynamic_axes={"window": {0: "batch"}, "positions": {0: "batch"}}, opset_version=opset)
    tmp.replace(path)
    return path


def onnx_outputs(path: str | Path, x: np.ndarray) -> tuple[np.ndarray, str]:
    """Outputs of the ONNX model on ``x`` and the name of the runtime used."""
    try:
        import onnxruntime as ort  # noqa: F401
    except ImportError:
        import onnx
        from onnx.reference import ReferenceEvaluator

        sess = ReferenceEvaluator(onnx.load(str(path)))
        return np.asarray(sess.run(None, {"window": x})[0]), "onnx.reference"
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return np.asarray(sess.run(None, {"window": x})[0]), "onnxruntime"


def check_onnx(model, path: str | Path, lookback: int, *, n: int = 8, seed: int = 0, atol: float = 1e-3) -> dict:
    """Max absolute difference (metres) between torch and ONNX on random scaled windows."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 1.0, size=(n, lookback, 184)).astype(np.float32)
    x[:, :, feature_index("opp1", "x")] = UNKNOWN_X_SCALED  # one unknown opponent: both decoding branches run
    with torch.no_grad():
        want = model.eval()(torch.from_numpy(x)).numpy()
    got, runtime = onnx_outputs(path, x)
    diff = float(np.abs(got - want).max())
    return {"max_abs_diff": diff, "ok": diff <= atol, "runtime": runtime, "n": n}


def export_registered(registry: Registry, ref: str = "champion", *, path: str | Path | None = None) -> dict:
    """Export a registered run (default: the champion) to ``<run>/model.onnx`` and check it."""
    model, cfg = registry.load(ref)
    out = Path(path) if path else registry.run_dir(cfg["run_id"]) / "model.onnx"
    export_onnx(model, int(cfg["lookback"]), out)
    check = check_onnx(model, out, int(cfg["lookback"]))
    if not check["ok"]:
        raise RuntimeError(f"ONNX export of {cfg['run_id']} differs from torch by {check['max_abs_diff']:.3g} m")
    registry.write_metrics(cfg["run_id"], {"onnx": {"path": registry.stored(out), **check}})
    return {"run_id": cfg["run_id"], "path": str(out), **check}
