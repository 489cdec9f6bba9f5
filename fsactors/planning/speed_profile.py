"""Speed profile on a waypoint path, and the lap-time integral (the oracle).

The limits are taken from the path's curvature as the car drives it: bounded by ``kappa_max``
(no FS track turns tighter than the rules' hairpin, so a line that does is bending at its
freshly mapped end, not with the track) and averaged over ``curvature_window`` metres (a
tracking controller drives a kink as a bend spread over about its lookahead). Per waypoint the
target speed is then the smallest of

* ``v_max``;
* the lateral-acceleration limit ``sqrt(a_lat_max / |κ|)``;
* the steering-rate limit: with the kinematic front-wheel angle ``δ(s) = atan(L κ(s))`` (clipped
  to the steer limit), ``dδ/dt = dδ/ds · v ≤ steer_rate_max`` gives ``v ≤ steer_rate_max /
  |dδ/ds|``. ``dδ/ds`` is taken over ``rate_window`` metres: a tracking controller spreads a
  curvature step (skidpad circle to circle) over about its lookahead, not over one waypoint;

then a forward pass (``v² ≤ v_prev² + 2 a ds``) and a backward pass (``v² ≤ v_next² +
2 a_brake ds``). Forward, ``a`` is ``a_accel`` or, with a :class:`DriveLimit`, the least of
``a_accel`` and what the car's drivetrain gives at that speed (the axles' torque limit at the
wheels less drag and rolling resistance), so the profile is one the car can follow at full
torque, not one it falls behind on every straight. A closed path is solved as a loop (the
passes start at the slowest point, which no pass can change). An optional stop: speed 0 from
arc length ``stop_s`` on (stop zones, end of a local horizon). Speeds in m/s, accelerations
m/s², lengths m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fsactors.planning.geometry import arc_length, as_points, curvature
from fsactors.vehicle import VehicleParams

G = 9.81  # m/s²


@dataclass(frozen=True)
class DriveLimit:
    """The car's forward acceleration at full torque (m/s²) at speed ``v`` (m/s):
    ``a(v) = (force − drag v²) / mass − rolling``, 0 from ``v_top`` on (the motors' speed
    limit). ``force``: N at the contact patches, ``drag``: N/(m/s)², ``rolling``: m/s²."""

    force: float
    mass: float
    drag: float = 0.0
    rolling: float = 0.0
    v_top: float = math.inf

    def __post_init__(self) -> None:
        vals = (self.force, self.mass, self.drag, self.rolling)
        if not all(np.isfinite(vals)) or self.force <= 0 or self.mass <= 0 or min(vals) < 0:
            raise ValueError(f"DriveLimit: force, mass > 0 and drag, rolling >= 0, got {vals}")
        if self.force / self.mass <= self.rolling or not self.v_top > 0:
            raise ValueError("DriveLimit: the car cannot move (force under its rolling "
                             "resistance, or v_top <= 0)")

    @classmethod
    def of(cls, car: VehicleParams) -> DriveLimit:
        """The envelope of the simulated car (fsactors.sim.vehicle): each driven axle's torque
        limit at the wheel radius, the same drag and rolling resistance, the motors' top
        speed."""
        return cls(car.axle_torque_max * len(car.driven_axles) / car.wheel_radius, car.mass,
                   car.drag_coeff, car.rolling_coeff * G, car.v_max_drivetrain)

    def accel(self, v):
        """Acceleration (m/s²) at full torque at speed ``v`` (m/s, scalar or array)."""
        a = (self.force - self.drag * np.square(v)) / self.mass - self.rolling
        return np.where(np.asarray(v) < self.v_top, a, 0.0)


@dataclass(frozen=True)
class SpeedLimits:
    """Vehicle and comfort limits for the profile (ADS-DV defaults). ``drive``: the car's
    acceleration envelope (None: ``a_accel`` at every speed); ``a_accel`` caps it."""

    v_max: float = 15.0
    a_lat_max: float = 9.81
    a_accel: float = 4.0
    a_brake: float = 6.0
    wheelbase: float = 1.53
    steer_max: float = 0.3665
    steer_rate_max: float = 1.0472
    rate_window: float = 2.0
    drive: DriveLimit | None = None
    kappa_max: float = math.inf  # 1/m
    curvature_window: float = 0.0  # m (0: each waypoint's own curvature)

    def __post_init__(self) -> None:
        for name in ("v_max", "a_lat_max", "a_accel", "a_brake", "wheelbase", "steer_max",
                     "steer_rate_max", "rate_window"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"SpeedLimits.{name} must be finite and > 0, got {value}")
        if not self.kappa_max > 0 or not (np.isfinite(self.curvature_window)
                                          and self.curvature_window >= 0):
            raise ValueError(f"SpeedLimits: kappa_max must be > 0 and curvature_window >= 0, got "
                             f"{self.kappa_max}, {self.curvature_window}")


@dataclass(frozen=True)
class Profile:
    """Arc length (N,), speed (N,), and the pointwise limit (N,) before the passes."""

    s: np.ndarray
    speed: np.ndarray
    limit: np.ndarray


def planning_curvature(s: np.ndarray, kappa: np.ndarray, lim: SpeedLimits, closed: bool,
                       total: float) -> np.ndarray:
    """The curvature (N,) 1/m the profile's limits are taken from: ``kappa`` at arc lengths
    ``s`` (N,) clipped to ``±kappa_max``, then its mean over ``curvature_window`` m centred on
    each waypoint (the heading change across the window over its length; an open path's window
    stops at its ends). ``total``: a closed path's loop length."""
    kappa = np.minimum(np.maximum(kappa, -lim.kappa_max), lim.kappa_max)
    h = 0.5 * lim.curvature_window
    if h <= 0 or len(s) < 3:
        return kappa
    if closed:
        ss, kk = np.concatenate([s - total, s, s + total, [s[0] + 2 * total]]), np.tile(kappa, 3)
        kk = np.append(kk, kappa[0])
        lo, hi = s - h, s + h
    else:
        ss, kk = s, kappa
        lo, hi = np.maximum(s - h, s[0]), np.minimum(s + h, s[-1])
    heading = np.concatenate([[0.0], np.cumsum(0.5 * (kk[1:] + kk[:-1]) * np.diff(ss))])
    span = hi - lo
    mean = (np.interp(hi, ss, heading) - np.interp(lo, ss, heading)) / np.maximum(span, 1e-9)
    return np.where(span > 1e-9, mean, kappa)


