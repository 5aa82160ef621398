"""A model's predictions of one game as an MCAP file that opens in Foxglove beside the game's archive.

One file per (model, game): ``Warehouse.predictions_file(model_id, batch_id, game_id)``. The
file holds one message per *scored cycle* (a cycle the evaluation scored: the last row of one of
its windows) on each of three channels, named after the model (``topics``; ``<model>`` is the
registry's run id, the ``model_id`` of the path; the repository's Foxglove layout template,
``LAYOUT_TEMPLATE``, writes ``MODEL_PLACEHOLDER`` there and ``layout_for`` fills it in):

``/denoised/<model>``
    ``ss2d.World`` (the archive's world schema, ``pipeline.archive.world_descriptor``): the
    model's estimate of every opponent in ``x`` and ``y``; every other value is NaN (unknown):
    the model estimates the opponents' positions only, and the archive's ``/noisy`` and
    ``/accurate`` already hold the rest of the game.
``/scene/<model>``
    ``foxglove.SceneUpdate`` (Foxglove's own descriptors, ``foxglove_schemas_protobuf``): one
    entity ``opp<u>`` per opponent on the archive's noisy pitch, drawn the way the archive's
    ``/scene`` draws it (x right, y down as rcssmonitor does, frame ``pitch``): the true
    position (a white cube), the noisy/last-seen position (an orange sphere), the model's
    estimate (a magenta sphere) and a line from the estimate to the truth coloured by the error
    (``error_color``: green at 0 m to red at ``ERROR_SCALE_M`` and beyond). A forgotten
    opponent (no noisy position) shows the estimate only. The entities live ``SCENE_LIFETIME_NS``
    so that they vanish where scoring stops (stoppages, the first rows of a sequence).
``/errors/<model>``
    ``ss2d.Errors`` as JSON (``ERRORS_SCHEMA``): per opponent the error in metres and the
    pos_count; ``mean_m``, the mean error over the ``n_scored`` opponents the message scores
    (every opponent with an estimate and a truth: all 11 for a model), a number in every message,
    which the layout's Plot panel draws (``/errors/<model>.mean_m`` beside
    ``/errors/<model>.opponents[:]{unum==5}.error_m``); and ``headline_mean_m``, the mean over
    the opponents the headline slice holds (pos_count >= the evaluation's
    ``HEADLINE_POS_COUNT``), null in a cycle where it holds none (about a fifth of the cycles),
    so it is shown in Raw Messages, not plotted.

Log time is the archive's for the same cycle (``pipeline.archive.time_base_ns`` of the game's
kick-off and first cycle, plus ``cycle * CYCLE_NS``), so the two files line up in Foxglove. A
metadata record ``ss2d.predictions`` carries the provenance (model id, snapshot id, evaluation
id, game, batch). This module lays the file out; what goes in it (the estimates and errors the
evaluation scored) comes from ``training.game_predictions``.

Examples
--------
>>> topics("r1")["scene"]
'/scene/r1'
>>> error_color(0.0)[:2], error_color(ERROR_SCALE_M)[:2]
((0.0, 1.0), (1.0, 0.0))
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline import archive, schema
from pipeline.atomic import atomic_path
from pipeline.paths import REPO_ROOT, Warehouse

N_OPP = schema.N_PLAYERS
#: channel topics of a model's file; ``{model}`` is the model id (the registry's run id)
TOPICS = {"denoised": "/denoised/{model}", "scene": "/scene/{model}", "errors": "/errors/{model}"}
ERRORS_SCHEMA_NAME = "ss2d.Errors"
#: the ``/errors/<model>`` message; a missing value (no estimate, no truth, no opponent in the
#: headline slice) is null
ERRORS_SCHEMA = {
    "title": ERRORS_SCHEMA_NAME,
    "type": "object",
    "properties": {
        "cycle": {"type": "integer"},
        "opponents": {"type": "array", "items": {
            "type": "object",
            "properties": {"unum": {"type": "integer"},
                           "error_m": {"type": ["number", "null"], "description": "estimate - truth, metres"},
                           "pos_count": {"type": ["integer", "null"],
                                         "description": "the observer's pos_count; null: forgotten"}}}},
        "mean_m": {"type": ["number", "null"],
                   "description": "mean error of the opponents with an error (n_scored); null only if none"},
        "n_scored": {"type": "integer"},
        "headline_mean_m": {"type": ["number", "null"],
                            "description": "mean error of the opponents with pos_count >= headline_pos_count"},
        "headline_n": {"type": "integer"},
        "headline_pos_count": {"type": "integer"},
    },
}
PROVENANCE_RECORD = "ss2d.predictions"
#: an error of ERROR_SCALE_M metres or more draws the estimate-to-truth line fully red
ERROR_SCALE_M = 10.0
#: scene entities expire two cycles after their message, so none outlives the scored cycles
SCENE_LIFETIME_NS = 2 * archive.CYCLE_NS
#: colours (r, g, b, a) and sizes (metres) of the scene's primitives
COLORS = {"truth": (1.0, 1.0, 1.0, 0.9), "noisy": (1.0, 0.55, 0.0, 0.8), "estimate": (1.0, 0.0, 1.0, 1.0)}
SIZES = {"truth": 0.9, "noisy": 0.9, "estimate": 1.1, "line": 0.25}
#: the Foxglove layout template shipped in the repository: ``MODEL_PLACEHOLDER`` stands for the
#: model in its topics, so it opens empty as it is; ``layout_for`` fills it in, and ``ss2d evaluate
#: --archive`` / ``ss2d predict`` write the filled-in copies (``write_layout``)
LAYOUT_TEMPLATE = REPO_ROOT / "docs" / "foxglove" / "ss2d-layout.template.json"
MODEL_PLACEHOLDER = "MODEL"


def topics(model: str) -> dict[str, str]:
    """The three topics of ``model``'s file."""
    return {k: t.format(model=model) for k, t in TOPICS.items()}


