"""fsactors messages as ROS 2 messages (field dicts that ``mcap-ros2-support`` encodes as CDR
with the definitions of :mod:`fsactors.recording.ros2_msgs`), for the ROS 2 export.

Each fsactors message class maps to ROS 2 messages on the topic ``/<node>/<output>`` of its
fsactors topic:

========================  ===============================================================
fsactors                  ROS 2
========================  ===============================================================
ImuSample, ImuBatch       ``sensor_msgs/msg/Imu`` per sample, frame ``base_link`` (no
                          orientation: ``orientation_covariance[0] = -1``)
GnssFix                   ``sensor_msgs/msg/NavSatFix``, frame ``base_link``
VehicleState (estimate)   ``nav_msgs/msg/Odometry`` map → ``base_link``, and that transform
                          on ``/tf`` (``tf2_msgs/msg/TFMessage``)
VehicleTruth (simulator)  ``nav_msgs/msg/Odometry`` map → ``base_link_truth``, and on ``/tf``
ConeObservations          ``eufs_msgs/msg/ConeArrayWithCovariance`` in ``base_link``
ConeMap                   ``eufs_msgs/msg/ConeArrayWithCovariance`` in ``map``
ControlCommand            ``ackermann_msgs/msg/AckermannDriveStamped``, frame ``base_link``:
                          ``steer`` → ``steering_angle``, ``target_speed`` → ``speed``,
                          ``accel`` → ``acceleration``
========================  ===============================================================

Frames are those of :mod:`fsactors.messages`: ``map`` is the local ENU plane (x east, y north,
m), yaw is CCW from +x about +z, ``base_link`` is the car (x forward, y left); the sensors are
in ``base_link`` too, as a recording holds no mounting offsets. The car is planar: z, roll and
pitch are 0. Header stamps are the messages' stamps (run-clock seconds: simulated time in
lockstep, so play with ``--clock`` and ``use_sim_time``); log times are the recording's, an IMU
batch's samples spread back from it by their own stamps.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Iterator

import numpy as np

from fsactors import messages as m
from fsactors.recording import ros2_msgs as rm

Payload = tuple[str, str, int, dict[str, Any]]  # (ROS 2 topic, type, log time ns, fields)


def _time(t_s: float) -> dict[str, int]:
    sec, nsec = divmod(round(t_s * 1e9), 1_000_000_000)
    return {"sec": sec, "nanosec": nsec}


def _header(t_s: float, frame: str) -> dict[str, Any]:
    return {"stamp": _time(t_s), "frame_id": frame}


def _xyz(x: float, y: float, z: float = 0.0) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _yaw_quat(yaw: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def _imu_payload(t_s: float, gyro: Any, accel: Any) -> dict[str, Any]:
    return {"header": _header(t_s, "base_link"), "orientation": _yaw_quat(0.0),
            "orientation_covariance": [-1.0] + [0.0] * 8,  # no orientation estimate
            "angular_velocity": _xyz(*gyro), "angular_velocity_covariance": [0.0] * 9,
            "linear_acceleration": _xyz(*accel), "linear_acceleration_covariance": [0.0] * 9}


def _imu(topic: str, msg: m.ImuSample, log_ns: int) -> Iterator[Payload]:
    yield topic, rm.IMU, log_ns, _imu_payload(msg.stamp, msg.gyro, msg.accel)


def _imu_batch(topic: str, msg: m.ImuBatch, log_ns: int) -> Iterator[Payload]:
    for t, gyro, accel in zip(msg.stamps.tolist(), msg.gyro.tolist(), msg.accel.tolist()):
        yield (topic, rm.IMU, max(0, log_ns + round((t - msg.stamp) * 1e9)),
               _imu_payload(t, gyro, accel))


# NavSatStatus as the u-blox ROS driver reports it: differential → SBAS, carrier phase → GBAS
_FIX_STATUS = {m.FixType.NONE: -1, m.FixType.STANDALONE: 0, m.FixType.DGPS: 1,
               m.FixType.RTK_FLOAT: 2, m.FixType.RTK_FIXED: 2}


def _fix(topic: str, msg: m.GnssFix, log_ns: int) -> Iterator[Payload]:
    h = float(msg.h_acc_m)
    if math.isfinite(h):  # the receiver states the horizontal accuracy only: the vertical is
        cov, kind = [h * h, 0, 0, 0, h * h, 0, 0, 0, 4 * h * h], 1  # taken as twice it
    else:  # (APPROXIMATED), as the Foxglove channel does
        cov, kind = [0.0] * 9, 0  # UNKNOWN
    yield topic, rm.NAV_SAT_FIX, log_ns, {
        "header": _header(msg.stamp, "base_link"),
        "status": {"status": _FIX_STATUS[m.FixType(msg.fix)], "service": 1},  # GPS
        "latitude": float(msg.lat_deg), "longitude": float(msg.lon_deg),
        "altitude": float(msg.alt_m), "position_covariance": [float(c) for c in cov],
        "position_covariance_type": kind}


def _tf(t_s: float, child: str, x: float, y: float, yaw: float) -> dict[str, Any]:
    return {"transforms": [{"header": _header(t_s, "map"), "child_frame_id": child,
                            "transform": {"translation": _xyz(x, y),
                                          "rotation": _yaw_quat(yaw)}}]}


def _odometry(t_s: float, child: str, x: float, y: float, yaw: float, v: float,
              yaw_rate: float, cov: np.ndarray | None = None) -> dict[str, Any]:
    """Odometry of ``child`` in ``map``; ``cov``: the 4x4 covariance of (x, y, yaw, v), into the
    pose's (x, y, yaw) and the twist's forward speed (in ``child``, as ROS states the twist)."""
    pose_cov, twist_cov = [0.0] * 36, [0.0] * 36
    if cov is not None and cov.shape == (4, 4):
        at = (0, 1, 5)  # x, y, yaw among (x, y, z, roll, pitch, yaw)
        for i, p in enumerate(at):
            for j, q in enumerate(at):
                pose_cov[6 * p + q] = float(cov[i, j])
        twist_cov[0] = float(cov[3, 3])
    return {"header": _header(t_s, "map"), "child_frame_id": child,
            "pose": {"pose": {"position": _xyz(x, y), "orientation": _yaw_quat(yaw)},
                     "covariance": pose_cov},
            "twist": {"twist": {"linear": _xyz(v, 0.0), "angular": _xyz(0.0, 0.0, yaw_rate)},
                      "covariance": twist_cov}}


def _state(topic: str, msg: m.VehicleState, log_ns: int) -> Iterator[Payload]:
    yield topic, rm.ODOMETRY, log_ns, _odometry(msg.stamp, "base_link", msg.x, msg.y, msg.yaw,
                                                msg.v, msg.yaw_rate, np.asarray(msg.cov))
    yield "/tf", rm.TF_MESSAGE, log_ns, _tf(msg.stamp, "base_link", msg.x, msg.y, msg.yaw)


def _truth(topic: str, msg: m.VehicleTruth, log_ns: int) -> Iterator[Payload]:
    yield topic, rm.ODOMETRY, log_ns, _odometry(msg.stamp, "base_link_truth", msg.x, msg.y,
                                                msg.yaw, msg.v, msg.yaw_rate)
    yield "/tf", rm.TF_MESSAGE, log_ns, _tf(msg.stamp, "base_link_truth", msg.x, msg.y, msg.yaw)


CONE_ARRAYS = {m.ConeColor.BLUE: "blue_cones", m.ConeColor.YELLOW: "yellow_cones",
               m.ConeColor.ORANGE: "orange_cones", m.ConeColor.LARGE_ORANGE: "big_orange_cones",
               m.ConeColor.UNKNOWN: "unknown_color_cones"}


def _cone_array(t_s: float, frame: str, xy: np.ndarray, color: np.ndarray,
                cov: np.ndarray | None) -> dict[str, Any]:
    """Cones by colour (a class outside ConeColor counts as unknown); ``cov`` (N,2,2) m² or
    None (zeros: not known)."""
    out: dict[str, Any] = {"header": _header(t_s, frame)}
    out.update({name: [] for name in CONE_ARRAYS.values()})
    for i, (x, y) in enumerate(np.asarray(xy, float).reshape(-1, 2).tolist()):
        name = CONE_ARRAYS.get(int(color[i]), "unknown_color_cones")
        c = np.asarray(cov[i], float).ravel().tolist() if cov is not None else [0.0] * 4
        out[name].append({"point": _xyz(x, y), "covariance": c})
    return out


def _observations(topic: str, msg: m.ConeObservations, log_ns: int) -> Iterator[Payload]:
    cov = msg.cov if len(msg.cov) == len(msg.xy) else None
    yield topic, rm.CONE_ARRAY, log_ns, _cone_array(msg.stamp, "base_link", msg.xy, msg.color,
                                                    cov)


def _cone_map(topic: str, msg: m.ConeMap, log_ns: int) -> Iterator[Payload]:
    yield topic, rm.CONE_ARRAY, log_ns, _cone_array(msg.stamp, "map", msg.xy, msg.color, None)


def _command(topic: str, msg: m.ControlCommand, log_ns: int) -> Iterator[Payload]:
    yield topic, rm.ACKERMANN, log_ns, {
        "header": _header(msg.stamp, "base_link"),
        "drive": {"steering_angle": float(msg.steer), "steering_angle_velocity": 0.0,
                  "speed": float(msg.target_speed), "acceleration": float(msg.accel),
                  "jerk": 0.0}}


CONVERTERS: dict[type, Callable[[str, Any, int], Iterator[Payload]]] = {
    m.ImuSample: _imu, m.ImuBatch: _imu_batch, m.GnssFix: _fix, m.VehicleState: _state,
    m.VehicleTruth: _truth, m.ConeObservations: _observations, m.ConeMap: _cone_map,
    m.ControlCommand: _command,
}


def to_ros2(topic: str, msg: m.Message, log_ns: int) -> list[Payload]:
    """The ROS 2 messages of ``msg`` recorded on fsactors ``topic`` at ``log_ns``; [] for a class
    that has none."""
    conv = CONVERTERS.get(type(msg))
    return list(conv("/" + topic.lstrip("/"), msg, log_ns)) if conv is not None else []