def _steer_rate_limit(s, kappa, lim: SpeedLimits, closed: bool, total: float) -> np.ndarray:
    delta = np.minimum(np.maximum(np.arctan(lim.wheelbase * kappa), -lim.steer_max),
                       lim.steer_max)  # np.clip, without its wrapper
    h = 0.5 * lim.rate_window
    if closed:
        ss = np.concatenate([s - total, s, s + total])
        dd = np.tile(delta, 3)
        ahead, behind = np.interp(s + h, ss, dd), np.interp(s - h, ss, dd)
        span = np.full_like(s, 2 * h)
    else:
        ahead, behind = np.interp(s + h, s, delta), np.interp(s - h, s, delta)
        span = np.minimum(s + h, s[-1]) - np.maximum(s - h, s[0])
    rate = np.abs(ahead - behind) / np.maximum(span, 1e-9)
    return np.where(rate > 1e-9, lim.steer_rate_max / np.maximum(rate, 1e-9), np.inf)


def _forward(v: np.ndarray, ds: np.ndarray, a: float) -> None:
    """In place: ``v[i] = min(v[i], sqrt(v[i-1]² + 2 a ds[i-1]))`` in order (Python floats: the
    same IEEE operations as on numpy scalars, without their per-element cost)."""
    vs, steps = v.tolist(), ds.tolist()
    for i in range(1, len(vs)):
        cap = math.sqrt(vs[i - 1] ** 2 + 2.0 * a * steps[i - 1])
        if vs[i] > cap:
            vs[i] = cap
    v[:] = vs


def _forward_drive(v: np.ndarray, ds: np.ndarray, a: float, drive: DriveLimit) -> None:
    """:func:`_forward` under the drive envelope as well: ``u = v²`` obeys ``du/ds = 2 (A −
    B u)`` at full torque (``A = force/mass − rolling``, ``B = drag/mass``), whose step over
    ``ds`` is exact: ``u₁ = u∞ + (u₀ − u∞) e^(−2 B ds)``, ``u∞ = A / B``."""
    A, B = drive.force / drive.mass - drive.rolling, drive.drag / drive.mass
    decay = np.exp(-2.0 * B * ds).tolist()
    vs, steps = v.tolist(), ds.tolist()
    u_inf = A / B if B > 0 else math.inf
    for i in range(1, len(vs)):
        u0 = vs[i - 1] ** 2
        u1 = (u_inf + (u0 - u_inf) * decay[i - 1]) if B > 0 else u0 + 2.0 * A * steps[i - 1]
        cap = math.sqrt(max(min(u0 + 2.0 * a * steps[i - 1], u1), 0.0))
        if vs[i] > cap:
            vs[i] = cap
    v[:] = vs


