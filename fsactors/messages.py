"""The typed messages exchanged between nodes: the only vocabulary of the dataflow.

Conventions for every message:

* ``stamp``: seconds on the run's clock (simulated time in lockstep, monotonic time since the
  run started in wall mode) at which the content is valid.
* ``trace``: the sensor samples the message descends from, as ``((sensor, stamp), ...)``, the
  newest sample of each sensor. A node that derives a message from inputs passes
  ``merge_traces(*inputs)``; the end-to-end latency of a path is ``now - stamp of its sensor``.
  (Newest, not oldest: around a feedback loop such as controller → EKF → controller the oldest
  stamp would never advance.)
* SI units, angles in radians unless the field name says ``_deg``.
* Frames: ``map`` is a local ENU plane (x east, y north, metres) fixed at the first GNSS fix;
  yaw is measured counter-clockwise from +x. ``base_link`` is the car: origin at the rear-axle
  centre, x forward, y left. Steering angle is the bicycle-model front wheel angle, + left.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import math
import re
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

Trace = tuple[tuple[str, float], ...]

#: the largest magnitude any float of the vocabulary may take (positions, times, counters):
#: no quantity of a run comes near it, and squares and products of a few stay far from float
#: overflow, so a value past it is corruption, not data
MAX_ABS = 1e12
_MAX_SQ = MAX_ABS * MAX_ABS


def merge_traces(*msgs: Any) -> Trace:
    """Union of the traces of ``msgs``, keeping the newest stamp per sensor, sorted by sensor."""
    newest: dict[str, float] = {}
    for m in msgs:
        if m is None:
            continue
        for sensor, stamp in getattr(m, "trace", ()):
            if sensor not in newest or stamp > newest[sensor]:
                newest[sensor] = stamp
    return tuple(sorted(newest.items()))


class ConeColor(enum.IntEnum):
    """FSOCO cone classes; blue marks the left boundary, yellow the right."""

    BLUE = 0
    YELLOW = 1
    ORANGE = 2
    LARGE_ORANGE = 3
    UNKNOWN = 4


class AsState(enum.IntEnum):
    """AS states, numbered as the ADS-DV VCU2AI_Status.AS_STATE signal."""

    OFF = 1
    READY = 2
    DRIVING = 3
    EMERGENCY = 4
    FINISHED = 5


class MissionStatusCode(enum.IntEnum):
    """AI2VCU_Status.MISSION_STATUS values."""

    NOT_SELECTED = 0
    SELECTED = 1
    RUNNING = 2
    FINISHED = 3


class Ami(enum.IntEnum):
    """ADS-DV AMI_STATE (mission chosen on the car's touchscreen)."""

    NOT_SELECTED = 0
    ACCELERATION = 1
    SKIDPAD = 2
    AUTOCROSS = 3
    TRACKDRIVE = 4
    STATIC_INSPECTION_A = 5
    STATIC_INSPECTION_B = 6
    AUTONOMOUS_DEMO = 7


class FixType(enum.IntEnum):
    """GNSS solution quality, worst to best."""

    NONE = 0
    STANDALONE = 1
    DGPS = 2
    RTK_FLOAT = 3
    RTK_FIXED = 4


class Lifecycle(enum.Enum):
    """Managed-node lifecycle (after ROS 2): created → configured → inactive ⇄ active → shut down."""

    CREATED = "created"
    INACTIVE = "inactive"
    ACTIVE = "active"
    SHUTDOWN = "shutdown"
    FAILED = "failed"


@dataclass(frozen=True)
class Message:
    """Base of every message.

    ``LIMITS``: the physical range ``(lo, hi)`` of some float (or int) fields, inclusive, for
    :meth:`problem`; every other float field, float tuple and float array must be finite and
    within ±``MAX_ABS`` (arrays: their Euclidean norm), except the ``NAN_FIELDS``."""

    stamp: float
    trace: Trace = ()

    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {}

    def problem(self) -> str:
        """What makes this message unusable ("" if nothing): a stamp (own or in the trace)
        that is not finite, or a value outside its range. Cheap enough to run on every
        delivery (a few microseconds)."""
        return _problem(self)


# --- sensors -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class StereoFrame(Message):
    """A rectified stereo pair (uint8 HxWx3, BGR). ``depth_m`` (HxW float32) when a camera SDK
    supplies it. Large arrays travel by shared memory, never copied per hop."""

    left: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3), np.uint8))
    right: np.ndarray | None = None
    depth_m: np.ndarray | None = None
    frame_id: str = "camera_left"

    NAN_FIELDS: ClassVar[frozenset[str]] = frozenset({"depth_m"})  # NaN: no depth there


