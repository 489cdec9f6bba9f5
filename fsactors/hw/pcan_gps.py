"""The PEAK PCAN-GPS module on the ADS-DV's AI CAN bus: its IMU, magnetometer and GPS-course
frames as a pure core (no I/O, no clock of its own), decoded and encoded with cantools from the
official 2026 DBC (``ADS-DV_2026_CAN1.dbc``: FS-AI's file from the public ADS-DV documentation,
github.com/FS-AI/FS-AI_ADS-DV_Documentation, MIT licence, shipped unmodified; its quirks are in
``reference/ads-dv/README.md``).

Wire units (the DBC's): acceleration 0x600 in mG (×3.91 per bit), rotation rate 0x610/0x611 in
°/s (IEEE float32), magnetic field 0x628 in µT (×0.3 per bit), GPS course 0x621 in ° clockwise
from north and speed in km/h. The decoder turns them into SI body-frame values (x forward,
y left, z up): rad/s, m/s² (specific force: +g up at rest), µT, and yaw in the map frame (rad,
CCW from east).

:class:`PcanGpsDecoder` applies the mounting rotation (sensor -> body) from the car file; at the
first standstill of ``calib_s`` seconds it estimates the gyro bias (mean rate) and the mounting
tilt (the rotation that turns the mean specific force onto body +z), then applies both. Bad
frames (wrong DLC, non-finite float, value outside the DBC's range) are counted, never raised.
:class:`PcanGpsEncoder` is its inverse, for the simulator.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path

import cantools
import numpy as np

from fsactors.messages import CanFrame, ImuBatch, MagHeading

DBC_PATH = Path(__file__).with_name("ADS-DV_2026_CAN1.dbc")
G0 = 9.80665  # m/s² per g (mG -> m/s²: × G0 / 1000)
ACCEL_ID, ROT_A_ID, ROT_B_ID, MAG_ID, COURSE_ID = 0x600, 0x610, 0x611, 0x628, 0x621
DECODED_IDS = frozenset((ACCEL_ID, ROT_A_ID, ROT_B_ID, MAG_ID, COURSE_ID))
# The module's frames (its transmit range); the gateway hands these over instead of dropping them
PCAN_GPS_ID_RANGE = (0x600, 0x64F)
# Earth's field the simulator's magnetometer sees (central Europe, µT): horizontal, vertical up
EARTH_FIELD_H_UT = 20.0
EARTH_FIELD_UP_UT = -44.0


def is_pcan_gps(frame_id: int) -> bool:
    """True for an ID the PCAN-GPS module sends."""
    return PCAN_GPS_ID_RANGE[0] <= frame_id <= PCAN_GPS_ID_RANGE[1]


@functools.lru_cache(maxsize=1)
def pcan_gps_db() -> cantools.database.Database:
    """The PCAN-GPS messages of the official 2026 DBC (its text has ° and µ: latin-1)."""
    full = cantools.database.load_file(DBC_PATH, encoding="latin-1")
    db = cantools.database.Database()
    for m in full.messages:
        if m.frame_id in DECODED_IDS:
            db.messages.append(m)
    db.refresh()
    return db


def yaw_from_field(b_body: np.ndarray, declination_rad: float) -> float:
    """Map-frame yaw (rad, CCW from east) of a level car whose magnetometer reads ``b_body``
    (body frame, µT): yaw + declination = atan2(b_x, b_y) (facing magnetic north: b_y = 0)."""
    yaw = math.atan2(float(b_body[0]), float(b_body[1])) - declination_rad
    return (yaw + math.pi) % (2 * math.pi) - math.pi


def field_for_yaw(yaw: float, declination_rad: float) -> np.ndarray:
    """The body-frame field (µT) a level car at map yaw ``yaw`` (rad) sees; inverse of
    :func:`yaw_from_field`."""
    a = yaw + declination_rad
    return np.array([EARTH_FIELD_H_UT * math.sin(a), EARTH_FIELD_H_UT * math.cos(a),
                     EARTH_FIELD_UP_UT])


def _rotation_onto(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking direction ``a`` onto direction ``b`` (3x3)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -1.0 + 1e-9:  # opposite: half a turn about any axis normal to a
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


@dataclass
class MagCalibration:
    """Magnetometer calibration: ``corrected = soft_iron @ (raw - hard_iron)`` (µT, sensor
    frame); ``declination_rad`` is magnetic north's angle east of true north."""

    hard_iron_ut: np.ndarray = field(default_factory=lambda: np.zeros(3))
    soft_iron: np.ndarray = field(default_factory=lambda: np.eye(3))
    declination_rad: float = 0.0


