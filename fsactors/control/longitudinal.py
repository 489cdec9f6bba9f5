"""Longitudinal control: acceleration demand from the speed error, and its split into an axle
torque demand or a brake demand (never both) as the ADS-DV takes it.

``a = gain · (v_t − v)`` (the paper: gain 0.5), clipped to ``[-a_brake, a_accel]``, with an
optional preview term ``min_j (v_j² − v²) / (2 d_j)`` over points ``d_j`` spread up to a
preview distance ``d_p`` ahead: the largest constant acceleration that keeps the car at or under
the profile speed ``v_j`` at each of them. On the profile it equals the profile's own
acceleration (so a braking ramp is followed instead of lagged by the P term's 2 s time
constant); off the profile it adds the missing correction. Aiming at the end point alone
accelerated a car that was over the bound at a corner's apex towards the faster exit, over the
profile and past the planned lateral acceleration (a bench/driving.py circuit; bench/README.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fsactors.vehicle import VehicleParams

G = 9.81  # m/s²


@dataclass(frozen=True)
class SpeedController:
    """P speed controller with optional preview; gain in 1/s, accelerations in m/s²,
    ``t_preview`` in s (preview distance ``max(v t_preview, d_min)`` m)."""

    gain: float = 0.5
    feedforward: bool = False
    a_accel: float = 4.0
    a_brake: float = 6.0
    t_preview: float = 0.5
    d_min: float = 1.0
    n_preview: int = 4

    def preview_distance(self, v: float) -> float:
        return max(v * self.t_preview, self.d_min)

    def preview_points(self, v: float) -> np.ndarray:
        """Distances ahead (m, ascending, ending at :meth:`preview_distance`, none under
        ``d_min``) at which the profile speed is previewed."""
        d = self.preview_distance(v) * np.arange(1, self.n_preview + 1) / self.n_preview
        return np.maximum(d, self.d_min)

    def accel(self, v: float, v_target: float, v_preview=None) -> float:
        """Acceleration demand (m/s²) at speed ``v`` towards ``v_target`` (m/s); ``v_preview``
        (used with ``feedforward``) is the profile speed at each of :meth:`preview_points`, or a
        scalar: the speed at the last one."""
        a = self.gain * (v_target - v)
        if self.feedforward and v_preview is not None:
            vp = np.atleast_1d(np.asarray(v_preview, float))
            d = self.preview_points(v)[-len(vp):]
            a += float(np.min((vp**2 - v**2) / (2.0 * d)))
        return float(np.clip(a, -self.a_brake, self.a_accel))


@dataclass(frozen=True)
class DriveDemand:
    """Total driven-axle torque (N·m, ≥ 0) and hydraulic brake demand (0–100 %); at most one is
    non-zero."""

    axle_torque_nm: float
    brake_pct: float


def split_demand(accel: float, v: float, vehicle: VehicleParams = VehicleParams()) -> DriveDemand:
    """Map an acceleration demand (m/s²) at speed ``v`` (m/s) to torque or brake.

    Drive: ``T = (m a + c_d v² + c_rr m g) · r_w``, capped at the axles' torque limit. Braking:
    only the part of the deceleration that drag and rolling resistance do not already supply is
    asked of the hydraulic brake. Raises ValueError on NaN."""
    if not (np.isfinite(accel) and np.isfinite(v)):
        raise ValueError(f"split_demand: accel and v must be finite, got {accel}, {v}")
    resist = vehicle.drag_coeff * v * v + vehicle.rolling_coeff * vehicle.mass * G  # N
    force = vehicle.mass * accel + resist
    if force > 0:
        t_max = vehicle.axle_torque_max * len(vehicle.driven_axles)
        return DriveDemand(float(min(force * vehicle.wheel_radius, t_max)), 0.0)
    decel = -force / vehicle.mass
    return DriveDemand(0.0, float(np.clip(100.0 * decel / vehicle.brake_decel_max, 0.0, 100.0)))