@dataclass(frozen=True)
class GroundTruthBoxes(Message):
    """Simulator ground truth for a rendered frame: boxes (N,4: x1,y1,x2,y2 px), classes (N,),
    and cone positions (N,2) in base_link, for training and evaluating the vision pipeline."""

    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    classes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    xy_base: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


@dataclass(frozen=True)
class ImuSample(Message):
    """Body-frame (x fwd, y left, z up) angular rate in rad/s and specific force in m/s²."""

    gyro: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel: tuple[float, float, float] = (0.0, 0.0, 0.0)

    # past any automotive MEMS range (±2000 °/s ≈ ±35 rad/s, ±16 g ≈ ±157 m/s²)
    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {"gyro": (-50.0, 50.0),
                                                         "accel": (-200.0, 200.0)}


@dataclass(frozen=True)
class ImuBatch(Message):
    """The IMU samples of one step, oldest first: sample times ``stamps`` (N,) s, body-frame
    angular rate ``gyro`` (N,3) rad/s and specific force ``accel`` (N,3) m/s² (frames as
    :class:`ImuSample`). ``stamp`` is the newest sample's time; one message carries a 400 Hz
    IMU's samples of a 10 ms step, so the data plane moves a quarter of the messages."""

    stamps: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gyro: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    accel: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def __len__(self) -> int:
        return len(self.stamps)

    def samples(self) -> tuple[ImuSample, ...]:
        """The batch as single samples, each traced to its own sample time."""
        return tuple(ImuSample(stamp=t, trace=(("imu", t),), gyro=tuple(g), accel=tuple(a))
                     for t, g, a in zip(self.stamps.tolist(), self.gyro.tolist(),
                                        self.accel.tolist()))

    def problem(self) -> str:
        why = _problem(self)
        if why:
            return why
        n = len(self.stamps)
        if self.stamps.shape != (n,) or self.gyro.shape != (n, 3) or self.accel.shape != (n, 3):
            return (f"shapes stamps {self.stamps.shape}, gyro {self.gyro.shape}, accel "
                    f"{self.accel.shape}: expected (N,), (N, 3), (N, 3)")
        for name, (lo, hi) in ImuSample.LIMITS.items():  # NaN fails the comparison too
            v = getattr(self, name)
            if n and not (v.min() >= lo and v.max() <= hi):
                bad = v[~((v >= lo) & (v <= hi))][0]
                return f"{name} {float(bad)!r} outside [{lo:g}, {hi:g}]"
        if n and not (np.diff(self.stamps).min(initial=0.0) >= 0.0 and self.stamps[-1] == self.stamp):
            return "stamps must rise, the newest equal to stamp"
        return ""


@dataclass(frozen=True)
class MagHeading(Message):
    """Magnetometer heading: yaw in the map frame (rad, CCW from east) and its 1-sigma."""

    yaw: float = 0.0
    sigma: float = 0.0

    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {"sigma": (0.0, 2 * math.pi)}


@dataclass(frozen=True)
class SerialChunk(Message):
    """Raw bytes from (or for) a serial device, e.g. a GNSS receiver's UBX/NMEA stream."""

    data: bytes = b""
    port: str = ""


