"""SimVcu and GatewayCore back to back over a python-can virtual bus, on a simulated clock."""

from __future__ import annotations

import dataclasses
import itertools
import math

import can
import numpy as np
import pytest

from fsactors.hw.adsdv_codec import (
    AdsDvCodec,
    Ai2VcuBrake,
    Ai2VcuDriveF,
    Ai2VcuDriveR,
    Ai2VcuStatus,
    Ai2VcuSteer,
    Direction,
)
from fsactors.hw.can_gateway import GatewayCore
from fsactors.hw.canbus import from_can_message, to_can_message
from fsactors.messages import (
    Ami,
    AsState,
    CanFrame,
    ControlCommand,
    MissionStatus,
    MissionStatusCode,
)
from fsactors.sim.vcu import SimVcu

DT = 0.01
R_WHEEL, MASS = 0.2575, 320.0
_channels = itertools.count()


class Car:
    """A point-mass car driven by the VCU's actuation (enough to roll and stop)."""

    def __init__(self) -> None:
        self.v = 0.0

    def step(self, act, dt: float) -> None:
        wheel_rpm = self.rpm()
        drive = act.rear_torque_nm / R_WHEEL / MASS
        if wheel_rpm * 3.5 >= act.motor_speed_max_rpm[1]:
            drive = 0.0
        decel = 9.0 if act.ebs_active else act.brake_pct / 100 * 8.0
        self.v = max(self.v + (drive - decel) * dt, 0.0)

    def rpm(self) -> float:
        return self.v / (2 * math.pi * R_WHEEL) * 60


class Rig:
    """A gateway (or a hand-driven AI) and a SimVcu on two ends of one virtual bus."""

    def __init__(self, **vcu_kwargs) -> None:
        self.channel = ch = f"test_sim_vcu_{next(_channels)}"
        self.ai_bus = can.Bus(interface="virtual", channel=ch)
        self.vcu_bus = can.Bus(interface="virtual", channel=ch)
        self.gw = GatewayCore()
        self.vcu = SimVcu(**vcu_kwargs)
        self.car = Car()
        self.k = 0
        self.ai_frames: list[CanFrame] = []
        self.states: list[AsState] = [self.vcu.as_state]
        self.rpm_override: float | None = None
        # the AS master's MissionStatus, handed to the gateway before each of its ticks (the
        # master publishes every 10 ms); None: the master sends nothing (the last one stands)
        self.mission: MissionStatus | None = None

    @property
    def t(self) -> float:
        return self.k * DT

    def step(self, *, tick: bool = True, ai_frames: list[CanFrame] | None = None) -> None:
        t = self.t
        if tick and self.mission is not None:
            self.gw.set_mission(dataclasses.replace(self.mission, stamp=t), t)
        frames = self.gw.tick(t) if tick else []
        for f in frames + (ai_frames or []):
            self.ai_bus.send(to_can_message(f))
            self.ai_frames.append(f)
        while (m := self.vcu_bus.recv(0)) is not None:
            self.vcu.on_frame(from_can_message(m, t), t)
        rpm = self.car.rpm() if self.rpm_override is None else self.rpm_override
        for f in self.vcu.step(t, (rpm, rpm, rpm, rpm), 0.0):
            self.vcu_bus.send(to_can_message(f))
        while (m := self.ai_bus.recv(0)) is not None:
            self.gw.on_frame(from_can_message(m, t), t)
        self.car.step(self.vcu.actuation(), DT)
        if self.vcu.as_state != self.states[-1]:
            self.states.append(self.vcu.as_state)
        self.k += 1

    def run_until(self, pred, max_s: float, **kw) -> float:
        end = self.t + max_s
        while not pred() and self.t < end:
            self.step(**kw)
        assert pred(), f"condition not met within {max_s} s (state {self.vcu.as_state!r})"
        return self.t

    def master(self, status: MissionStatusCode, complete: bool = False) -> None:
        """From now on the master says ``status`` (it decides; the gateway adds the bus rules)."""
        self.mission = MissionStatus(stamp=self.t, mission="acceleration", status=status,
                                     complete=complete)

    def sent_status(self) -> list[MissionStatusCode]:
        """MISSION_STATUS of every AI2VCU_Status frame put on the bus so far."""
        codec = AdsDvCodec("VCU")
        return [codec.decode(f).mission_status for f in self.ai_frames
                if f.arbitration_id == 0x510]

    def alive(self, cmd: ControlCommand | None = None) -> None:
        self.gw.master_alive(self.t)
        if cmd is not None:
            self.gw.set_command(cmd, self.t)

    def close(self) -> None:
        self.ai_bus.shutdown()
        self.vcu_bus.shutdown()


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def _arm(r: Rig) -> None:
    r.vcu.set_mission(Ami.ACCELERATION)
    r.vcu.set_asms(True)
    r.vcu.set_tsms(True)


