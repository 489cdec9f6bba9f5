"""Simulated sensors: RTK-GNSS, IMU, magnetometer, wheel speeds and modelled cone perception, each
with a rate, a dead time (latency) and noise, configured by ``configs/sensors.yaml``.

Every sensor samples at ``k / rate_hz`` (run-clock seconds, k integer). A sample taken at ``ts``
measures the truth at ``ts`` (linearly interpolated between the two instants around it that the
simulator passed to :meth:`SensorSuite.step`), is stamped ``ts`` with the trace
``((sensor, ts),)``, and is returned by the first step that reaches ``ts + latency_s``. A step
(the simulator's 10 ms, with the truth at each physics substep) generates each sensor's samples
at once with numpy; the IMU's travel as one :class:`ImuBatch` per step. Frames: map = local ENU,
yaw CCW from east; body (base_link) x forward, y left, z up. All randomness comes from the
generator given to the suite, each sensor drawing its numbers in the same order however the
samples are grouped into steps.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from fsactors.hw.gnss import LocalEnu
from fsactors.messages import (FixType, GnssFix, ImuBatch, MagHeading, Message, SerialChunk,
                               WheelSpeeds)
from fsactors.sim.gnss_writer import GnssWriter
from fsactors.sim.perception_model import ConePerceptionModel, PerceptionParams
from fsactors.vehicle import VehicleParams

SENSORS_YAML = Path(__file__).resolve().parents[2] / "configs" / "sensors.yaml"
_EPS = 1e-9  # s, tolerance of the sample/release schedule against float round-off

TWO_PI = 2 * math.pi
Vec3 = tuple[float, float, float]

#: the columns of a truth row (:meth:`Truth.row`, :meth:`SensorSuite.step`)
TRUTH_COLUMNS = ("x", "y", "yaw", "v", "yaw_rate", "ax", "ay", "steer",
                 "fl_rpm", "fr_rpm", "rl_rpm", "rr_rpm")
X, Y, YAW, V, YAW_RATE, AX, AY, STEER = range(8)
RPM = slice(8, 12)


@dataclass(frozen=True)
class Truth:
    """Ground truth of base_link: pose in the map frame (m, rad), speed (m/s), yaw rate (rad/s),
    body accelerations (m/s², x forward, y left), front-wheel steering angle (rad, + left) and
    wheel speeds (rpm: FL, FR, RL, RR)."""

    x: float
    y: float
    yaw: float
    v: float = 0.0
    yaw_rate: float = 0.0
    ax: float = 0.0
    ay: float = 0.0
    steer: float = 0.0
    wheel_rpm: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def row(self) -> tuple[float, ...]:
        """The values in the order of :data:`TRUTH_COLUMNS`."""
        return (self.x, self.y, self.yaw, self.v, self.yaw_rate, self.ax, self.ay, self.steer,
                *self.wheel_rpm)


def in_windows(t: float, windows: list[tuple[float, float]]) -> bool:
    """True if ``t`` (s) lies in one of the windows [start, start + duration)."""
    return any(s - _EPS <= t < s + d - _EPS for s, d in windows)


def kinematic_wheel_rpm(v: float, yaw_rate: float, steer: float,
                        vehicle: VehicleParams) -> tuple[float, float, float, float]:
    """Wheel speeds (rpm: FL, FR, RL, RR) of a rigid car without slip: base_link speed v (m/s)
    along x and yaw rate (rad/s); front wheels at x = wheelbase, wheels at y = ±track/2."""
    h = vehicle.track / 2
    vx_l, vx_r = v - yaw_rate * h, v + yaw_rate * h
    vy_f = yaw_rate * vehicle.wheelbase
    to_rpm = 60.0 / (2 * math.pi * vehicle.wheel_radius)
    return (math.hypot(vx_l, vy_f) * to_rpm, math.hypot(vx_r, vy_f) * to_rpm,
            abs(vx_l) * to_rpm, abs(vx_r) * to_rpm)


# --- parameters ----------------------------------------------------------------------------------


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class GnssSensorParams(_Model):
    """RTK-GNSS receiver: σ per horizontal axis by solution mode (m), up σ twice that."""

    enabled: bool = True
    rate_hz: float = Field(10.0, gt=0.0, le=100.0)
    latency_s: float = Field(0.05, ge=0.0, le=1.0)
    mode: Literal["fixed", "float", "standalone"] = "fixed"
    mode_changes: list[tuple[float, Literal["fixed", "float", "standalone"]]] = []  # (t, mode)
    sigma_fixed_m: float = Field(0.02, gt=0.0, le=1.0)
    sigma_float_m: float = Field(0.2, gt=0.0, le=5.0)
    sigma_standalone_m: float = Field(1.5, gt=0.0, le=20.0)
    correlation_time_s: float = Field(0.0, ge=0.0, le=600.0)  # 0: white; else Gauss-Markov
    dropouts: list[tuple[float, float]] = []  # (t_start, duration) s: no solution
    dropout_output: Literal["nofix", "silent"] = "nofix"
    output: Literal["serial", "fix"] = "serial"  # receiver bytes (SerialChunk) or GnssFix
    protocol: Literal["ubx", "nmea", "ubx+nmea"] = "ubx"
    ref_lat_deg: float = Field(49.3267, ge=-90.0, le=90.0)  # map origin (Hockenheim)
    ref_lon_deg: float = Field(8.5656, ge=-180.0, le=180.0)
    ref_alt_m: float = Field(100.0, ge=-500.0, le=9000.0)
    antenna_xy: tuple[float, float] = (0.0, 0.0)  # antenna in base_link, m
    speed_sigma_mps: float = Field(0.05, ge=0.0, le=5.0)
    num_sv: int = Field(24, ge=0, le=64)

    @field_validator("dropouts")
    @classmethod
    def _check_dropouts(cls, v: list[tuple[float, float]]) -> list[tuple[float, float]]:
        for start, dur in v:
            if not (start >= 0.0 and dur > 0.0):
                raise ValueError(f"dropout ({start}, {dur}) needs t_start >= 0, duration > 0")
        return v

    @field_validator("mode_changes")
    @classmethod
    def _check_modes(cls, v: list[tuple[float, str]]) -> list[tuple[float, str]]:
        if [t for t, _ in v] != sorted(t for t, _ in v) or any(t < 0 for t, _ in v):
            raise ValueError("mode_changes must be in time order with t >= 0")
        return v


class ImuParams(_Model):
    """IMU: per-sample white-noise σ, constant bias and optional bias random walk (σ/√s)."""

    enabled: bool = True
    rate_hz: float = Field(400.0, gt=0.0, le=2000.0)
    latency_s: float = Field(0.0025, ge=0.0, le=1.0)
    gyro_noise_std: float = Field(0.002, ge=0.0, le=1.0)  # rad/s
    accel_noise_std: float = Field(0.05, ge=0.0, le=10.0)  # m/s²
    gyro_bias: Vec3 = (0.0, 0.0, 0.001)  # rad/s
    accel_bias: Vec3 = (0.02, -0.02, 0.0)  # m/s²
    gyro_bias_rw: float = Field(0.0, ge=0.0, le=1.0)  # rad/s/√s
    accel_bias_rw: float = Field(0.0, ge=0.0, le=10.0)  # m/s²/√s
    gravity: float = Field(9.80665, gt=0.0)


class MagParams(_Model):
    """Magnetometer heading: yaw (rad) with a constant bias and white noise."""

    enabled: bool = True
    rate_hz: float = Field(50.0, gt=0.0, le=1000.0)
    latency_s: float = Field(0.01, ge=0.0, le=1.0)
    yaw_noise_std: float = Field(0.03, gt=0.0, le=1.0)
    yaw_bias: float = Field(0.0, ge=-math.pi, le=math.pi)


class WheelParams(_Model):
    """Wheel speeds (rpm, white noise then quantised) and steering angle, as the VCU sends them."""

    enabled: bool = True
    rate_hz: float = Field(100.0, gt=0.0, le=1000.0)
    latency_s: float = Field(0.01, ge=0.0, le=1.0)
    rpm_noise_std: float = Field(1.0, ge=0.0, le=100.0)
    rpm_resolution: float = Field(1.0, ge=0.0, le=100.0)  # 0: no quantisation
    rpm_max: float = Field(1250.0, gt=0.0)
    steer_noise_std: float = Field(0.002, ge=0.0, le=0.5)  # rad
    steer_resolution_rad: float = Field(math.radians(0.1), ge=0.0, le=0.1)


class SensorsConfig(_Model):
    """All simulated sensors (``configs/sensors.yaml``)."""

    gnss: GnssSensorParams = GnssSensorParams()
    imu: ImuParams = ImuParams()
    mag: MagParams = MagParams()
    wheels: WheelParams = WheelParams()
    perception: PerceptionParams = PerceptionParams()


def load_sensors_config(path: str | Path = SENSORS_YAML) -> SensorsConfig:
    """Read and validate a sensors YAML; errors name the file and the field."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except (OSError, yaml.YAMLError) as err:
        raise ValueError(f"{p}: cannot read sensors config: {err}") from err
    if not isinstance(data, dict):
        raise ValueError(f"{p}: sensors config must be a mapping, got {type(data).__name__}")
    try:
        return SensorsConfig(**data)
    except ValidationError as err:
        raise ValueError(f"{p}: invalid sensors config:\n{err}") from err