def _accelerate(v: np.ndarray, ds: np.ndarray, limits: SpeedLimits) -> None:
    if limits.drive is None:
        _forward(v, ds, limits.a_accel)
    else:
        _forward_drive(v, ds, limits.a_accel, limits.drive)


def speed_profile(
    xy: np.ndarray,
    limits: SpeedLimits = SpeedLimits(),
    closed: bool = False,
    kappa: np.ndarray | None = None,
    v_start: float | None = None,
    stop_s: float | None = None,
    v_end: float | None = None,
) -> Profile:
    """Target speeds on the waypoints ``xy`` (N,2). ``kappa`` (N,) defaults to the polyline's
    curvature (the limits take it through :func:`planning_curvature`). ``v_start`` pins the
    first speed (open paths: standing start = 0); ``stop_s`` makes the speed 0 from that arc
    length on; ``v_end`` caps the last speed of an open path (the end of a local horizon)."""
    xy = as_points(xy, "path")
    n = len(xy)
    if n == 0:
        return Profile(np.zeros(0), np.zeros(0), np.zeros(0))
    kappa = curvature(xy, closed) if kappa is None else np.asarray(kappa, float)
    if kappa.shape != (n,) or not np.isfinite(kappa).all():
        raise ValueError(f"curvature must be finite with shape ({n},), got {kappa.shape}")
    s = arc_length(xy)
    ds = s[1:] - s[:-1]
    total = s[-1] + (float(np.hypot(*(xy[0] - xy[-1]))) if closed else 0.0)
    kappa = planning_curvature(s, kappa, limits, closed, total)
    with np.errstate(divide="ignore"):
        v_lat = np.sqrt(limits.a_lat_max / np.abs(kappa))
    v_top = limits.v_max if limits.drive is None else min(limits.v_max, limits.drive.v_top)
    limit = np.minimum(v_top, v_lat)
    if n >= 2:
        limit = np.minimum(limit, _steer_rate_limit(s, kappa, limits, closed, total))
    if stop_s is not None:
        limit[s >= stop_s] = 0.0
    if v_end is not None and not closed:
        limit[-1] = min(limit[-1], max(v_end, 0.0))
    v = limit.copy()
    if v_start is not None:
        v[0] = min(v[0], max(v_start, 0.0))
    if closed and n >= 2:
        k = int(np.argmin(v))
        ds_loop = np.append(ds, total - s[-1])  # ds_loop[i] = distance from i to i+1 (mod n)
        order = np.roll(np.arange(n), -k)
        vv = np.append(v[order], v[k])
        step = np.append(ds_loop[order], 0.0)
        _accelerate(vv, step, limits)
        vb = vv[::-1].copy()
        _forward(vb, step[:-1][::-1], limits.a_brake)
        v[order] = vb[::-1][:-1]
    else:
        _accelerate(v, ds, limits)
        vb = v[::-1].copy()
        _forward(vb, ds[::-1], limits.a_brake)
        v = vb[::-1]
    return Profile(s, v, limit)


def lap_time(s: np.ndarray, v: np.ndarray, closed: bool = False, total: float | None = None) -> float:
    """Time (s) to drive the profile: ``Σ 2 ds / (v_i + v_{i+1})`` (exact for constant
    acceleration between waypoints). ``total`` is the loop length of a closed path (needed for
    the closing segment). Infinite if the profile stops before its end."""
    s, v = np.asarray(s, float), np.asarray(v, float)
    ds = np.diff(s)
    vs = v[:-1] + v[1:]
    if closed:
        if total is None:
            raise ValueError("lap_time: a closed profile needs its loop length")
        ds = np.append(ds, total - s[-1])
        vs = np.append(vs, v[-1] + v[0])
    if np.any((vs <= 0) & (ds > 0)):
        return float("inf")
    return float(np.sum(np.where(ds > 0, 2.0 * ds / np.maximum(vs, 1e-12), 0.0)))


def oracle_lap_time(
    centerline: np.ndarray, limits: SpeedLimits = SpeedLimits(), closed: bool = True,
    v_start: float | None = None,
) -> float:
    """The oracle: the same solver on a given centre line (N,2), its lap time in seconds.
    ``v_start=0`` for a standing start on an open or closed line."""
    xy = as_points(centerline, "centerline")
    if closed and v_start is not None:
        xy = np.vstack([xy, xy[:1]])  # a standing-start lap: open path once around
        closed = False
    prof = speed_profile(xy, limits, closed=closed, v_start=v_start)
    total = float(prof.s[-1] + np.hypot(*(xy[0] - xy[-1]))) if closed else None
    return lap_time(prof.s, prof.speed, closed, total)
