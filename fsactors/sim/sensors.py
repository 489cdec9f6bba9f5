"""Simulated sensors: RTK-GNSS, IMU, magnetometer, wheel speeds and modelled cone perception, each
with a rate, a dead time (latency) and noise, configured by ``sensors.yaml`` (config search path).

Every sensor samples at ``k / rate_hz`` (run-clock seconds, k integer). A sample taken at ``ts``
measures the truth at ``ts`` (linearly interpolated between the two instants around it that the
simulator passed to :meth:`SensorSuite.step`), is stamped ``ts`` with the trace
``((sensor, ts),)``, and is returned by the first step that reaches ``ts + latency_s``. The
simulator hands over a whole step (10 ms, the truth at each physics substep) at once; the IMU's
samples released in it travel as one :class:`ImuBatch`. The noise is drawn and scaled with
numpy a block of 4096 normals at a time, so a sample is a few float operations on its truth
(a step holds 1-4 samples per sensor: arrays that small cost more in call overhead than they
save). Frames: map = local ENU, yaw CCW from east; body (base_link) x forward, y left, z up.
All randomness comes from the generator given to the suite, each sensor drawing its numbers in
the same order however the instants are grouped into steps.
"""

from __future__ import annotations

import bisect
import collections
import itertools
import math
import operator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from fsactors.configs import config_path
from fsactors.hw.gnss import LocalEnu
from fsactors.messages import (FixType, GnssFix, ImuBatch, MagHeading, Message, SerialChunk,
                               WheelSpeeds)
from fsactors.sim.gnss_writer import GnssWriter
from fsactors.sim.perception_model import ConePerceptionModel, PerceptionParams
from fsactors.vehicle import VehicleParams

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


class Columns:
    """The truth columns a sensor reads (indices into :data:`TRUTH_COLUMNS`): ``get`` takes
    them from a row as a tuple."""

    __slots__ = ("get",)

    def __init__(self, *cols: int):
        self.get = operator.itemgetter(*cols) if len(cols) > 1 else lambda row: (row[cols[0]],)


class Instants:
    """The instants of one :meth:`SensorSuite.step`: times ``t`` (s, rising) with truth rows
    ``x`` (:data:`TRUTH_COLUMNS`), and the last instant of the step before (``t_prev``,
    ``x_prev``; None before the first step)."""

    __slots__ = ("t", "x", "t_eps", "t_prev", "x_prev", "_spans")

    def __init__(self, t: list[float], x: list[tuple[float, ...]], t_prev: float | None,
                 x_prev: tuple[float, ...] | None):
        self.t, self.x, self.t_prev, self.x_prev = t, x, t_prev, x_prev
        # (one instant, the usual call, without a comprehension's frame)
        self.t_eps = [ti + _EPS for ti in t] if len(t) > 1 else [t[0] + _EPS]
        self._spans: dict = {}  # instant → what interpolating before it needs

    def span(self, i: int) -> tuple | None:
        """What interpolating between instant ``i`` and the one before it needs: (that one's
        time s, the time from it to instant ``i`` s, its truth row, the row's change to instant
        ``i`` with the yaw's along the shorter arc); None before the first step ever. Computed
        once per step."""
        span = self._spans.get(i, False)
        if span is False:
            if i:
                ta, a = self.t[i - 1], self.x[i - 1]
            elif self.x_prev is not None:
                ta, a = self.t_prev, self.x_prev
            else:
                self._spans[i] = None
                return None
            b = self.x[i]
            diff = list(map(operator.sub, b, a))
            diff[YAW] = math.remainder(b[YAW] - a[YAW], TWO_PI)
            span = self._spans[i] = (ta, self.t[i] - ta, a, diff)
        return span

    def truth_at(self, ts: float, cols: Columns) -> tuple[float, ...]:
        """The truth at sample time ``ts`` in the columns ``cols``: the row of the first
        instant ``t`` with ``ts <= t + ε``, linearly interpolated towards the instant before
        it (none before the first step ever), yaw along the shorter arc."""
        i = bisect.bisect_left(self.t_eps, ts)
        if self.t[i] - ts <= _EPS:
            return cols.get(self.x[i])
        span = self.span(i)
        if span is None:
            return cols.get(self.x[i])
        ta, dt, a, diff = span
        w = (ts - ta) / dt
        w = 0.0 if 0.0 > w else 1.0 if 1.0 < w else w  # min(max(w, 0), 1), the same float
        out = []
        for ai, di in zip(cols.get(a), cols.get(diff)):  # a loop: cheaper than a comprehension
            out.append(ai + w * di)
        return tuple(out)


