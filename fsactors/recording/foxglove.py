"""Convert fsactors messages to Foxglove's well-known schemas (``foxglove-sdk``'s typed messages,
protobuf-encoded), or to plain JSON.

Every converter returns :class:`~fsactors.recording.generic_json.Encoded` records ``(topic,
schema, payload)``: the MCAP topic, the schema (``foxglove.*`` protobuf schemas as the SDK
gives them, ``fsactors.<Class>`` JSON Schemas otherwise) and the encoded message.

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
quaternion (0, 0, sin ψ/2, cos ψ/2) about +z. Timestamps are the run clock's.
"""

from __future__ import annotations

import functools
import math
import threading
from typing import Any, Callable

import cv2
import foxglove.messages as fm
import numpy as np

from fsactors import messages as m
from fsactors.recording.generic_json import Encoded, SchemaDef, generic_json
from fsactors.vehicle import VehicleParams

_VEHICLE = VehicleParams()
JPEG_QUALITY = 80


@functools.lru_cache(maxsize=None)
def schema_of(cls: type) -> SchemaDef:
    """The MCAP schema of an SDK message class (``foxglove.<Name>``, protobuf)."""
    s = cls.get_schema()
    return SchemaDef(s.name, s.encoding, bytes(s.data))


def timestamp(t_s: float) -> fm.Timestamp:
    """Run-clock seconds (finite, ≥ 0) → a Foxglove timestamp."""
    if not math.isfinite(t_s) or t_s < 0:
        raise ValueError(f"timestamp must be finite and >= 0 s, got {t_s!r}")
    return fm.Timestamp(*divmod(round(t_s * 1e9), 1_000_000_000))


def yaw_quat(yaw: float) -> fm.Quaternion:
    """Rotation by ``yaw`` (rad, CCW) about +z as a quaternion."""
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _rgba(r: float, g: float, b: float, a: float = 1.0) -> fm.Color:
    return fm.Color(r=r, g=g, b=b, a=a)


_NO_TURN = yaw_quat(0.0)
_ORIGIN = fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=0.0), orientation=_NO_TURN)

# RGB per ConeColor and (base diameter, height) in metres (FS small / large cones).
CONE_RGBA = {
    m.ConeColor.BLUE: (0.1, 0.35, 1.0), m.ConeColor.YELLOW: (1.0, 0.85, 0.0),
    m.ConeColor.ORANGE: (1.0, 0.5, 0.0), m.ConeColor.LARGE_ORANGE: (1.0, 0.35, 0.0),
    m.ConeColor.UNKNOWN: (0.6, 0.6, 0.6),
}
SMALL_CONE = (0.228, 0.325)
LARGE_CONE = (0.285, 0.505)


@functools.lru_cache(maxsize=64)
def _cone_look(color: int, alpha: float) -> tuple[fm.Vector3, fm.Color, float]:
    """A cone's size, colour and centre height (m) by its class (unknown classes: grey)."""
    cc = m.ConeColor(color) if color in m.ConeColor._value2member_map_ else m.ConeColor.UNKNOWN
    d, h = LARGE_CONE if cc == m.ConeColor.LARGE_ORANGE else SMALL_CONE
    return fm.Vector3(x=d, y=d, z=h), _rgba(*CONE_RGBA[cc], alpha), h / 2


class _Recent:
    """SDK objects made from arrays, looked up by the arrays' content: a mapper sends most of
    its cones, a planner its path and the mapper its boundaries again unchanged, and comparing
    costs far less than building the objects (figures: bench/README.md). Thread-safe."""

    def __init__(self, size: int):
        self.size = size
        self._items: dict[tuple[Any, ...], Any] = {}
        self._lists: list[tuple[np.ndarray, tuple[Any, ...], Any]] = []
        self._lock = threading.Lock()

    def get_many(self, keys: list[tuple[Any, ...]], make: Callable[..., Any]) -> list[Any]:
        """The object for each hashable key, made by ``make(*key)`` where it is not kept; the
        oldest beyond ``size`` are forgotten."""
        with self._lock:
            items = self._items
            out = []
            for key in keys:
                obj = items.get(key)
                if obj is None:
                    obj = items[key] = make(*key)
                out.append(obj)
            while len(items) > self.size:
                del items[next(iter(items))]
            return out

    def get_array(self, xy: np.ndarray, key: tuple[Any, ...], make: Callable[[], Any]) -> Any:
        """The object for array ``xy`` (by content, NaN equal to NaN) and hashable ``key``."""
        xy = np.asarray(xy, np.float64)
        with self._lock:
            items = self._lists
            for k, (seen, seen_key, obj) in enumerate(items):
                if seen_key == key and seen.shape == xy.shape and np.array_equal(
                        seen, xy, equal_nan=True):
                    if k:
                        items.insert(0, items.pop(k))
                    return obj
        obj = make()
        with self._lock:
            self._lists.insert(0, (xy.copy(), key, obj))
            del self._lists[self.size:]
        return obj