def error_color(error_m: float) -> tuple[float, float, float, float]:
    """Green (0 m) through yellow to red (``ERROR_SCALE_M`` and beyond)."""
    t = min(max(float(error_m) / ERROR_SCALE_M, 0.0), 1.0)
    return (min(1.0, 2.0 * t), min(1.0, 2.0 * (1.0 - t)), 0.0, 1.0)


@dataclass
class GamePredictions:
    """What a model made of one game, per scored cycle (``n`` cycles, increasing), in metres.

    ``estimate``, ``truth`` and ``noisy`` are ``(n, 11, 2)`` (x, y) of opponents 1..11, NaN
    where there is none (``noisy``: the last-seen position, NaN where forgotten); ``errors``
    ``(n, 11)`` the evaluation's errors; ``pos_count`` ``(n, 11)``, NaN = forgotten;
    ``headline_mean`` ``(n,)`` the mean error over the ``headline_n`` opponents with
    pos_count >= ``headline_pos_count`` (NaN where none): the evaluation's headline slice."""

    model: str
    game_id: str
    batch_id: str
    cycles: np.ndarray
    estimate: np.ndarray
    truth: np.ndarray
    noisy: np.ndarray
    errors: np.ndarray
    pos_count: np.ndarray
    headline_mean: np.ndarray
    headline_n: np.ndarray
    headline_pos_count: int
    provenance: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.cycles)
        for name, shape in (("estimate", (n, N_OPP, 2)), ("truth", (n, N_OPP, 2)), ("noisy", (n, N_OPP, 2)),
                            ("errors", (n, N_OPP)), ("pos_count", (n, N_OPP)), ("headline_mean", (n,)), ("headline_n", (n,))):
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"{self.game_id}: {name} has shape {np.shape(getattr(self, name))}, not {shape}")
        if n > 1 and not np.all(np.diff(self.cycles) > 0):
            raise ValueError(f"{self.game_id}: scored cycles must increase")


