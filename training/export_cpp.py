"""Export a registered model as header-only C++17 for a RoboCup agent, checked against torch.

``ss2d models export RUN --format cpp`` writes two files into ``<run>/cpp/`` (or ``--output DIR``):

- ``ss2d_denoiser.hpp``: the inference (standard library only), from ``training/cpp/ss2d_denoiser.hpp.in``
  with the schema's constants (``pipeline.schema``: feature order, scales, sentinels, the held
  test of ``pipeline.snapshot.features.held``) and the run's architecture and target coding written in;
- ``ss2d_denoiser.weights``: the weights and the served per-pos_count blend, little-endian:

  ====== ===== ============================================================
  offset bytes field
  ====== ===== ============================================================
  0      8     magic ``SS2DWTS1``
  8      4     u32 format version (``FORMAT_VERSION``)
  12     4     u32 header bytes (160)
  16     28    u32 kind (1 DNN, 2 LSTM, 3 per-opponent), flat window (1/0), lookback,
                184 inputs, network outputs (22 or 44), target (0 absolute, 1 residual,
                2 split), layers
  44     32    u32 sizes, 8 slots: the hidden sizes (per-opponent: the shared MLP's,
                then the widths of the player encoder, the context and the unum
                embedding); unused: 0
  76     4     u32 blended (1/0)
  80     8     u64 number of float32 values n
  88     64    run id, NUL-padded (the header refuses another run's weights)
  152    8     reserved (zero)
  160    4 n   float32 values: per layer the transposed weights and the biases in the order
                ``weight_order`` gives, then the 31 blend weights
  end    4     u32 CRC-32 (zlib) of every byte before it
  ====== ===== ============================================================

The check compiles a small driver (``training/cpp/check_driver.cpp``) with the machine's C++
compiler (``$CXX``, else g++, c++ or clang++), feeds it raw rows with unknowns and sequence gaps,
and compares its estimates with the torch model on the same windows (max difference under 1e-3
m). Without a compiler the files are written and the check says so. DNN and LSTM networks and
the per-opponent network (``perop``, ``training.models.PerOpponent``, the default; its weights
in the order ``weight_order`` gives) are supported; a Transformer is refused (export it with
``--format onnx``).

Over 400 lines on purpose: the weights file's layout, the header's generated constants and the
compiled check are one contract with ``training/cpp/``; each half is only right with the other.
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import tempfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pipeline import schema
from pipeline.errors import UsageError
from pipeline.paths import Warehouse
from pipeline.snapshot.features import _HELD_MARGIN, UNKNOWN_SCALED, feature_index

HERE = Path(__file__).resolve().parent / "cpp"
TEMPLATE = HERE / "ss2d_denoiser.hpp.in"
CHECK_DRIVER = HERE / "check_driver.cpp"
HEADER_NAME, WEIGHTS_NAME = "ss2d_denoiser.hpp", "ss2d_denoiser.weights"
MAGIC = b"SS2DWTS1"
FORMAT_VERSION = 1
HEADER_BYTES, MAX_LAYERS, RUN_ID_BYTES = 160, 8, 64
KINDS = {"dnn": 1, "lstm": 2, "perop": 3}
TARGET_CODES = {"absolute": 0, "residual": 1, "split": 2}
#: the architectures the C++ export carries (training.config.ARCHITECTURES kinds)
SUPPORTED_KINDS = tuple(KINDS)
CXXFLAGS = ("-O2", "-std=c++17")


@dataclass(frozen=True)
class Architecture:
    kind: str  # "dnn", "lstm" or "perop"
    flat: bool  # DNN: flat window (True) or last row; otherwise False
    hidden: tuple[int, ...]  # perop: the shared MLP's (its first layer, then the head's)
    n_out: int
    widths: tuple[int, ...] = ()  # perop: the player encoder's, the context's and the unum embedding's

    @property
    def sizes(self) -> tuple[int, ...]:
        """The file header's size slots (the hidden sizes, then the widths)."""
        return self.hidden + self.widths


