"""A simulated ADS-DV VCU: the vehicle side of the AI<->VCU CAN interface, without I/O.

It speaks the same frames as the car (:mod:`fsactors.hw.adsdv_codec`, role ``"VCU"``), runs the
ADS-DV autonomous state machine of ``reference/ads-dv/README.md`` §2.5 and its fault rules, and
tells the vehicle model what to actuate. Stepped with a simulated clock: feed it the AI's frames
with :meth:`on_frame`, call :meth:`step` every 10 ms with the wheel speeds (rpm) and the measured
steering angle (rad, + left); it returns the seven VCU2AI frames.

State machine (evaluated in :meth:`step`):

* AS_OFF → AS_READY: TSMS and ASMS on, a mission selected (AMI ≠ 0), EBS armed (AI frames
  valid), the AI sends MISSION_STATUS = SELECTED, no E-stop, and no power cycle pending.
* AS_READY → AS_DRIVING: a RES Go rising edge after ≥ ``ready_hold_s`` (5 s) in AS_READY, with
  zero torque and steer requests, |steer| < 5° and DIRECTION = NEUTRAL (an edge that comes too
  early or with those unmet is dropped).
* AS_DRIVING → AS_FINISHED: MISSION_STATUS = FINISHED with every wheel < 10 rpm.
* → AS_EMERGENCY: RES E-stop or TSMS off (SDC open) from AS_READY/AS_DRIVING/AS_FINISHED; in
  AS_READY and AS_DRIVING also the AI's E-stop and AI_COMMS_LOST; in AS_DRIVING also Go off,
  ASMS off, MISSION_STATUS_FAULT (FINISHED while a wheel > 10 rpm), AUTONOMOUS_BRAKING_FAULT
  (NEUTRAL while a wheel > 10 rpm), BRAKE_PLAUSIBILITY_FAULT (torque with hydraulic brake).
* AS_READY/AS_FINISHED → AS_OFF: ASMS off. AS_EMERGENCY → AS_OFF: ``ebs_hold_s`` (15 s) elapsed
  and ASMS off; driving again then needs :meth:`power_cycle`.

AI_COMMS_LOST (not in AS_OFF): any AI2VCU message unseen for ``comms_timeout_s`` (10 frames,
100 ms), or the handshake not echoed for as long. Fault flags stay set until a power cycle.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from fsactors.hw.adsdv_codec import (
    FAULT_FLAGS,
    AdsDvCodec,
    Ai2VcuBrake,
    Ai2VcuDriveF,
    Ai2VcuDriveR,
    Ai2VcuStatus,
    Ai2VcuSteer,
    CodecError,
    Direction,
    EbsStatus,
    Vcu2AiBrake,
    Vcu2AiDriveF,
    Vcu2AiDriveR,
    Vcu2AiSpeeds,
    Vcu2AiStatus,
    Vcu2AiSteer,
    Vcu2AiWheelCounts,
)
from fsactors.messages import Ami, AsState, CanFrame, MissionStatusCode

PERIOD_S = 0.01  # VCU2AI cycle
BURST_FRAMES_PER_STEP = 10  # malformed frames per VCU cycle in a CAN burst
MAX_CAN_ID = 0x7FF  # 11-bit identifiers
MOVING_RPM = 10.0  # wheel rpm of the standstill / moving rules
_EPS = 1e-6
_CAUSE = dict(FAULT_FLAGS)


class Actuation(NamedTuple):
    """What the VCU applies: axle torques (N·m), motor-speed limits (rpm, front/rear), hydraulic
    brake (% of full pressure, mean of front and rear), steering request (rad, + left), EBS."""

    front_torque_nm: float
    rear_torque_nm: float
    motor_speed_max_rpm: tuple[float, float]
    brake_pct: float
    steer_request_rad: float
    ebs_active: bool


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class SimVcu:
    """The ADS-DV VCU's AI interface and AS state machine, stepped on a simulated clock."""

    def __init__(
        self,
        *,
        angle_max_deg: float = 21.0,
        axle_trq_max_nm: float = 195.0,
        ready_hold_s: float = 5.0,
        ebs_hold_s: float = 15.0,
        comms_timeout_s: float = 10 * PERIOD_S,
        pulses_per_rev: int = 20,
    ):
        self.angle_max_deg = angle_max_deg
        self.axle_trq_max_nm = axle_trq_max_nm
        self.ready_hold_s = ready_hold_s
        self.ebs_hold_s = ebs_hold_s
        self.comms_timeout_s = comms_timeout_s
        self.pulses_per_rev = pulses_per_rev
        self._codec = AdsDvCodec("VCU")
        self.bad_frames = 0
        self.power_cycle()

    # --- operator inputs -------------------------------------------------------------------------

    def power_cycle(self) -> None:
        """LV power off and on: everything back to AS_OFF, faults cleared, switches off."""
        self._state = AsState.OFF
        self._t_state: float | None = None
        self._ami = Ami.NOT_SELECTED
        self._asms = self._tsms = self._go_switch = False
        self._go_edge = self._go_signal = self._sdc_open = False
        self._needs_power_cycle = False
        self._faults: set[str] = set()
        self._cause = 0
        self._ai: dict[str, object] = {}
        self._ai_t: dict[str, float] = {}
        self._hs = False
        self._echoed = False
        self._t_hs: float | None = None
        self._last_step: float | None = None
        self._pulses = [0.0, 0.0, 0.0, 0.0]
        self._act = Actuation(0.0, 0.0, (0.0, 0.0), 0.0, 0.0, False)

    def set_mission(self, ami: Ami) -> bool:
        """Select the mission on the touchscreen; only possible in AS_OFF (returns False else)."""
        if self._state is not AsState.OFF:
            return False
        self._ami = Ami(ami)
        return True

    def set_asms(self, on: bool) -> None:
        self._asms = bool(on)

    def set_tsms(self, on: bool) -> None:
        self._tsms = bool(on)

    def set_go(self, on: bool) -> None:
        """The RES Go switch; OFF→ON is the R2D edge, ON→OFF in AS_DRIVING an emergency."""
        if on and not self._go_switch:
            self._go_edge = True
        self._go_switch = bool(on)

    def press_go(self) -> None:
        """Toggle the RES Go switch to ON (off first if it was already on)."""
        self.set_go(False)
        self.set_go(True)

    def res_estop(self) -> None:
        """The RES E-stop: opens the shutdown circuit (until a power cycle)."""
        self._sdc_open = True

    # --- bus -------------------------------------------------------------------------------------

    def on_frame(self, frame: CanFrame, now: float) -> None:
        """A frame from the AI. Unknown or malformed frames are counted in ``bad_frames``."""
        try:
            msg = self._codec.decode(frame)
        except CodecError:
            self.bad_frames += 1
            return
        if not isinstance(msg, (Ai2VcuStatus, Ai2VcuDriveF, Ai2VcuDriveR, Ai2VcuSteer,
                                Ai2VcuBrake)):
            return  # another VCU2AI transmitter: not ours to act on
        name = type(msg).NAME
        self._ai[name], self._ai_t[name] = msg, now
        if isinstance(msg, Ai2VcuStatus) and msg.handshake == self._hs:
            self._echoed = True

    def step(self, now: float, wheel_rpm: tuple[float, float, float, float],
             steer_rad: float) -> list[CanFrame]:
        """Advance to ``now``: handshake, faults, state machine; returns the VCU2AI frames."""
        if self._t_hs is None:
            self._t_hs = now
        if self._t_state is None:
            self._t_state = now
        if self._echoed:  # ping-pong: flip once the AI has echoed our value
            self._hs, self._echoed, self._t_hs = not self._hs, False, now
        dt = 0.0 if self._last_step is None else max(now - self._last_step, 0.0)
        self._last_step = now
        rpm = tuple(max(float(w), 0.0) for w in wheel_rpm)
        self._run_state_machine(now, rpm, steer_rad)
        self._act = self._actuation()
        for i, w in enumerate(rpm):
            self._pulses[i] = (self._pulses[i] + w / 60.0 * dt * self.pulses_per_rev) % 65536
        return self._frames(now, rpm, steer_rad)

    # --- outputs ---------------------------------------------------------------------------------

    @property
    def as_state(self) -> AsState:
        return self._state

    @property
    def faults(self) -> frozenset[str]:
        """Raised fault flags (VCU2AI_Status names, e.g. ``"AI_COMMS_LOST"``)."""
        return frozenset(self._faults)

    def actuation(self) -> Actuation:
        """What the vehicle model applies until the next step."""
        return self._act

    # --- rules -----------------------------------------------------------------------------------

    def _msg(self, cls):
        return self._ai.get(cls.NAME) or cls()

    def _comms_ok(self, now: float) -> bool:
        timeout = self.comms_timeout_s - _EPS
        names = (Ai2VcuStatus.NAME, Ai2VcuDriveF.NAME, Ai2VcuDriveR.NAME, Ai2VcuSteer.NAME,
                 Ai2VcuBrake.NAME)
        if any(n not in self._ai_t or now - self._ai_t[n] >= timeout for n in names):
            return False
        return now - self._t_hs < timeout

    def _ebs_armed(self, now: float) -> bool:
        return self._asms and self._tsms and not self._sdc_open and self._comms_ok(now)

    def _enter(self, state: AsState, now: float) -> None:
        self._state, self._t_state = state, now
        if state is AsState.DRIVING:
            self._go_signal = True
        elif state is AsState.OFF:
            self._go_signal = False

    def _fault(self, name: str, now: float) -> None:
        if name not in self._faults:
            self._faults.add(name)
            self._cause = self._cause or _CAUSE[name]
        if self._state in (AsState.READY, AsState.DRIVING):
            self._enter(AsState.EMERGENCY, now)

    def _run_state_machine(self, now: float, rpm: tuple[float, ...], steer_rad: float) -> None:
        st = self._state
        status, steer = self._msg(Ai2VcuStatus), self._msg(Ai2VcuSteer)
        drive_f, drive_r = self._msg(Ai2VcuDriveF), self._msg(Ai2VcuDriveR)
        brake = self._msg(Ai2VcuBrake)
        go_edge, self._go_edge = self._go_edge, False
        moving, stopped = max(rpm) > MOVING_RPM, max(rpm) < MOVING_RPM
        sdc_open = self._sdc_open or not self._tsms
        if status.estop_request and st is not AsState.OFF:
            self._fault("AI_ESTOP_REQUEST", now)
        if st is not AsState.OFF and not self._comms_ok(now):
            self._fault("AI_COMMS_LOST", now)
        st = self._state
        if st is AsState.OFF:
            if (self._asms and self._tsms and self._ami != Ami.NOT_SELECTED
                    and self._ebs_armed(now) and not status.estop_request
                    and status.mission_status == MissionStatusCode.SELECTED
                    and not self._needs_power_cycle):
                self._enter(AsState.READY, now)
        elif st is AsState.READY:
            if sdc_open:
                self._enter(AsState.EMERGENCY, now)
            elif not self._asms:
                self._enter(AsState.OFF, now)
            elif (go_edge and now - self._t_state >= self.ready_hold_s - _EPS
                  and drive_f.axle_trq_request_nm == 0 and drive_r.axle_trq_request_nm == 0
                  and steer.steer_request_deg == 0 and abs(math.degrees(steer_rad)) < 5.0
                  and status.direction_request == Direction.NEUTRAL):
                self._enter(AsState.DRIVING, now)
        elif st is AsState.DRIVING:
            torque = drive_f.axle_trq_request_nm > 0 or drive_r.axle_trq_request_nm > 0
            braking = brake.hyd_press_f_req_pct > 0 or brake.hyd_press_r_req_pct > 0
            if sdc_open or not self._go_switch or not self._asms:
                self._enter(AsState.EMERGENCY, now)
            elif status.mission_status == MissionStatusCode.FINISHED and moving:
                self._fault("MISSION_STATUS_FAULT", now)
            elif status.direction_request == Direction.NEUTRAL and moving:
                self._fault("AUTONOMOUS_BRAKING_FAULT", now)
            elif torque and braking:
                self._fault("BRAKE_PLAUSIBILITY_FAULT", now)
            elif status.mission_status == MissionStatusCode.FINISHED and stopped:
                self._enter(AsState.FINISHED, now)
        elif st is AsState.FINISHED:
            if sdc_open:
                self._enter(AsState.EMERGENCY, now)
            elif not self._asms:
                self._enter(AsState.OFF, now)
        elif st is AsState.EMERGENCY:
            if now - self._t_state >= self.ebs_hold_s - _EPS and not self._asms:
                self._enter(AsState.OFF, now)
                self._needs_power_cycle = True

    def _actuation(self) -> Actuation:
        if self._state is AsState.EMERGENCY:
            return Actuation(0.0, 0.0, (0.0, 0.0), 0.0, 0.0, True)
        if self._state is not AsState.DRIVING:
            return Actuation(0.0, 0.0, (0.0, 0.0), 0.0, 0.0, False)
        f, r = self._msg(Ai2VcuDriveF), self._msg(Ai2VcuDriveR)
        b, s = self._msg(Ai2VcuBrake), self._msg(Ai2VcuSteer)
        steer = _clip(s.steer_request_deg, -self.angle_max_deg, self.angle_max_deg)
        return Actuation(
            front_torque_nm=min(f.axle_trq_request_nm, self.axle_trq_max_nm),
            rear_torque_nm=min(r.axle_trq_request_nm, self.axle_trq_max_nm),
            motor_speed_max_rpm=(f.motor_speed_max_rpm, r.motor_speed_max_rpm),
            brake_pct=(b.hyd_press_f_req_pct + b.hyd_press_r_req_pct) / 2,
            steer_request_rad=math.radians(steer),
            ebs_active=False,
        )

    def _frames(self, now: float, rpm: tuple[float, ...], steer_rad: float) -> list[CanFrame]:
        act, emergency = self._act, self._state is AsState.EMERGENCY
        f, r = self._msg(Ai2VcuDriveF), self._msg(Ai2VcuDriveR)
        b, s = self._msg(Ai2VcuBrake), self._msg(Ai2VcuSteer)
        flags = {name.lower(): name in self._faults for name, _ in FAULT_FLAGS}
        status = Vcu2AiStatus(
            handshake=self._hs, as_switch_status=self._asms, ts_switch_status=self._tsms,
            go_signal=self._go_signal, steering_status=int(self._asms and self._tsms),
            as_state=int(self._state), ami_state=self._ami, fault_status=bool(self._faults),
            shutdown_cause=self._cause, **flags,
        )
        if emergency:
            ebs = EbsStatus.TRIGGERED
        elif self._ebs_armed(now):
            ebs = EbsStatus.ARMED
        else:
            ebs = EbsStatus.UNAVAILABLE
        applied_f = 100.0 if emergency else _clip(act.brake_pct, 0.0, 100.0)
        trq = self.axle_trq_max_nm
        lim = 30.0  # the DBC range of the steering signals
        enc = self._codec.encode
        return [
            enc(status, now),
            enc(Vcu2AiDriveF(act.front_torque_nm, _clip(f.axle_trq_request_nm, 0, trq), trq), now),
            enc(Vcu2AiDriveR(act.rear_torque_nm, _clip(r.axle_trq_request_nm, 0, trq), trq), now),
            enc(Vcu2AiSteer(_clip(math.degrees(steer_rad), -lim, lim), self.angle_max_deg,
                            _clip(s.steer_request_deg, -lim, lim)), now),
            enc(Vcu2AiBrake(applied_f, b.hyd_press_f_req_pct, applied_f, b.hyd_press_r_req_pct,
                            1, ebs), now),
            enc(Vcu2AiSpeeds(*(min(round(w), 1250) for w in rpm)), now),
            enc(Vcu2AiWheelCounts(*(int(p) for p in self._pulses)), now),
        ]


