"""Simulated sensors: RTK-GNSS, IMU, magnetometer, wheel speeds and modelled cone perception, each
with a rate, a dead time (latency) and noise, configured by ``sensors.yaml`` (config search path).

Every sensor samples at ``k / rate_hz`` (run-clock seconds, k integer). A sample taken at ``ts``
measures the truth at ``ts`` (linearly interpolated between the two :meth:`SensorSuite.sample`
calls around it), is stamped ``ts`` with the trace ``((sensor, ts),)``, and is returned by the
first call whose ``t >= ts + latency_s``. Frames: map = local ENU, yaw CCW from east; body
(base_link) x forward, y left, z up. All randomness comes from the generator given to the suite.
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

from fsactors.configs import config_path
from fsactors.hw.gnss import LocalEnu
from fsactors.messages import (FixType, GnssFix, ImuSample, MagHeading, Message, SerialChunk,
                               WheelSpeeds)
from fsactors.sim.gnss_writer import GnssWriter
from fsactors.sim.perception_model import ConePerceptionModel, PerceptionParams
from fsactors.vehicle import VehicleParams

_EPS = 1e-9  # s, tolerance of the sample/release schedule against float round-off

Vec3 = tuple[float, float, float]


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

    def is_finite(self) -> bool:
        return all(map(math.isfinite, (self.x, self.y, self.yaw, self.v, self.yaw_rate, self.ax,
                                       self.ay, self.steer, *self.wheel_rpm)))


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


def _interp(a: Truth, b: Truth, w: float) -> Truth:
    """Truth a + w·(b − a), yaw along the shorter arc."""
    ra, rb = a.wheel_rpm, b.wheel_rpm
    return Truth(a.x + w * (b.x - a.x), a.y + w * (b.y - a.y),
                 a.yaw + w * math.remainder(b.yaw - a.yaw, 2 * math.pi),
                 a.v + w * (b.v - a.v), a.yaw_rate + w * (b.yaw_rate - a.yaw_rate),
                 a.ax + w * (b.ax - a.ax), a.ay + w * (b.ay - a.ay),
                 a.steer + w * (b.steer - a.steer),
                 (ra[0] + w * (rb[0] - ra[0]), ra[1] + w * (rb[1] - ra[1]),
                  ra[2] + w * (rb[2] - ra[2]), ra[3] + w * (rb[3] - ra[3])))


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
    """All simulated sensors (``sensors.yaml``)."""

    gnss: GnssSensorParams = GnssSensorParams()
    imu: ImuParams = ImuParams()
    mag: MagParams = MagParams()
    wheels: WheelParams = WheelParams()
    perception: PerceptionParams = PerceptionParams()


def load_sensors_config(path: str | Path | None = None) -> SensorsConfig:
    """Read and validate a sensors YAML (default: ``sensors.yaml`` on the config search path);
    errors name the file and the field."""
    p = Path(path) if path is not None else config_path("sensors.yaml")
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


class _Sensor:
    """Sampling schedule and dead-time queue of one sensor; subclasses implement measure()."""

    name = ""

    def __init__(self, rate_hz: float, latency_s: float, rng: np.random.Generator):
        self.rate_hz, self.latency_s, self.rng = rate_hz, latency_s, rng
        self._next_k: int | None = None
        self._pending: collections.deque[tuple[float, Message]] = collections.deque()
        self._normals: list[float] = []
        self._ni = 0

    def normals(self, k: int) -> list[float]:
        """k standard-normal draws (taken from ``rng`` in blocks: same seed, same stream)."""
        if self._ni + k > len(self._normals):
            self._normals, self._ni = self.rng.standard_normal(max(4096, k)).tolist(), 0
        out = self._normals[self._ni : self._ni + k]
        self._ni += k
        return out

    def due(self, t: float) -> list[float]:
        """Sample times not yet taken up to ``t``; the first call starts at the first tick >= t."""
        if self._next_k is None:
            self._next_k = math.ceil(t * self.rate_hz - _EPS * self.rate_hz)
        out = []
        while self._next_k / self.rate_hz <= t + _EPS:
            out.append(self._next_k / self.rate_hz)
            self._next_k += 1
        return out

    def push(self, ts: float, truth: Truth) -> None:
        msg = self.measure(ts, truth)
        if msg is not None:
            self._pending.append((ts + self.latency_s, msg))

    def release(self, t: float) -> list[Message]:
        out = []
        while self._pending and self._pending[0][0] <= t + _EPS:
            out.append(self._pending.popleft()[1])
        return out

    def measure(self, ts: float, truth: Truth) -> Message | None:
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
        self._z = self.normals(3)  # unit-variance error state (east, north, up)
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

    def measure(self, ts: float, truth: Truth) -> Message | None:
        p = self.p
        phi = self._phi
        n = self.normals(4)
        k = math.sqrt(1.0 - phi * phi)
        self._z = [phi * z + k * w for z, w in zip(self._z, n)]
        speed = truth.v + p.speed_sigma_mps * n[3]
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
            c, s = math.cos(truth.yaw), math.sin(truth.yaw)
            ax, ay = p.antenna_xy
            east = truth.x + c * ax - s * ay + sigma * self._z[0]
            north = truth.y + s * ax + c * ay + sigma * self._z[1]
            up = 2.0 * sigma * self._z[2]
            h_acc = sigma
        if p.output == "serial":
            data = self.writer.encode(ts, east, north, up, fix=fix, h_acc_m=h_acc,
                                      num_sv=p.num_sv, speed_mps=max(speed, 0.0),
                                      course_rad=truth.yaw)
            return SerialChunk(stamp=ts, trace=trace, data=data, port=self.name)
        if fix is FixType.NONE:
            return GnssFix(stamp=ts, trace=trace)
        lat, lon, alt = (float(v) for v in self.enu.to_geodetic(east, north, up))
        return GnssFix(stamp=ts, trace=trace, lat_deg=lat, lon_deg=lon, alt_m=alt, east=east,
                       north=north, up=up, fix=fix, h_acc_m=h_acc, num_sv=p.num_sv,
                       speed_mps=max(speed, 0.0), course_rad=truth.yaw)


class ImuSensor(_Sensor):
    """IMU at base_link on flat ground: gyro (0, 0, yaw rate), specific force (ax, ay, g)."""

    name = "imu"

    def __init__(self, p: ImuParams, rng: np.random.Generator):
        super().__init__(p.rate_hz, p.latency_s, rng)
        self.p = p
        self.bias = [*p.gyro_bias, *p.accel_bias]  # gyro x, y, z (rad/s), accel x, y, z (m/s²)

    def measure(self, ts: float, truth: Truth) -> Message:
        p, b = self.p, self.bias
        if p.gyro_bias_rw or p.accel_bias_rw:
            dt = math.sqrt(1.0 / p.rate_hz)
            rw = (p.gyro_bias_rw * dt,) * 3 + (p.accel_bias_rw * dt,) * 3
            b[:] = [bi + r * w for bi, r, w in zip(b, rw, self.normals(6))]
        n = self.normals(6)
        sg, sa = p.gyro_noise_std, p.accel_noise_std
        gx, gy, gz = b[0] + sg * n[0], b[1] + sg * n[1], b[2] + sg * n[2]
        ax, ay, az = b[3] + sa * n[3], b[4] + sa * n[4], b[5] + sa * n[5]
        return ImuSample(stamp=ts, trace=((self.name, ts),), gyro=(gx, gy, gz + truth.yaw_rate),
                         accel=(ax + truth.ax, ay + truth.ay, az + p.gravity))


class MagSensor(_Sensor):
    name = "mag"

    def __init__(self, p: MagParams, rng: np.random.Generator):
        super().__init__(p.rate_hz, p.latency_s, rng)
        self.p = p

    def measure(self, ts: float, truth: Truth) -> Message:
        yaw = truth.yaw + self.p.yaw_bias + self.p.yaw_noise_std * self.normals(1)[0]
        return MagHeading(stamp=ts, trace=((self.name, ts),),
                          yaw=math.remainder(yaw, 2 * math.pi), sigma=self.p.yaw_noise_std)


def _quantise(v: float, step: float) -> float:
    return round(v / step) * step if step > 0 else v


class WheelSensor(_Sensor):
    name = "wheels"

    def __init__(self, p: WheelParams, rng: np.random.Generator):
        super().__init__(p.rate_hz, p.latency_s, rng)
        self.p = p

    def measure(self, ts: float, truth: Truth) -> Message:
        p = self.p
        noise = self.normals(5)
        fl, fr, rl, rr = (min(max(_quantise(r + p.rpm_noise_std * n, p.rpm_resolution), 0.0),
                              p.rpm_max) for r, n in zip(truth.wheel_rpm, noise))
        steer = _quantise(truth.steer + p.steer_noise_std * noise[4], p.steer_resolution_rad)
        return WheelSpeeds(stamp=ts, trace=((self.name, ts),), fl_rpm=fl, fr_rpm=fr, rl_rpm=rl,
                           rr_rpm=rr, steer_rad=steer)


class PerceptionSensor(_Sensor):
    """Modelled cone perception (:class:`ConePerceptionModel`) on the camera's schedule."""

    name = "camera"

    def __init__(self, p: PerceptionParams, cones: tuple[np.ndarray, np.ndarray],
                 rng: np.random.Generator):
        super().__init__(p.rate_hz, p.latency_s, rng)
        self.model = ConePerceptionModel(p, cones[0], cones[1], rng, sensor=self.name)

    def measure(self, ts: float, truth: Truth) -> Message:
        return self.model.observe(truth.x, truth.y, truth.yaw, ts)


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
        self._truth_prev: Truth | None = None

    def sample(self, t: float, truth: Truth) -> list[Message]:
        """Take every sample due in (t_prev, t] at the truth interpolated to its time, and
        return the messages whose dead time has passed by ``t``, ordered by stamp."""
        if not math.isfinite(t):
            raise ValueError(f"sensor time must be finite, got {t}")
        if not truth.is_finite():
            raise ValueError(f"truth holds NaN or inf at t={t}: {truth}")
        if self._t_prev is not None and t < self._t_prev:
            raise ValueError(f"sensor time went backwards: {t} < {self._t_prev}")
        prev, t_prev = self._truth_prev, self._t_prev
        at: dict[float, Truth] = {}  # sensors sharing a sample time share its truth
        out: list[Message] = []
        for s in self.sensors:
            for ts in s.due(t):
                tr = at.get(ts)
                if tr is None:
                    if prev is None or t_prev is None or t - ts <= _EPS:
                        tr = truth
                    else:
                        w = min(max((ts - t_prev) / (t - t_prev), 0.0), 1.0)
                        tr = _interp(prev, truth, w)
                    at[ts] = tr
                s.push(ts, tr)
            out.extend(s.release(t))
        self._t_prev, self._truth_prev = t, truth
        if len(out) > 1:  # most calls release one message (the IMU's) or none
            order = {s.name: i for i, s in enumerate(self.sensors)}
            out.sort(key=lambda m: (m.stamp, order[m.trace[0][0]]))
        return out
