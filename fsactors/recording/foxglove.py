"""Convert fsactors messages to Foxglove's JSON-encoded well-known schemas, or to plain JSON.

Every converter returns :class:`Encoded` records ``(topic, schema_name, schema, payload)``: the
MCAP topic, the schema name (``foxglove.*`` for the well-known ones, ``fsactors.<Class>``
otherwise), a JSON Schema (a dict; MCAP schema encoding ``jsonschema``) and the message payload
(a JSON-able dict, or its JSON bytes; MCAP message encoding ``json``), written by
:mod:`fsactors.recording.generic_json`.

Mapping (MCAP topic ``/<node>/<output>`` for fsactors topic ``<node>/<output>``):

* ConeMap, TrackBoundaries, Path, VehicleState, VehicleTruth → ``foxglove.SceneUpdate`` in the
  ``map`` frame; ConeObservations → ``foxglove.SceneUpdate`` in ``base_link``. Cones are
  coloured truncated cylinders, paths line strips, the car a cube with a heading arrow.
* VehicleState / VehicleTruth also → ``foxglove.FrameTransform`` map → ``base_link`` (estimate)
  or map → ``base_link_truth`` (ground truth) on ``/tf``, and their fields as JSON on
  ``/<topic>/fields`` so speed and yaw rate can be plotted.
* GnssFix → ``foxglove.LocationFix`` (plus JSON fields on ``/<topic>/fields``).
* StereoFrame → ``foxglove.CompressedImage`` of the left image (JPEG).
* Everything else → JSON of the dataclass with a JSON Schema derived from its type hints
  (:func:`~fsactors.recording.generic_json.generic_json`).

Frames are those of :mod:`fsactors.messages` (map = local ENU, yaw CCW from +x); a yaw ψ is the
quaternion (0, 0, sin ψ/2, cos ψ/2) about +z. Times are ``{"sec", "nsec"}`` of the run clock.
"""

from __future__ import annotations

import base64
import functools
import math
import re
import threading
from typing import Any, Callable

import cv2
import numpy as np
import orjson

from fsactors import messages as m
from fsactors.recording.generic_json import Encoded, dumps, finite, generic_json
from fsactors.vehicle import VehicleParams

_VEHICLE = VehicleParams()
JPEG_QUALITY = 80


# --- JSON Schemas of the Foxglove messages we emit (the fields we fill) -----------------------

_NUM = {"type": "number"}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                          "nsec": {"type": "integer", "minimum": 0,
                                                   "maximum": 999_999_999}}}
_DURATION = {"type": "object", "properties": {"sec": {"type": "integer"},
                                              "nsec": {"type": "integer", "minimum": 0}}}
_VEC3 = {"type": "object", "properties": {k: _NUM for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: _NUM for k in "xyzw"}}
_COLOR = {"type": "object", "properties": {k: _NUM for k in "rgba"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}
_CUBE = {"type": "object", "properties": {"pose": _POSE, "size": _VEC3, "color": _COLOR}}
_CYLINDER = {"type": "object", "properties": {"pose": _POSE, "size": _VEC3,
                                              "bottom_scale": _NUM, "top_scale": _NUM,
                                              "color": _COLOR}}
_ARROW = {"type": "object", "properties": {"pose": _POSE, "shaft_length": _NUM,
                                           "shaft_diameter": _NUM, "head_length": _NUM,
                                           "head_diameter": _NUM, "color": _COLOR}}
_LINE = {"type": "object", "properties": {
    "type": {"type": "integer", "enum": [0, 1, 2]},  # LINE_STRIP, LINE_LOOP, LINE_LIST
    "pose": _POSE, "thickness": _NUM, "scale_invariant": {"type": "boolean"},
    "points": {"type": "array", "items": _VEC3}, "color": _COLOR,
    "colors": {"type": "array", "items": _COLOR},
    "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}}}}
_KV = {"type": "object", "properties": {"key": {"type": "string"}, "value": {"type": "string"}}}
_ENTITY = {"type": "object", "properties": {
    "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
    "lifetime": _DURATION, "frame_locked": {"type": "boolean"},
    "metadata": {"type": "array", "items": _KV},
    "arrows": {"type": "array", "items": _ARROW}, "cubes": {"type": "array", "items": _CUBE},
    "cylinders": {"type": "array", "items": _CYLINDER},
    "lines": {"type": "array", "items": _LINE}}}
_DELETION = {"type": "object", "properties": {"timestamp": _TIME,
                                              "type": {"type": "integer", "enum": [0, 1]},
                                              "id": {"type": "string"}}}

SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.SceneUpdate": {
        "title": "foxglove.SceneUpdate", "type": "object",
        "properties": {"deletions": {"type": "array", "items": _DELETION},
                       "entities": {"type": "array", "items": _ENTITY}}},
    "foxglove.FrameTransform": {
        "title": "foxglove.FrameTransform", "type": "object",
        "properties": {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                       "child_frame_id": {"type": "string"}, "translation": _VEC3,
                       "rotation": _QUAT}},
    "foxglove.LocationFix": {
        "title": "foxglove.LocationFix", "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                       "latitude": _NUM, "longitude": _NUM, "altitude": _NUM,
                       "position_covariance": {"type": "array", "items": _NUM,
                                               "minItems": 9, "maxItems": 9},
                       "position_covariance_type": {"type": "integer", "enum": [0, 1, 2, 3]}}},
    "foxglove.CompressedImage": {
        "title": "foxglove.CompressedImage", "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                       "data": {"type": "string", "contentEncoding": "base64"},
                       "format": {"type": "string"}}},
}