class MalformedBurst:
    """Malformed traffic on the VCU side of the bus (fault injection): each :meth:`mix` puts
    ``per_step`` frames among the VCU's own, alternately an interface ID with a wrong DLC and an
    ID outside the interface, both with random payloads. ``malformed`` and ``unknown`` count
    what was sent; everything comes from ``rng`` (same seed, same frames)."""

    def __init__(self, rng: np.random.Generator, per_step: int = BURST_FRAMES_PER_STEP):
        self.rng = rng
        self.per_step = per_step
        self._dlc = {m.frame_id: m.length for m in AdsDvCodec("VCU").db.messages}
        self._ids = sorted(self._dlc)
        self._foreign = np.setdiff1d(np.arange(MAX_CAN_ID + 1), self._ids)
        self.malformed = self.unknown = 0

    def _wrong_dlc(self, now: float) -> CanFrame:
        fid = self._ids[int(self.rng.integers(len(self._ids)))]
        dlc = [n for n in range(9) if n != self._dlc[fid]][int(self.rng.integers(8))]
        self.malformed += 1
        return CanFrame(arbitration_id=fid, data=self.rng.bytes(dlc), timestamp=now)

    def _foreign_id(self, now: float) -> CanFrame:
        fid = int(self._foreign[int(self.rng.integers(len(self._foreign)))])
        self.unknown += 1
        return CanFrame(arbitration_id=fid, data=self.rng.bytes(int(self.rng.integers(9))),
                        timestamp=now)

    def mix(self, frames: list[CanFrame], now: float) -> list[CanFrame]:
        """``frames`` (kept in order) with this step's burst, stamped ``now`` (s), in between."""
        out = list(frames)
        for i in range(self.per_step):
            bad = self._wrong_dlc(now) if i % 2 == 0 else self._foreign_id(now)
            out.insert(int(self.rng.integers(len(out) + 1)), bad)
        return out