# --- sensors -------------------------------------------------------------------------------------


def _remainder_2pi(d: np.ndarray) -> np.ndarray:
    """``math.remainder(d, 2π)`` elementwise: exact for |d| < 3π, the range of a difference of
    two wrapped angles (d − 2πn is then exact for n ∈ {−1, 0, 1})."""
    return d - TWO_PI * np.round(d / TWO_PI)


def truth_at(ts: np.ndarray, times: np.ndarray, x: np.ndarray, t_prev: float | None,
             x_prev: np.ndarray | None) -> np.ndarray:
    """Truth rows (m, 12) at sample times ``ts`` (m,): the row of the first call time ``t`` with
    ``ts <= t + ε``, linearly interpolated towards the call before it (``t_prev``/``x_prev``
    before the first of ``times``; none before the first call ever), yaw along the shorter arc."""
    i = np.searchsorted(times + _EPS, ts)
    b, tb = x[i], times[i]
    interp = tb - ts > _EPS
    if x_prev is None:
        interp &= i > 0
    if not interp.any():
        return b
    j = np.flatnonzero(interp)
    ij = i[j]
    ta = np.concatenate(([t_prev if t_prev is not None else 0.0], times))[ij]
    a = np.vstack([x_prev if x_prev is not None else x[:1], x])[ij]
    w = np.clip((ts[j] - ta) / (tb[j] - ta), 0.0, 1.0)[:, None]
    d = b[j] - a
    d[:, YAW] = _remainder_2pi(d[:, YAW])
    b = b.copy()
    b[j] = a + w * d
    return b