def _to_driving(r: Rig, cmd: ControlCommand | None = None) -> float:
    """OFF → READY → DRIVING (Go after 5.2 s in READY); returns the DRIVING entry time."""
    r.master(MissionStatusCode.SELECTED)  # every node ready
    _arm(r)
    t_ready = r.run_until(lambda: r.vcu.as_state == AsState.READY, 0.2)
    while r.t < t_ready + 5.2:
        r.alive(cmd)
        r.step()
    r.vcu.press_go()
    r.alive(cmd)
    r.step()
    assert r.vcu.as_state == AsState.DRIVING
    r.master(MissionStatusCode.RUNNING)  # the master follows the VCU into DRIVING
    return r.t - DT


def test_full_cycle_off_ready_driving_finished(rig: Rig) -> None:
    r, rng = rig, np.random.default_rng(7)
    r.master(MissionStatusCode.SELECTED)  # every node ready
    _arm(r)
    t_ready = r.run_until(lambda: r.vcu.as_state == AsState.READY, 0.2)
    assert t_ready <= 0.03  # READY as soon as the AI's frames and SELECTED arrive
    r.run_until(lambda: r.t >= 2.0, 3.0, tick=True)
    r.vcu.press_go()  # too early: dropped
    r.step()
    assert r.vcu.as_state == AsState.READY
    while r.t < t_ready + 5.1:
        r.alive()
        r.step()
    r.vcu.press_go()
    r.step()
    assert r.vcu.as_state == AsState.DRIVING
    t_drive = r.t - DT
    r.master(MissionStatusCode.RUNNING)
    moved_at = None
    for _ in range(int(8.0 / DT)):  # random steering, accelerate to ~8 m/s
        cmd = ControlCommand(stamp=r.t, steer=float(rng.uniform(-1.0, 1.0)), accel=3.0,
                             target_speed=8.0)
        r.alive(cmd)
        r.step()
        if moved_at is None and r.car.v > 0:
            moved_at = r.t
    assert moved_at is not None and moved_at - t_drive >= 3.0 - 1e-9
    assert r.car.v > 5.0
    r.master(MissionStatusCode.RUNNING, complete=True)  # complete while moving: keep RUNNING

    def brake() -> bool:
        r.alive(ControlCommand(stamp=r.t, steer=0.0, accel=-6.0, target_speed=0.0))
        return r.vcu.as_state == AsState.FINISHED

    r.run_until(lambda: brake() or r.car.rpm() == 0.0, 5.0)
    n_sent = len(r.sent_status())
    for _ in range(30):  # stopped, complete, still RUNNING (the master's 0.3 s standstill hold)
        brake()
        r.step()
    assert r.vcu.as_state == AsState.DRIVING and r.car.rpm() == 0.0
    assert set(r.sent_status()[n_sent:]) == {MissionStatusCode.RUNNING}  # complete alone: no
    r.master(MissionStatusCode.FINISHED, complete=True)
    t_finish = r.t
    r.run_until(brake, 0.05)
    assert r.t - t_finish <= 2 * DT + 1e-9  # the next AI2VCU_Status, read on the VCU's step
    assert r.car.rpm() < 10.0
    assert r.states == [AsState.OFF, AsState.READY, AsState.DRIVING, AsState.FINISHED]
    assert r.vcu.faults == frozenset()
    r.vcu.set_asms(False)
    r.step()
    assert r.vcu.as_state == AsState.OFF
    # the handshake ran ping-pong the whole time, and the gateway saw it
    assert r.gw.health()["handshake_toggles"] > 0.4 * r.k
    _check_ai_frames(r.ai_frames, angle_max_deg=21.0)


