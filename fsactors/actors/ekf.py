"""EKF node: fuses IMU, GNSS, wheel speeds (+ magnetometer, + commanded acceleration) into a
:class:`VehicleState` of base_link in the map frame (core: :class:`BicycleEkf`)."""

from __future__ import annotations

import heapq
import math
from typing import Any, Literal

import numpy as np
from pydantic import Field

from fsactors.actors.base import Input, Node, Params
from fsactors.estimation.ekf import BicycleEkf, EkfNoise
from fsactors.estimation.enu import EnuFrame
from fsactors.messages import (ControlCommand, FixType, GnssFix, ImuBatch, MagHeading, Message,
                               VehicleState, WheelSpeeds, merge_traces)

# measurements waiting for their turn (lag_s of every sensor: ~600 at 1 s); past it the oldest go
PENDING_MAX = 4096


class EkfParams(Params):
    rate_hz: float = Field(100.0, gt=0.0, le=1000.0)
    noise: Literal["tuned", "paper"] = "tuned"
    gate_prob: float = Field(0.9999, gt=0.5, lt=1.0)
    dropout_after_s: float = Field(0.5, gt=0.0, le=10.0)
    min_fix: FixType = FixType.STANDALONE
    accel_source: Literal["command", "imu"] = "command"  # imu: body-x specific force
    position_source: Literal["enu", "latlon"] = "enu"  # latlon: ENU from the first fix
    publish_on_wheels: bool = False
    # Sensors arrive with different dead times (IMU ~3 ms, wheels over CAN ~20 ms, GNSS ~50 ms):
    # measurements wait this long and are then fused in stamp order; the published state is
    # the filter predicted to the current time.
    lag_s: float = Field(0.0, ge=0.0, le=1.0)  # 0: fuse on arrival
    # Inputs stamped more than this ahead of the run clock, or older, are rejected (s): a stamp
    # far ahead would move the filter past every later sample
    max_ahead_s: float = Field(0.2, gt=0.0, le=10.0)
    max_age_s: float = Field(1.0, gt=0.0, le=60.0)
    # physical ranges the filter clamps its inputs to (steer: the largest ANGLE_MAX an ADS-DV
    # VCU reports, 30 deg in the 2026 DBC) or rejects measurements past (speed, yaw rate)
    steer_max: float = Field(math.radians(30.0), gt=0.0, lt=math.pi / 2)  # rad
    accel_max: float = Field(20.0, gt=0.0, le=100.0)  # m/s²
    v_max: float = Field(50.0, gt=0.0, le=150.0)  # m/s
    yaw_rate_max: float = Field(10.0, gt=0.0, le=50.0)  # rad/s
    max_gap_s: float = Field(5.0, gt=0.0, le=60.0)  # longest prediction; longer resets
    # the GNSS antenna in base_link (m, the car file's lever arm): fixes are moved to base_link
    antenna_xy_m: tuple[float, float] = (0.0, 0.0)
    # the first fix starts the filter only once a heading has been fused, so the start yaw comes
    # from the magnetometer (or GNSS course), not yaw 0 with a ±π prior (the car: its heading
    # source may come up after the receiver)
    init_needs_heading: bool = False


