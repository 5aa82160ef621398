"""What Foxglove's 3D panel draws: ``foxglove.SceneUpdate`` messages of the two pitches.

``/scene``: per message, the noisy world's 23 spheres on the left pitch and the accurate
world's 23 on the right one (``SCENE_OFFSET_X`` metres further), y down as rcssmonitor
draws it; teammates blue, opponents red-orange, ball white; a noisy player fades with its
pos_count, an unknown one is transparent at the centre spot (every message of a game has one
size). Built with ``protowire`` a chunk of rows at a time.

``/field``: once, both pitches' lines and a label above each (lifetime 0, so it stays while
the player seeks), built with Foxglove's own message classes (one message a game).

Examples
--------
>>> m = scene_messages(np.zeros((1, 23, 8), np.float32), np.zeros((1, 23, 8), np.float32), [0])[0]
>>> from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
>>> [(e.id, len(e.spheres)) for e in SceneUpdate.FromString(m).entities]
[('noisy', 23), ('accurate', 23)]
"""

from __future__ import annotations

import math
import struct
from functools import lru_cache

import numpy as np

from pipeline import schema
from pipeline.archive import protowire as pw

FRAME_ID = "pitch"
SCENE_OFFSET_X = 2 * schema.PITCH_HALF_LENGTH + 15.0  # accurate pitch to the right of the noisy one
#: Sphere colours (r, g, b): a zero component is not written (see ``_sphere``).
COLORS = {"ball": (1.0, 1.0, 1.0), "teammate": (0.0, 0.45, 1.0), "opponent": (1.0, 0.2, 0.0)}
SIZES = {"ball": 0.5, "teammate": 1.2, "opponent": 1.2}
#: a noisy player's alpha: 1 - pos_count / FORGET_COUNT, within these bounds
ALPHA_RANGE = (0.25, 1.0)


# field numbers of foxglove.SceneUpdate and what it holds (foxglove/schemas)
_UPDATE_ENTITIES = 2
_ENTITY = {"timestamp": 1, "frame_id": 2, "id": 3, "lifetime": 4, "spheres": 9}
_STAMP = {"seconds": 1, "nanos": 2}
_SPHERE = {"pose": 1, "size": 2, "color": 3}
_POSE = {"position": 1, "orientation": 2}
_ORIENTATION_W = 4
_COLOR_ALPHA = 4


@lru_cache(maxsize=None)
def _sphere(cls: str, x: float, y: float, alpha: float) -> bytes:
    """One ``SpherePrimitive`` of an object class as the ``spheres`` field of a SceneEntity.
    x, y and alpha are always written (they vary per cycle), so that every sphere of a class
    has the same size; the zero doubles (z, the orientation's x, y, z, a colour's zero
    components) are left out, as proto3 does - every byte here is written, compressed and
    checksummed 4776 times a game."""
    r, g, b = COLORS[cls]
    s = SIZES[cls]
    position = pw.f64(1, x) + pw.f64(2, y)
    pose = pw.sub(_POSE["position"], position) + pw.sub(_POSE["orientation"], pw.f64(_ORIENTATION_W, 1.0))
    color = [part for i, v in enumerate((r, g, b)) if v for part in pw.f64(i + 1, v)] + pw.f64(_COLOR_ALPHA, alpha)
    sphere = (pw.sub(_SPHERE["pose"], pose) + pw.sub(_SPHERE["size"], pw.f64(1, s) + pw.f64(2, s) + pw.f64(3, s))
              + pw.sub(_SPHERE["color"], color))
    return b"".join(pw.sub(_ENTITY["spheres"], sphere))


_MARK = {"x": 1.0e300, "y": -1.0e300, "a": 3.0e-300}


@lru_cache(maxsize=None)
def _sphere_layout(cls: str) -> dict[str, int]:
    """Where the x, y and alpha doubles lie in a sphere record of a class."""
    rec = _sphere(cls, _MARK["x"], _MARK["y"], _MARK["a"])
    offs = {k: rec.find(struct.pack("<d", v)) for k, v in _MARK.items()}
    assert all(o > 0 for o in offs.values()) and len(_sphere(cls, 0.0, 0.0, 1.0)) == len(rec)
    return offs


def _class_runs() -> list[tuple[str, int, int]]:
    """``(class, first, end)`` of the runs of ``schema.OBJECTS`` of one class (ball,
    teammates, opponents)."""
    runs: list[tuple[str, int, int]] = []
    for i, o in enumerate(schema.OBJECTS):
        cls = schema.object_class(o)
        if runs and runs[-1][0] == cls:
            runs[-1] = (cls, runs[-1][1], i + 1)
        else:
            runs.append((cls, i, i + 1))
    return runs


def _spheres(x: np.ndarray, y: np.ndarray, alpha) -> list:
    """The 23 spheres of one world, ``(rows, 23)`` positions and alpha (a column or 1): one
    block of equal records per class."""
    blocks = []
    for cls, i0, i1 in _class_runs():
        offs = _sphere_layout(cls)
        fills = {offs["x"]: x[:, i0:i1], offs["y"]: y[:, i0:i1]}
        if not np.isscalar(alpha):
            fills[offs["a"]] = alpha[:, i0:i1]
        blocks.append(pw.Block(_sphere(cls, 0.0, 0.0, 1.0) * (i1 - i0), i1 - i0, fills))
    return blocks