@dataclass(frozen=True)
class GnssFix(Message):
    """A GNSS position. ``east``/``north``/``up`` in the map frame (metres from the first fix).
    ``h_acc_m`` (1-sigma, m) is infinite exactly when there is no fix."""

    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    east: float = 0.0
    north: float = 0.0
    up: float = 0.0
    fix: FixType = FixType.NONE
    h_acc_m: float = float("inf")
    num_sv: int = 0
    speed_mps: float = 0.0
    course_rad: float = 0.0

    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {
        "lat_deg": (-90.0, 90.0), "lon_deg": (-180.0, 180.0),
        "alt_m": (-11_000.0, 100_000.0),  # ellipsoidal: the ocean floor to the edge of space
        # a map frame is fixed near the car: farther than the Earth's diameter is no position
        "east": (-2e7, 2e7), "north": (-2e7, 2e7), "up": (-2e7, 2e7),
        "h_acc_m": (1e-3, math.inf),  # receivers report accuracy in mm
        "num_sv": (0, 255), "speed_mps": (0.0, 300.0)}

    def problem(self) -> str:
        why = _problem(self)
        if not why and (self.h_acc_m == math.inf) != (self.fix == FixType.NONE):
            why = f"h_acc_m {self.h_acc_m!r} with fix {FixType(self.fix).name}"
        return why


@dataclass(frozen=True)
class WheelSpeeds(Message):
    """Wheel speeds in rpm (front-left, front-right, rear-left, rear-right) and the measured
    steering angle (rad, + left), as the VCU reports them."""

    fl_rpm: float = 0.0
    fr_rpm: float = 0.0
    rl_rpm: float = 0.0
    rr_rpm: float = 0.0
    steer_rad: float = 0.0

    # wheel rpm: thrice the ADS-DV's top speed; steering: a bicycle wheel angle short of ±90°
    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {
        **{w: (-5000.0, 5000.0) for w in ("fl_rpm", "fr_rpm", "rl_rpm", "rr_rpm")},
        "steer_rad": (-1.5, 1.5)}


# --- CAN -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CanFrame:
    """One classic CAN frame. ``timestamp`` in run-clock seconds."""

    arbitration_id: int
    data: bytes
    timestamp: float = 0.0
    is_error_frame: bool = False


@dataclass(frozen=True)
class CanFrames(Message):
    """CAN frames that crossed the bus during one step (lockstep transport of the bus)."""

    frames: tuple[CanFrame, ...] = ()


@dataclass(frozen=True)
class VcuStatus(Message):
    """Decoded VCU2AI state."""

    as_state: AsState = AsState.OFF
    ami: Ami = Ami.NOT_SELECTED
    go: bool = False
    asms_on: bool = False
    tsms_on: bool = False
    handshake: bool = False
    ebs_armed: bool = False
    estop_seen: bool = False
    steer_angle_max_rad: float = np.deg2rad(21.0)
    faults: frozenset[str] = frozenset()
    bus_ok: bool = True
    # the gateway's own report: when (s, run clock) it latched ESTOP_REQUEST, and why (None:
    # not requested)
    estop_request_t: float | None = None
    estop_reason: str = ""

    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {"steer_angle_max_rad": (0.0, 1.5)}


# --- perception ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Detections(Message):
    """Cone detections in an image: boxes (N,4: x1,y1,x2,y2 px), classes (N,) ConeColor,
    scores (N,). ``image_size`` is (width, height)."""

    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    classes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    image_size: tuple[int, int] = (0, 0)


@dataclass(frozen=True)
class TrackedDetections(Detections):
    """Detections with stable track identities (N,) and per-box depth in metres (N,, NaN if
    unknown)."""

    track_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    depth_m: np.ndarray | None = None

    NAN_FIELDS: ClassVar[frozenset[str]] = frozenset({"depth_m"})  # NaN: depth unknown