def architecture(model) -> Architecture:
    """What the C++ needs to know of ``model.net``; a ``UsageError`` for a network it cannot run."""
    from training.models import DNN, LSTM, PerOpponent

    net = model.net
    if isinstance(net, DNN):
        lin = [m for m in net.net if isinstance(m, torch.nn.Linear)]
        return Architecture("dnn", net.window == "flat", tuple(m.out_features for m in lin[:-1]), lin[-1].out_features)
    if isinstance(net, LSTM):
        return Architecture("lstm", False, tuple(l.hidden_size for l in net.layers), net.head.out_features)
    if isinstance(net, PerOpponent):
        return _perop_architecture(net)
    raise UsageError(f"the C++ export runs DNN, LSTM and per-opponent networks (dnn1-dnn5, lstm6-lstm9, perop), "
                     f"not {type(net).__name__}", fix="export it with --format onnx")


def _perop_architecture(net) -> Architecture:
    """The sizes of a ``PerOpponent``; a ``UsageError`` where its layers are not the ones the
    header's ``PerOpNetwork`` computes (the check against torch would fail later, less clearly)."""
    from training.models import _F

    head = [m for m in net.head if isinstance(m, torch.nn.Linear)]
    player, context = net.player[0], net.context[0]
    own = (net.lookback * (_F + 2), net.own.out_features)
    ctx_in = net.lookback * 2 * _F + 2 + 4 * player.out_features
    expected = [
        (player.in_features, _F + 2), (type(net.player[1]), torch.nn.ReLU), (context.in_features, ctx_in),
        (type(net.context[1]), torch.nn.ReLU), ((net.own.in_features, net.own.out_features), own),
        (net.ctx_in.in_features, context.out_features + net.unum.embedding_dim), (net.ctx_in.bias, None),
        (len(net.head), 2 * len(head) - 1), (head[-1].out_features, net.k),
    ]
    if any(a != b for a, b in expected) or not all(isinstance(m, torch.nn.ReLU) for m in list(net.head)[1::2]):
        raise UsageError("this per-opponent network's layers are not the ones the C++ export carries",
                         fix="export it with --format onnx")
    return Architecture("perop", False, (net.own.out_features,) + tuple(m.out_features for m in head[:-1]),
                        head[-1].out_features * schema.N_PLAYERS,
                        (player.out_features, context.out_features, net.unum.embedding_dim))


def weight_order(model) -> list[tuple[str, np.ndarray]]:
    """(name, float32 array) in the file's order: a weight matrix transposed (inputs x outputs)."""
    arch = architecture(model)
    out = []
    if arch.kind == "dnn":
        for i, m in enumerate(x for x in model.net.net if isinstance(x, torch.nn.Linear)):
            out += [(f"dense{i}.weight_t", m.weight.T), (f"dense{i}.bias", m.bias)]
    elif arch.kind == "perop":
        net = model.net
        out += [("player.weight_t", net.player[0].weight.T), ("player.bias", net.player[0].bias),
                ("context.weight_t", net.context[0].weight.T), ("context.bias", net.context[0].bias),
                ("unum.weight", net.unum.weight),  # 11 x embed, unum 1 first
                ("own.weight_t", net.own.weight.T), ("own.bias", net.own.bias),
                ("ctx_in.weight_t", net.ctx_in.weight.T)]  # (context + embed) x hidden: the context's rows first
        for i, m in enumerate(x for x in net.head if isinstance(x, torch.nn.Linear)):
            out += [(f"head{i}.weight_t", m.weight.T), (f"head{i}.bias", m.bias)]
    else:
        for i, layer in enumerate(model.net.layers):
            out += [(f"lstm{i}.weight_ih_t", layer.weight_ih_l0.T), (f"lstm{i}.weight_hh_t", layer.weight_hh_l0.T),
                    (f"lstm{i}.bias_ih", layer.bias_ih_l0), (f"lstm{i}.bias_hh", layer.bias_hh_l0)]
        out += [("head.weight_t", model.net.head.weight.T), ("head.bias", model.net.head.bias)]
    out.append(("blend", model.blend))
    return [(n, np.ascontiguousarray(t.detach().cpu().numpy(), dtype="<f4")) for n, t in out]


def _floats(values) -> str:
    return ", ".join(f"{float(v)!r}" for v in values)


def _floats32(values) -> str:
    return ", ".join(f"{float(np.float32(v))!r}f" for v in values)


