"""The AI side of the ADS-DV CAN interface as a pure core: no I/O and no clock of its own.

:class:`GatewayCore` turns the AS's commands into the five AI2VCU frames and the VCU2AI frames
into :class:`VcuStatus` / :class:`WheelSpeeds`. Every method takes ``now`` (seconds on one
clock, the caller's); ``tick(now)`` is to be called every 10 ms. The rules it enforces
(``reference/ads-dv/README.md`` §2.2, §2.6, §2.7):

* HANDSHAKE: the VCU's bit is copied on reception, so the next Status frame echoes it.
* MISSION_STATUS: SELECTED in AS_OFF/AS_READY once the VCU shows a mission (AMI ≠ 0); RUNNING in
  AS_DRIVING; FINISHED only when the mission says complete and every wheel is below 10 rpm.
  DIRECTION: FORWARD in AS_DRIVING, otherwise NEUTRAL, but never NEUTRAL while a wheel turns
  at 10 rpm or more.
* Actuation: zero torque, zero steer and no brake until ``r2d_hold_s`` (3 s) after the VCU
  entered AS_DRIVING. Then ``accel >= 0`` becomes axle torque ``m·a·r`` (split over the driven
  axles, clamped to the VCU's AXLE_TRQ_MAX) with the motor-speed limit
  ``target_speed/(2πr)·60·motor_ratio``; ``accel < 0`` becomes hydraulic brake
  ``-a/brake_decel_max·100 %``. Never torque and brake in one frame. Steering (rad, + left) is
  clamped to the VCU's ANGLE_MAX.
* ESTOP_REQUEST latches on :meth:`request_estop` or on the watchdog: in AS_DRIVING, no fresh
  command for ``cmd_timeout_s``, no master heartbeat for ``master_timeout_s``, no VCU2AI_Status
  for ``vcu_timeout_s`` or the bus reported down; and on a frame the DBC cannot carry (counted;
  that period sends :meth:`safe_frames`). Only :meth:`reset_estop` in AS_OFF clears it.

Thread-safe (one lock), so a bus adapter's RX and TX threads may share it with the node.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from typing import Any

from fsactors.hw.adsdv_codec import (
    AI2VCU_TYPES,
    AdsDvCodec,
    Ai2VcuBrake,
    Ai2VcuDriveF,
    Ai2VcuDriveR,
    Ai2VcuStatus,
    Ai2VcuSteer,
    Direction,
    EbsStatus,
    EncodeError,
    MalformedFrameError,
    UnknownFrameError,
    Vcu2AiBrake,
    Vcu2AiDriveF,
    Vcu2AiDriveR,
    Vcu2AiSpeeds,
    Vcu2AiStatus,
    Vcu2AiSteer,
    Vcu2AiWheelCounts,
)
from fsactors.causes import GatewayEstop
from fsactors.hw.pcan_gps import is_pcan_gps
from fsactors.messages import (
    AsState,
    CanFrame,
    ControlCommand,
    MissionStatus,
    MissionStatusCode,
    VcuStatus,
    WheelSpeeds,
)
from fsactors.vehicle import VehicleParams

STANDSTILL_RPM = 10.0  # wheel rpm below which the VCU considers the car stopped
PCAN_GPS_KEEP = 256  # PCAN-GPS frames held for the IMU node between takes (~40 ms at 100 Hz)
_EPS = 1e-9  # float slack for time comparisons on a stepped clock


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class GatewayCore:
    """AI-side ADS-DV protocol logic. Times are seconds on the caller's clock."""

    def __init__(
        self,
        vehicle: VehicleParams | None = None,
        *,
        cmd_timeout_s: float = 0.05,
        master_timeout_s: float = 0.05,
        vcu_timeout_s: float = 0.1,
        r2d_hold_s: float = 3.0,
        source: str = "vcu",
    ):
        self.vehicle = vehicle or VehicleParams()
        self.cmd_timeout_s = cmd_timeout_s
        self.master_timeout_s = master_timeout_s
        self.vcu_timeout_s = vcu_timeout_s
        self.r2d_hold_s = r2d_hold_s
        self.source = source
        self._codec = AdsDvCodec("AI")
        self._lock = threading.RLock()
        # what the VCU told us, with reception times
        self._status: Vcu2AiStatus | None = None
        self._status_t: float | None = None
        self._steer: Vcu2AiSteer | None = None
        self._brake: Vcu2AiBrake | None = None
        self._trq_max: dict[str, float] = {}
        self._speeds: Vcu2AiSpeeds | None = None
        self._speeds_t: float | None = None
        self._counts: Vcu2AiWheelCounts | None = None
        self._hs_echo = False
        self._driving_since: float | None = None
        # what the AS told us
        self._cmd: ControlCommand | None = None
        self._cmd_t: float | None = None
        self._mission: MissionStatus | None = None
        self._master_t: float | None = None
        # outputs and bookkeeping
        self._estop_reason: str | None = None
        self._estop_t: float | None = None
        self._mission_out = MissionStatusCode.NOT_SELECTED
        self._direction = Direction.NEUTRAL
        self._bus_down = False
        self._last_tick: float | None = None
        self._n = dict(frames_rx=0, bad_frames=0, unknown_frames=0, ignored_frames=0,
                       error_frames=0, bad_commands=0, bus_errors=0, handshake_toggles=0,
                       encode_errors=0, ticks=0)
        self._last_error = ""
        self._pcan_gps: deque[CanFrame] = deque(maxlen=PCAN_GPS_KEEP)

    # --- inputs ----------------------------------------------------------------------------------

    def on_frame(self, frame: CanFrame, now: float) -> None:
        """A frame received from the bus. Bad frames are counted, never raised."""
        with self._lock:
            self._n["frames_rx"] += 1
            if frame.is_error_frame:
                self._n["error_frames"] += 1
                self._last_error = "error frame"
                return
            try:
                msg = self._codec.decode(frame)
            except UnknownFrameError:
                self._n["unknown_frames"] += 1  # other nodes on the bus (RES, PCAN-GPS...)
                if is_pcan_gps(frame.arbitration_id):  # for the IMU node: take_pcan_gps()
                    self._pcan_gps.append(frame)
                return
            except MalformedFrameError as e:
                self._n["bad_frames"] += 1
                self._last_error = str(e)
                return
            if isinstance(msg, Vcu2AiStatus):
                self._on_status(msg, now)
            elif isinstance(msg, Vcu2AiSpeeds):
                self._speeds, self._speeds_t = msg, now
            elif isinstance(msg, Vcu2AiSteer):
                self._steer = msg
            elif isinstance(msg, Vcu2AiDriveF):
                self._trq_max["front"] = msg.axle_trq_max_nm
            elif isinstance(msg, Vcu2AiDriveR):
                self._trq_max["rear"] = msg.axle_trq_max_nm
            elif isinstance(msg, Vcu2AiBrake):
                self._brake = msg
            elif isinstance(msg, Vcu2AiWheelCounts):
                self._counts = msg
            elif isinstance(msg, AI2VCU_TYPES):
                self._n["ignored_frames"] += 1  # another AI transmitter, or our own echo

    def _on_status(self, msg: Vcu2AiStatus, now: float) -> None:
        prev = self._status
        if prev is not None and prev.handshake != msg.handshake:
            self._n["handshake_toggles"] += 1
        self._hs_echo = msg.handshake  # echoed by the very next Status frame
        if msg.as_state == AsState.DRIVING:
            if self._driving_since is None:
                self._driving_since = now
        else:
            self._driving_since = None
        self._status, self._status_t = msg, now

    def set_command(self, cmd: ControlCommand, now: float) -> bool:
        """The controller's latest command; rejected (counted, False) if not finite."""
        with self._lock:
            if not all(math.isfinite(v) for v in (cmd.steer, cmd.accel, cmd.target_speed)):
                self._n["bad_commands"] += 1
                self._last_error = f"non-finite command {cmd!r}"
                return False
            self._cmd, self._cmd_t = cmd, now
            return True

    def set_mission(self, status: MissionStatus, now: float) -> None:
        """The mission's progress (lap counter, completion)."""
        with self._lock:
            self._mission = status

    def master_alive(self, now: float) -> None:
        """A heartbeat from the AS master."""
        with self._lock:
            self._master_t = now

    def request_estop(self, reason: str, now: float) -> None:
        """Latch ESTOP_REQUEST = 1 (the first reason is kept)."""
        with self._lock:
            if self._estop_reason is None:
                self._estop_reason = reason or "requested"
                self._estop_t = now

    def reset_estop(self, now: float) -> bool:
        """Clear the E-stop latch; allowed only while the VCU reports AS_OFF."""
        with self._lock:
            if self._as_state() is not AsState.OFF:
                return False
            self._estop_reason = self._estop_t = None
            return True

    def bus_error(self, reason: str, now: float, *, down: bool = False) -> None:
        """The bus adapter reports a send/receive error; ``down`` marks the bus unusable."""
        with self._lock:
            self._n["bus_errors"] += 1
            self._last_error = reason
            self._bus_down = self._bus_down or down

    def bus_restored(self, now: float) -> None:
        """The bus adapter sent successfully again."""
        with self._lock:
            self._bus_down = False

    # --- outputs ---------------------------------------------------------------------------------

    def take_pcan_gps(self) -> list[CanFrame]:
        """The PCAN-GPS module's frames received since the last call, oldest first (at most
        :data:`PCAN_GPS_KEEP`: the oldest go first)."""
        with self._lock:
            out = list(self._pcan_gps)
            self._pcan_gps.clear()
            return out

    def tick(self, now: float) -> list[CanFrame]:
        """The five AI2VCU frames for this 10 ms period (Status, Drive_F, Drive_R, Steer, Brake).
        A value the DBC cannot carry never raises: it is counted (``encode_errors``), latches
        the E-stop request, and the period sends :meth:`safe_frames` instead."""
        with self._lock:
            self._last_tick = now
            self._n["ticks"] += 1
            state = self._as_state()
            self._watchdog(state, now)
            self._update_mission_direction(state)
            try:
                return self._frames(state, now)
            except EncodeError as e:
                self._n["encode_errors"] += 1
                self._last_error = str(e)
                self.request_estop(GatewayEstop.NOT_ENCODABLE.text(str(e)), now)
                return self.safe_frames(now)

    def safe_frames(self, now: float) -> list[CanFrame]:
        """The E-stop command as this gateway sends it once the E-stop is latched: Status with
        ESTOP_REQUEST (handshake echoed), zero torque and motor speed, zero steer, no hydraulic
        brake (the VCU's EBS brakes); made of values every DBC range holds."""
        with self._lock:
            enc = self._codec.encode
            status = Ai2VcuStatus(handshake=self._hs_echo, estop_request=True,
                                  mission_status=self._mission_out,
                                  direction_request=self._direction)
            return [enc(status, now), enc(Ai2VcuDriveF(), now), enc(Ai2VcuDriveR(), now),
                    enc(Ai2VcuSteer(), now), enc(Ai2VcuBrake(), now)]

    def _frames(self, state: AsState, now: float) -> list[CanFrame]:
        front, rear, steer_deg, brake_pct = self._actuation(state, now)
        rear_rpm = (self._speeds.rl_rpm + self._speeds.rr_rpm) / 2 if self._speeds else 0.0
        v_kmh = rear_rpm * 2 * math.pi / 60 * self.vehicle.wheel_radius * 3.6
        status = Ai2VcuStatus(
            handshake=self._hs_echo,
            estop_request=self._estop_reason is not None,
            mission_status=self._mission_out,
            direction_request=self._direction,
            lap_counter=int(_clip(self._mission.lap if self._mission else 0, 0, 15)),
            veh_speed_actual_kmh=int(_clip(round(v_kmh), 0, 255)),
            veh_speed_demand_kmh=int(_clip(round(self._cmd.target_speed * 3.6), 0, 255))
            if self._cmd else 0,
        )
        enc = self._codec.encode
        return [
            enc(status, now),
            enc(Ai2VcuDriveF(*front), now),
            enc(Ai2VcuDriveR(*rear), now),
            enc(Ai2VcuSteer(steer_deg), now),
            enc(Ai2VcuBrake(brake_pct, brake_pct), now),
        ]

    def vcu_status(self, now: float) -> VcuStatus:
        """The VCU's state as last received; ``bus_ok`` False if stale or the bus is down; the
        E-stop request this gateway latched (time on the caller's clock)."""
        with self._lock:
            s = self._status or Vcu2AiStatus()
            ebs_armed = s.ebs_state == 2 or (
                self._brake is not None and self._brake.status_ebs == EbsStatus.ARMED)
            return VcuStatus(
                stamp=now,
                trace=((self.source, self._status_t),) if self._status_t is not None else (),
                as_state=self._as_state(),
                ami=s.ami_state,
                go=s.go_signal,
                asms_on=s.as_switch_status,
                tsms_on=s.ts_switch_status,
                handshake=s.handshake,
                ebs_armed=ebs_armed,
                estop_seen=s.ai_estop_request,
                steer_angle_max_rad=math.radians(self._angle_max_deg()),
                faults=s.faults(),
                bus_ok=self._bus_ok(now),
                estop_request_t=self._estop_t,
                estop_reason=self._estop_reason or "",
            )

    def wheel_speeds(self, now: float) -> WheelSpeeds:
        """Last wheel speeds (rpm) and measured steering (rad, + left), stamped at reception."""
        with self._lock:
            sp = self._speeds or Vcu2AiSpeeds()
            stamp = self._speeds_t if self._speeds_t is not None else now
            return WheelSpeeds(
                stamp=stamp,
                trace=((self.source, stamp),) if self._speeds_t is not None else (),
                fl_rpm=sp.fl_rpm, fr_rpm=sp.fr_rpm, rl_rpm=sp.rl_rpm, rr_rpm=sp.rr_rpm,
                steer_rad=math.radians(self._steer.angle_deg) if self._steer else 0.0,
            )

    def health(self) -> dict[str, Any]:
        """Counters and flags (JSON-able). ``critical``: in AS_DRIVING with the bus not ok."""
        with self._lock:
            now = self._last_tick
            state = self._as_state()
            bus_ok = now is not None and self._bus_ok(now)
            return dict(
                self._n,
                as_state=state.name,
                estop=self._estop_reason is not None,
                estop_reason=self._estop_reason or "",
                bus_ok=bus_ok,
                bus_down=self._bus_down,
                vcu_age_s=(now - self._status_t)
                if now is not None and self._status_t is not None else None,
                critical=state is AsState.DRIVING and not bus_ok,
                last_error=self._last_error,
            )

    # --- rules -----------------------------------------------------------------------------------

    def _as_state(self) -> AsState:
        s = self._status.as_state if self._status else 1
        return AsState(s) if 1 <= s <= 5 else AsState.OFF  # 0 = AS_INIT (2026)

    def _bus_ok(self, now: float) -> bool:
        fresh = self._status_t is not None and now - self._status_t <= self.vcu_timeout_s + _EPS
        return fresh and not self._bus_down

    def _standstill(self) -> bool:
        sp = self._speeds
        return sp is not None and max(sp.fl_rpm, sp.fr_rpm, sp.rl_rpm, sp.rr_rpm) < STANDSTILL_RPM

    def _angle_max_deg(self) -> float:
        if self._steer is not None and self._steer.angle_max_deg > 0:
            return self._steer.angle_max_deg
        return math.degrees(self.vehicle.steer_max)

    def _watchdog(self, state: AsState, now: float) -> None:
        if state is not AsState.DRIVING or self._estop_reason is not None:
            return
        since = self._driving_since if self._driving_since is not None else now
        if now - max(self._cmd_t if self._cmd_t is not None else since, since) \
                > self.cmd_timeout_s + _EPS:
            self.request_estop(GatewayEstop.COMMAND_TIMEOUT.text(), now)
        elif now - max(self._master_t if self._master_t is not None else since, since) \
                > self.master_timeout_s + _EPS:
            self.request_estop(GatewayEstop.MASTER_LOST.text(), now)
        elif not self._bus_ok(now):
            self.request_estop((GatewayEstop.BUS_DOWN if self._bus_down
                               else GatewayEstop.VCU_LINK_LOST).text(), now)

    def _update_mission_direction(self, state: AsState) -> None:
        # The master decides (SELECTED only once every node is ready, FINISHED only once the
        # mission is complete and the car has stood still); the gateway adds the bus-level
        # rules: no SELECTED without an AMI mission, no FINISHED while a wheel turns.
        m = self._mission
        asked = m.status if m is not None else MissionStatusCode.NOT_SELECTED
        if state is AsState.DRIVING:
            done = asked == MissionStatusCode.FINISHED and self._standstill()
            self._mission_out = MissionStatusCode.FINISHED if done else MissionStatusCode.RUNNING
        elif state is AsState.FINISHED:
            self._mission_out = MissionStatusCode.FINISHED
        elif state in (AsState.OFF, AsState.READY):
            ami = self._status.ami_state if self._status else 0
            self._mission_out = (MissionStatusCode.SELECTED
                                 if ami != 0 and asked == MissionStatusCode.SELECTED
                                 else MissionStatusCode.NOT_SELECTED)
        # AS_EMERGENCY: keep the last value
        if state is AsState.DRIVING:
            self._direction = Direction.FORWARD
        elif self._direction is Direction.FORWARD and not self._standstill():
            pass  # NEUTRAL while the wheels turn is an AUTONOMOUS_BRAKING_FAULT
        else:
            self._direction = Direction.NEUTRAL

    def _actuation(
        self, state: AsState, now: float
    ) -> tuple[tuple[float, float], tuple[float, float], float, float]:
        """((front Nm, front motor rpm), (rear Nm, rear motor rpm), steer deg, brake %)."""
        idle = ((0.0, 0.0), (0.0, 0.0), 0.0, 0.0)
        if (state is not AsState.DRIVING or self._estop_reason is not None or self._cmd is None
                or self._driving_since is None
                or now - self._driving_since < self.r2d_hold_s - _EPS):
            return idle
        veh, cmd = self.vehicle, self._cmd
        lim = self._angle_max_deg()
        steer_deg = _clip(math.degrees(cmd.steer), -lim, lim)
        if cmd.accel < 0.0:
            brake = _clip(-cmd.accel / veh.brake_decel_max * 100.0, 0.0, 100.0)
            return (0.0, 0.0), (0.0, 0.0), steer_deg, brake
        motor_rpm = _clip(cmd.target_speed / (2 * math.pi * veh.wheel_radius) * 60
                          * veh.motor_ratio, 0.0, veh.motor_rpm_max)
        per_axle = veh.mass * cmd.accel * veh.wheel_radius / max(len(veh.driven_axles), 1)
        axles = {}
        for axle in ("front", "rear"):
            if axle in veh.driven_axles and motor_rpm > 0.0:
                tmax = min(self._trq_max.get(axle, veh.axle_torque_max), veh.axle_torque_max)
                axles[axle] = (_clip(per_axle, 0.0, tmax), motor_rpm)
            else:
                axles[axle] = (0.0, 0.0)
        return axles["front"], axles["rear"], steer_deg, 0.0