@dataclass(frozen=True)
class ConeObservations(Message):
    """Cones seen in one frame, in base_link: xy (N,2) m, color (N,) ConeColor, cov (N,2,2) m²."""

    xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    color: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    cov: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))


@dataclass(frozen=True)
class ConeMap(Message):
    """The cone map in the map frame: xy (N,2), color (N,), ids (N,), observation counts (N,),
    and which cones were seen in the latest frame (N, bool)."""

    xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    color: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    n_obs: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    visible: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))


@dataclass(frozen=True)
class TrackBoundaries(Message):
    """Ordered left (blue) and right (yellow) boundary cones in the map frame, (N,2) each,
    starting at the start line; ``loop_closed`` once the circuit is known end to end."""

    left: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    right: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    loop_closed: bool = False


# --- estimation, awareness -----------------------------------------------------------------------


@dataclass(frozen=True)
class VehicleState(Message):
    """Estimated pose of base_link in the map frame, speed (m/s), yaw rate (rad/s), and the
    covariance of (x, y, yaw, v)."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    v: float = 0.0
    yaw_rate: float = 0.0
    cov: np.ndarray = field(default_factory=lambda: np.eye(4))


@dataclass(frozen=True)
class MapAwareness(Message):
    """Where the car is in the mission: laps, lap kind, finish, track limits, skidpad circle."""

    laps_completed: int = 0
    lap_kind: str = "recon"  # "recon" | "timed"
    finish_reached: bool = False
    near_finish: bool = False
    out_of_track: bool = False
    skidpad_circle: str = ""  # "", "right", "left", "exit"
    central_crossings: int = 0
    distance_m: float = 0.0


# --- planning, control ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Path(Message):
    """Waypoints in the map frame (N,2), target speed (N,) m/s, curvature (N,) 1/m.

    ``preview_speed`` (N,) m/s, or empty: on a discovery-lap line, the profile without the
    braking ramp to the line's end. That end is a sensing horizon that recedes as the car
    drives, so the controller's preview must not brake for it; ``speed`` keeps the ramp and
    stays the bound the car is held to."""

    xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    speed: np.ndarray = field(default_factory=lambda: np.zeros(0))
    curvature: np.ndarray = field(default_factory=lambda: np.zeros(0))
    preview_speed: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mode: str = "local"  # "local" | "global"
    closed: bool = False


@dataclass(frozen=True)
class ControlCommand(Message):
    """Steering (rad, + left), longitudinal acceleration demand (m/s²) and target speed (m/s)."""

    steer: float = 0.0
    accel: float = 0.0
    target_speed: float = 0.0

    # 10 g either way; steering is clamped to the vehicle's limit by those that act on it
    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {"accel": (-100.0, 100.0)}


# --- AS, health ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class AsStatus(Message):
    """The AS state machine's state, its mission sub-state and the mission."""

    state: AsState = AsState.OFF
    substate: str = ""
    mission: str = ""


@dataclass(frozen=True)
class MissionStatus(Message):
    """Mission progress, as reported to the CAN gateway and the operator."""

    mission: str = ""
    status: MissionStatusCode = MissionStatusCode.NOT_SELECTED
    lap: int = 0
    lap_times_s: tuple[float, ...] = ()
    complete: bool = False


@dataclass(frozen=True)
class LifecycleCommand(Message):
    """Ask the runtime to activate or deactivate the receiving node (handled by the host)."""

    active: bool = False


@dataclass(frozen=True)
class ParamUpdate(Message):
    """Initial-state parameters for the receiving node (e.g. the EKF's reference pose)."""

    values: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class Heartbeat(Message):
    """A node's health, published by its host every step (lockstep) or every period (wall)."""

    node: str = ""
    seq: int = 0
    lifecycle: Lifecycle = Lifecycle.CREATED
    ok: bool = True
    proc_p50_ms: float = 0.0
    proc_p99_ms: float = 0.0
    drops: int = 0
    errors: int = 0
    nan_outputs: int = 0
    last_error: str = ""
    rejected: int = 0  # inputs refused on delivery (stamp outside the window, bad value)
    last_rejected: str = ""  # the input and why, for the latest of them
    input_age_s: tuple[tuple[str, float], ...] = ()
    stale_inputs: tuple[str, ...] = ()
    extra: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class HealthReport(Message):
    """The supervisor's view: per node 'ok' | 'warn' | 'fail', and whether a critical failure
    is present (with reasons)."""

    nodes: tuple[tuple[str, str], ...] = ()
    all_ready: bool = False
    critical: bool = False
    reasons: tuple[str, ...] = ()


