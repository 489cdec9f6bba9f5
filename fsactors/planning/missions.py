"""Reference paths and driving logic per FS mission (pure).

* Skidpad: entry straight, right circle twice, left circle twice, exit straight and stop, from
  the two circle centres (centre-line radius 9.125 m) and the entry direction.
* Acceleration: straight along the lane, braking to a stop at a given distance (in the zone).
* Autocross: one discovery lap in local mode, then stop. Trackdrive: discovery lap, global mode
  for the rest, stop after lap 10 (:func:`driving_phase`).
* Inspection: a steering sine sweep and a slow drivetrain spin with no motion
  (:class:`InspectionSequence`, a command generator over time).

Map frame (ENU, yaw CCW from +x), metres, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fsactors.planning.geometry import arc_length, as_points, resample

SKIDPAD_RADIUS = 9.125  # m, centre line of each circle
MISSIONS = ("skidpad", "acceleration", "autocross", "trackdrive", "inspection")


@dataclass(frozen=True)
class MissionPath:
    """A fixed reference path (N,2) with its curvature (N,), where to be stopped (arc length,
    m) and the arc length at which each named section starts."""

    xy: np.ndarray
    curvature: np.ndarray
    stop_s: float | None
    sections: tuple[tuple[str, float], ...]


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    n = float(np.hypot(*v))
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"direction must be a finite non-zero 2-vector, got {v}")
    return v / n


def skidpad_path(
    center_right,
    center_left,
    entry_dir,
    radius: float = SKIDPAD_RADIUS,
    entry_length: float = 15.0,
    exit_length: float = 25.0,
    stop_after: float = 12.0,
    spacing: float = 0.25,
    tol: float = 0.5,
) -> MissionPath:
    """The skidpad sequence. ``center_right``/``center_left``: circle centres (map, m);
    ``entry_dir``: direction of travel through the centre (2-vector). The path starts
    ``entry_length`` m before the centre point, and ends ``exit_length`` m after it; the stop is
    ``stop_after`` m past the centre (the middle of the exit zone). ValueError if the layout is
    inconsistent (centres not 2·radius apart within ``tol``, right centre not on the right)."""
    cr, cl = np.asarray(center_right, float), np.asarray(center_left, float)
    d = _unit(entry_dir)
    gap = float(np.hypot(*(cr - cl)))
    if not np.isfinite(gap) or abs(gap - 2 * radius) > tol:
        raise ValueError(f"skidpad centres are {gap:.3f} m apart, expected {2 * radius:.3f} m")
    c = 0.5 * (cr + cl)
    left_n = np.array([-d[1], d[0]])
    if float((cr - c) @ left_n) > -0.9 * radius:
        raise ValueError("skidpad: center_right is not on the right of the entry direction")
    if abs(float(_unit(cl - cr) @ d)) > 0.1:
        raise ValueError("skidpad: the entry direction must be perpendicular to the centre line")
    entry = np.array([c - d * entry_length, c])
    n_circ = max(int(np.ceil(2 * math.pi * radius / spacing)), 16)
    phi0_r = math.atan2(*(c - cr)[::-1])
    phi0_l = math.atan2(*(c - cl)[::-1])
    t = np.linspace(0.0, 4 * math.pi, 2 * n_circ + 1)
    right = cr + radius * np.column_stack([np.cos(phi0_r - t), np.sin(phi0_r - t)])
    left = cl + radius * np.column_stack([np.cos(phi0_l + t), np.sin(phi0_l + t)])
    exit_ = np.array([c, c + d * exit_length])
    e = resample(entry, spacing)
    x = resample(exit_, spacing)
    xy = np.vstack([e, right[1:], left[1:], x[1:]])
    kappa = np.concatenate([
        np.zeros(len(e)), np.full(2 * n_circ, -1 / radius), np.full(2 * n_circ, 1 / radius),
        np.zeros(len(x) - 1),
    ])
    s = arc_length(xy)
    s_c = s[len(e) - 1]
    s_right = s[len(e) - 1 + 2 * n_circ] - s_c
    sections = (
        ("entry", 0.0), ("right_1", s_c), ("right_2", s_c + 0.5 * s_right),
        ("left_1", s_c + s_right), ("left_2", s_c + s_right + 0.5 * s_right),
        ("exit", s_c + 2 * s_right),
    )
    return MissionPath(xy, kappa, s_c + 2 * s_right + stop_after, sections)


def skidpad_from_start(
    pose: tuple[float, float, float], entry_length: float = 15.0, radius: float = SKIDPAD_RADIUS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Circle centres (right, left) and entry direction of the FS skidpad layout for a car at the
    start ``pose`` (x, y, yaw), facing the centre point ``entry_length`` m ahead."""
    d = np.array([math.cos(pose[2]), math.sin(pose[2])])
    c = np.array(pose[:2], float) + d * entry_length
    left_n = np.array([-d[1], d[0]])
    return c - radius * left_n, c + radius * left_n, d