@pytest.mark.parametrize("master", [None, MissionStatusCode.NOT_SELECTED,
                                    MissionStatusCode.RUNNING, MissionStatusCode.FINISHED])
def test_no_ready_until_the_master_selects(rig: Rig, master) -> None:
    """AMI set on the VCU but the master not ready (or silent): NOT_SELECTED, and AS_OFF."""
    r = rig
    if master is not None:
        r.master(master, complete=True)
    _arm(r)
    for _ in range(100):
        r.alive()
        r.step()
    assert r.vcu.as_state == AsState.OFF and not r.vcu.faults
    assert set(r.sent_status()) == {MissionStatusCode.NOT_SELECTED}
    assert r.gw.vcu_status(r.t).ami == Ami.ACCELERATION  # the gateway saw the AMI mission
    r.master(MissionStatusCode.SELECTED)  # every node ready
    t_selected = r.t
    r.run_until(lambda: r.vcu.as_state == AsState.READY, 0.2)
    assert r.t - t_selected <= 2 * DT + 1e-9
    assert r.sent_status()[-1] == MissionStatusCode.SELECTED


def test_master_finished_waits_for_every_wheel_below_10rpm(rig: Rig) -> None:
    """The master says FINISHED while a wheel still turns at 10 rpm: the gateway keeps RUNNING
    (no MISSION_STATUS_FAULT), and sends FINISHED once the VCU reports all wheels below."""
    r = rig
    cmd = ControlCommand(stamp=0.0, accel=-1.0, target_speed=0.0)
    _to_driving(r, cmd)
    r.rpm_override = 10.0
    for _ in range(10):
        r.alive(cmd)
        r.step()
    n_sent = len(r.sent_status())
    r.master(MissionStatusCode.FINISHED, complete=True)
    for rpm in (100.0, 10.0):  # rolling, then at the 10 rpm limit
        r.rpm_override = rpm
        for _ in range(30):
            r.alive(cmd)
            r.step()
        assert r.vcu.as_state == AsState.DRIVING and not r.vcu.faults
    assert set(r.sent_status()[n_sent:]) == {MissionStatusCode.RUNNING}
    r.rpm_override = 9.0  # the bus carries whole rpm
    t_slow = r.t

    def finished() -> bool:
        r.alive(cmd)
        return r.vcu.as_state == AsState.FINISHED

    r.run_until(finished, 0.05)
    assert r.t - t_slow <= 3 * DT + 1e-9  # VCU speeds frame, the gateway's tick, the VCU's step
    assert not r.vcu.faults and r.sent_status()[-1] == MissionStatusCode.FINISHED


def _check_ai_frames(frames: list[CanFrame], angle_max_deg: float) -> None:
    """Every AI2VCU period: never torque with brake, never steer beyond ANGLE_MAX."""
    codec = AdsDvCodec("VCU")
    torque = brake = None
    n_drive = 0
    for f in frames:
        m = codec.decode(f)
        if isinstance(m, Ai2VcuDriveR):
            torque = m.axle_trq_request_nm
            n_drive += torque > 0
        elif isinstance(m, Ai2VcuDriveF):
            assert m.axle_trq_request_nm == 0  # rear-wheel drive
        elif isinstance(m, Ai2VcuSteer):
            assert abs(m.steer_request_deg) <= angle_max_deg + 1e-9
        elif isinstance(m, Ai2VcuBrake):
            brake = m.hyd_press_f_req_pct + m.hyd_press_r_req_pct
            assert not (torque > 0 and brake > 0)
    assert n_drive > 0  # the check saw driving frames