def game_time_base(wh: Warehouse, batch_id: str, game_id: str) -> int:
    """The log time of cycle 0 in the game's archive: ``archive.time_base_ns`` of the kick-off
    (the frames partition's provenance) and the first cycle of the frames, as ``write_archive``
    computes it from the same table."""
    import pyarrow.parquet as pq

    from pipeline import lake
    from pipeline.errors import UsageError

    path = wh.frames_file(batch_id, game_id)
    if not path.exists():
        raise UsageError(f"game {game_id} of batch {batch_id} is not in the warehouse {wh.root} "
                         f"(no {path.name} in its frames partition)", fix="ingest its batch first: ss2d ingest")
    cycles = pq.read_table(path, columns=["cycle"]).column("cycle")
    first = int(cycles[0].as_py()) if len(cycles) else 0
    return archive.time_base_ns(lake.read_provenance(path).get("kickoff_time") or None, first)


# ----------------------------------------------------------------------------------------
# messages


def world_messages(preds: GamePredictions) -> list[bytes]:
    """One ``ss2d.World`` per scored cycle (the archive's encoder, ``archive.world_messages``):
    the opponents' estimated x, y; NaN elsewhere."""
    opp = [schema.OBJECTS.index(f"opp{u}") for u in range(1, N_OPP + 1)]
    cube = np.full((len(preds.cycles), schema.N_OBJECTS, len(schema.FIELDS)), np.nan, dtype=np.float32)
    cube[:, opp, schema.FIELDS.index("x")] = preds.estimate[..., 0]
    cube[:, opp, schema.FIELDS.index("y")] = preds.estimate[..., 1]
    return archive.world_messages(cube, preds.cycles)


