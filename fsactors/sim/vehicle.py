"""Kinematic bicycle model of the car for the simulator, driven by ADS-DV style actuator requests.

State of ``base_link`` (rear-axle centre) in the map frame: ``x``, ``y`` (m), ``yaw`` (rad, CCW
from +x), ``v`` (m/s, ≥ 0: the car never reverses) and the front-wheel ``steer`` angle (rad,
+ left). Kinematics on the rear axle: ``ẋ = v cos ψ``, ``ẏ = v sin ψ``, ``ψ̇ = v tan δ / L``, so a
constant steer angle drives the rear axle on a circle of radius ``L / tan δ``.

Longitudinal force (N): speed-limited axle torque (ADS-DV semantics, see
``reference/ads-dv/README.md`` §2.6: each axle's motor works as a speed controller saturated at
the requested absolute torque, so the torque drives while the motor rpm is below the limit and
brakes (regen) above it; zero torque coasts) minus drag ``c_d v²`` and rolling resistance
``c_rr m g``, plus the hydraulic brake (``brake_pct`` / 100 · ``brake_decel_max``) and the EBS
(``ebs_decel``, which also cuts the drive torque).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fsactors.messages import VehicleTruth
from fsactors.vehicle import VehicleParams

G = 9.81  # m/s²
INTERNAL_HZ = 400.0  # minimum integration rate (Hz)
SPEED_LIMIT_BAND_RPM = 20.0  # motor rpm below the limit where the torque tapers to 0 (and above: regen)
BODY_LENGTH_M = 2.0  # footprint used for contact with cones, centred on the wheelbase midpoint
BODY_WIDTH_M = 1.4
TWO_PI = 2 * math.pi


def _clip(x: float, lo: float, hi: float) -> float:
    """``min(max(x, lo), hi)``, the same float (signed zeros included) without the builtins'
    call cost: the hot loop below runs a few of these per substep."""
    x = lo if lo > x else x
    return hi if hi < x else x


@dataclass
class BicycleState:
    """base_link pose in the map frame (m, rad), speed (m/s) and front-wheel angle (rad, + left)."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    v: float = 0.0
    steer: float = 0.0