def test_stalled_gateway_trips_comms_lost_within_100ms(rig: Rig) -> None:
    r = rig
    cmd = ControlCommand(stamp=0.0, accel=1.0, target_speed=3.0)
    _to_driving(r, cmd)
    for _ in range(50):
        r.alive(cmd)
        r.step()
    assert r.vcu.as_state == AsState.DRIVING
    t_stall = r.t - DT  # the last period with AI frames
    r.run_until(lambda: r.vcu.as_state == AsState.EMERGENCY, 0.2, tick=False)
    t_emergency = r.t - DT
    assert 0.09 <= t_emergency - t_stall <= 0.1 + 1e-9
    assert "AI_COMMS_LOST" in r.vcu.faults and r.vcu.actuation().ebs_active
    # EBS hold: ASMS off does not end EMERGENCY before 15 s; then OFF, and no READY again
    r.vcu.set_asms(False)
    r.run_until(lambda: r.vcu.as_state == AsState.OFF, 15.5, tick=False)
    assert r.t - DT - t_emergency == pytest.approx(15.0, abs=0.011)
    r.vcu.set_asms(True)
    r.master(MissionStatusCode.SELECTED)  # the master is ready again: it is the VCU that blocks
    for _ in range(30):
        r.step()
    assert r.vcu.as_state == AsState.OFF  # a power cycle is needed
    r.vcu.power_cycle()
    _arm(r)
    r.run_until(lambda: r.vcu.as_state == AsState.READY, 0.2)


class FakeAi:
    """A hand-driven AI transmitter that echoes the handshake unless told not to."""

    def __init__(self, rig: Rig) -> None:
        self.codec = AdsDvCodec("AI")
        self.rig = rig
        self.echo = True
        self.status = Ai2VcuStatus(mission_status=MissionStatusCode.SELECTED)
        self.drive = Ai2VcuDriveR()
        self.brake = Ai2VcuBrake()
        self.skip: set[str] = set()
        self._hs = False

    def frames(self) -> list[CanFrame]:
        s = self.rig.gw.vcu_status(self.rig.t)  # the gateway core only decodes here
        if self.echo:
            self._hs = s.handshake
        status = Ai2VcuStatus(**{**self.status.__dict__, "handshake": self._hs})
        msgs = [status, Ai2VcuDriveF(), self.drive, Ai2VcuSteer(), self.brake]
        return [self.codec.encode(m, self.rig.t) for m in msgs if m.NAME not in self.skip]

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.rig.step(tick=False, ai_frames=self.frames())


def _fake_driving(r: Rig) -> FakeAi:
    """DRIVING with a hand-driven AI (the rig's VCU has a 0.5 s READY hold to keep tests fast)."""
    ai = FakeAi(r)
    _arm(r)
    ai.step(3)
    assert r.vcu.as_state == AsState.READY
    ai.step(int((r.vcu.ready_hold_s + 0.1) / DT))
    r.vcu.press_go()
    ai.step()
    assert r.vcu.as_state == AsState.DRIVING
    ai.status = Ai2VcuStatus(mission_status=MissionStatusCode.RUNNING,
                             direction_request=Direction.FORWARD)
    r.rpm_override = 100.0  # the car is rolling
    ai.step(10)
    assert r.vcu.as_state == AsState.DRIVING and not r.vcu.faults
    return ai