def _pose(pb, x: float, y: float):
    # the archive's /scene convention: y down, as rcssmonitor draws the pitch
    return pb["Pose"](position=pb["Vector3"](x=float(x), y=-float(y), z=0.0),
                      orientation=pb["Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))


def _color(pb, rgba) -> object:
    r, g, b, a = rgba
    return pb["Color"](r=r, g=g, b=b, a=a)


def _foxglove():
    from foxglove_schemas_protobuf import (Color_pb2, CubePrimitive_pb2, KeyValuePair_pb2, LinePrimitive_pb2,
                                           Point3_pb2, Pose_pb2, Quaternion_pb2, SceneEntity_pb2, SceneUpdate_pb2,
                                           SpherePrimitive_pb2, Vector3_pb2)

    return {"Color": Color_pb2.Color, "Cube": CubePrimitive_pb2.CubePrimitive, "KeyValue": KeyValuePair_pb2.KeyValuePair,
            "Line": LinePrimitive_pb2.LinePrimitive, "Point3": Point3_pb2.Point3, "Pose": Pose_pb2.Pose,
            "Quaternion": Quaternion_pb2.Quaternion, "Entity": SceneEntity_pb2.SceneEntity,
            "SceneUpdate": SceneUpdate_pb2.SceneUpdate, "Sphere": SpherePrimitive_pb2.SpherePrimitive,
            "Vector3": Vector3_pb2.Vector3}


def _known(v) -> bool:
    return bool(np.all(np.isfinite(v)))


def scene_message(preds: GamePredictions, i: int, time_ns: int) -> bytes:
    """The ``foxglove.SceneUpdate`` of scored cycle ``i``: one entity per opponent."""
    pb = _foxglove()
    sec, nsec = divmod(int(time_ns), 1_000_000_000)
    update = pb["SceneUpdate"]()
    for u in range(1, N_OPP + 1):
        k = u - 1
        est, truth, noisy = preds.estimate[i, k], preds.truth[i, k], preds.noisy[i, k]
        forgotten = bool(np.isnan(preds.pos_count[i, k]))
        err = float(preds.errors[i, k])
        e = update.entities.add(frame_id=archive.FRAME_ID, id=f"opp{u}", frame_locked=False)
        e.timestamp.seconds, e.timestamp.nanos = sec, nsec
        e.lifetime.FromNanoseconds(SCENE_LIFETIME_NS)
        e.metadata.append(pb["KeyValue"](key="error_m", value="" if np.isnan(err) else f"{err:.2f}"))
        e.metadata.append(pb["KeyValue"](key="pos_count", value="" if forgotten else str(int(preds.pos_count[i, k]))))
        if _known(est):
            s = SIZES["estimate"]
            e.spheres.append(pb["Sphere"](pose=_pose(pb, *est), size=pb["Vector3"](x=s, y=s, z=s),
                                          color=_color(pb, COLORS["estimate"])))
        if forgotten:
            continue  # the estimate only
        if _known(truth):
            s = SIZES["truth"]
            e.cubes.append(pb["Cube"](pose=_pose(pb, *truth), size=pb["Vector3"](x=s, y=s, z=s),
                                      color=_color(pb, COLORS["truth"])))
        if _known(noisy):
            s = SIZES["noisy"]
            e.spheres.append(pb["Sphere"](pose=_pose(pb, *noisy), size=pb["Vector3"](x=s, y=s, z=s),
                                          color=_color(pb, COLORS["noisy"])))
        if _known(est) and _known(truth) and not np.isnan(err):
            a, b = _pose(pb, *est).position, _pose(pb, *truth).position
            e.lines.append(pb["Line"](type=pb["Line"].LINE_STRIP, pose=_pose(pb, 0.0, 0.0), thickness=SIZES["line"],
                                      scale_invariant=False, points=[pb["Point3"](x=a.x, y=a.y, z=0.0),
                                                                     pb["Point3"](x=b.x, y=b.y, z=0.0)],
                                      color=_color(pb, error_color(err))))
    return update.SerializeToString()


def _num(v):
    return None if v is None or np.isnan(v) else float(v)


def errors_message(preds: GamePredictions, i: int) -> bytes:
    """The ``ss2d.Errors`` JSON of scored cycle ``i``."""
    pc, err = preds.pos_count[i], preds.errors[i]
    n_scored = int(np.count_nonzero(~np.isnan(err)))
    msg = {"cycle": int(preds.cycles[i]),
           "opponents": [{"unum": u, "error_m": _num(preds.errors[i, u - 1]),
                          "pos_count": None if np.isnan(pc[u - 1]) else int(pc[u - 1])} for u in range(1, N_OPP + 1)],
           "mean_m": _num(np.nanmean(err)) if n_scored else None,
           "n_scored": n_scored,
           "headline_mean_m": _num(preds.headline_mean[i]),
           "headline_n": int(preds.headline_n[i]),
           "headline_pos_count": int(preds.headline_pos_count)}
    return json.dumps(msg, separators=(",", ":")).encode()


def _file_descriptor_set(descriptor) -> bytes:
    """A ``FileDescriptorSet`` of a message type's file and every file it imports."""
    from google.protobuf import descriptor_pb2

    fs, seen = descriptor_pb2.FileDescriptorSet(), set()

    def add(fd) -> None:
        if fd.name in seen:
            return
        seen.add(fd.name)
        for dep in fd.dependencies:
            add(dep)
        fd.CopyToProto(fs.file.add())

    add(descriptor.file)
    return fs.SerializeToString()


# ----------------------------------------------------------------------------------------
# the file


def write_predictions(preds: GamePredictions, path: str | Path, *, time_base_ns: int) -> dict:
    """Write ``preds`` to ``path`` atomically (``mcap``'s writer, zstd chunks). Returns
    ``{"path", "bytes", "messages": {topic: n}}``."""
    from mcap.writer import CompressionType, Writer

    path = Path(path)
    names = topics(preds.model)
    times = [int(time_base_ns + int(c) * archive.CYCLE_NS) for c in preds.cycles]
    worlds = world_messages(preds)
    scene_type = _foxglove()["SceneUpdate"]
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library=f"ss2d-denoise {schema.PIPELINE_VERSION}")
        world_schema = w.register_schema(archive.WORLD_SCHEMA_NAME, "protobuf", archive.world_descriptor())
        scene_schema = w.register_schema(scene_type.DESCRIPTOR.full_name, "protobuf",
                                         _file_descriptor_set(scene_type.DESCRIPTOR))
        errors_schema = w.register_schema(ERRORS_SCHEMA_NAME, "jsonschema", json.dumps(ERRORS_SCHEMA).encode())
        meta = {"model": preds.model, "game_id": preds.game_id}
        ch = {"denoised": w.register_channel(names["denoised"], "protobuf", world_schema, {**meta, "world": "denoised"}),
              "scene": w.register_channel(names["scene"], "protobuf", scene_schema, meta),
              "errors": w.register_channel(names["errors"], "json", errors_schema,
                                           {**meta, "headline_pos_count": str(preds.headline_pos_count)})}
        for i, t in enumerate(times):
            for key, data in (("denoised", worlds[i]), ("scene", scene_message(preds, i, t)),
                              ("errors", errors_message(preds, i))):
                w.add_message(ch[key], log_time=t, data=data, publish_time=t, sequence=i)
        w.add_metadata(PROVENANCE_RECORD, {k: "" if v is None else str(v) for k, v in
                                           {"model_id": preds.model, "game_id": preds.game_id,
                                            "batch_id": preds.batch_id, "pipeline_version": schema.PIPELINE_VERSION,
                                            **preds.provenance}.items()})
        w.finish()
    return {"path": str(path), "bytes": path.stat().st_size, "messages": {t: len(times) for t in names.values()}}


def layout_for(models: str | list[str]) -> dict:
    """The repository's layout template (``LAYOUT_TEMPLATE``) with the topics of ``models``: one
    model, every ``MODEL`` topic becomes that model's; two or more (a comparison), the 3D panel
    shows each model's scene, the Plot panel draws each model's lines (labelled with the model)
    and the Raw Messages panel shows the first model's errors, with the second's as its diff topic.

    >>> lay = layout_for("r1")
    >>> sorted(layout_topics(lay))
    ['/errors/r1', '/field', '/scene', '/scene/r1']
    >>> sorted(layout_topics(layout_for(["r1", "r2"])))
    ['/errors/r1', '/errors/r2', '/field', '/scene', '/scene/r1', '/scene/r2']
    """
    models = [models] if isinstance(models, str) else list(models)
    if not models:
        raise ValueError("layout_for needs a model")
    layout = json.loads(LAYOUT_TEMPLATE.read_text())
    mark = f"/{MODEL_PLACEHOLDER}"

    def fill(text: str, model: str) -> str:
        for t in TOPICS.values():
            text = text.replace(t.format(model=MODEL_PLACEHOLDER), t.format(model=model))
        return text

    for pid, cfg in layout["configById"].items():
        if pid.startswith("3D!"):
            cfg["topics"] = {fill(t, m): v for t, v in cfg.get("topics", {}).items()
                             for m in (models if mark in t else models[:1])}
        elif pid.startswith("Plot!"):
            paths = []
            for p in cfg.get("paths", []):
                for m in (models if mark in p["value"] else models[:1]):
                    label = p.get("label", "") + (f" ({m})" if len(models) > 1 and mark in p["value"] else "")
                    paths.append({**p, "value": fill(p["value"], m), "label": label})
            cfg["paths"] = paths
        elif pid.startswith("RawMessages!"):
            cfg["topicPath"] = fill(cfg["topicPath"], models[0])
            if len(models) > 1:  # shown beside it when the panel's diff is switched on
                cfg["diffTopicPath"] = TOPICS["errors"].format(model=models[1])
    text = json.dumps(layout)
    if mark in text:  # a topic the template names in a panel this function does not fill
        raise ValueError(f"{LAYOUT_TEMPLATE.name}: {MODEL_PLACEHOLDER} left in the layout after filling it in")
    return layout


def layout_topics(layout: dict) -> set[str]:
    """The topics a Foxglove layout names, as ``tools/foxglove-check`` reads them: the 3D
    panels' topics, the Plot panels' paths and the Raw Messages panels' topic (and diff topic)
    paths, a message path being its topic up to the first ``.``."""
    out: set[str] = set()
    for pid, cfg in layout.get("configById", {}).items():
        if pid.startswith("3D!"):
            out |= set(cfg.get("topics", {}))
        elif pid.startswith("Plot!"):
            out |= {p["value"].split(".")[0] for p in cfg.get("paths", [])}
        elif pid.startswith("RawMessages!"):
            out |= {cfg[k].split(".")[0] for k in ("topicPath", "diffTopicPath") if cfg.get(k)}
    return out


def write_layout(path: str | Path, models: str | list[str]) -> Path:
    """Write ``layout_for(models)`` to ``path`` atomically (what Foxglove's *Import from file* reads)."""
    from pipeline.atomic import write_bytes_atomic

    path = Path(path)
    write_bytes_atomic(path, (json.dumps(layout_for(models), indent=2) + "\n").encode())
    return path