@dataclass(frozen=True)
class EmergencyRequest(Message):
    """Request the E-stop (EBS) through the CAN gateway."""

    reason: str = ""
    source: str = ""


# --- simulation ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class VehicleTruth(Message):
    """Simulator ground truth of base_link in the map frame, with speed and steering."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    v: float = 0.0
    yaw_rate: float = 0.0
    ax: float = 0.0
    steer: float = 0.0


@dataclass(frozen=True)
class RefereeStatus(Message):
    """Competition logic: lap times, penalties and outcome."""

    laps: tuple[tuple[float, bool], ...] = ()  # (time_s, timed)
    lap_ends: tuple[float, ...] = ()  # run time (s) each lap of ``laps`` ended
    cones_hit: int = 0
    off_course: int = 0
    dnf: bool = False
    dnf_reason: str = ""
    finished: bool = False
    stopped: bool = False
    distance_m: float = 0.0
    hit_xy: tuple[tuple[float, float], ...] = ()  # map-frame positions (m) of the cones hit
    # (kind "cone" | "off_course", t s, x m, y m): the cone's position, or where the car left
    penalties: tuple[tuple[str, float, float, float], ...] = ()


# --- helpers -------------------------------------------------------------------------------------


def _canonical(value: Any, h: "hashlib._Hash") -> None:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        h.update(type(value).__name__.encode())
        for f in dataclasses.fields(value):
            h.update(f.name.encode())
            _canonical(getattr(value, f.name), h)
    elif isinstance(value, np.ndarray):
        h.update(str(value.dtype).encode() + str(value.shape).encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, (tuple, list)):
        h.update(b"(%d" % len(value))
        for v in value:
            _canonical(v, h)
    elif isinstance(value, (frozenset, set)):
        h.update(repr(sorted(map(repr, value))).encode())
    elif isinstance(value, dict):
        for k in sorted(value, key=repr):
            h.update(repr(k).encode())
            _canonical(value[k], h)
    elif isinstance(value, float):
        h.update(np.float64(value).tobytes())
    else:
        h.update(repr(value).encode())


def digest(msg: Any) -> str:
    """A content hash of a message (arrays by bytes, floats by bits): equal iff identical."""
    h = hashlib.blake2b(digest_size=12)
    _canonical(msg, h)
    return h.hexdigest()


@functools.cache
def _nan_checked_fields(cls: type) -> tuple[str, ...]:
    """The fields of message class ``cls`` that :func:`has_nan` looks at."""
    allowed = getattr(cls, "NAN_FIELDS", frozenset())
    return tuple(f.name for f in dataclasses.fields(cls) if f.name not in allowed)


_FLOAT_TUPLE = re.compile(r"tuple\[float(, float)*(, \.\.\.)?\]")
_SCALAR, _TUPLE, _ARRAY = 0, 1, 2


@functools.cache
def _checks(cls: type) -> tuple[tuple[str, int, float, float], ...]:
    """What :func:`_problem` checks in messages of class ``cls``: (field, kind, lo, hi), from
    the fields' annotations (float, int with a limit, tuple of floats, numpy array)."""
    limits = cls.LIMITS
    skip = getattr(cls, "NAN_FIELDS", frozenset()) | {"stamp", "trace"}
    out = []
    for f in dataclasses.fields(cls):
        t = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
        if f.name in skip:
            continue
        if t == "float" or (t == "int" and f.name in limits):
            kind = _SCALAR
        elif _FLOAT_TUPLE.fullmatch(t):
            kind = _TUPLE
        elif "np.ndarray" in t:
            kind = _ARRAY
        else:
            continue
        out.append((f.name, kind, *limits.get(f.name, (-MAX_ABS, MAX_ABS))))
    return tuple(out)


