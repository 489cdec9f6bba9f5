"""Synthetic ground truth and sensor streams for testing and benchmarking the EKF.

A kinematic-bicycle lap (map frame, yaw CCW from +x) sampled at the IMU rate, and the sensor
samples a car would produce along it: IMU yaw rate and longitudinal specific force, rear wheel
speeds (rpm) with measured steering, GNSS fixes, magnetometer heading. Seeded, deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GNSS_SIGMA_M = {"rtk": 0.02, "float": 0.2, "standalone": 1.5}


@dataclass(frozen=True)
class Trajectory:
    """Ground truth at times ``t`` (s): x, y (m), yaw (rad), v (m/s), a (m/s²), steer (rad)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    a: np.ndarray
    steer: np.ndarray

    def at(self, t: float) -> tuple[float, float, float, float]:
        """(x, y, yaw, v) at the nearest sample to ``t``."""
        i = int(np.clip(np.searchsorted(self.t, t), 0, len(self.t) - 1))
        return self.x[i], self.y[i], self.yaw[i], self.v[i]


def bicycle_lap(duration_s: float = 60.0, rate_hz: float = 400.0, wheelbase: float = 1.53,
                v_mean: float = 9.0) -> Trajectory:
    """A smooth, winding drive: steering a sum of sinusoids (|δ| ≤ ~0.2 rad), speed
    ``v_mean ± 3`` m/s, integrated with the midpoint rule."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    steer = 0.12 * np.sin(2 * np.pi * t / 11.0) + 0.07 * np.sin(2 * np.pi * t / 4.3 + 1.0)
    v = v_mean + 3.0 * np.sin(2 * np.pi * t / 17.0)
    a = np.gradient(v, t)
    x, y, yaw = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    yaw[0] = 0.3
    dt = 1.0 / rate_hz
    for i in range(len(t) - 1):
        vm, dm = 0.5 * (v[i] + v[i + 1]), 0.5 * (steer[i] + steer[i + 1])
        ym = yaw[i] + 0.5 * dt * v[i] * math.tan(steer[i]) / wheelbase
        x[i + 1] = x[i] + dt * vm * math.cos(ym)
        y[i + 1] = y[i] + dt * vm * math.sin(ym)
        yaw[i + 1] = yaw[i] + dt * vm * math.tan(dm) / wheelbase
    yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    return Trajectory(t, x, y, yaw, v, a, steer)


def sensor_events(traj: Trajectory, gnss_sigma: float, seed: int = 0, wheelbase: float = 1.53,
                  wheel_radius: float = 0.2575, imu_hz: float = 400.0, wheel_hz: float = 100.0,
                  gnss_hz: float = 10.0, mag_hz: float = 10.0, gyro_sigma: float = 0.002,
                  accel_sigma: float = 0.05, rpm_sigma: float = 0.7,
                  steer_sigma: float = math.radians(0.2), mag_sigma: float = math.radians(5.0),
                  ) -> list[tuple[float, str, tuple]]:
    """Time-ordered ``(stamp, sensor, values)``: ``imu (gyro_z, accel_x)``,
    ``wheels (rl_rpm, rr_rpm, steer)``, ``gnss (east, north, h_acc)``, ``heading (yaw, sigma)``."""
    rng = np.random.default_rng(seed)
    rpm_per_mps = 60.0 / (2 * math.pi * wheel_radius)
    events: list[tuple[float, str, tuple]] = []
    base_hz = 1.0 / (traj.t[1] - traj.t[0])

    def every(hz: float) -> np.ndarray:
        return np.arange(0, len(traj.t), max(1, int(round(base_hz / hz))))

    for i in every(imu_hz):
        w = traj.v[i] * math.tan(traj.steer[i]) / wheelbase
        events.append((traj.t[i], "imu", (w + rng.normal(0, gyro_sigma),
                                           traj.a[i] + rng.normal(0, accel_sigma))))
    for i in every(wheel_hz):
        rpm = traj.v[i] * rpm_per_mps
        events.append((traj.t[i], "wheels", (rpm + rng.normal(0, rpm_sigma),
                                              rpm + rng.normal(0, rpm_sigma),
                                              traj.steer[i] + rng.normal(0, steer_sigma))))
    for i in every(gnss_hz):
        e, n = rng.normal(0, gnss_sigma, 2)
        events.append((traj.t[i], "gnss", (traj.x[i] + e, traj.y[i] + n, gnss_sigma)))
    for i in every(mag_hz):
        events.append((traj.t[i], "heading", (traj.yaw[i] + rng.normal(0, mag_sigma), mag_sigma)))
    order = {"wheels": 0, "imu": 1, "heading": 2, "gnss": 3}
    events.sort(key=lambda e: (e[0], order[e[1]]))
    return events