class _Sensor:
    """Sampling schedule, noise stream and dead-time queue of one sensor; subclasses implement
    :meth:`measure` for the samples of a step."""

    name = ""

    def __init__(self, rate_hz: float, latency_s: float, rng: np.random.Generator):
        self.rate_hz, self.latency_s, self.rng = rate_hz, latency_s, rng
        self._next_k: int | None = None
        self._pending: collections.deque[tuple[float, Message]] = collections.deque()
        self._normals = np.zeros(0)
        self._ni = 0

    def normals(self, rows: int, cols: int) -> np.ndarray:
        """(rows, cols) standard-normal draws, the same numbers as ``rows`` draws of ``cols`` one
        after the other: ``rng`` is read in blocks of 4096 and a block's tail too short for a
        row is skipped, so the stream does not depend on how samples are grouped into steps."""
        out = np.empty((rows, cols))
        r = 0
        while r < rows:
            fit = (len(self._normals) - self._ni) // cols
            if fit == 0:
                self._normals, self._ni = self.rng.standard_normal(max(4096, cols)), 0
                fit = len(self._normals) // cols
            take = min(fit, rows - r)
            out[r:r + take] = self._normals[self._ni:self._ni + take * cols].reshape(take, cols)
            self._ni += take * cols
            r += take
        return out

    def due(self, t_first: float, t: float) -> np.ndarray:
        """Sample times (s) not yet taken up to ``t``; the first call starts at the first tick
        at or after its ``t_first``."""
        rate = self.rate_hz
        if self._next_k is None:
            self._next_k = math.ceil(t_first * rate - _EPS * rate)
        last = math.floor((t + _EPS) * rate)
        while last / rate > t + _EPS:
            last -= 1
        while (last + 1) / rate <= t + _EPS:
            last += 1
        k0, self._next_k = self._next_k, max(self._next_k, last + 1)
        return np.arange(k0, last + 1) / rate

    def sample(self, times: np.ndarray, x: np.ndarray, t_prev: float | None,
               x_prev: np.ndarray | None) -> list[Message]:
        """Take the samples due up to the last of ``times`` (truth rows ``x``) and return the
        messages whose dead time has passed by then, oldest first."""
        ts = self.due(float(times[0]), float(times[-1]))
        if len(ts):
            self.measure(ts, truth_at(ts, times, x, t_prev, x_prev))
        return self.release(float(times[-1]))

    def queue(self, ts: float, msg: Message | None) -> None:
        if msg is not None:
            self._pending.append((ts + self.latency_s, msg))

    def release(self, t: float) -> list[Message]:
        out = []
        while self._pending and self._pending[0][0] <= t + _EPS:
            out.append(self._pending.popleft()[1])
        return out

    def measure(self, ts: np.ndarray, x: np.ndarray) -> None:
        """Measure truth rows ``x`` (m, 12) at sample times ``ts`` (m,) and :meth:`queue` them."""
        raise NotImplementedError