def acceleration_path(
    start_xy, direction, length: float = 75.0, stop_s: float = 75.0 + 50.0,
    exit_length: float = 100.0, spacing: float = 0.5,
) -> MissionPath:
    """Straight acceleration lane from ``start_xy`` along ``direction``: ``length`` m to the
    finish line, then ``exit_length`` m of exit lane; the car is to be stopped at ``stop_s`` m
    (inside the exit zone). ValueError if the stop is not after the finish or past the lane."""
    d = _unit(direction)
    if not (length < stop_s <= length + exit_length):
        raise ValueError(f"stop_s {stop_s} m must lie in the exit lane ({length}, "
                         f"{length + exit_length}] m")
    p0 = np.asarray(start_xy, float)
    xy = resample(np.array([p0, p0 + d * (length + exit_length)]), spacing)
    return MissionPath(xy, np.zeros(len(xy)), float(stop_s),
                       (("straight", 0.0), ("exit", float(length))))


def fit_lane(left: np.ndarray, right: np.ndarray, heading) -> tuple[np.ndarray, np.ndarray] | None:
    """A straight lane from its mapped cones: the common direction of two parallel lines through
    the ``left`` and ``right`` cones (total least squares on each side's centred cones) and a
    point on the midline between them. Returns (point, unit direction along ``heading``), or None
    without a cone on each side and two on one of them. Map frame, m."""
    sides = [as_points(c, "lane cones") for c in (left, right)]
    if min(len(c) for c in sides) < 1 or max(len(c) for c in sides) < 2:
        return None
    centred = np.vstack([c - c.mean(axis=0) for c in sides])
    d = np.linalg.svd(centred, full_matrices=False)[2][0]
    d = d if d @ _unit(heading) >= 0 else -d
    return 0.5 * (sides[0].mean(axis=0) + sides[1].mean(axis=0)), d


def stop_s_in_zone(path_xy: np.ndarray, zone: np.ndarray) -> float:
    """Arc length (m) along ``path_xy`` closest to the centroid of a stop-zone polygon (K,2)."""
    xy, poly = as_points(path_xy, "path"), as_points(zone, "stop zone")
    if len(poly) < 3 or len(xy) < 2:
        raise ValueError("stop zone needs ≥ 3 corners and the path ≥ 2 points")
    centroid = poly.mean(axis=0)
    s = arc_length(xy)
    return float(s[int(np.argmin(np.hypot(*(xy - centroid).T)))])


@dataclass(frozen=True)
class DrivingPhase:
    """What the planner does now: ``mode`` "local" | "global" | "fixed" | "inspection", and
    whether to bring the car to a stop."""

    mode: str
    stop: bool


def driving_phase(
    mission: str, laps_completed: int, finish_reached: bool, loop_closed: bool,
    total_laps: int = 10,
) -> DrivingPhase:
    """The planning phase of a mission from the awareness (laps, finish) and the mapper (loop
    closure). Autocross: local, stop after the finish of lap 1. Trackdrive: local until the loop
    is closed, then global; stop after ``total_laps``."""
    if mission not in MISSIONS:
        raise ValueError(f"unknown mission {mission!r}; expected one of {MISSIONS}")
    if mission in ("skidpad", "acceleration"):
        return DrivingPhase("fixed", finish_reached)
    if mission == "inspection":
        return DrivingPhase("inspection", False)
    if mission == "autocross":
        return DrivingPhase("local", finish_reached or laps_completed >= 1)
    mode = "global" if loop_closed and laps_completed >= 1 else "local"
    return DrivingPhase(mode, laps_completed >= total_laps)


@dataclass(frozen=True)
class InspectionSequence:
    """Static inspection (car jacked up): a steering sine sweep, then a slow drivetrain spin,
    then brake to rest. ``command(t)`` gives (steer rad, accel m/s², target_speed m/s, done).

    The sweep has amplitude ``amplitude · steer_max`` and a frequency low enough that the peak
    rate ``2π f A`` stays within ``steer_rate_max``; during it the motion command is zero. The
    spin asks for a small acceleration up to ``spin_speed`` (wheel surface speed, m/s)."""

    steer_max: float = 0.3665
    steer_rate_max: float = 1.0472
    amplitude: float = 0.9
    sweep_hz: float = 0.25
    sweep_s: float = 12.0
    spin_speed: float = 1.0
    spin_accel: float = 0.5
    spin_s: float = 10.0
    brake_s: float = 3.0
    brake_accel: float = -1.0

    @property
    def frequency(self) -> float:
        """Sweep frequency (Hz), lowered if needed so the steering rate stays within its limit."""
        a = self.amplitude * self.steer_max
        return min(self.sweep_hz, 0.9 * self.steer_rate_max / (2 * math.pi * a))

    @property
    def duration(self) -> float:
        return self.sweep_s + self.spin_s + self.brake_s

    def command(self, t: float) -> tuple[float, float, float, bool]:
        if not np.isfinite(t) or t < 0:
            return 0.0, 0.0, 0.0, False
        if t < self.sweep_s:
            f = self.frequency
            if t >= math.floor(f * self.sweep_s) / f:  # whole cycles only: end centred
                return 0.0, 0.0, 0.0, False
            steer = self.amplitude * self.steer_max * math.sin(2 * math.pi * f * t)
            return float(steer), 0.0, 0.0, False
        if t < self.sweep_s + self.spin_s:
            return 0.0, self.spin_accel, self.spin_speed, False
        if t < self.duration:
            return 0.0, self.brake_accel, 0.0, False
        return 0.0, 0.0, 0.0, True