def generated_block(model, lookback: int, run_id: str, unknown: str) -> tuple[str, str]:
    """The generated parts of the header: the constants (the schema's, then the model's), and the
    network's type."""
    from training.models import OBSERVER

    arch = architecture(model)
    if len(arch.sizes) > MAX_LAYERS:
        raise UsageError(f"{len(arch.sizes)} sizes: the C++ export carries at most {MAX_LAYERS}")
    if unknown not in schema.UNKNOWN_POSITION:
        raise ValueError(f"unknown must be one of {tuple(schema.UNKNOWN_POSITION)}, got {unknown!r}")
    f = {name: i for i, name in enumerate(schema.FIELDS)}
    ux, uy = schema.UNKNOWN_POSITION[unknown]
    names = ",\n    ".join(f'"{c}"' for c in schema.FEATURE_COLUMNS)
    opp_x = [feature_index(o, "x") for o in schema.OPPONENTS]
    opp_pc = [feature_index(o, "pos_count") for o in schema.OPPONENTS]
    # the header reads object o's field f at o * kFields + f, the teammates and the opponents in
    # unum order after their first: the feature order must be that
    if [feature_index(o, x) for o in schema.OBJECTS for x in schema.FIELDS] != list(range(len(schema.FEATURE_COLUMNS))) \
            or any(schema.OBJECTS[schema.OBJECTS.index(g[0]) + k] != o for g in (schema.TEAMMATES, schema.OPPONENTS)
                   for k, o in enumerate(g)):
        raise RuntimeError("pipeline.schema.FEATURE_COLUMNS is no longer objects x fields in order: "
                           "training/cpp/ss2d_denoiser.hpp.in (make_features) must follow it")
    threshold = np.float32(UNKNOWN_SCALED["x"] + _HELD_MARGIN)
    scale = [float(v) for v in model.scale]
    rscale = [float(v) for v in model.rscale]
    sizes = ", ".join(str(h) for h in arch.hidden)
    slots = list(arch.sizes) + [0] * (MAX_LAYERS - len(arch.sizes))
    if arch.kind == "dnn":
        network = f"detail::DnnNetwork<kLookback, {'true' if arch.flat else 'false'}, kNetOutputs{', ' + sizes if sizes else ''}>"
    elif arch.kind == "perop":
        network = f"detail::PerOpNetwork<kLookback, kNetOutputs, {', '.join(map(str, arch.widths))}, {sizes}>"
    else:
        network = f"detail::LstmNetwork<kLookback, kNetOutputs, {sizes}>"
    rid = run_id.encode()[:RUN_ID_BYTES - 1].decode(errors="ignore")
    return f"""namespace schema {{
// pipeline.schema: {schema.N_OBJECTS} objects (ball, teammates 1..{schema.N_PLAYERS}, opponents 1..{schema.N_PLAYERS}) x {len(schema.FIELDS)} fields
inline constexpr int kFeatures = {len(schema.FEATURE_COLUMNS)};
inline constexpr int kObjects = {schema.N_OBJECTS};
inline constexpr int kFields = {len(schema.FIELDS)};
inline constexpr int kOpponents = {len(schema.OPPONENTS)};
// the first object of each kind (the teammates and the opponents follow in unum order)
inline constexpr int kBallObject = {schema.OBJECTS.index("ball")}, kFirstTeammate = {schema.OBJECTS.index("tm1")}, kFirstOpponent = {schema.OBJECTS.index("opp1")};
// field positions inside an object's block ({", ".join(schema.FIELDS)})
inline constexpr int kX = {f["x"]}, kY = {f["y"]}, kPosCount = {f["pos_count"]}, kVx = {f["vx"]}, kVy = {f["vy"]}, kVelCount = {f["vel_count"]}, kBody = {f["body"]}, kBodyCount = {f["body_count"]};
// pipeline.snapshot.features.make_features_matrix: value / scale per field, sentinels for unknowns (variant "{unknown}")
inline constexpr double kScale[kFields] = {{{_floats(schema.SCALE[x] for x in schema.FIELDS)}}};
inline constexpr double kUnknownX = {float(ux)!r}, kUnknownY = {float(uy)!r};
inline constexpr double kUnknownVx = {float(schema.UNKNOWN_VELOCITY[0])!r}, kUnknownVy = {float(schema.UNKNOWN_VELOCITY[1])!r};
inline constexpr double kUnknownBody = {float(schema.UNKNOWN_BODY)!r};
inline constexpr double kUnknownCount = {float(schema.UNKNOWN_COUNT)!r};
// pipeline.snapshot.features.held: a scaled x above this holds the object
inline constexpr float kHeldThreshold = {float(threshold)!r}f;
inline constexpr float kPosCountScale = {float(np.float32(schema.SCALE["pos_count"]))!r}f;
// feature positions of the opponents' x (y follows) and pos_count
inline constexpr int kOppX[kOpponents] = {{{", ".join(map(str, opp_x))}}};
inline constexpr int kOppPosCount[kOpponents] = {{{", ".join(map(str, opp_pc))}}};
// pipeline.schema.FEATURE_COLUMNS: the order of a pushed row
inline constexpr const char* kFeatureNames[kFeatures] = {{
    {names}}};
}}  // namespace schema

namespace model {{
inline constexpr char kMagic[9] = "{MAGIC.decode()}";
inline constexpr std::uint32_t kFormatVersion = {FORMAT_VERSION};
inline constexpr char kRunId[] = "{rid}";
inline constexpr std::uint32_t kKind = {KINDS[arch.kind]};  // {arch.kind}
inline constexpr std::uint32_t kFlat = {int(arch.flat)};
inline constexpr std::uint32_t kLookback = {int(lookback)};
inline constexpr std::uint32_t kNetOutputs = {arch.n_out};
inline constexpr std::uint32_t kTargetAbsolute = 0, kTargetResidual = 1, kTargetSplit = 2;
inline constexpr std::uint32_t kTarget = {TARGET_CODES[model.target]};  // {model.target}
inline constexpr int kLayers = {len(arch.hidden)};
inline constexpr int kHidden[{max(len(arch.hidden), 1)}] = {{{sizes or "0"}}};
// the weights file's size slots: the hidden sizes{", then the player encoder's, the context's and the unum embedding's widths" if arch.widths else ""}; 0 after them
inline constexpr int kSizeSlots = {MAX_LAYERS};
inline constexpr int kSizes[kSizeSlots] = {{{", ".join(str(v) for v in slots)}}};
// training.models.OBSERVER: the observer's own block (the per-opponent network's reference point)
inline constexpr int kObserverObject = {schema.OBJECTS.index(OBSERVER)};
// training.models.Denoiser: metres per unit of the absolute and the correction outputs
inline constexpr float kTargetScale[{len(scale)}] = {{{_floats32(scale)}}};
inline constexpr float kResidualScale[{len(rscale)}] = {{{_floats32(rscale)}}};
inline constexpr int kBlendSize = {len(model.blend)};  // pos_count 0..{len(model.blend) - 1}
inline constexpr bool kBlended = {"true" if model.blended else "false"};
}}  // namespace model""", f"using Network = {network};"