class _Sensor:
    """Sampling schedule, noise and dead-time queue of one sensor. Subclasses set ``draws``
    (standard normals per sample), turn each block of them into per-sample noise terms with
    numpy (:meth:`prepare`) and measure one sample from its truth row and terms
    (:meth:`measure`)."""

    name = ""
    draws = 0
    columns: Columns

    def __init__(self, rate_hz: float, latency_s: float, rng: np.random.Generator):
        self.rate_hz, self.latency_s, self.rng = rate_hz, latency_s, rng
        #: run time (s) before which :meth:`sample` has nothing to do: its next sample time or
        #: its next release, whichever is first (a step ending before it skips the sensor)
        self.wake = -math.inf
        self._next_k: int | None = None
        self._pending: collections.deque[tuple[float, Message]] = collections.deque()
        self._block = np.zeros(0)
        self._bi = 0  # numbers of the block used
        self._terms: list = []
        self._ti = 0

    def _room(self, k: int) -> None:
        """Make sure ``k`` unused normals are in the block: ``rng`` is read in blocks of 4096
        and a block's tail shorter than ``k`` is skipped, so the numbers depend only on the
        order of the draws, never on how samples are grouped into steps."""
        if self._bi + k > len(self._block):
            self._block, self._bi = self.rng.standard_normal(max(4096, k)), 0

    def normals(self, k: int) -> np.ndarray:
        """The next ``k`` standard normals of the stream."""
        self._room(k)
        self._bi += k
        return self._block[self._bi - k:self._bi]

    def _next_terms(self):
        """The noise terms of the next sample, from the current block's rows (all of them
        prepared at once when the block is first reached)."""
        if self._ti == len(self._terms):
            k = self.draws
            self._room(k)
            rows = (len(self._block) - self._bi) // k
            self._terms = self.prepare(self._block[self._bi:self._bi + rows * k].reshape(rows, k))
            self._bi += rows * k
            self._ti = 0
        self._ti += 1
        return self._terms[self._ti - 1]

    def prepare(self, draws: np.ndarray) -> list:
        """Per-sample noise terms of the draws (rows, ``draws``) of consecutive samples."""
        return draws.tolist()

    def due(self, t_first: float, t: float) -> range:
        """Sample indices k (time k / rate_hz) not yet taken up to ``t``; the first call starts
        at the first tick at or after its ``t_first``."""
        rate = self.rate_hz
        if self._next_k is None:
            self._next_k = math.ceil(t_first * rate - _EPS * rate)
        k0 = k = self._next_k
        t += _EPS
        while k / rate <= t:
            k += 1
        self._next_k = k
        return range(k0, k)

    def sample(self, step: Instants) -> list[Message]:
        """Take the samples due up to the step's last instant and return the messages whose
        dead time has passed by then, oldest first."""
        rate, lat, cols, pending = self.rate_hz, self.latency_s, self.columns, self._pending
        times = step.t
        for k in self.due(times[0], times[-1]):
            ts = k / rate
            if self._ti < len(self._terms):  # _next_terms without the call, within a block
                terms = self._terms[self._ti]
                self._ti += 1
            else:
                terms = self._next_terms()
            msg = self.measure(ts, step.truth_at(ts, cols), terms)
            if msg is not None:
                pending.append((ts + lat, msg))
        if not pending:
            self.wake = self._next_k / rate
            return []
        t = times[-1] + _EPS
        out = []
        while pending and pending[0][0] <= t:
            out.append(pending.popleft()[1])
        self._set_wake(pending[0][0] if pending else math.inf)
        return out

    def _set_wake(self, release: float) -> None:
        """:attr:`wake` from the next release time (s) and the schedule's next sample."""
        nxt = self._next_k / self.rate_hz
        self.wake = release if release < nxt else nxt

    def measure(self, ts: float, x: tuple[float, ...], terms) -> Message | None:
        """The sample taken at ``ts`` (s) of the truth ``x`` in :attr:`columns` with its
        noise ``terms``."""
        raise NotImplementedError