def footprint_corners(
    x: float,
    y: float,
    yaw: float,
    wheelbase: float,
    length: float = BODY_LENGTH_M,
    width: float = BODY_WIDTH_M,
) -> np.ndarray:
    """Corners (4,2) of the body rectangle in the map frame, counter-clockwise from front-left.

    The rectangle (``length`` x ``width`` m) is centred on the wheelbase midpoint of the car whose
    base_link (rear axle) is at ``(x, y)`` with heading ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    cx, cy = x + 0.5 * wheelbase * c, y + 0.5 * wheelbase * s
    local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float) * [0.5 * length, 0.5 * width]
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + [cx, cy]


class BicycleModel:
    """The simulated car. Call :meth:`step` once per simulation step with the actuator requests."""

    def __init__(
        self,
        params: VehicleParams | None = None,
        state: BicycleState | None = None,
        internal_hz: float = INTERNAL_HZ,
    ):
        if internal_hz < 200.0:
            raise ValueError(f"internal_hz must be >= 200 Hz, got {internal_hz}")
        self.p = params or VehicleParams()
        self.state = state or BicycleState()
        self.internal_hz = internal_hz
        self._ax = 0.0
        self._req: tuple | None = None  # the last step's held requests, what they set (step)
        self._held: tuple = ()

    def reset(self, x: float, y: float, yaw: float, v: float = 0.0, steer: float = 0.0) -> None:
        """Place the car (base_link pose in the map frame, m / rad)."""
        self.state = BicycleState(x, y, yaw, max(0.0, v), steer)
        self._ax = 0.0

    # --- dynamics ---------------------------------------------------------------------------

    def step(
        self,
        dt: float,
        front_torque_nm: float,
        rear_torque_nm: float,
        motor_speed_max_rpm: float,
        brake_pct: float,
        steer_request_rad: float,
        ebs_active: bool,
    ) -> BicycleState:
        """Advance ``dt`` seconds holding the requests, in substeps of at most 1/``internal_hz``.

        Torques are absolute axle torques (N·m, clamped to [0, axle_torque_max]); the front one
        acts only if ``"front"`` is in ``driven_axles``. ``motor_speed_max_rpm`` is the motor-speed
        limit of both axles. ``brake_pct`` in [0, 100]. Non-finite requests raise ValueError."""
        req = (dt, front_torque_nm, rear_torque_nm, motor_speed_max_rpm, brake_pct, steer_request_rad)
        # a finite sum means every request is finite: one call in the common case
        if not math.isfinite(sum(req)) and not all(map(math.isfinite, req)):
            raise ValueError(f"non-finite vehicle request: {req}")
        if dt < 0:
            raise ValueError(f"dt must be >= 0, got {dt}")
        if dt == 0:
            return self.state
        p, s = self.p, self.state
        steer_target = _clip(steer_request_rad, -p.steer_max, p.steer_max)
        # the rest depends on requests the simulator holds over a step's substeps (and that
        # most steps repeat): kept from the last call while they stay the same
        held = (dt, front_torque_nm, rear_torque_nm, motor_speed_max_rpm, brake_pct, ebs_active,
                p, self.internal_hz)
        if held != self._req:
            n = max(1, math.ceil(dt * self.internal_hz - 1e-9))
            h = dt / n
            brake_decel = _clip(brake_pct, 0.0, 100.0) / 100.0 * p.brake_decel_max
            decel = brake_decel + (p.ebs_decel if ebs_active else 0.0)
            # each driving axle's motor is a speed controller saturated at its clamped torque:
            # the force at the contact patch is torque · gain / r, gain tapering from +1 to -1
            # across the band around the rpm limit
            torques = []  # rear first: the force sums them in this order
            if not ebs_active:
                if "rear" in p.driven_axles:
                    torques.append(_clip(rear_torque_nm, 0.0, p.axle_torque_max))
                if "front" in p.driven_axles:
                    torques.append(_clip(front_torque_nm, 0.0, p.axle_torque_max))
            # the substep loop reads its constants from locals (each written as the model's
            # formulas group them, so every substep computes the same floats)
            self._req, self._held = held, (
                n, h, decel, p.steer_rate_max * h, torques,
                _clip(motor_speed_max_rpm, 0.0, p.motor_rpm_max), 2 * math.pi * p.wheel_radius,
                p.motor_ratio, p.mass, p.drag_coeff, p.wheelbase, p.rolling_coeff * G,
                p.wheel_radius)
        (n, h, decel, max_ds, torques, limit, rpm_per_mps, ratio, mass, drag, wheelbase, rolling,
         radius) = self._held
        tan, cos, sin, remainder = math.tan, math.cos, math.sin, math.remainder
        neg_ds = -max_ds
        x, y, yaw, v, steer = s.x, s.y, s.yaw, s.v, s.steer
        v0 = v
        for _ in range(n):
            # steering actuator: rate-limited towards the clamped request
            ds = steer_target - steer
            ds = neg_ds if neg_ds > ds else ds
            steer += max_ds if max_ds < ds else ds
            # longitudinal
            force = 0.0
            if torques:
                motor_rpm = v / rpm_per_mps * 60.0 * ratio
                gain = (limit - motor_rpm) / SPEED_LIMIT_BAND_RPM
                gain = gain if gain < 1.0 else 1.0
                gain = gain if gain > -1.0 else -1.0
                for torque in torques:
                    force += torque * gain / radius
            resist = drag * v * v / mass + rolling
            a_drive = force / mass
            if v <= 0.0 and a_drive <= resist + decel:
                v_new = 0.0  # at rest: brakes and resistances hold, nothing reverses
            else:
                a = a_drive - resist - decel
                v_new = v + a * h
                v_new = v_new if v_new > 0.0 else 0.0
            v_mid = 0.5 * (v + v_new)
            yaw_rate = v_mid * tan(steer) / wheelbase
            yaw_mid = yaw + 0.5 * yaw_rate * h
            x += v_mid * cos(yaw_mid) * h
            y += v_mid * sin(yaw_mid) * h
            yaw = remainder(yaw + yaw_rate * h, TWO_PI)
            v = v_new
        s.x, s.y, s.yaw, s.v, s.steer = x, y, yaw, v, steer
        self._ax = (s.v - v0) / dt
        return s

    # --- accessors --------------------------------------------------------------------------

    @property
    def yaw_rate(self) -> float:
        """Yaw rate (rad/s, CCW +)."""
        return self.state.v * math.tan(self.state.steer) / self.p.wheelbase

    @property
    def ax(self) -> float:
        """Longitudinal acceleration (m/s²) over the last step."""
        return self._ax

    @property
    def ay(self) -> float:
        """Lateral (centripetal) acceleration at base_link (m/s², + left)."""
        return self.state.v * self.yaw_rate

    def wheel_rpm(self) -> tuple[float, float, float, float]:
        """Wheel speeds (rpm) fl, fr, rl, rr from the rigid-body velocity at each wheel centre."""
        return self.truth_row()[8:]

    def truth_row(self) -> tuple[float, ...]:
        """x, y, yaw, v, yaw rate, ax, ay, steer and the wheel speeds fl, fr, rl, rr: the truth
        in the order of :data:`fsactors.sim.sensors.TRUTH_COLUMNS` (units as the accessors).
        The simulator reads it at every physics substep: one function, each term once."""
        s, p = self.state, self.p
        v = s.v
        wheelbase = p.wheelbase
        w = v * math.tan(s.steer) / wheelbase
        half = 0.5 * p.track
        k = 60.0 / (2 * math.pi * p.wheel_radius)
        v_left, v_right, v_lat = v - w * half, v + w * half, w * wheelbase
        rl, rr = v_left * k, v_right * k
        return (s.x, s.y, s.yaw, v, w, self._ax, v * w, s.steer, math.hypot(v_left, v_lat) * k,
                math.hypot(v_right, v_lat) * k, 0.0 if 0.0 > rl else rl, 0.0 if 0.0 > rr else rr)

    def footprint(self, length: float = BODY_LENGTH_M, width: float = BODY_WIDTH_M) -> np.ndarray:
        """Body rectangle corners (4,2) in the map frame (see :func:`footprint_corners`)."""
        s = self.state
        return footprint_corners(s.x, s.y, s.yaw, self.p.wheelbase, length, width)

    def truth(self, stamp: float) -> VehicleTruth:
        """The ground-truth message at run-clock time ``stamp`` (trace starts at the simulator)."""
        s = self.state
        return VehicleTruth(
            stamp=stamp,
            trace=(("sim_vehicle", stamp),),
            x=s.x,
            y=s.y,
            yaw=s.yaw,
            v=s.v,
            yaw_rate=self.yaw_rate,
            ax=self._ax,
            steer=s.steer,
        )