def weights_bytes(model, lookback: int, run_id: str) -> bytes:
    arch = architecture(model)
    values = np.concatenate([a.reshape(-1) for _, a in weight_order(model)]).astype("<f4")
    hidden = list(arch.sizes) + [0] * (MAX_LAYERS - len(arch.sizes))
    rid = run_id.encode()[:RUN_ID_BYTES - 1]
    head = (MAGIC + struct.pack("<II", FORMAT_VERSION, HEADER_BYTES)
            + struct.pack("<7I", KINDS[arch.kind], int(arch.flat), int(lookback), len(schema.FEATURE_COLUMNS),
                          arch.n_out, TARGET_CODES[model.target], len(arch.hidden))
            + struct.pack(f"<{MAX_LAYERS}I", *hidden) + struct.pack("<I", int(model.blended))
            + struct.pack("<Q", values.size) + rid.ljust(RUN_ID_BYTES, b"\0") + bytes(8))
    assert len(head) == HEADER_BYTES
    body = head + values.tobytes()
    return body + struct.pack("<I", zlib.crc32(body))


def export_cpp(model, lookback: int, out_dir: str | Path, *, run_id: str, unknown: str = "paper") -> dict:
    """Write ``ss2d_denoiser.hpp`` and ``ss2d_denoiser.weights`` of ``model`` (a ``Denoiser``, its
    blend included) into ``out_dir``; returns their paths."""
    from pipeline.atomic import write_bytes_atomic

    model = model.eval().cpu()
    constants, network = generated_block(model, lookback, run_id, unknown)
    text = TEMPLATE.read_text()
    if text.count("@@GENERATED@@") != 1 or text.count("@@NETWORK@@") != 1:
        raise RuntimeError(f"{TEMPLATE}: needs exactly one @@GENERATED@@ and one @@NETWORK@@ marker")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    header, weights = out / HEADER_NAME, out / WEIGHTS_NAME
    write_bytes_atomic(weights, weights_bytes(model, lookback, run_id))
    write_bytes_atomic(header, text.replace("@@GENERATED@@", constants).replace("@@NETWORK@@", network).encode())
    return {"header": header, "weights": weights}