@pytest.mark.parametrize("misbehaviour, fault, max_steps", [
    ("stale_handshake", "AI_COMMS_LOST", 11),
    ("drop_brake_frames", "AI_COMMS_LOST", 11),
    ("finished_while_moving", "MISSION_STATUS_FAULT", 1),
    ("neutral_while_moving", "AUTONOMOUS_BRAKING_FAULT", 1),
    ("torque_and_brake", "BRAKE_PLAUSIBILITY_FAULT", 1),
    ("estop_request", "AI_ESTOP_REQUEST", 1),
])
def test_each_fault_rule(misbehaviour: str, fault: str, max_steps: int) -> None:
    r = Rig(ready_hold_s=0.5)
    ai = _fake_driving(r)
    running = dict(mission_status=MissionStatusCode.RUNNING, direction_request=Direction.FORWARD)
    if misbehaviour == "stale_handshake":
        ai.echo = False
    elif misbehaviour == "drop_brake_frames":
        ai.skip = {Ai2VcuBrake.NAME}
    elif misbehaviour == "finished_while_moving":
        ai.status = Ai2VcuStatus(**{**running, "mission_status": MissionStatusCode.FINISHED})
    elif misbehaviour == "neutral_while_moving":
        ai.status = Ai2VcuStatus(**{**running, "direction_request": Direction.NEUTRAL})
    elif misbehaviour == "torque_and_brake":
        ai.drive, ai.brake = Ai2VcuDriveR(50.0, 1000.0), Ai2VcuBrake(10.0, 10.0)
    elif misbehaviour == "estop_request":
        ai.status = Ai2VcuStatus(**running, estop_request=True)
    for n in range(1, max_steps + 1):
        ai.step()
        if r.vcu.as_state == AsState.EMERGENCY:
            break
    assert r.vcu.as_state == AsState.EMERGENCY and n >= max_steps - 1
    assert fault in r.vcu.faults
    assert r.vcu.actuation().ebs_active and r.vcu.actuation().rear_torque_nm == 0.0
    # the gateway decodes the fault from the VCU2AI_Status flags
    ai.step()
    assert fault in r.gw.vcu_status(r.t).faults
    assert r.gw.vcu_status(r.t).as_state == AsState.EMERGENCY
    r.close()


def test_finished_at_standstill_is_not_a_fault() -> None:
    r = Rig(ready_hold_s=0.5)
    ai = _fake_driving(r)
    r.rpm_override = 9.0
    ai.status = Ai2VcuStatus(mission_status=MissionStatusCode.FINISHED,
                             direction_request=Direction.FORWARD)
    ai.step()
    assert r.vcu.as_state == AsState.FINISHED and not r.vcu.faults
    r.close()


def test_gateway_estop_and_master_watchdog_stop_the_car(rig: Rig) -> None:
    r = rig
    _to_driving(r)
    cmd = ControlCommand(stamp=0.0, accel=1.0, target_speed=3.0)
    for _ in range(20):
        r.alive(cmd)
        r.step()
    t_last = r.t - DT  # master and controller go silent
    r.mission = None
    r.run_until(lambda: r.vcu.as_state == AsState.EMERGENCY, 0.2)
    assert r.gw.health()["estop_reason"] == "command timeout"
    assert "AI_ESTOP_REQUEST" in r.vcu.faults
    assert r.t - DT - t_last <= 0.05 + 2 * DT  # 50 ms watchdog + one period to the VCU


def test_malformed_frames_are_counted_not_fatal(rig: Rig) -> None:
    r = rig
    noise = can.Bus(interface="virtual", channel=r.channel)
    r.master(MissionStatusCode.SELECTED)
    _arm(r)
    garbage = [
        can.Message(arbitration_id=0x520, data=b"\x00\x00\x07\x00\x00\x00\x00\x00",
                    is_extended_id=False),  # AS_STATE 7
        can.Message(arbitration_id=0x525, data=b"\x01", is_extended_id=False),  # DLC 1
        can.Message(arbitration_id=0x513, data=b"\xff\x7f", is_extended_id=False),  # 3276 deg
        can.Message(arbitration_id=0x510, data=b"\x00" * 3, is_extended_id=False),  # DLC 3
        can.Message(arbitration_id=0x181, data=b"\x00" * 8, is_extended_id=False),  # RES
    ]
    for k in range(100):
        noise.send(garbage[k % len(garbage)])
        r.alive()
        r.step()
    noise.shutdown()
    h = r.gw.health()
    assert (h["bad_frames"], h["unknown_frames"]) == (80, 20)
    assert r.vcu.bad_frames == 100  # everything it cannot use, RES frames included
    assert r.vcu.as_state == AsState.READY and not r.vcu.faults
    assert r.gw.vcu_status(r.t).as_state == AsState.READY  # garbage never changed the state