# --- small builders --------------------------------------------------------------------------


def _sec_nsec(t_s: float) -> tuple[int, int]:
    if not math.isfinite(t_s) or t_s < 0:
        raise ValueError(f"timestamp must be finite and >= 0 s, got {t_s!r}")
    return divmod(round(t_s * 1e9), 1_000_000_000)


def ftime(t_s: float) -> dict[str, int]:
    """Run-clock seconds (finite, ≥ 0) → Foxglove ``{"sec", "nsec"}``."""
    sec, nsec = _sec_nsec(t_s)
    return {"sec": sec, "nsec": nsec}


class _Template:
    """The compact JSON of a fixed structure with its numbers filled in per message: made once
    from ``build(*numbers)`` called with sentinel numbers, then filled with orjson's text of
    each message's numbers (NaN and inf → null): the same bytes as dumping what ``build``
    returns, much cheaper than building and dumping the dicts."""

    def __init__(self, build: Callable[..., Any], n: int):
        tokens = [b"%d.5" % (9000 + 10 * k) for k in range(n)]  # prefix-free, in no constant
        text = dumps(build(*(float(t) for t in tokens)))
        found = sorted((hit.start(), tokens.index(hit.group())) for hit in re.finditer(
            rb"(?<![0-9.])(?:" + b"|".join(tokens) + rb")(?![0-9])", text))
        if {i for _, i in found} != set(range(n)):
            raise ValueError("a sentinel number is missing from the template")
        self.head, self.slots = text[:found[0][0]], []
        for k, (pos, i) in enumerate(found):
            end = found[k + 1][0] if k + 1 < len(found) else len(text)
            self.slots.append((i, text[pos + len(tokens[i]):end]))

    def fill(self, *numbers: float) -> bytes:
        text = orjson.dumps(numbers, option=orjson.OPT_SERIALIZE_NUMPY)[1:-1].split(b",")
        out = [self.head]
        for i, tail in self.slots:
            out += (text[i], tail)
        return b"".join(out)