class GnssSensor(_Sensor):
    """RTK-GNSS at the antenna: mode-dependent Gauss-Markov (or white) error, dropouts, and
    injected silence (:meth:`silence`: the receiver sends nothing)."""

    name = "gnss"
    SIGMA_FIELD = {"fixed": "sigma_fixed_m", "float": "sigma_float_m",
                   "standalone": "sigma_standalone_m"}
    FIX = {"fixed": FixType.RTK_FIXED, "float": FixType.RTK_FLOAT,
           "standalone": FixType.STANDALONE}

    def __init__(self, p: GnssSensorParams, rng: np.random.Generator):
        super().__init__(p.rate_hz, p.latency_s, rng)
        self.p = p
        self.writer = GnssWriter(p.ref_lat_deg, p.ref_lon_deg, p.ref_alt_m, p.protocol)
        self.enu: LocalEnu = self.writer.enu
        self._z = self.normals(1, 3)[0].tolist()  # unit-variance error state (east, north, up)
        self._phi = math.exp(-1.0 / (p.rate_hz * p.correlation_time_s)) \
            if p.correlation_time_s > 0 else 0.0
        self.silent: list[tuple[float, float]] = []  # (t_start, duration) s
        self.silenced = 0  # samples not sent

    def mode_at(self, t: float) -> str:
        mode = self.p.mode
        for start, m in self.p.mode_changes:
            if t + _EPS >= start:
                mode = m
        return mode

    def in_dropout(self, t: float) -> bool:
        return in_windows(t, self.p.dropouts)

    def silence(self, start_s: float, duration_s: float) -> None:
        """Send nothing for the samples taken in [start_s, start_s + duration_s) (s)."""
        self.silent.append((start_s, duration_s))

    def measure(self, ts: np.ndarray, x: np.ndarray) -> None:
        # the error state is a recursion: one sample after the other
        for t, row, n in zip(ts.tolist(), x.tolist(), self.normals(len(ts), 4).tolist()):
            self.queue(t, self._measure_one(t, row, n))

    def _measure_one(self, ts: float, row: list[float], n: list[float]) -> Message | None:
        p = self.p
        phi = self._phi
        k = math.sqrt(1.0 - phi * phi)
        self._z = [phi * z + k * w for z, w in zip(self._z, n)]
        x, y, yaw, v = row[X], row[Y], row[YAW], row[V]
        speed = v + p.speed_sigma_mps * n[3]
        trace = ((self.name, ts),)
        if in_windows(ts, self.silent):  # after the noise draws: the stream stays the same
            self.silenced += 1
            return None
        if self.in_dropout(ts):
            if p.dropout_output == "silent":
                return None
            fix, h_acc, east, north, up = FixType.NONE, float("inf"), 0.0, 0.0, 0.0
        else:
            mode = self.mode_at(ts)
            fix, sigma = self.FIX[mode], getattr(p, self.SIGMA_FIELD[mode])
            c, s = math.cos(yaw), math.sin(yaw)
            ax, ay = p.antenna_xy
            east = x + c * ax - s * ay + sigma * self._z[0]
            north = y + s * ax + c * ay + sigma * self._z[1]
            up = 2.0 * sigma * self._z[2]
            h_acc = sigma
        if p.output == "serial":
            data = self.writer.encode(ts, east, north, up, fix=fix, h_acc_m=h_acc,
                                      num_sv=p.num_sv, speed_mps=max(speed, 0.0),
                                      course_rad=yaw)
            return SerialChunk(stamp=ts, trace=trace, data=data, port=self.name)
        if fix is FixType.NONE:
            return GnssFix(stamp=ts, trace=trace)
        lat, lon, alt = (float(v) for v in self.enu.to_geodetic(east, north, up))
        return GnssFix(stamp=ts, trace=trace, lat_deg=lat, lon_deg=lon, alt_m=alt, east=east,
                       north=north, up=up, fix=fix, h_acc_m=h_acc, num_sv=p.num_sv,
                       speed_mps=max(speed, 0.0), course_rad=yaw)