class GnssSensor(_Sensor):
    """RTK-GNSS at the antenna: mode-dependent Gauss-Markov (or white) error, dropouts, and
    injected silence (:meth:`silence`: the receiver sends nothing)."""

    name = "gnss"
    draws = 4  # error state east, north, up; speed
    columns = Columns(X, Y, YAW, V)
    SIGMA_FIELD = {"fixed": "sigma_fixed_m", "float": "sigma_float_m",
                   "standalone": "sigma_standalone_m"}
    FIX = {"fixed": FixType.RTK_FIXED, "float": FixType.RTK_FLOAT,
           "standalone": FixType.STANDALONE}

    def __init__(self, p: GnssSensorParams, rng: np.random.Generator):
        super().__init__(p.rate_hz, p.latency_s, rng)
        self.p = p
        self.writer = GnssWriter(p.ref_lat_deg, p.ref_lon_deg, p.ref_alt_m, p.protocol)
        self.enu: LocalEnu = self.writer.enu
        self._z = self.normals(3).tolist()  # unit-variance error state (east, north, up)
        self._phi = math.exp(-1.0 / (p.rate_hz * p.correlation_time_s)) \
            if p.correlation_time_s > 0 else 0.0
        self._k = math.sqrt(1.0 - self._phi * self._phi)  # the innovation's weight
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

    def measure(self, ts: float, x: tuple[float, ...], n: list[float]) -> Message | None:
        p = self.p
        phi, k, (z0, z1, z2) = self._phi, self._k, self._z
        # a recursion: sample by sample
        self._z = [phi * z0 + k * n[0], phi * z1 + k * n[1], phi * z2 + k * n[2]]
        x0, y0, yaw, v = x
        speed = v + p.speed_sigma_mps * n[3]
        trace = ((self.name, ts),)
        if self.silent and in_windows(ts, self.silent):  # after the noise draws: the stream
            self.silenced += 1  # stays the same
            return None
        if p.dropouts and self.in_dropout(ts):
            if p.dropout_output == "silent":
                return None
            fix, h_acc, east, north, up = FixType.NONE, float("inf"), 0.0, 0.0, 0.0
        else:
            mode = self.mode_at(ts)
            fix, sigma = self.FIX[mode], getattr(p, self.SIGMA_FIELD[mode])
            c, s = math.cos(yaw), math.sin(yaw)
            ax, ay = p.antenna_xy
            east = x0 + c * ax - s * ay + sigma * self._z[0]
            north = y0 + s * ax + c * ay + sigma * self._z[1]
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
    columns = Columns(YAW_RATE, AX, AY)

    def __init__(self, p: ImuParams, rng: np.random.Generator):
        super().__init__(p.rate_hz, p.latency_s, rng)
        self.p = p
        # gyro x, y, z (rad/s), accel x, y, z (m/s²)
        self.bias = np.array([*p.gyro_bias, *p.accel_bias], float)
        self._rw = np.repeat([p.gyro_bias_rw, p.accel_bias_rw], 3) * math.sqrt(1.0 / p.rate_hz)
        self._sigma = np.repeat([p.gyro_noise_std, p.accel_noise_std], 3)
        # per sample: a bias step (with a random walk), then the white noise
        self.draws = 12 if self._rw.any() else 6
        self._stamps: list[float] = []  # the samples taken, not yet released (s)
        self._flat: list[float] = []  # their ts, gyro, accel: 7 values a sample

    def prepare(self, draws: np.ndarray) -> list:
        """bias + σ·noise of each sample (the bias walked sample by sample: a running sum)."""
        if self.draws == 12:
            bias = np.cumsum(np.vstack([self.bias, self._rw * draws[:, :6]]), axis=0)[1:]
            self.bias = bias[-1].copy()
            return (bias + self._sigma * draws[:, 6:]).tolist()
        return (self.bias + self._sigma * draws).tolist()

    def sample(self, step: Instants) -> list[Message]:
        rate, g, stamps, flat = self.rate_hz, self.p.gravity, self._stamps, self._flat
        times, xs, t_eps = step.t, step.x, step.t_eps
        terms = self._terms
        # Instants.truth_at for the three columns, written out: a 400 Hz sensor's hot path
        for k in self.due(times[0], times[-1]):
            ts = k / rate
            i = bisect.bisect_left(t_eps, ts) if len(t_eps) > 1 else 0
            b = xs[i]
            span = None if times[i] - ts <= _EPS else step.span(i)
            if span is None:
                wz, ax, ay = b[YAW_RATE], b[AX], b[AY]
            else:
                ta, dt, a, d = span
                w = (ts - ta) / dt
                w = 0.0 if 0.0 > w else 1.0 if 1.0 < w else w
                wz, ax, ay = (a[YAW_RATE] + w * d[YAW_RATE], a[AX] + w * d[AX],
                              a[AY] + w * d[AY])
            if self._ti < len(terms):  # _next_terms without the call, within a block
                e = terms[self._ti]
                self._ti += 1
            else:
                e = self._next_terms()
                terms = self._terms
            stamps.append(ts)
            flat += (ts, e[0], e[1], e[2] + wz, e[3] + ax, e[4] + ay, e[5] + g)
        t, lat = times[-1] + _EPS, self.latency_s
        n = 0
        for ts in stamps:
            if ts + lat > t:
                break
            n += 1
        if n == 0:
            self._set_wake(stamps[0] + lat if stamps else math.inf)
            return []
        newest = stamps[n - 1]
        del stamps[:n]
        self._set_wake(stamps[0] + lat if stamps else math.inf)
        # one flat list: numpy reads it several times faster than nested rows
        arr = np.array(flat[:7 * n]).reshape(n, 7)
        del flat[:7 * n]
        return [ImuBatch(stamp=newest, trace=((self.name, newest),), stamps=arr[:, 0],
                         gyro=arr[:, 1:4], accel=arr[:, 4:7])]


