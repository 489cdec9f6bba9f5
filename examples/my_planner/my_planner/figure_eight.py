"""The skidpad's figure of eight as a path, and a constant-speed profile along it.

Pure numpy, no fsactors import: the geometry can be tested on its own. Map frame, metres,
radians (yaw CCW from +x).
"""

from __future__ import annotations

import math

import numpy as np

RADIUS_M = 9.125  # FS rules: the centre line between the 15.25 m and 21.25 m circles


def skidpad_from_pose(x: float, y: float, yaw: float, entry_m: float, radius: float = RADIUS_M):
    """Circle centres (right, left) for a car at (x, y) facing the centre point ``entry_m``
    ahead, and the entry direction (yaw)."""
    d = np.array([math.cos(yaw), math.sin(yaw)])
    n = np.array([-d[1], d[0]])  # to the left
    c = np.array([x, y]) + entry_m * d
    return c - radius * n, c + radius * n, yaw


def figure_eight(right: np.ndarray, left: np.ndarray, entry_yaw: float, entry_m: float,
                 stop_m: float, spacing: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Waypoints (N,2) and curvature (N,) 1/m of the skidpad run: ``entry_m`` straight to the
    centre point between the circles, twice round the right circle (clockwise), twice round the
    left one, then straight on; the run stops ``stop_m`` past the centre. Returns the path and
    the arc length (m) of that stop. The path goes 5 m beyond it (something to aim at while
    stopping)."""
    right, left = np.asarray(right, float), np.asarray(left, float)
    c = 0.5 * (right + left)
    radius = 0.5 * float(np.hypot(*(left - right)))
    d = np.array([math.cos(entry_yaw), math.sin(entry_yaw)])
    entry = c + np.outer(np.arange(-entry_m, 0.0, spacing), d)
    n = max(int(math.ceil(2 * math.pi * radius / spacing)), 16)
    t = np.linspace(0.0, 4 * math.pi, 2 * n, endpoint=False)  # two laps, ends back at c
    a_r = math.atan2(*(c - right)[::-1])
    a_l = math.atan2(*(c - left)[::-1])
    ring_r = right + radius * np.column_stack([np.cos(a_r - t), np.sin(a_r - t)])
    ring_l = left + radius * np.column_stack([np.cos(a_l + t), np.sin(a_l + t)])
    exit_ = c + np.outer(np.arange(0.0, stop_m + 5.0 + 1e-9, spacing), d)
    xy = np.vstack([entry, ring_r, ring_l, exit_])
    kappa = np.concatenate([np.zeros(len(entry)), np.full(len(ring_r), -1.0 / radius),
                            np.full(len(ring_l), 1.0 / radius), np.zeros(len(exit_))])
    s_centre_out = float(arc_length(xy)[len(entry) + len(ring_r) + len(ring_l)])
    return xy, kappa, s_centre_out + stop_m


def constant_speed(xy: np.ndarray, kappa: np.ndarray, cruise: float, a_lat_max: float,
                   decel: float, stop_s: float) -> np.ndarray:
    """Speed (N,) m/s: ``cruise``, lower where the curvature would need more than
    ``a_lat_max`` (m/s²), braking at ``decel`` (m/s²) to rest at arc length ``stop_s`` and
    at rest after it. No acceleration ramp: the car accelerates as hard as its controller lets
    it up to the cruise speed."""
    s = arc_length(xy)
    corner = np.sqrt(a_lat_max / np.maximum(np.abs(kappa), 1e-9))
    brake = np.sqrt(2.0 * decel * np.clip(stop_s - s, 0.0, None))
    return np.minimum.reduce([np.full(len(s), cruise), corner, brake])


def arc_length(xy: np.ndarray) -> np.ndarray:
    """Cumulative distance (N,) along a polyline, from 0 (m)."""
    return np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))
