"""The simulated world of one run: car, VCU and RES, sensors, modelled perception, referee and the
operator who switches the car on and presses Go.

Everything the AS sees crosses the real wire formats: the VCU speaks ADS-DV CAN frames (the AI's
frames come in, VCU2AI frames with wheel speeds and steering go out) and the GNSS receiver emits
UBX bytes. :class:`SimWorld` has no I/O and no clock of its own: :meth:`step` advances it to a
given time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from fsactors.messages import (
    Ami,
    AsState,
    CanFrame,
    Message,
    RefereeStatus,
    VehicleTruth,
    WheelSpeeds,
)
from fsactors.sim.referee import LAPS, Referee
from fsactors.sim.sensors import SensorsConfig, SensorSuite, in_windows
from fsactors.sim.tracks import Track
from fsactors.sim.vcu import MalformedBurst, SimVcu
from fsactors.sim.vehicle import BicycleModel
from fsactors.vehicle import VehicleParams

MISSION_AMI = {
    "acceleration": Ami.ACCELERATION,
    "skidpad": Ami.SKIDPAD,
    "autocross": Ami.AUTOCROSS,
    "trackdrive": Ami.TRACKDRIVE,
    "ebs_test": Ami.AUTONOMOUS_DEMO,  # the ADS-DV AMI has no EBS test; the demo slot stands in
    "inspection": Ami.STATIC_INSPECTION_A,
}
REFEREE_MISSION = {"ebs_test": "acceleration"}
FAULTS = ("gnss_dropout", "can_burst")  # see SimWorld.inject


class OperatorScript(BaseModel):
    """What the team and the RES operator do, in run-clock seconds."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    power_on_s: float = Field(0.2, ge=0.0)  # ASMS and TSMS on, mission selected
    go_after_ready_s: float = Field(6.0, ge=0.0)  # Go this long after the VCU entered READY
    estop_at_s: float | None = Field(None, ge=0.0)  # RES E-stop at this time (faults, EBS test)
    estop_at_speed_mps: float | None = Field(None, gt=0.0)  # ... or when the car reaches this speed


@dataclass
class StepOutput:
    """What one step produced: VCU2AI frames, sensor messages (stamped at their sample time),
    ground truth and the referee's view."""

    frames: list[CanFrame]
    messages: list[Message]
    truth: VehicleTruth
    referee: RefereeStatus | None
    as_state: AsState
    events: list[str] = field(default_factory=list)