class ImuProcessor:
    """Body-frame IMU samples and map-frame headings from a sensor's own frame: the mounting
    rotation (sensor -> body), gyro bias and tilt estimated at the first standstill of
    ``calib_s`` seconds, the magnetometer's heading (hard and soft iron, declination) and the
    GPS course once moving. Fed by :class:`PcanGpsDecoder` (the PCAN-GPS frames) and the ZED's
    SDK (:mod:`fsactors.hw.zed_imu`). Times in seconds on the caller's clock."""

    def __init__(self, mounting: np.ndarray | None = None, mag: MagCalibration | None = None, *,
                 calib_s: float = 2.0, mag_sigma_rad: float = 0.05,
                 course_min_speed_mps: float = 3.0, course_sigma_rad: float = 0.05,
                 mag_heading: bool = True, course_heading: bool = True,
                 source: str = "pcan_gps"):
        self.mounting = np.eye(3) if mounting is None else np.asarray(mounting, float)
        if self.mounting.shape != (3, 3) or not np.allclose(
                self.mounting @ self.mounting.T, np.eye(3), atol=1e-6):
            raise ValueError("mounting must be a 3x3 rotation matrix")
        self.mag = mag or MagCalibration()
        self.calib_s = calib_s
        self.mag_sigma_rad = mag_sigma_rad
        self.course_min_speed_mps = course_min_speed_mps
        self.course_sigma_rad = course_sigma_rad
        self.mag_heading, self.course_heading = mag_heading, course_heading
        self.source = source
        self._rotation = self.mounting  # sensor -> body, tilt included once estimated
        self.gyro_bias = np.zeros(3)  # rad/s, sensor frame
        self.calibrated = False
        self._stamps: list[float] = []
        self._gyro: list[np.ndarray] = []  # sensor frame, rad/s, bias not removed
        self._accel: list[np.ndarray] = []  # sensor frame, m/s²
        self._headings: list[MagHeading] = []
        self._still_since: float | None = None
        self._still_gyro: list[np.ndarray] = []
        self._still_accel: list[np.ndarray] = []
        self.counters = dict(samples=0, headings=0)
        self.last_error = ""

    # --- input (sensor frame, SI) ------------------------------------------------------------

    def add_sample(self, t: float, gyro_rad_s: np.ndarray, accel_mps2: np.ndarray) -> None:
        """One IMU sample at ``t``: angular rate (rad/s) and specific force (m/s²)."""
        gyro, accel = np.asarray(gyro_rad_s, float), np.asarray(accel_mps2, float)
        self._stamps.append(t)
        self._gyro.append(gyro)
        self._accel.append(accel)
        self.counters["samples"] += 1
        if self._still_since is not None and not self.calibrated:
            self._still_gyro.append(gyro)
            self._still_accel.append(accel)
            if t - self._still_since >= self.calib_s:
                self._calibrate()

    def add_field(self, t: float, raw_ut: np.ndarray) -> None:
        """One magnetometer reading at ``t`` (µT, uncalibrated)."""
        if not self.mag_heading:
            return
        raw = np.asarray(raw_ut, float)
        b = self._rotation @ (self.mag.soft_iron @ (raw - self.mag.hard_iron_ut))
        self._heading(t, yaw_from_field(b, self.mag.declination_rad), self.mag_sigma_rad)

    def add_course(self, t: float, course_deg: float, speed_mps: float) -> None:
        """The GPS course (deg clockwise from north) at ground speed ``speed_mps``."""
        if not self.course_heading or speed_mps < self.course_min_speed_mps:
            # slow, the course is noise
            return
        yaw = math.pi / 2 - math.radians(course_deg)  # clockwise from north -> CCW from east
        self._heading(t, (yaw + math.pi) % (2 * math.pi) - math.pi, self.course_sigma_rad)

    def _heading(self, t: float, yaw: float, sigma: float) -> None:
        self._headings.append(MagHeading(stamp=t, trace=((self.source, t),), yaw=yaw,
                                         sigma=sigma))
        self.counters["headings"] += 1

    def set_standstill(self, still: bool, now: float) -> None:
        """Whether the car stands still (wheels at rest) from ``now`` on; the first standstill
        of ``calib_s`` seconds calibrates gyro bias and tilt."""
        if not still:
            self._still_since = None
            self._still_gyro.clear()
            self._still_accel.clear()
        elif self._still_since is None:
            self._still_since = now

    def _calibrate(self) -> None:
        self.gyro_bias = np.mean(self._still_gyro, axis=0)
        down = self.mounting @ np.mean(self._still_accel, axis=0)
        self._rotation = _rotation_onto(down, np.array([0.0, 0.0, 1.0])) @ self.mounting
        self.calibrated = True
        self._still_gyro.clear()
        self._still_accel.clear()

    # --- output ------------------------------------------------------------------------------

    def take_imu(self) -> ImuBatch | None:
        """The samples completed since the last call, in the body frame (None if there are none)."""
        if not self._stamps:
            return None
        stamps = np.array(self._stamps)
        gyro = (np.array(self._gyro) - self.gyro_bias) @ self._rotation.T
        accel = np.array(self._accel) @ self._rotation.T
        self._stamps, self._gyro, self._accel = [], [], []
        return ImuBatch(stamp=float(stamps[-1]), trace=((self.source, float(stamps[-1])),),
                        stamps=stamps, gyro=gyro, accel=accel)

    def take_headings(self) -> list[MagHeading]:
        """The headings (magnetometer, GPS course) since the last call, oldest first."""
        out, self._headings = self._headings, []
        return out

    def health(self) -> dict[str, object]:
        return dict(self.counters, calibrated=self.calibrated,
                    gyro_bias_rad_s=[round(float(b), 6) for b in self.gyro_bias],
                    last_error=self.last_error)