def _problem(msg: Message) -> str:
    """:meth:`Message.problem` for the fields :func:`_checks` lists (comparisons written so
    that NaN fails them)."""
    try:
        s = msg.stamp
        if not -MAX_ABS <= s <= MAX_ABS:
            return f"stamp {s!r}"
        for sensor, ts in msg.trace:
            if not -MAX_ABS <= ts <= MAX_ABS:
                return f"trace stamp {ts!r} of {sensor!r}"
        for name, kind, lo, hi in _checks(type(msg)):
            v = getattr(msg, name)
            if kind == _SCALAR:
                if not lo <= v <= hi:
                    return f"{name} {v!r} outside [{lo:g}, {hi:g}]"
            elif kind == _TUPLE:
                for e in v:
                    if not lo <= e <= hi:
                        return f"{name} {e!r} outside [{lo:g}, {hi:g}]"
            elif v is not None and v.dtype.kind == "f":
                r = v.ravel()
                if not r.dot(r) <= _MAX_SQ:  # one BLAS call: NaN, inf and the huge all fail it
                    return f"{name}: not finite or beyond ±{MAX_ABS:g}"
    except (TypeError, ValueError, AttributeError) as e:  # a field of the wrong type
        return f"malformed {type(msg).__name__}: {type(e).__name__}: {e}"
    return ""


def has_nan(msg: Any) -> bool:
    """True if any float field or float array of ``msg`` holds NaN, except the fields its class
    lists in ``NAN_FIELDS`` (where NaN means "no value", e.g. invalid depth pixels)."""
    for name in _nan_checked_fields(type(msg)):
        v = getattr(msg, name)
        if isinstance(v, float) and v != v:
            return True
        if isinstance(v, np.ndarray) and v.dtype.kind == "f" and v.size and np.isnan(v).any():
            return True
    return False


# --- construction ------------------------------------------------------------------------------

_FACTORY = object()  # "not given" for a field with a default factory


def _direct_init(cls: type) -> Any:
    """An ``__init__`` for the frozen dataclass ``cls`` with the signature and defaults of the
    one ``dataclasses`` writes, which stores the fields in the instance's ``__dict__`` at once
    instead of one ``object.__setattr__`` per field (a :class:`Heartbeat`'s 16 fields: half the
    time). Every message of a run is built this way, thousands per simulated second."""
    names, params, factories, env = [], [], [], {"_FACTORY": _FACTORY}
    for f in dataclasses.fields(cls):
        names.append(f.name)
        if f.default is not dataclasses.MISSING:
            env[f"_d_{f.name}"] = f.default
            params.append(f"{f.name}=_d_{f.name}")
        elif f.default_factory is not dataclasses.MISSING:
            env[f"_f_{f.name}"] = f.default_factory
            params.append(f"{f.name}=_FACTORY")
            factories.append(f"    if {f.name} is _FACTORY:\n        {f.name} = _f_{f.name}()\n")
        else:
            params.append(f.name)
    src = (f"def __init__(self, {', '.join(params)}):\n" + "".join(factories)
           + "    self.__dict__.update({" + ", ".join(f"{n!r}: {n}" for n in names) + "})\n")
    exec(src, env)  # noqa: S102 - source built above from the class's own field names
    init = env["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    return init


def _message_classes(root: type) -> list[type]:
    out = [root]
    for sub in root.__subclasses__():
        out += _message_classes(sub)
    return out


for _cls in (*_message_classes(Message), CanFrame):  # (every class here: plain fields only)
    _cls.__init__ = _direct_init(_cls)