_RECENT_CONES = _Recent(4096)  # one cylinder per (x, y, class, alpha)
_RECENT_CONE_LISTS = _Recent(8)  # whole lists of them by the cones
_RECENT_LINES = _Recent(8)  # whole lines by their points


def _finite_rows(xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    return xy[np.isfinite(xy).all(axis=1)]


def _cylinder(x: float, y: float, color: int, alpha: float) -> fm.CylinderPrimitive:
    size, rgba, z = _cone_look(color, alpha)
    return fm.CylinderPrimitive(pose=fm.Pose(position=fm.Vector3(x=x, y=y, z=z),
                                             orientation=_NO_TURN),
                                size=size, bottom_scale=1.0, top_scale=0.15, color=rgba)


def _cone_cylinders(xy: np.ndarray, color: np.ndarray,
                    alpha: np.ndarray | None = None) -> list[fm.CylinderPrimitive]:
    """One truncated cylinder per cone (non-finite positions skipped)."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    color = np.asarray(color).reshape(-1)
    if len(color) != len(xy):
        raise ValueError(f"{len(xy)} cone positions but {len(color)} colours")
    a = np.ones(len(xy)) if alpha is None else np.asarray(alpha, float).reshape(-1)
    ok = np.isfinite(xy).all(axis=1)
    cones = np.column_stack((xy[ok], color[ok].astype(np.int64), a[ok]))

    def make() -> list[fm.CylinderPrimitive]:
        keys = list(zip(*cones[:, :2].T.tolist(), cones[:, 2].astype(np.int64).tolist(),
                        cones[:, 3].tolist()))
        return _RECENT_CONES.get_many(keys, _cylinder)
    return _RECENT_CONE_LISTS.get_array(cones, (), make)


def _make_line(xy: np.ndarray, z: float, rgba: tuple[float, ...], closed: bool,
               thickness: float) -> fm.LinePrimitive:
    points = [fm.Point3(x=x, y=y, z=z) for x, y in _finite_rows(xy).tolist()]
    kind = fm.LinePrimitiveLineType.LineLoop if closed else fm.LinePrimitiveLineType.LineStrip
    return fm.LinePrimitive(type=kind, pose=_ORIGIN, thickness=thickness, scale_invariant=False,
                            points=points, color=_rgba(*rgba))


def _line(xy: np.ndarray, rgba: tuple[float, float, float, float], closed: bool = False,
          thickness: float = 0.08, z: float = 0.02) -> fm.LinePrimitive:
    """A line through the finite points of ``xy`` at height ``z``."""
    key = (z, rgba, bool(closed), thickness)
    return _RECENT_LINES.get_array(xy, key, functools.partial(_make_line, xy, *key))


def _scene(topic: str, stamp: float, frame: str, eid: str, **prims: Any) -> Encoded:
    """A SceneUpdate of one entity made of ``prims``."""
    entity = fm.SceneEntity(timestamp=timestamp(stamp), frame_id=frame, id=eid, **prims)
    return Encoded(topic, schema_of(fm.SceneUpdate), fm.SceneUpdate(entities=[entity]).encode())


def _car(topic: str, msg: m.VehicleState | m.VehicleTruth, eid: str,
         rgb: tuple[float, float, float], child: str) -> list[Encoded]:
    """The car as a cube centred half a wheelbase ahead of the rear axle and a heading arrow
    from the rear axle whose shaft grows with speed; its transform ``map`` → ``child``; its
    fields."""
    x, y, yaw = float(msg.x), float(msg.y), float(msg.yaw)
    half = _VEHICLE.wheelbase / 2
    turn = yaw_quat(yaw)
    cube = fm.CubePrimitive(
        pose=fm.Pose(position=fm.Vector3(x=x + half * math.cos(yaw), y=y + half * math.sin(yaw),
                                         z=0.3), orientation=turn),
        size=fm.Vector3(x=_VEHICLE.wheelbase + 0.9, y=_VEHICLE.track + 0.2, z=0.6),
        color=_rgba(*rgb, 0.6))
    arrow = fm.ArrowPrimitive(
        pose=fm.Pose(position=fm.Vector3(x=x, y=y, z=0.65), orientation=turn),
        shaft_length=0.5 + 0.2 * max(0.0, float(msg.v)), shaft_diameter=0.08, head_length=0.3,
        head_diameter=0.2, color=_rgba(*rgb))
    tf = fm.FrameTransform(timestamp=timestamp(msg.stamp), parent_frame_id="map",
                           child_frame_id=child, translation=fm.Vector3(x=x, y=y, z=0.0),
                           rotation=turn)
    return [_scene(topic, msg.stamp, "map", eid, cubes=[cube], arrows=[arrow]),
            Encoded("/tf", schema_of(fm.FrameTransform), tf.encode()),
            generic_json(topic + "/fields", msg)]


# --- converters per message type -------------------------------------------------------------


def _cone_map(topic: str, msg: m.ConeMap) -> list[Encoded]:
    vis = np.asarray(msg.visible, bool).reshape(-1)
    alpha = np.where(vis, 1.0, 0.5) if len(vis) == len(msg.xy) else None
    return [_scene(topic, msg.stamp, "map", "cone_map",
                   cylinders=_cone_cylinders(msg.xy, msg.color, alpha))]


def _cone_obs(topic: str, msg: m.ConeObservations) -> list[Encoded]:
    return [_scene(topic, msg.stamp, "base_link", "cone_observations",
                   cylinders=_cone_cylinders(msg.xy, msg.color))]


def _boundaries(topic: str, msg: m.TrackBoundaries) -> list[Encoded]:
    lines = [_line(msg.left, (0.1, 0.35, 1.0, 1.0), msg.loop_closed),
             _line(msg.right, (1.0, 0.85, 0.0, 1.0), msg.loop_closed)]
    return [_scene(topic, msg.stamp, "map", "boundaries", lines=lines)]


def _path(topic: str, msg: m.Path) -> list[Encoded]:
    rgba = (0.1, 0.9, 0.3, 1.0) if msg.mode == "global" else (0.9, 0.2, 0.9, 1.0)
    return [_scene(topic, msg.stamp, "map", f"path_{msg.mode}",
                   lines=[_line(msg.xy, rgba, msg.closed, 0.12)])]


def _state(topic: str, msg: m.VehicleState) -> list[Encoded]:
    return _car(topic, msg, "car_estimate", (0.2, 0.6, 1.0), "base_link")


def _truth(topic: str, msg: m.VehicleTruth) -> list[Encoded]:
    return _car(topic, msg, "car_truth", (0.9, 0.9, 0.9), "base_link_truth")


def _finite_or_0(x: float) -> float:
    x = float(x)
    return x if math.isfinite(x) else 0.0


def _gnss(topic: str, msg: m.GnssFix) -> list[Encoded]:
    h = float(msg.h_acc_m)
    known = math.isfinite(h) and h >= 0
    cov = [h * h, 0, 0, 0, h * h, 0, 0, 0, 4 * h * h] if known else [0.0] * 9
    kind = fm.LocationFixPositionCovarianceType
    fix = fm.LocationFix(timestamp=timestamp(msg.stamp), frame_id="gnss",
                         latitude=_finite_or_0(msg.lat_deg), longitude=_finite_or_0(msg.lon_deg),
                         altitude=_finite_or_0(msg.alt_m), position_covariance=cov,
                         position_covariance_type=kind.DiagonalKnown if known else kind.Unknown)
    return [Encoded(topic, schema_of(fm.LocationFix), fix.encode()),
            generic_json(topic + "/fields", msg)]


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
    image = fm.CompressedImage(timestamp=timestamp(msg.stamp), frame_id=msg.frame_id,
                               data=encode_jpeg(msg.left), format="jpeg")
    return [Encoded(topic, schema_of(fm.CompressedImage), image.encode())]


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