class SimWorld:
    """Car + VCU + sensors + referee on ``track`` for ``mission``."""

    def __init__(self, track: Track, mission: str, vehicle: VehicleParams, sensors: SensorsConfig,
                 rng: np.random.Generator, operator: OperatorScript | None = None,
                 physics_hz: float = 400.0):
        if mission not in MISSION_AMI:
            raise ValueError(f"unknown mission {mission!r}; expected one of {sorted(MISSION_AMI)}")
        self.track = track
        self.mission = mission
        self.vehicle = vehicle
        self.operator = operator or OperatorScript()
        self.physics_hz = physics_hz
        self.car = BicycleModel(vehicle)
        self.car.reset(*track.start_pose)
        self.jacked = mission == "inspection"  # on stands: wheels turn, the car stays put
        self.vcu = SimVcu(angle_max_deg=math.degrees(vehicle.steer_max),
                          axle_trq_max_nm=vehicle.axle_torque_max)
        self.sensors = SensorSuite(sensors, rng, cones=(track.cones_xy, track.cones_color))
        self._rng = rng
        self.burst: MalformedBurst | None = None
        self._burst_windows: list[tuple[float, float]] = []  # (t_start, duration) s
        ref_mission = REFEREE_MISSION.get(mission, mission)
        self.referee = Referee(track, ref_mission, vehicle=vehicle) if ref_mission in LAPS else None
        self.t = 0.0
        self._powered = False
        self._ready_since: float | None = None
        self._go_done = False
        self._estop_done = False
        self.estop_t: float | None = None
        self.estop_xy: tuple[float, float] | None = None
        self.max_speed = 0.0
        self._wheel_meas = (0.0, 0.0, 0.0, 0.0)
        self._steer_meas = 0.0
        self._ebs_since: float | None = None

    # --- inputs --------------------------------------------------------------------------------

    def receive(self, frames: list[CanFrame] | tuple[CanFrame, ...], now: float) -> None:
        """AI2VCU frames that reached the VCU (malformed ones are counted by the VCU)."""
        for f in frames:
            self.vcu.on_frame(f, now)

    def inject(self, kind: str, start_s: float, duration_s: float) -> None:
        """Schedule fault ``kind`` for [start_s, start_s + duration_s) of run time (s):
        ``gnss_dropout``, the GNSS receiver sends nothing; ``can_burst``, malformed frames
        (:class:`MalformedBurst`) go out beside the VCU's on every step."""
        if kind == "gnss_dropout":
            if self.sensors.gnss is None:
                raise ValueError("fault gnss_dropout: the simulated GNSS receiver is disabled")
            self.sensors.gnss.silence(start_s, duration_s)
        elif kind == "can_burst":
            if self.burst is None:  # its own stream: the sensors' noise does not change
                self.burst = MalformedBurst(self._rng.spawn(1)[0])
            self._burst_windows.append((start_s, duration_s))
        else:
            raise ValueError(f"the simulator does not support fault {kind!r} "
                             f"(supported: {', '.join(FAULTS)})")

    def fault_counters(self) -> dict[str, int]:
        """What the injected faults did so far: GNSS samples not sent, burst frames sent."""
        out: dict[str, int] = {}
        gnss = self.sensors.gnss
        if gnss is not None and gnss.silent:
            out["gnss_silenced"] = gnss.silenced
        if self.burst is not None:
            out["burst_malformed"] = self.burst.malformed
            out["burst_unknown"] = self.burst.unknown
        return out

    def res_estop(self, now: float) -> None:
        if not self._estop_done:
            self._estop_done = True
            self.estop_t = now
            s = self.car.state
            self.estop_xy = (s.x, s.y)
            self.vcu.res_estop()

    # --- stepping ------------------------------------------------------------------------------

    def _operate(self, now: float, events: list[str]) -> None:
        op = self.operator
        if not self._powered and now + 1e-9 >= op.power_on_s:
            self._powered = True
            self.vcu.set_asms(True)
            self.vcu.set_tsms(True)
            self.vcu.set_mission(MISSION_AMI[self.mission])
            events.append("power_on")
        state = self.vcu.as_state
        if state is AsState.READY and self._ready_since is None:
            self._ready_since = now
        if (not self._go_done and self._ready_since is not None and state is AsState.READY
                and now + 1e-9 >= self._ready_since + op.go_after_ready_s):
            self._go_done = True
            self.vcu.press_go()
            events.append("go")
        if not self._estop_done and (
            (op.estop_at_s is not None and now + 1e-9 >= op.estop_at_s)
            or (op.estop_at_speed_mps is not None and self.car.state.v >= op.estop_at_speed_mps)
        ):
            self.res_estop(now)
            events.append("res_estop")

    def step(self, now: float) -> StepOutput:
        """Advance from the last step to ``now`` (s): physics at ``physics_hz`` with the VCU's
        actuation held, sensors sampled on their own schedules, then the VCU runs."""
        events: list[str] = []
        self._operate(now, events)
        act = self.vcu.actuation()
        dt = now - self.t
        messages: list[Message] = []
        if dt > 0:
            n = max(1, math.ceil(dt * self.physics_hz - 1e-9))
            h = dt / n
            times, truths = [], []
            motor_rpm_max = max(act.motor_speed_max_rpm)
            for i in range(n):
                t_sub = self.t + (i + 1) * h
                pose = (self.car.state.x, self.car.state.y, self.car.state.yaw)
                self.car.step(h, act.front_torque_nm, act.rear_torque_nm, motor_rpm_max,
                              act.brake_pct, act.steer_request_rad, act.ebs_active)
                if self.jacked:
                    s = self.car.state
                    s.x, s.y, s.yaw = pose
                times.append(t_sub)
                truths.append(self._truth_row())
                if self.referee is not None and not self.jacked:
                    s = self.car.state
                    self.referee.update(t_sub, s.x, s.y, s.yaw, s.v)
            messages = self._sense(times, truths)
        self.t = now
        self.max_speed = max(self.max_speed, self.car.state.v)
        frames = self.vcu.step(now, self._wheel_meas, self._steer_meas)
        if self.burst is not None and in_windows(now, self._burst_windows):
            frames = self.burst.mix(frames, now)
        if self.vcu.as_state is AsState.EMERGENCY and self._ebs_since is None:
            self._ebs_since = now
            events.append("emergency")
        return StepOutput(frames, [m for m in messages if not isinstance(m, WheelSpeeds)],
                          self.car.truth(now),
                          self.referee.status() if self.referee is not None else None,
                          self.vcu.as_state, events)

    def _truth_row(self) -> tuple[float, ...]:
        """The car's truth now, as a row of :data:`fsactors.sim.sensors.TRUTH_COLUMNS`."""
        car = self.car
        if self.jacked:  # on stands: the wheels turn, the body does not move
            s = car.state
            return (s.x, s.y, s.yaw, 0.0, 0.0, 0.0, 0.0, s.steer, *car.wheel_rpm())
        return car.truth_row()

    def _sense(self, times: list[float], truths: list[tuple[float, ...]]) -> list[Message]:
        """The sensors over one step: the truth at each physics substep ``times`` (s)."""
        out = self.sensors.step(times, truths)
        for m in out:
            if isinstance(m, WheelSpeeds):  # wheel sensors feed the VCU, which reports over CAN
                self._wheel_meas = (m.fl_rpm, m.fr_rpm, m.rl_rpm, m.rr_rpm)
                self._steer_meas = m.steer_rad
        return out

    # --- results -------------------------------------------------------------------------------

    def stop_distance(self) -> float | None:
        """Distance (m) from the RES E-stop to where the car stands now."""
        if self.estop_xy is None:
            return None
        s = self.car.state
        return math.hypot(s.x - self.estop_xy[0], s.y - self.estop_xy[1])