# ---- the check: compile a driver, run it on raw rows, compare with torch --------------------


def find_compiler() -> str | None:
    """``$CXX`` when set (None when it names no program), else g++, c++ or clang++ on PATH."""
    cxx = os.environ.get("CXX")
    if cxx:
        return shutil.which(cxx)
    for name in ("g++", "c++", "clang++"):
        if shutil.which(name):
            return shutil.which(name)
    return None


def compile_driver(header_dir: str | Path, source: str | Path, exe: str | Path, *, compiler: str | None = None,
                   flags=CXXFLAGS) -> Path:
    cxx = compiler or find_compiler()
    if cxx is None:
        raise FileNotFoundError("no C++ compiler (set CXX, or install g++)")
    cmd = [cxx, *flags, "-I", str(header_dir), str(source), "-o", str(exe)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{r.stderr[-4000:]}")
    return Path(exe)


def run_driver(exe: str | Path, weights: str | Path, raw: np.ndarray, cycles: np.ndarray, resets: np.ndarray | None,
               workdir: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Push every raw row (n x 184, NaN = unknown) through the compiled check driver: with
    ``resets`` (bool per row) it calls reset() there, else it uses push(cycle, ...). Returns
    (ready (n,) bool, xy (n, 22) float32)."""
    workdir = Path(workdir)
    raw = np.asarray(raw, dtype="<f4")
    n = len(raw)
    rec = np.zeros(n, dtype=[("cycle", "<i4"), ("reset", "<i4"), ("row", "<f4", (raw.shape[1],))])
    rec["cycle"], rec["row"] = cycles, raw
    rec["reset"] = resets if resets is not None else 0
    rows_path, out_path = workdir / "rows.bin", workdir / "out.bin"
    rows_path.write_bytes(struct.pack("<i", n) + rec.tobytes())
    mode = "reset" if resets is not None else "cycle"
    r = subprocess.run([str(exe), str(weights), str(rows_path), str(out_path), mode], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"C++ driver failed ({r.returncode}): {r.stderr.strip()}")
    out = np.frombuffer(out_path.read_bytes(), dtype=[("ready", "<i4"), ("xy", "<f4", (2 * schema.N_PLAYERS,))])
    return out["ready"].astype(bool), out["xy"].copy()


def synthetic_rows(n: int = 64, *, seed: int = 0, gaps=(20, 41)) -> tuple[np.ndarray, np.ndarray]:
    """(raw rows n x 184 as the extractor writes them, cycles): random values in the fields'
    domains, unknown objects, velocities and bodies (NaN), never-known counts (1000), and
    sequence gaps after the rows in ``gaps``."""
    rng = np.random.default_rng(seed)
    m = np.empty((n, schema.N_OBJECTS, len(schema.FIELDS)))
    lim = {"x": 60.0, "y": 40.0, "vx": 1.5, "vy": 1.5, "body": 180.0}
    for i, f in enumerate(schema.FIELDS):
        m[:, :, i] = rng.uniform(-lim[f], lim[f], (n, schema.N_OBJECTS)) if f in lim else \
            rng.integers(0, 36, (n, schema.N_OBJECTS)).astype(float)
    m[:, :, 5][rng.random((n, schema.N_OBJECTS)) < 0.1] = schema.NEVER_KNOWN
    m[rng.random((n, schema.N_OBJECTS)) < 0.2] = np.nan
    m[:, :, 3:6][rng.random((n, schema.N_OBJECTS)) < 0.1] = np.nan
    m[:, :, 6:8][rng.random((n, schema.N_OBJECTS)) < 0.1] = np.nan
    cycles = np.arange(n) + 1
    for g in gaps:
        cycles[g:] += 5
    return m.reshape(n, -1).astype(np.float32), cycles


def reference_outputs(model, raw: np.ndarray, cycles: np.ndarray, lookback: int, *, unknown: str = "paper"):
    """(window end rows, torch positions) for the windows the training data has on these rows."""
    from pipeline.snapshot.features import make_features_matrix
    from pipeline.schema import sequence_ids
    from training.data import gather

    feats = make_features_matrix(np.asarray(raw, dtype=np.float64), unknown=unknown)
    seq = sequence_ids(cycles)
    start = np.concatenate([[0], np.flatnonzero(np.diff(seq)) + 1])
    step = np.arange(len(seq)) - start[seq]
    ends = np.flatnonzero(step >= lookback - 1)
    with torch.no_grad():
        want = model.eval()(torch.from_numpy(gather(feats, ends, lookback))).numpy() if len(ends) else \
            np.zeros((0, 2 * schema.N_PLAYERS), np.float32)
    return ends, want


def check_cpp(model, out_dir: str | Path, lookback: int, *, unknown: str = "paper", atol: float = 1e-3,
              compiler: str | None = None) -> dict:
    """Compile the exported header with a driver and compare it with torch on synthetic rows."""
    cxx = compiler or find_compiler()
    if cxx is None:
        why = f"CXX={os.environ['CXX']!r} names no program" if os.environ.get("CXX") else "no C++ compiler on PATH"
        return {"ok": None, "checked": False, "reason": f"{why} (set CXX, or install g++)"}
    out_dir = Path(out_dir)
    raw, cycles = synthetic_rows(max(64, 4 * lookback + 8), gaps=(lookback + 3, 2 * lookback + 9))
    ends, want = reference_outputs(model, raw, cycles, lookback, unknown=unknown)
    with tempfile.TemporaryDirectory(prefix="ss2d-cpp-") as tmp:
        try:
            exe = compile_driver(out_dir, CHECK_DRIVER, Path(tmp) / "check", compiler=cxx)
        except (RuntimeError, OSError) as exc:
            first = next((l.strip() for l in str(exc).splitlines()[1:] if "error" in l), str(exc).splitlines()[0])
            raise UsageError(f"{cxx} could not compile the exported header ({first[:200]}); the files are written "
                             f"in {out_dir}", fix="set CXX to a C++17 compiler (g++ 7 or later, clang++ 5 or later)") from None
        ready, xy = run_driver(exe, out_dir / WEIGHTS_NAME, raw, cycles, None, tmp)
    windows_ok = bool(np.array_equal(np.flatnonzero(ready), ends))
    diff = float(np.abs(xy[ends] - want).max()) if len(ends) else 0.0
    return {"ok": windows_ok and diff <= atol, "checked": True, "max_abs_diff": diff, "windows": int(len(ends)),
            "windows_match": windows_ok, "compiler": Path(cxx).name, "flags": " ".join(CXXFLAGS)}


def snapshot_unknown(snapshot_id: str | None, wh: Warehouse) -> tuple[str, str]:
    """(the unknown-position variant the run's snapshot was built with, where it came from)."""
    from pipeline.snapshot import resolve_snapshot

    if snapshot_id:
        try:
            snap = resolve_snapshot(snapshot_id, wh)
            return snap.manifest.parameters.get("unknown", "paper"), f"snapshot {snapshot_id}"
        except (UsageError, OSError, ValueError):
            pass
    return "paper", f"default: snapshot {snapshot_id} not found"


def export_registered_cpp(registry, ref: str = "champion", *, path: str | Path | None = None) -> dict:
    """Export a registered run (default: the champion) to ``<run>/cpp/`` and check it (its snapshot
    looked up in the registry's warehouse)."""
    model, cfg = registry.load(ref, served=True)
    architecture(model)  # a Transformer is one line, before any file is written
    out = Path(path) if path else registry.run_dir(cfg["run_id"]) / "cpp"
    unknown, source = snapshot_unknown(cfg.get("snapshot_id"), registry.warehouse)
    files = export_cpp(model, int(cfg["lookback"]), out, run_id=cfg["run_id"], unknown=unknown)
    check = check_cpp(model, out, int(cfg["lookback"]), unknown=unknown)
    if check["ok"] is False:
        raise RuntimeError(f"C++ export of {cfg['run_id']} differs from torch (max {check['max_abs_diff']:.3g} m, "
                           f"windows match: {check['windows_match']})")
    stored = {k: registry.stored(p) for k, p in files.items()}  # relative to the warehouse root when inside it
    registry.write_metrics(cfg["run_id"], {"cpp": {**stored, "unknown": unknown, **check}})
    return {"run_id": cfg["run_id"], "header": str(files["header"]), "weights": str(files["weights"]),
            "model": cfg["model"], "lookback": int(cfg["lookback"]), "blended": bool(model.blended),
            "unknown": unknown, "unknown_from": source, **check}