def yaw_quat(yaw: float) -> dict[str, float]:
    """Rotation by ``yaw`` (rad, CCW) about +z as a quaternion."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def _pose(x: float, y: float, z: float = 0.0, yaw: float = 0.0) -> dict[str, Any]:
    return {"position": {"x": float(x), "y": float(y), "z": float(z)},
            "orientation": yaw_quat(float(yaw))}


def _rgba(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


# RGBA per ConeColor and (base diameter, height) in metres (FS small / large cones).
CONE_RGBA = {
    m.ConeColor.BLUE: (0.1, 0.35, 1.0), m.ConeColor.YELLOW: (1.0, 0.85, 0.0),
    m.ConeColor.ORANGE: (1.0, 0.5, 0.0), m.ConeColor.LARGE_ORANGE: (1.0, 0.35, 0.0),
    m.ConeColor.UNKNOWN: (0.6, 0.6, 0.6),
}
SMALL_CONE = (0.228, 0.325)
LARGE_CONE = (0.285, 0.505)


_ORIENTATION_0 = orjson.dumps(yaw_quat(0.0))


_CYLINDER_HEAD = b'{"pose":{"position":{"x":'


@functools.lru_cache(maxsize=64)
def _cylinder_tail(color: int, alpha: float) -> bytes:
    """The JSON of one cone's cylinder after its ``x,"y":y`` (z of the centre, orientation,
    size, colour)."""
    cc = m.ConeColor(color) if color in m.ConeColor._value2member_map_ else m.ConeColor.UNKNOWN
    d, h = LARGE_CONE if cc == m.ConeColor.LARGE_ORANGE else SMALL_CONE
    rest = {"size": {"x": d, "y": d, "z": h}, "bottom_scale": 1.0, "top_scale": 0.15,
            "color": _rgba(*CONE_RGBA[cc], alpha)}
    return (b',"z":' + orjson.dumps(h / 2) + b'},"orientation":' + _ORIENTATION_0 + b"},"
            + orjson.dumps(rest)[1:])


def _finite_rows(xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    return np.ascontiguousarray(xy[np.isfinite(xy).all(axis=1)])


def _xy_items(xy: np.ndarray) -> list[bytes]:
    """``b'x,"y":y'`` for each row of finite (N,2) ``xy`` (orjson's shortest float text)."""
    if not len(xy):
        return []
    return orjson.dumps(xy, option=orjson.OPT_SERIALIZE_NUMPY)[2:-2].replace(b",", b',"y":') \
        .split(b'],"y":[')


def _cone_cylinders(xy: np.ndarray, color: np.ndarray,
                    alpha: np.ndarray | None = None) -> orjson.Fragment:
    """The JSON of a list of cone cylinders (non-finite positions skipped)."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    color = np.asarray(color).reshape(-1)
    if len(color) != len(xy):
        raise ValueError(f"{len(xy)} cone positions but {len(color)} colours")
    a = np.ones(len(xy)) if alpha is None else np.asarray(alpha, float).reshape(-1)
    ok = np.isfinite(xy).all(axis=1)
    items = _xy_items(np.ascontiguousarray(xy[ok]))
    if not items:
        return orjson.Fragment(b"[]")
    keys = list(zip(color[ok].astype(np.int64).tolist(), a[ok].tolist()))
    tails = {k: _cylinder_tail(*k) for k in set(keys)}
    body = (b"," + _CYLINDER_HEAD).join([item + tails[k] for item, k in zip(items, keys)])
    return orjson.Fragment(b"[" + _CYLINDER_HEAD + body + b"]")


class _RecentPoints:
    """The JSON of the last ``size`` point lists made, looked up by content: a planner sends
    its path again unchanged most of the time, the mapper its boundaries, and comparing costs
    far less than converting (figures: bench/README.md). Thread-safe."""

    def __init__(self, size: int = 8):
        self.size = size
        self._items: list[tuple[np.ndarray, float, orjson.Fragment]] = []
        self._lock = threading.Lock()

    def get(self, xy: np.ndarray, z: float) -> orjson.Fragment:
        xy = np.asarray(xy, np.float64)
        with self._lock:
            items = self._items
            for k, (seen, seen_z, text) in enumerate(items):
                if seen.shape == xy.shape and seen_z == z and np.array_equal(seen, xy,
                                                                              equal_nan=True):
                    if k:
                        items.insert(0, items.pop(k))
                    return text
            text = _points_json(xy, z)
            items.insert(0, (xy.copy(), z, text))
            del items[self.size:]
            return text


def _points_json(xy: np.ndarray, z: float) -> orjson.Fragment:
    items = _xy_items(_finite_rows(xy))
    if not items:
        return orjson.Fragment(b"[]")
    sep = b',"z":' + orjson.dumps(z) + b'},{"x":'
    return orjson.Fragment(b'[{"x":' + sep.join(items) + sep[:-6] + b"]")


_RECENT_POINTS = _RecentPoints()


def _points(xy: np.ndarray, z: float = 0.02) -> orjson.Fragment:
    """The JSON of a list of points (non-finite ones skipped)."""
    return _RECENT_POINTS.get(xy, z)


def _line(xy: np.ndarray, rgba: tuple[float, float, float, float], closed: bool = False,
          thickness: float = 0.08) -> dict[str, Any]:
    """A line primitive."""
    return {"type": 1 if closed else 0, "pose": _pose(0, 0), "thickness": thickness,
            "scale_invariant": False, "points": _points(xy), "color": _rgba(*rgba)}


def _entity(stamp: float, frame: str, eid: str, **prims: Any) -> dict[str, Any]:
    return {"timestamp": ftime(stamp), "frame_id": frame, "id": eid,
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": [], **prims}


def _scene(topic: str, *entities: dict[str, Any]) -> Encoded:
    """A SceneUpdate of ``entities``."""
    name = "foxglove.SceneUpdate"
    return Encoded(topic, name, SCHEMAS[name],
                   dumps({"deletions": [], "entities": list(entities)}))


def _car_scene_dict(eid: str, rgb: tuple[float, float, float], sec: int, nsec: int,
                    cx: float, cy: float, qz: float, qw: float, x: float, y: float,
                    shaft: float) -> dict[str, Any]:
    """The car's SceneUpdate: a cube centred at (cx, cy) and a heading arrow from (x, y) whose
    shaft is ``shaft`` long, both turned by the quaternion (0, 0, qz, qw)."""
    rot = {"x": 0.0, "y": 0.0, "z": qz, "w": qw}
    cube = {"pose": {"position": {"x": cx, "y": cy, "z": 0.3}, "orientation": rot},
            "size": {"x": _VEHICLE.wheelbase + 0.9, "y": _VEHICLE.track + 0.2, "z": 0.6},
            "color": _rgba(*rgb, 0.6)}
    arrow = {"pose": {"position": {"x": x, "y": y, "z": 0.65}, "orientation": rot},
             "shaft_length": shaft, "shaft_diameter": 0.08, "head_length": 0.3,
             "head_diameter": 0.2, "color": _rgba(*rgb)}
    return {"deletions": [], "entities": [{
        "timestamp": {"sec": sec, "nsec": nsec}, "frame_id": "map", "id": eid,
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": [],
        "cubes": [cube], "arrows": [arrow]}]}


def _tf_dict(child: str, sec: int, nsec: int, x: float, y: float, qz: float,
             qw: float) -> dict[str, Any]:
    return {"timestamp": {"sec": sec, "nsec": nsec}, "parent_frame_id": "map",
            "child_frame_id": child, "translation": {"x": x, "y": y, "z": 0.0},
            "rotation": {"x": 0.0, "y": 0.0, "z": qz, "w": qw}}


@functools.lru_cache(maxsize=16)
def _car_templates(eid: str, rgb: tuple[float, float, float], child: str
                   ) -> tuple[_Template, _Template]:
    return (_Template(functools.partial(_car_scene_dict, eid, rgb), 9),
            _Template(functools.partial(_tf_dict, child), 6))


def _car(topic: str, msg: m.VehicleState | m.VehicleTruth, eid: str,
         rgb: tuple[float, float, float], child: str) -> list[Encoded]:
    """The car as a cube centred half a wheelbase ahead of the rear axle and a heading arrow
    from the rear axle whose shaft grows with speed; its transform ``map`` → ``child``; its
    fields."""
    sec, nsec = _sec_nsec(msg.stamp)
    x, y, yaw = float(msg.x), float(msg.y), float(msg.yaw)
    half = _VEHICLE.wheelbase / 2
    qz, qw = math.sin(yaw / 2), math.cos(yaw / 2)
    scene, tf = _car_templates(eid, rgb, child)
    shaft = 0.5 + 0.2 * max(0.0, float(msg.v))
    return [Encoded(topic, "foxglove.SceneUpdate", SCHEMAS["foxglove.SceneUpdate"],
                    scene.fill(sec, nsec, x + half * math.cos(yaw), y + half * math.sin(yaw),
                               qz, qw, x, y, shaft)),
            Encoded("/tf", "foxglove.FrameTransform", SCHEMAS["foxglove.FrameTransform"],
                    tf.fill(sec, nsec, x, y, qz, qw)),
            generic_json(topic + "/fields", msg)]


# --- converters per message type -------------------------------------------------------------


def _cone_map(topic: str, msg: m.ConeMap) -> list[Encoded]:
    vis = np.asarray(msg.visible, bool).reshape(-1)
    alpha = np.where(vis, 1.0, 0.5) if len(vis) == len(msg.xy) else None
    return [_scene(topic, _entity(msg.stamp, "map", "cone_map",
                                  cylinders=_cone_cylinders(msg.xy, msg.color, alpha)))]


def _cone_obs(topic: str, msg: m.ConeObservations) -> list[Encoded]:
    return [_scene(topic, _entity(msg.stamp, "base_link", "cone_observations",
                                  cylinders=_cone_cylinders(msg.xy, msg.color)))]


def _boundaries(topic: str, msg: m.TrackBoundaries) -> list[Encoded]:
    lines = [_line(msg.left, (0.1, 0.35, 1.0, 1.0), msg.loop_closed),
             _line(msg.right, (1.0, 0.85, 0.0, 1.0), msg.loop_closed)]
    return [_scene(topic, _entity(msg.stamp, "map", "boundaries", lines=lines))]


def _path(topic: str, msg: m.Path) -> list[Encoded]:
    rgba = (0.1, 0.9, 0.3, 1.0) if msg.mode == "global" else (0.9, 0.2, 0.9, 1.0)
    return [_scene(topic, _entity(msg.stamp, "map", f"path_{msg.mode}",
                                  lines=[_line(msg.xy, rgba, msg.closed, 0.12)]))]


def _state(topic: str, msg: m.VehicleState) -> list[Encoded]:
    return _car(topic, msg, "car_estimate", (0.2, 0.6, 1.0), "base_link")


def _truth(topic: str, msg: m.VehicleTruth) -> list[Encoded]:
    return _car(topic, msg, "car_truth", (0.9, 0.9, 0.9), "base_link_truth")


def _gnss(topic: str, msg: m.GnssFix) -> list[Encoded]:
    name = "foxglove.LocationFix"
    h = float(msg.h_acc_m)
    known = math.isfinite(h) and h >= 0
    cov = [h * h, 0, 0, 0, h * h, 0, 0, 0, 4 * h * h] if known else [0.0] * 9
    fix = Encoded(topic, name, SCHEMAS[name], {
        "timestamp": ftime(msg.stamp), "frame_id": "gnss",
        "latitude": finite(msg.lat_deg), "longitude": finite(msg.lon_deg),
        "altitude": finite(msg.alt_m), "position_covariance": cov,
        "position_covariance_type": 2 if known else 0})  # DIAGONAL_KNOWN | UNKNOWN
    return [fix, generic_json(topic + "/fields", msg)]


def encode_jpeg(bgr: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    """uint8 HxWx3 BGR (or HxW grey) image → JPEG bytes."""
    img = np.asarray(bgr)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or img.size == 0:
        raise ValueError(f"expected a non-empty uint8 HxW[x3] image, got {img.dtype} {img.shape}")
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("cv2.imencode failed")
    return buf.tobytes()


def _stereo(topic: str, msg: m.StereoFrame) -> list[Encoded]:
    name = "foxglove.CompressedImage"
    data = base64.b64encode(encode_jpeg(msg.left)).decode("ascii")
    return [Encoded(topic, name, SCHEMAS[name], {"timestamp": ftime(msg.stamp),
                                                 "frame_id": msg.frame_id, "data": data,
                                                 "format": "jpeg"})]


CONVERTERS: dict[type, Callable[[str, Any], list[Encoded]]] = {
    m.ConeMap: _cone_map, m.ConeObservations: _cone_obs, m.TrackBoundaries: _boundaries,
    m.Path: _path, m.VehicleState: _state, m.VehicleTruth: _truth, m.GnssFix: _gnss,
    m.StereoFrame: _stereo,
}


def mcap_topic(topic: str) -> str:
    """fsactors topic ``node/output`` → MCAP topic ``/node/output``."""
    return topic if topic.startswith("/") else "/" + topic


def to_foxglove(topic: str, msg: m.Message) -> list[Encoded]:
    """All MCAP messages recorded for ``msg`` published on fsactors ``topic``."""
    conv = CONVERTERS.get(type(msg))
    t = mcap_topic(topic)
    return conv(t, msg) if conv is not None else [generic_json(t, msg)]