class MagSensor(_Sensor):
    name = "mag"
    draws = 1
    columns = Columns(YAW)

    def __init__(self, p: MagParams, rng: np.random.Generator):
        super().__init__(p.rate_hz, p.latency_s, rng)
        self.p = p

    def prepare(self, draws: np.ndarray) -> list:
        return (self.p.yaw_noise_std * draws[:, 0]).tolist()

    def measure(self, ts: float, x: tuple[float, ...], e: float) -> Message:
        yaw = x[0] + self.p.yaw_bias + e
        return MagHeading(stamp=ts, trace=((self.name, ts),),
                          yaw=math.remainder(yaw, TWO_PI), sigma=self.p.yaw_noise_std)


class WheelSensor(_Sensor):
    name = "wheels"
    draws = 5
    columns = Columns(STEER, *range(RPM.start, RPM.stop))

    def __init__(self, p: WheelParams, rng: np.random.Generator):
        super().__init__(p.rate_hz, p.latency_s, rng)
        self.p = p

    def prepare(self, draws: np.ndarray) -> list:
        return (draws * np.repeat([self.p.rpm_noise_std, self.p.steer_noise_std], [4, 1])).tolist()

    def measure(self, ts: float, x: tuple[float, ...], e: list[float]) -> Message:
        p = self.p
        res, top = p.rpm_resolution, p.rpm_max
        steer, fl, fr, rl, rr = x
        # the four wheels written out (a loop costs more than its work); v quantised to a
        # step q: round(v / q) * q (q = 0: not quantised); then min(max(v, 0), top), the
        # same float without the builtins' calls
        fl, fr, rl, rr = fl + e[0], fr + e[1], rl + e[2], rr + e[3]
        if res > 0:
            fl, fr = round(fl / res) * res, round(fr / res) * res
            rl, rr = round(rl / res) * res, round(rr / res) * res
        fl = 0.0 if 0.0 > fl else top if top < fl else fl
        fr = 0.0 if 0.0 > fr else top if top < fr else fr
        rl = 0.0 if 0.0 > rl else top if top < rl else rl
        rr = 0.0 if 0.0 > rr else top if top < rr else rr
        steer += e[4]
        q = p.steer_resolution_rad
        if q > 0:
            steer = round(steer / q) * q
        return WheelSpeeds(stamp=ts, trace=((self.name, ts),), fl_rpm=fl, fr_rpm=fr, rl_rpm=rl,
                           rr_rpm=rr, steer_rad=steer)