class ImuSensor(_Sensor):
    """IMU at base_link on flat ground: gyro (0, 0, yaw rate), specific force (ax, ay, g). The
    samples released by one :meth:`SensorSuite.step` travel as one :class:`ImuBatch`."""

    name = "imu"

    def __init__(self, p: ImuParams, rng: np.random.Generator):
        super().__init__(p.rate_hz, p.latency_s, rng)
        self.p = p
        # gyro x, y, z (rad/s), accel x, y, z (m/s²)
        self.bias = np.array([*p.gyro_bias, *p.accel_bias], float)
        self._rw = np.repeat([p.gyro_bias_rw, p.accel_bias_rw], 3) * math.sqrt(1.0 / p.rate_hz)
        self._sigma = np.repeat([p.gyro_noise_std, p.accel_noise_std], 3)
        self._truth_cols = np.array([YAW_RATE, AX, AY])
        self._ts = np.zeros(0)
        self._meas = np.zeros((0, 6))  # taken, not yet released: gyro xyz, accel xyz

    def measure(self, ts: np.ndarray, x: np.ndarray) -> None:
        m = len(ts)
        if self._rw.any():  # per sample a bias step, then the white noise
            draws = self.normals(2 * m, 6)
            bias = np.cumsum(np.vstack([self.bias, self._rw * draws[0::2]]), axis=0)[1:]
            self.bias = bias[-1].copy()
            noise = draws[1::2]
        else:
            bias, noise = self.bias, self.normals(m, 6)
        meas = bias + self._sigma * noise
        meas[:, 2] += x[:, YAW_RATE]
        meas[:, 3] += x[:, AX]
        meas[:, 4] += x[:, AY]
        meas[:, 5] += self.p.gravity
        self._ts = np.concatenate((self._ts, ts))
        self._meas = np.vstack((self._meas, meas))

    def release(self, t: float) -> list[Message]:
        n = int(np.count_nonzero(self._ts + self.latency_s <= t + _EPS))
        if n == 0:
            return []
        ts, meas = self._ts[:n], self._meas[:n]
        self._ts, self._meas = self._ts[n:], self._meas[n:]
        newest = float(ts[-1])
        return [ImuBatch(stamp=newest, trace=((self.name, newest),), stamps=ts,
                         gyro=meas[:, :3], accel=meas[:, 3:])]


class MagSensor(_Sensor):
    name = "mag"

    def __init__(self, p: MagParams, rng: np.random.Generator):
        super().__init__(p.rate_hz, p.latency_s, rng)
        self.p = p

    def measure(self, ts: np.ndarray, x: np.ndarray) -> None:
        p = self.p
        yaw = x[:, YAW] + p.yaw_bias + p.yaw_noise_std * self.normals(len(ts), 1)[:, 0]
        for t, y in zip(ts.tolist(), yaw.tolist()):
            self.queue(t, MagHeading(stamp=t, trace=((self.name, t),),
                                     yaw=math.remainder(y, 2 * math.pi), sigma=p.yaw_noise_std))


def _quantise(v: np.ndarray, step: float) -> np.ndarray:
    """v rounded to multiples of ``step`` (half to even; 0: as is). A zero is +0.0, as an
    integer count of steps gives it: NumPy's rounding keeps the sign of -0.3's -0.0."""
    return (np.round(v / step) + 0.0) * step if step > 0 else v