class EkfNode(Node):
    """Inputs ``imu``, ``gnss``, ``wheels``, ``heading`` (optional), ``command`` (optional);
    output ``state`` at ``rate_hz`` (and after each wheel update if ``publish_on_wheels``).
    ``on_params`` takes an initial reference ``{"x0", "y0", "yaw0", "v0"}`` (m, rad, m/s)."""

    kind = "ekf"
    Params = EkfParams
    inputs = {
        # (trigger: on the wall clock the state follows each IMU batch, not a phase of its own)
        "imu": Input(ImuBatch, trigger=True,
                     doc="yaw rate measurements; accel x if accel_source=imu"),
        "gnss": Input(GnssFix),
        "wheels": Input(WheelSpeeds, doc="rear wheel rpm → speed; measured steering"),
        "heading": Input(MagHeading, required=False),
        "command": Input(ControlCommand, required=False, doc="acceleration for the prediction"),
    }
    outputs = {"state": VehicleState}

    def on_configure(self) -> None:
        p = self.params
        noise = EkfNoise.paper() if p.noise == "paper" else EkfNoise.tuned()
        car = self.ctx.vehicle
        self.ekf = BicycleEkf(car.wheelbase, car.wheel_radius, noise, gate_prob=p.gate_prob,
                              dropout_after_s=p.dropout_after_s, steer_max=p.steer_max,
                              accel_max=p.accel_max, v_max=p.v_max, yaw_rate_max=p.yaw_rate_max,
                              max_gap_s=p.max_gap_s)
        self._latest: dict[str, Message] = {}
        self._enu: EnuFrame | None = None
        self._gyro_z: float | None = None
        self._t_seen = 0.0
        self.rejected_fixes = 0
        self.fixes_before_heading = 0
        self._heading_fused = False
        self._pending: list[tuple[float, int, str, Message]] = []
        self._seq = 0
        self.rejected: dict[str, int] = {}  # per input: stamp not finite or outside the window
        self.dropped = 0  # waiting measurements dropped past PENDING_MAX

    def on_input(self, port: str, msg: Message, now: float) -> None:
        if port == "imu":  # each sample in turn, as if it had come on its own
            for t, gz, ax in zip(msg.stamps.tolist(), msg.gyro[:, 2].tolist(),
                                 msg.accel[:, 0].tolist()):
                if self._queue(port, t, (gz, ax), now):
                    self._latest[port] = msg
        elif self._queue(port, msg.stamp, msg, now):
            self._latest[port] = msg

    def _queue(self, port: str, t: float, what: Any, now: float) -> bool:
        """Queue measurement ``what`` of ``port`` stamped ``t`` (s) and fuse what is due; False
        (and counted) when its stamp is outside the window around ``now``."""
        p = self.params
        if not now - p.max_age_s <= t <= now + p.max_ahead_s:  # NaN fails too
            self.rejected[port] = self.rejected.get(port, 0) + 1
            return False
        self._t_seen = max(self._t_seen, t)
        self._seq += 1
        heapq.heappush(self._pending, (t, self._seq, port, what))
        if len(self._pending) > PENDING_MAX:
            heapq.heappop(self._pending)
            self.dropped += 1
        self._fuse(now - p.lag_s)
        return True

    def _fuse(self, until: float) -> None:
        """Fuse the waiting measurements stamped up to ``until``, oldest first."""
        while self._pending and self._pending[0][0] <= until:
            t, _, port, what = heapq.heappop(self._pending)
            self._update(port, t, what)

    def _update(self, port: str, t: float, msg: Any) -> None:
        """Fuse ``msg`` of ``port`` stamped ``t`` (s); an IMU sample is (gyro z rad/s,
        accel x m/s²)."""
        ekf = self.ekf
        if port == "imu":
            self._gyro_z, accel_x = msg
            if self.params.accel_source == "imu" or "command" not in self._latest:
                ekf.set_inputs(accel=accel_x)
            ekf.update_yaw_rate(t, self._gyro_z)
        elif port == "command" and self.params.accel_source == "command":
            ekf.set_inputs(accel=msg.accel)
        elif port == "heading":
            self._heading_fused = ekf.update_heading(t, msg.yaw, msg.sigma) or self._heading_fused
        elif port == "wheels":
            ekf.update_wheels(t, msg.rl_rpm, msg.rr_rpm, msg.steer_rad)
            if self.params.publish_on_wheels:
                self._publish(t)
        elif port == "gnss":
            self._on_fix(msg)

    def _on_fix(self, fix: GnssFix) -> None:
        if fix.fix < self.params.min_fix:
            self.rejected_fixes += 1
            return
        if self.params.init_needs_heading and not self.ekf.initialized \
                and not self._heading_fused:
            self.fixes_before_heading += 1
            return
        if self.params.position_source == "latlon":
            if self._enu is None:
                try:
                    self._enu = EnuFrame(fix.lat_deg, fix.lon_deg, fix.alt_m)
                except ValueError:
                    self.rejected_fixes += 1
                    return
            east, north, _ = self._enu.to_enu(fix.lat_deg, fix.lon_deg, fix.alt_m)
        else:
            east, north = fix.east, fix.north
        ax, ay = self.params.antenna_xy_m
        if ax or ay:  # antenna -> base_link at the best yaw known (before the first fix: heading)
            heading = self._latest.get("heading")
            yaw = float(self.ekf.x[2]) if self.ekf.initialized else (
                heading.yaw if heading is not None else 0.0)
            c, s = math.cos(yaw), math.sin(yaw)
            east, north = east - (c * ax - s * ay), north - (s * ax + c * ay)
        self.ekf.update_gnss(fix.stamp, east, north, fix.h_acc_m)

    def on_timer(self, now: float) -> None:
        self._fuse(now - self.params.lag_s)
        ekf = self.ekf
        if ekf.initialized and now - ekf.t > ekf.max_gap_s:
            ekf.reset(f"no measurement for {now - ekf.t:.3g} s")
        self._publish(now)

    def _publish(self, t: float) -> None:
        if not self.ekf.initialized:
            return
        x, P = self.ekf.predicted(t)
        yaw_rate = self._gyro_z if self._gyro_z is not None else self.ekf.yaw_rate
        self.emit("state", VehicleState(
            stamp=max(t, self.ekf.t), trace=merge_traces(*self._latest.values()),
            x=float(x[0]), y=float(x[1]), yaw=float(x[2]), v=float(x[3]),
            yaw_rate=float(yaw_rate), cov=P))

    def on_params(self, values: dict[str, Any]) -> None:
        if {"x0", "y0"} <= values.keys():
            vals = [float(values.get(k, 0.0)) for k in ("x0", "y0", "yaw0", "v0")]
            if not all(math.isfinite(v) for v in vals):
                raise ValueError(f"ekf reference must be finite, got {values}")
            yaw0 = vals[2] if "yaw0" in values else None
            self.ekf.initialize(self._t_seen, vals[0], vals[1], yaw0, vals[3],
                                pos_sigma=0.05, yaw_sigma=np.radians(2.0))

    def health(self) -> dict[str, Any]:
        h = {**self.ekf.health(), "rejected_fixes": self.rejected_fixes,
             "rejected": dict(sorted(self.rejected.items())), "dropped": self.dropped}
        if self.params.init_needs_heading:
            h["fixes_before_heading"] = self.fixes_before_heading
        return h