class PerceptionSensor(_Sensor):
    """Modelled cone perception (:class:`ConePerceptionModel`, which draws its own numbers) on
    the camera's schedule."""

    name = "camera"
    columns = Columns(X, Y, YAW)

    def __init__(self, p: PerceptionParams, cones: tuple[np.ndarray, np.ndarray],
                 rng: np.random.Generator):
        super().__init__(p.rate_hz, p.latency_s, rng)
        self.model = ConePerceptionModel(p, cones[0], cones[1], rng, sensor=self.name)

    def _next_terms(self) -> None:
        return None

    def measure(self, ts: float, x: tuple[float, ...], terms: None) -> Message:
        return self.model.observe(*x, ts)


_STAMP = operator.attrgetter("stamp")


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
        self._x_prev: tuple[float, ...] | None = None

    def sample(self, t: float, truth: Truth) -> list[Message]:
        """:meth:`step` over one instant ``t`` (s)."""
        return self.step([t], [truth.row()])

    def step(self, times: list[float], truths: list[tuple[float, ...]]) -> list[Message]:
        """Take every sample due in (last call's time, ``times[-1]``] at the truth interpolated
        to its time between the instants ``times`` (s, rising) with truth rows ``truths``
        (:data:`TRUTH_COLUMNS`), and return the messages whose dead time has passed by
        ``times[-1]``, ordered by stamp (then by sensor, in the order of :attr:`sensors`)."""
        if not times:
            return []
        if not self._plausible(times, truths):
            self._check(times, truths)
        step = Instants(times, truths, self._t_prev, self._x_prev)
        released = []  # each sensor's messages, oldest first
        end = times[-1] + _EPS
        for s in self.sensors:
            if s.wake > end:  # no sample due and nothing to release (exactly their tests)
                continue
            msgs = s.sample(step)
            if msgs:
                released.append(msgs)
        self._t_prev, self._x_prev = times[-1], truths[-1]
        if len(released) < 2:
            return released[0] if released else []
        out = []
        for msgs in released:
            out += msgs
        out.sort(key=_STAMP)  # stable: equal stamps keep the sensors' order, and their own
        return out

    def _plausible(self, times: list[float], truths: list[tuple[float, ...]]) -> bool:
        """True if :meth:`_check` would pass, tested with fewer calls: a sum of floats is
        finite only if each of them is, and rising times are finite between finite ends
        (False may still pass :meth:`_check`: a finite sum can overflow)."""
        if len(truths) != len(times):
            return False
        cols, total = len(TRUTH_COLUMNS), 0.0
        for x in truths:
            if len(x) != cols:
                return False
            total += sum(x)
        t0, t1 = times[0], times[-1]
        prev = self._t_prev if self._t_prev is not None else t0
        return (math.isfinite(total) and math.isfinite(t0) and math.isfinite(t1)
                and prev <= t0 and (len(times) == 1 or all(map(operator.le, times, times[1:]))))

    def _check(self, times: list[float], truths: list[tuple[float, ...]]) -> None:
        """Raise ValueError (naming what is wrong) unless there is a row of every truth column
        per instant, all finite, and the times are finite and rise from the last call's."""
        if len(truths) != len(times) or set(map(len, truths)) != {len(TRUTH_COLUMNS)}:
            raise ValueError(f"{len(times)} instants need as many truth rows of "
                             f"{len(TRUTH_COLUMNS)} values, got {[len(x) for x in truths]}")
        if not all(map(math.isfinite, times)):
            raise ValueError(f"sensor time must be finite, got {times}")
        if not all(map(math.isfinite, itertools.chain.from_iterable(truths))):
            raise ValueError(f"truth holds NaN or inf at t={times}: {truths}")
        prev = self._t_prev if self._t_prev is not None else -math.inf
        if not all(map(operator.le, [prev, *times], times)):
            raise ValueError(f"sensor time went backwards: {times} after {self._t_prev}")