def _entity_head(ident: str, sec, nsec, ls: int, ln: int) -> list:
    """Timestamp, frame id, id and a zero lifetime of a SceneEntity."""
    stamp = [pw.key(_STAMP["seconds"], pw.VARINT), pw.varint_cols(sec, ls),
             pw.key(_STAMP["nanos"], pw.VARINT), pw.varint_cols(nsec, ln)]
    return (pw.sub(_ENTITY["timestamp"], stamp)
            + [pw.key(_ENTITY["frame_id"], pw.LEN) + pw.varint(len(FRAME_ID)) + FRAME_ID.encode(),
               pw.key(_ENTITY["id"], pw.LEN) + pw.varint(len(ident)) + ident.encode(),
               pw.key(_ENTITY["lifetime"], pw.LEN) + b"\x00"])


def scene_parts(cube_n: np.ndarray, cube_a: np.ndarray, sec, nsec, ls: int, ln: int) -> list:
    """Parts of one ``foxglove.SceneUpdate`` per row (rows whose timestamps' varints take
    ``ls`` and ``ln`` bytes): the noisy world's 23 spheres, the accurate world's 23 spheres
    to the right. An unknown noisy object is drawn transparent at the centre spot, so that
    every message has the same shape; a noisy player fades with its pos_count."""
    known = ~np.isnan(cube_n[:, :, 0])
    alpha = np.clip(1.0 - np.nan_to_num(cube_n[:, :, 2].astype(np.float64), nan=0.0) / schema.FORGET_COUNT,
                    *ALPHA_RANGE)
    alpha[:, 0] = 1.0  # the ball's pos_count is not a staleness to fade with
    alpha[~known] = 0.0
    nx = np.where(known, cube_n[:, :, 0], 0.0).astype(np.float64)
    ny = -np.where(known, cube_n[:, :, 1], 0.0).astype(np.float64)  # y down, as rcssmonitor draws it
    ax = cube_a[:, :, 0].astype(np.float64) + SCENE_OFFSET_X
    ay = -cube_a[:, :, 1].astype(np.float64)
    noisy = _entity_head("noisy", sec, nsec, ls, ln) + _spheres(nx, ny, alpha)
    accurate = _entity_head("accurate", sec, nsec, ls, ln) + _spheres(ax, ay, 1.0)
    return pw.sub(_UPDATE_ENTITIES, noisy) + pw.sub(_UPDATE_ENTITIES, accurate)


def stamp_widths(times: np.ndarray) -> tuple[int, int]:
    """Bytes of the timestamp varints (seconds, nanoseconds) of a game's scene messages: the
    widest value's, every smaller value padded to it (a varint may carry continuation bytes
    of zeros: protobuf decoders read them as the same number), so that every scene message of
    the game has one size and all cycles are one array."""
    if len(times) == 0:
        return 1, 1
    sec, nsec = np.divmod(np.asarray(times, dtype=np.int64), 1_000_000_000)
    return len(pw.varint(int(sec.max()))), len(pw.varint(int(nsec.max())))


def scene_messages(cube_n: np.ndarray, cube_a: np.ndarray, times) -> list[bytes]:
    """One serialized ``foxglove.SceneUpdate`` per cycle."""
    times = np.asarray(times, dtype=np.int64)
    ls, ln = stamp_widths(times)
    sec, nsec = np.divmod(times, 1_000_000_000)
    return [bytes(r) for r in pw.pack(scene_parts(cube_n, cube_a, sec, nsec, ls, ln), len(times))]


def field_message(time_ns: int) -> bytes:
    """Both pitches: touch lines, half-way line, centre circle, goals, a label above each."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    L, W = schema.PITCH_HALF_LENGTH, schema.PITCH_HALF_WIDTH
    white = {"r": 1, "g": 1, "b": 1, "a": 1}
    identity = {"w": 1}
    lines, texts = [], []
    for dx, label in ((0.0, "noisy (observer's world model)"), (SCENE_OFFSET_X, "accurate (full state)")):
        def p(x, y):
            return {"x": x + dx, "y": y, "z": 0}
        strips = [[p(-L, -W), p(L, -W), p(L, W), p(-L, W), p(-L, -W)], [p(0, -W), p(0, W)],
                  [p(9.15 * math.cos(t), 9.15 * math.sin(t)) for t in (2 * math.pi * k / 48 for k in range(49))],
                  [p(-L, -7.01), p(-L - 2, -7.01), p(-L - 2, 7.01), p(-L, 7.01)],
                  [p(L, -7.01), p(L + 2, -7.01), p(L + 2, 7.01), p(L, 7.01)]]
        lines += [{"type": "LINE_STRIP", "pose": {"position": {}, "orientation": identity}, "thickness": 0.2,
                   "points": pts, "color": white} for pts in strips]
        texts.append({"pose": {"position": p(0, -W - 4), "orientation": identity}, "billboard": True,
                      "font_size": 3.0, "color": white, "text": label})
    sec, nsec = divmod(int(time_ns), 1_000_000_000)
    m = SceneUpdate(entities=[{"timestamp": {"seconds": sec, "nanos": nsec}, "frame_id": FRAME_ID, "id": "field",
                               "lifetime": {}, "lines": lines, "texts": texts}])
    return m.SerializeToString()