class PcanGpsDecoder(ImuProcessor):
    """PCAN-GPS frames in, :class:`ImuBatch` and :class:`MagHeading` out. A sample is complete
    once its acceleration and both rotation frames have arrived; it is stamped at the last of
    them."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._db = pcan_gps_db()
        self._parts: dict[int, tuple[float, dict[str, float]]] = {}
        self.counters = dict(frames=0, bad_frames=0, other_frames=0, **self.counters)

    def on_frame(self, frame: CanFrame, now: float) -> None:
        """A frame from the bus, received at ``now`` (s). Never raises."""
        self.counters["frames"] += 1
        if frame.is_error_frame or frame.arbitration_id not in DECODED_IDS:
            self.counters["other_frames"] += 1
            return
        values = self._decode(frame)
        if values is None:
            return
        fid = frame.arbitration_id
        if fid == MAG_ID:
            self.add_field(now, np.array([values["MagneticField_X"], values["MagneticField_Y"],
                                          values["MagneticField_Z"]]))
        elif fid == COURSE_ID:
            self.add_course(now, values["GPS_Course"], values["GPS_Speed"] / 3.6)
        else:
            self._parts[fid] = (now, values)
            if len(self._parts) == 3:
                self._on_sample()

    def _decode(self, frame: CanFrame) -> dict[str, float] | None:
        msg = self._db.get_message_by_frame_id(frame.arbitration_id)
        why = ""
        if len(frame.data) != msg.length:
            why = f"{msg.name}: DLC {len(frame.data)}, expected {msg.length}"
        else:
            values = msg.decode(frame.data, decode_choices=False)
            for sig in msg.signals:
                v = float(values[sig.name])
                if not math.isfinite(v):
                    why = f"{msg.name}.{sig.name} is {v}"
                elif sig.minimum is not None and not sig.minimum <= v <= sig.maximum:
                    why = f"{msg.name}.{sig.name} = {v} outside [{sig.minimum}, {sig.maximum}]"
                if why:
                    break
        if why:
            self.counters["bad_frames"] += 1
            self.last_error = why
            return None
        return {k: float(v) for k, v in values.items()}

    def _on_sample(self) -> None:
        t = max(p[0] for p in self._parts.values())
        a, ra, rb = (self._parts[i][1] for i in (ACCEL_ID, ROT_A_ID, ROT_B_ID))
        self._parts.clear()
        accel = np.array([a["Acceleration_X"], a["Acceleration_Y"], a["Acceleration_Z"]]) \
            * (G0 / 1000.0)
        gyro = np.radians([ra["Rotation_X"], ra["Rotation_Y"], rb["Rotation_Z"]])
        self.add_sample(t, gyro, accel)


class PcanGpsEncoder:
    """Body-frame IMU samples and headings as the PCAN-GPS frames (for the simulator): the
    inverse of :class:`PcanGpsDecoder` with a sensor mounted as ``mounting`` (sensor -> body)."""

    def __init__(self, mounting: np.ndarray | None = None, declination_rad: float = 0.0):
        self.mounting = np.eye(3) if mounting is None else np.asarray(mounting, float)
        self.declination_rad = declination_rad
        self._db = pcan_gps_db()

    def _frame(self, fid: int, values: dict[str, float], t: float) -> CanFrame:
        msg = self._db.get_message_by_frame_id(fid)
        return CanFrame(arbitration_id=fid, data=bytes(msg.encode(values, scaling=True,
                                                                  strict=False)),
                        timestamp=t)

    def imu_frames(self, t: float, gyro: np.ndarray, accel: np.ndarray) -> list[CanFrame]:
        """One sample (body-frame rad/s, m/s²) as BMC_Acceleration, L3GD20_Rotation_A and _B."""
        g = np.degrees(self.mounting.T @ np.asarray(gyro, float))
        a = np.clip(self.mounting.T @ np.asarray(accel, float) * (1000.0 / G0), -19999, 19999)
        return [
            self._frame(ACCEL_ID, {"Acceleration_X": a[0], "Acceleration_Y": a[1],
                                   "Acceleration_Z": a[2], "Temperature": 24.0,
                                   "VerticalAxis": 3, "Orientation": 0}, t),
            self._frame(ROT_A_ID, {"Rotation_X": g[0], "Rotation_Y": g[1]}, t),
            self._frame(ROT_B_ID, {"Rotation_Z": g[2]}, t),
        ]

    def mag_frame(self, t: float, yaw: float) -> CanFrame:
        """The BMC_MagneticField frame of a level car at map yaw ``yaw`` (rad)."""
        b = self.mounting.T @ field_for_yaw(yaw, self.declination_rad)
        return self._frame(MAG_ID, {"MagneticField_X": b[0], "MagneticField_Y": b[1],
                                    "MagneticField_Z": b[2]}, t)

    def course_frame(self, t: float, yaw: float, speed_mps: float) -> CanFrame:
        """GPS_CourseSpeed for map yaw ``yaw`` (rad) and ground speed (m/s)."""
        course = math.degrees(math.pi / 2 - yaw) % 360.0
        return self._frame(COURSE_ID, {"GPS_Course": course, "GPS_Speed": speed_mps * 3.6}, t)
