"""Controller node: regulated pure pursuit plus the speed controller, at 100 Hz.

Output :class:`ControlCommand` (steer rad + left, clamped to the steer limit; accel m/s²; target
speed m/s); the CAN gateway maps it to torque or brake
(:func:`fsactors.control.longitudinal.split_demand`). Without a usable path or state it commands
a stop (target 0, braking at ``stop_decel``). Inspection: the sweep commands of
:class:`~fsactors.planning.missions.InspectionSequence`, timed from activation, no path needed.
"""

from __future__ import annotations

import math
import time
from typing import Any, Literal

import numpy as np
from pydantic import Field

from fsactors.actors.base import Input, Node, Params
from fsactors.control.longitudinal import SpeedController
from fsactors.control.pure_pursuit import PurePursuit, PursuitParams
from fsactors.messages import ControlCommand, Path, VehicleState, merge_traces
from fsactors.missions import PathMode, path_modes
from fsactors.planning.missions import InspectionSequence
from fsactors.vehicle import VehicleParams

_V = VehicleParams()


class ControllerParams(Params):
    path_mode: path_modes(*(m for m in PathMode if m is not PathMode.CUSTOM)) = PathMode.TRACKDRIVE
    lookahead_mode: Literal["speed", "speed_error"] = "speed_error"  # measured: pure_pursuit.py
    t_lookahead: float = Field(0.35, gt=0.0, le=5.0)  # s (mode "speed")
    l_min: float = Field(2.0, gt=0.0, le=20.0)  # m
    l_max: float = Field(8.0, gt=0.0, le=40.0)  # m
    k_error: float = Field(1.0, gt=0.0, le=20.0)  # m per m/s (mode "speed_error")
    l_low: float = Field(2.5, gt=0.0, le=20.0)  # m
    l_high: float = Field(6.0, gt=0.0, le=40.0)  # m
    gain: float = Field(0.5, gt=0.0, le=10.0)  # 1/s, speed P gain
    feedforward: bool = True  # preview term: P alone overran the acceleration stop by 24 m
    # the steering the controller commands (rad, rad/s), within the car's: a limit of its own,
    # like the accelerations below (default: the ADS-DV's)
    steer_max: float = Field(_V.steer_max, gt=0.0, lt=math.radians(45))
    steer_rate_max: float = Field(_V.steer_rate_max, gt=0.0, le=20.0)  # (inspection)
    a_accel: float = Field(_V.accel_max, gt=0.0, le=20.0)  # m/s²
    a_brake: float = Field(_V.decel_max, gt=0.0, le=20.0)  # m/s²
    stop_decel: float = Field(4.0, gt=0.0, le=20.0)  # m/s² when there is nothing to follow
    hold_decel: float = Field(1.0, gt=0.0, le=10.0)  # m/s² of brake holding the car at rest
    max_path_age: float = Field(1.0, gt=0.0, le=10.0)  # s before a path counts as stale
    rate_hz: float = Field(100.0, gt=0.0, le=1000.0)


class ControllerNode(Node):
    kind = "controller"
    Params = ControllerParams
    inputs = {
        # (trigger: on the wall clock a command follows each state at once)
        "state": Input(VehicleState, trigger=True, doc="pose of base_link in the map frame"),
        "path": Input(Path, required=False, doc="waypoints with speed profile"),
    }
    outputs = {"command": ControlCommand}
    timer_hz = 100.0
    autostart = False

    def on_configure(self) -> None:
        p, car = self.params, self.ctx.vehicle
        self.pursuit = PurePursuit(PursuitParams(
            car.wheelbase, p.steer_max, p.lookahead_mode, p.t_lookahead, p.l_min, p.l_max,
            p.k_error, p.l_low, p.l_high))
        self.speed = SpeedController(p.gain, p.feedforward, p.a_accel, p.a_brake)
        self.inspection = InspectionSequence(p.steer_max, p.steer_rate_max)
        self.state: VehicleState | None = None
        self.path: Path | None = None
        self.t_active: float | None = None
        self.rejected = 0
        self.stops = 0
        self.last: dict[str, float] = {}

    def on_activate(self) -> None:
        self.t_active = None

    def on_input(self, port: str, msg, now: float) -> None:
        if port == "state":
            if not all(np.isfinite([msg.x, msg.y, msg.yaw, msg.v])):
                self.rejected += 1
                return
            self.state = msg
        elif port == "path":
            ok = (len(msg.xy) >= 2 and msg.xy.shape == (len(msg.speed), 2)
                  and np.isfinite(msg.xy).all() and np.isfinite(msg.speed).all()
                  and len(msg.preview_speed) in (0, len(msg.speed))
                  and np.isfinite(msg.preview_speed).all())
            if not ok:
                self.rejected += 1
                return
            self.pursuit.set_path(msg.xy, msg.closed)
            self.path = msg

    def _command(self, now: float) -> tuple[float, float, float]:
        p, st, path = self.params, self.state, self.path
        if p.path_mode == "inspection":
            if self.t_active is None:
                self.t_active = now
            steer, accel, target, _ = self.inspection.command(now - self.t_active)
            return steer, accel, target
        if st is None or path is None or now - path.stamp > p.max_path_age:
            self.stops += 1
            return 0.0, -p.stop_decel if st is not None and st.v > 0.05 else 0.0, 0.0
        out = self.pursuit.compute(st.x, st.y, st.yaw, st.v, path.speed)
        target = 0.0 if out.at_end else out.target_speed
        s_preview = out.s + self.speed.preview_points(st.v)
        if len(path.preview_speed) == len(path.speed):  # a receding horizon: see messages.Path
            preview = np.minimum(self.pursuit.speed_at(path.preview_speed, s_preview), target)
        else:
            preview = self.pursuit.speed_at(path.speed, s_preview)
        accel = self.speed.accel(st.v, target, 0.0 if out.at_end else preview)
        if out.at_end:  # the stop point: brake firmly, then hold the car with the brake
            accel = -p.stop_decel if st.v > 0.05 else -p.hold_decel
        self.last = {"cross_track_m": round(out.cross_track, 3),
                     "lookahead_m": round(out.lookahead, 2)}
        return out.steer, accel, target

    def on_timer(self, now: float) -> None:
        if not self.active:
            return
        t0 = time.perf_counter()
        steer, accel, target = self._command(now)
        self.last["ms"] = round(1e3 * (time.perf_counter() - t0), 3)
        steer = float(np.clip(steer, -self.params.steer_max, self.params.steer_max))
        self.emit("command", ControlCommand(stamp=now, trace=merge_traces(self.state, self.path),
                                            steer=steer, accel=accel, target_speed=target))

    def health(self) -> dict[str, Any]:
        return {"rejected_inputs": self.rejected, "stop_commands": self.stops, **self.last}