class WheelSensor(_Sensor):
    name = "wheels"

    def __init__(self, p: WheelParams, rng: np.random.Generator):
        super().__init__(p.rate_hz, p.latency_s, rng)
        self.p = p

    def measure(self, ts: np.ndarray, x: np.ndarray) -> None:
        p = self.p
        noise = self.normals(len(ts), 5)
        rpm = _quantise(x[:, RPM] + p.rpm_noise_std * noise[:, :4], p.rpm_resolution)
        rpm = np.minimum(np.maximum(rpm, 0.0), p.rpm_max)
        steer = _quantise(x[:, STEER] + p.steer_noise_std * noise[:, 4], p.steer_resolution_rad)
        for t, (fl, fr, rl, rr), st in zip(ts.tolist(), rpm.tolist(), steer.tolist()):
            self.queue(t, WheelSpeeds(stamp=t, trace=((self.name, t),), fl_rpm=fl, fr_rpm=fr,
                                      rl_rpm=rl, rr_rpm=rr, steer_rad=st))


class PerceptionSensor(_Sensor):
    """Modelled cone perception (:class:`ConePerceptionModel`) on the camera's schedule."""

    name = "camera"

    def __init__(self, p: PerceptionParams, cones: tuple[np.ndarray, np.ndarray],
                 rng: np.random.Generator):
        super().__init__(p.rate_hz, p.latency_s, rng)
        self.model = ConePerceptionModel(p, cones[0], cones[1], rng, sensor=self.name)

    def measure(self, ts: np.ndarray, x: np.ndarray) -> None:
        for t, (px, py, yaw) in zip(ts.tolist(), x[:, :3].tolist()):
            self.queue(t, self.model.observe(px, py, yaw, t))


class SensorSuite:
    """All enabled sensors of a :class:`SensorsConfig`, driven by the simulator's clock.

    ``cones``: (xy (N,2) map frame, colour (N,)) for modelled perception; without it there is
    no perception output. Each sensor draws from its own child of ``rng`` (spawned in a fixed
    order), so the same seed gives the same messages.
    """

    def __init__(self, params: SensorsConfig, rng: np.random.Generator,
                 cones: tuple[np.ndarray, np.ndarray] | None = None):
        self.params = params
        g_gnss, g_imu, g_mag, g_wheel, g_cam = rng.spawn(5)
        self.sensors: list[_Sensor] = []
        self.gnss = GnssSensor(params.gnss, g_gnss) if params.gnss.enabled else None
        if self.gnss is not None:
            self.sensors.append(self.gnss)
        if params.imu.enabled:
            self.sensors.append(ImuSensor(params.imu, g_imu))
        if params.mag.enabled:
            self.sensors.append(MagSensor(params.mag, g_mag))
        if params.wheels.enabled:
            self.sensors.append(WheelSensor(params.wheels, g_wheel))
        if params.perception.enabled and cones is not None:
            self.sensors.append(PerceptionSensor(params.perception, cones, g_cam))
        self._t_prev: float | None = None
        self._x_prev: np.ndarray | None = None

    def sample(self, t: float, truth: Truth) -> list[Message]:
        """:meth:`step` over one instant ``t`` (s)."""
        return self.step((t,), (truth.row(),))

    def step(self, times, truths) -> list[Message]:
        """Take every sample due in (last call's time, ``times[-1]``] at the truth interpolated
        to its time between the instants ``times`` (s, rising) with truth rows ``truths``
        ((n, 12): :data:`TRUTH_COLUMNS`), and return the messages whose dead time has passed by
        ``times[-1]``, ordered by stamp (then by sensor, in the order of :attr:`sensors`)."""
        ts = np.asarray(times, dtype=float).reshape(-1)
        x = np.asarray(truths, dtype=float).reshape(len(ts), len(TRUTH_COLUMNS))
        if not len(ts):
            return []
        if not np.isfinite(ts).all():
            raise ValueError(f"sensor time must be finite, got {ts.tolist()}")
        if not np.isfinite(x).all():
            raise ValueError(f"truth holds NaN or inf at t={ts.tolist()}: {x.tolist()}")
        if (self._t_prev is not None and ts[0] < self._t_prev) or (np.diff(ts) < 0).any():
            raise ValueError(f"sensor time went backwards: {ts.tolist()} after {self._t_prev}")
        out: list[tuple[float, int, Message]] = []
        for i, s in enumerate(self.sensors):
            out.extend((m.stamp, i, m) for m in s.sample(ts, x, self._t_prev, self._x_prev))
        self._t_prev, self._x_prev = float(ts[-1]), x[-1]
        if len(out) > 1:
            out.sort(key=lambda e: e[:2])  # stable: a sensor's own messages keep their order
        return [m for _, _, m in out]
