"""GatewayCore rules, the CAN gateway node, and the python-can bus adapter."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from fsactors.actors.can_gateway import CanGatewayNode
from fsactors.hw.adsdv_codec import (
    AdsDvCodec,
    Ai2VcuBrake,
    Ai2VcuDriveF,
    Ai2VcuDriveR,
    Ai2VcuStatus,
    Ai2VcuSteer,
    Direction,
    EbsStatus,
    EncodeError,
    Vcu2AiBrake,
    Vcu2AiDriveR,
    Vcu2AiSpeeds,
    Vcu2AiStatus,
    Vcu2AiSteer,
)
from fsactors.hw.can_gateway import GatewayCore
from fsactors.hw.canbus import CanBusAdapter, open_bus
from fsactors.messages import (
    Ami,
    AsState,
    AsStatus,
    CanFrame,
    CanFrames,
    ControlCommand,
    EmergencyRequest,
    MissionStatus,
    MissionStatusCode,
    VcuStatus,
    WheelSpeeds,
)
from fsactors.vehicle import VehicleParams

sys.path.insert(0, str(Path(__file__).parent / "helpers"))
from polling import wait_until  # noqa: E402

VCU = AdsDvCodec("VCU")
ROOT = Path(__file__).resolve().parents[1]


def feed(core: GatewayCore, t: float, *msgs) -> None:
    for m in msgs:
        core.on_frame(VCU.encode(m, t), t)


def out(core: GatewayCore, t: float) -> dict[type, object]:
    """Tick and decode the five AI2VCU frames by type."""
    frames = core.tick(t)
    assert [f.arbitration_id for f in frames] == [0x510, 0x511, 0x512, 0x513, 0x514]
    return {type(m): m for m in map(VCU.decode, frames)}


def driving_core(t0: float = 0.0, angle_max: float = 21.0, trq_max: float = 195.0,
                 **kw) -> GatewayCore:
    core = GatewayCore(**kw)
    feed(core, t0, Vcu2AiStatus(as_state=3, ami_state=Ami.AUTOCROSS),
         Vcu2AiSteer(0.0, angle_max, 0.0), Vcu2AiDriveR(0.0, 0.0, trq_max),
         Vcu2AiSpeeds(0, 0, 0, 0))
    return core


def alive(core: GatewayCore, t: float, cmd: ControlCommand) -> None:
    """The VCU (still in AS_DRIVING), the master and the controller all report at ``t``."""
    feed(core, t, Vcu2AiStatus(as_state=3, ami_state=Ami.AUTOCROSS))
    core.master_alive(t)
    core.set_command(cmd, t)


# --- core rules ----------------------------------------------------------------------------------


def test_handshake_is_echoed_in_the_next_status_frame() -> None:
    core = GatewayCore()
    assert out(core, 0.0)[Ai2VcuStatus].handshake is False
    for k, hs in enumerate([True, False, True, True, False]):
        feed(core, 0.01 * k, Vcu2AiStatus(handshake=hs))
        assert out(core, 0.01 * k)[Ai2VcuStatus].handshake is hs
    assert core.health()["handshake_toggles"] == 3


def master(core: GatewayCore, t: float, status: MissionStatusCode, **kw) -> None:
    """The AS master's MissionStatus (it decides; the gateway adds the bus-level rules)."""
    core.set_mission(MissionStatus(stamp=t, mission="skidpad", status=status, **kw), t)


def test_mission_status_and_direction_follow_the_vcu() -> None:
    core = GatewayCore()
    feed(core, 0.0, Vcu2AiStatus(as_state=1))
    s = out(core, 0.0)[Ai2VcuStatus]
    assert (s.mission_status, s.direction_request) == (MissionStatusCode.NOT_SELECTED,
                                                       Direction.NEUTRAL)
    master(core, 0.0, MissionStatusCode.SELECTED)  # no AMI mission on the VCU: not selected
    assert out(core, 0.005)[Ai2VcuStatus].mission_status == MissionStatusCode.NOT_SELECTED
    master(core, 0.005, MissionStatusCode.NOT_SELECTED)  # not every node ready yet
    feed(core, 0.01, Vcu2AiStatus(as_state=1, ami_state=Ami.SKIDPAD))
    assert out(core, 0.01)[Ai2VcuStatus].mission_status == MissionStatusCode.NOT_SELECTED
    master(core, 0.01, MissionStatusCode.SELECTED)
    assert out(core, 0.015)[Ai2VcuStatus].mission_status == MissionStatusCode.SELECTED
    feed(core, 0.02, Vcu2AiStatus(as_state=2, ami_state=Ami.SKIDPAD))
    s = out(core, 0.02)[Ai2VcuStatus]
    assert (s.mission_status, s.direction_request) == (MissionStatusCode.SELECTED,
                                                       Direction.NEUTRAL)
    master(core, 0.025, MissionStatusCode.NOT_SELECTED)  # a node dropped out in READY
    assert out(core, 0.025)[Ai2VcuStatus].mission_status == MissionStatusCode.NOT_SELECTED
    master(core, 0.025, MissionStatusCode.SELECTED)
    feed(core, 0.03, Vcu2AiStatus(as_state=3, ami_state=Ami.SKIDPAD), Vcu2AiSpeeds(50, 50, 52, 52))
    s = out(core, 0.03)[Ai2VcuStatus]  # the master still says SELECTED: DRIVING is RUNNING
    assert (s.mission_status, s.direction_request) == (MissionStatusCode.RUNNING,
                                                       Direction.FORWARD)
    master(core, 0.03, MissionStatusCode.FINISHED, lap=4, complete=True)
    s = out(core, 0.04)[Ai2VcuStatus]  # FINISHED asked but rolling: hold RUNNING/FORWARD
    assert (s.mission_status, s.direction_request, s.lap_counter) == (
        MissionStatusCode.RUNNING, Direction.FORWARD, 4)
    feed(core, 0.05, Vcu2AiSpeeds(9, 9, 9, 10))  # 10 rpm is not standstill
    assert out(core, 0.05)[Ai2VcuStatus].mission_status == MissionStatusCode.RUNNING
    feed(core, 0.055, Vcu2AiSpeeds(9, 9, 9, 9))
    master(core, 0.055, MissionStatusCode.RUNNING, lap=4, complete=True)
    s = out(core, 0.055)[Ai2VcuStatus]  # complete at standstill, but the master says RUNNING
    assert (s.mission_status, s.direction_request) == (MissionStatusCode.RUNNING,
                                                       Direction.FORWARD)
    master(core, 0.06, MissionStatusCode.FINISHED, lap=4, complete=True)
    assert out(core, 0.06)[Ai2VcuStatus].mission_status == MissionStatusCode.FINISHED
    feed(core, 0.07, Vcu2AiStatus(as_state=5, ami_state=Ami.SKIDPAD))
    s = out(core, 0.07)[Ai2VcuStatus]
    assert (s.mission_status, s.direction_request) == (MissionStatusCode.FINISHED,
                                                       Direction.NEUTRAL)


def test_no_finished_while_any_wheel_turns() -> None:
    """The master's FINISHED goes out only once every wheel is below 10 rpm."""
    for wheel in range(4):
        core = driving_core()
        master(core, 0.0, MissionStatusCode.FINISHED, complete=True)
        speeds = [0, 0, 0, 0]
        speeds[wheel] = 10
        feed(core, 0.01, Vcu2AiSpeeds(*speeds))
        assert out(core, 0.01)[Ai2VcuStatus].mission_status == MissionStatusCode.RUNNING
        speeds[wheel] = 9
        feed(core, 0.02, Vcu2AiSpeeds(*speeds))
        assert out(core, 0.02)[Ai2VcuStatus].mission_status == MissionStatusCode.FINISHED
        feed(core, 0.03, Vcu2AiSpeeds(*[200 if k == wheel else 0 for k in range(4)]))
        assert out(core, 0.03)[Ai2VcuStatus].mission_status == MissionStatusCode.RUNNING
    core = GatewayCore()  # no wheel speeds received at all: not standstill
    feed(core, 0.0, Vcu2AiStatus(as_state=3, ami_state=Ami.AUTOCROSS))
    master(core, 0.0, MissionStatusCode.FINISHED, complete=True)
    assert out(core, 0.0)[Ai2VcuStatus].mission_status == MissionStatusCode.RUNNING


def test_complete_alone_never_finishes() -> None:
    core = driving_core()
    for k, status in enumerate([MissionStatusCode.NOT_SELECTED, MissionStatusCode.SELECTED,
                                MissionStatusCode.RUNNING]):
        master(core, 0.01 * k, status, complete=True)
        assert out(core, 0.01 * k)[Ai2VcuStatus].mission_status == MissionStatusCode.RUNNING
    core = GatewayCore()  # in AS_OFF/AS_READY, complete does not stand in for SELECTED either
    for k, as_state in enumerate((1, 2)):
        feed(core, 0.01 * k, Vcu2AiStatus(as_state=as_state, ami_state=Ami.AUTOCROSS))
        master(core, 0.01 * k, MissionStatusCode.NOT_SELECTED, complete=True)
        assert out(core, 0.01 * k)[Ai2VcuStatus].mission_status == MissionStatusCode.NOT_SELECTED


def test_no_neutral_while_rolling_in_emergency() -> None:
    core = driving_core()
    feed(core, 0.0, Vcu2AiSpeeds(200, 200, 200, 200))
    assert out(core, 0.0)[Ai2VcuStatus].direction_request == Direction.FORWARD
    feed(core, 0.01, Vcu2AiStatus(as_state=4))
    assert out(core, 0.01)[Ai2VcuStatus].direction_request == Direction.FORWARD
    feed(core, 0.02, Vcu2AiSpeeds(0, 0, 0, 0))
    assert out(core, 0.02)[Ai2VcuStatus].direction_request == Direction.NEUTRAL


def test_zero_actuation_for_3s_then_torque_speed_limit_and_brake() -> None:
    core = driving_core(angle_max=18.0, trq_max=150.0)
    cmd = ControlCommand(stamp=0.0, steer=0.2, accel=1.5, target_speed=5.0)
    for k in range(300):  # 0 .. 2.99 s
        t = k * 0.01
        alive(core, t, cmd)
        o = out(core, t)
        assert (o[Ai2VcuDriveR].axle_trq_request_nm, o[Ai2VcuSteer].steer_request_deg,
                o[Ai2VcuBrake].hyd_press_f_req_pct) == (0.0, 0.0, 0.0)
    alive(core, 3.0, cmd)
    o = out(core, 3.0)
    assert o[Ai2VcuDriveR].axle_trq_request_nm == pytest.approx(320 * 1.5 * 0.2575, abs=0.05)
    rpm = 5.0 / (2 * math.pi * 0.2575) * 60 * 3.5
    assert o[Ai2VcuDriveR].motor_speed_max_rpm == round(rpm) == 649
    assert o[Ai2VcuDriveF] == Ai2VcuDriveF(0.0, 0.0)  # rear-wheel drive
    assert o[Ai2VcuSteer].steer_request_deg == pytest.approx(math.degrees(0.2), abs=0.05)
    assert o[Ai2VcuBrake].hyd_press_f_req_pct == 0.0
    alive(core, 3.01, ControlCommand(stamp=3.01, steer=-0.5, accel=9.0, target_speed=40.0))
    o = out(core, 3.01)
    assert o[Ai2VcuDriveR].axle_trq_request_nm == 150.0  # the VCU's AXLE_TRQ_MAX
    assert o[Ai2VcuDriveR].motor_speed_max_rpm == 4000  # motor limit
    assert o[Ai2VcuSteer].steer_request_deg == -18.0  # the VCU's ANGLE_MAX
    alive(core, 3.02, ControlCommand(stamp=3.02, steer=0.0, accel=-4.0, target_speed=0.0))
    o = out(core, 3.02)
    assert o[Ai2VcuDriveR] == Ai2VcuDriveR(0.0, 0.0)
    assert (o[Ai2VcuBrake].hyd_press_f_req_pct, o[Ai2VcuBrake].hyd_press_r_req_pct) == (50, 50)


@settings(max_examples=150, deadline=None, derandomize=True)
@given(steer=st.floats(-3.0, 3.0), accel=st.floats(-30.0, 30.0),
       target=st.floats(0.0, 60.0), angle_max=st.floats(5.0, 30.0),
       trq_max=st.floats(0.0, 195.0))
def test_never_torque_with_brake_never_beyond_angle_max(steer, accel, target, angle_max,
                                                         trq_max) -> None:
    core = driving_core(angle_max=angle_max, trq_max=trq_max)
    alive(core, 3.0, ControlCommand(stamp=3.0, steer=steer, accel=accel, target_speed=target))
    o = out(core, 3.0)
    torque = o[Ai2VcuDriveR].axle_trq_request_nm + o[Ai2VcuDriveF].axle_trq_request_nm
    brake = o[Ai2VcuBrake].hyd_press_f_req_pct + o[Ai2VcuBrake].hyd_press_r_req_pct
    assert not (torque > 0 and brake > 0)
    assert abs(o[Ai2VcuSteer].steer_request_deg) <= round(angle_max, 1) + 1e-9
    assert o[Ai2VcuDriveR].axle_trq_request_nm <= round(trq_max, 1) + 1e-9
    assert 0 <= o[Ai2VcuDriveR].motor_speed_max_rpm <= 4000
    assert not o[Ai2VcuStatus].estop_request


@pytest.mark.parametrize("silent", ["command", "master"])
def test_watchdog_latches_estop_in_driving(silent: str) -> None:
    core = driving_core()
    cmd = ControlCommand(stamp=0.0, accel=1.0, target_speed=2.0)
    for k in range(400):
        t = k * 0.01
        feed(core, t, Vcu2AiStatus(as_state=3, ami_state=Ami.AUTOCROSS))
        if silent != "master" or t < 3.5:
            core.master_alive(t)
        if silent != "command" or t < 3.5:
            core.set_command(cmd, t)
        o = out(core, t)
        if o[Ai2VcuStatus].estop_request:
            break
    reason = {"command": "command timeout", "master": "master heartbeat lost"}[silent]
    assert core.health()["estop_reason"] == reason
    assert t == pytest.approx(3.55)  # last input at 3.49; 3.54 is still within 50 ms
    assert o[Ai2VcuDriveR].axle_trq_request_nm == 0.0
    for k in range(5):  # latched, even when everything is back
        alive(core, 3.6 + k * 0.01, cmd)
        assert out(core, 3.6 + k * 0.01)[Ai2VcuStatus].estop_request
    assert not core.reset_estop(3.7)  # not in AS_OFF


def test_no_watchdog_outside_driving_and_explicit_estop() -> None:
    core = GatewayCore()
    feed(core, 0.0, Vcu2AiStatus(as_state=2, ami_state=Ami.ACCELERATION))
    for k in range(10):  # READY, nobody alive: no estop
        feed(core, k * 0.01, Vcu2AiStatus(as_state=2, ami_state=Ami.ACCELERATION))
        assert not out(core, k * 0.01)[Ai2VcuStatus].estop_request
    core.request_estop("master: lost localisation", 0.2)
    core.request_estop("second reason", 0.21)
    assert out(core, 0.22)[Ai2VcuStatus].estop_request
    assert core.health()["estop_reason"] == "master: lost localisation"
    feed(core, 0.3, Vcu2AiStatus(as_state=1))
    assert core.reset_estop(0.3) and not out(core, 0.3)[Ai2VcuStatus].estop_request


def test_vcu_silence_is_critical_in_driving() -> None:
    core = driving_core()
    cmd = ControlCommand(stamp=0.0)
    core.master_alive(0.1)
    core.set_command(cmd, 0.1)
    out(core, 0.1)
    assert core.health()["bus_ok"] and not core.health()["critical"]
    core.master_alive(0.11)
    core.set_command(cmd, 0.11)
    o = out(core, 0.11)  # no VCU2AI_Status since t=0
    h = core.health()
    assert not h["bus_ok"] and h["critical"] and h["estop_reason"] == "VCU link lost"
    assert o[Ai2VcuStatus].estop_request and not core.vcu_status(0.11).bus_ok


def test_bad_frames_and_commands_are_counted() -> None:
    core = GatewayCore()
    core.on_frame(CanFrame(0x520, b"\x00"), 0.0)
    core.on_frame(CanFrame(0x525, b"\xff" * 8), 0.0)
    core.on_frame(CanFrame(0x181, b"\x00" * 8), 0.0)
    core.on_frame(CanFrame(0x520, b"\x00" * 8, is_error_frame=True), 0.0)
    core.on_frame(CanFrame(0x513, b"\x00\x00"), 0.0)  # an AI2VCU frame seen on RX
    assert not core.set_command(ControlCommand(stamp=0.0, steer=float("nan")), 0.0)
    assert not core.set_command(ControlCommand(stamp=0.0, accel=float("inf")), 0.0)
    h = core.health()
    assert (h["bad_frames"], h["unknown_frames"], h["error_frames"], h["ignored_frames"],
            h["bad_commands"], h["frames_rx"]) == (2, 1, 1, 1, 2, 5)
    assert len(core.tick(0.0)) == 5


def test_pcan_gps_frames_are_handed_over_not_dropped() -> None:
    core = GatewayCore()
    frames = [CanFrame(0x610, bytes(8), 0.01), CanFrame(0x628, bytes(6), 0.02)]
    for f in frames:
        core.on_frame(f, f.timestamp)
    core.on_frame(CanFrame(0x181, bytes(8)), 0.03)  # the RES: not handed on
    assert core.health()["unknown_frames"] == 3  # outside the AI<->VCU interface, all three
    assert core.take_pcan_gps() == frames and core.take_pcan_gps() == []
    node = CanGatewayNode("gw")
    node.configure()
    node.activate()
    node.on_timer(0.0)
    assert "pcan_gps" not in dict(node.drain())  # none received: nothing sent
    node.on_input("can_rx", CanFrames(stamp=0.01, frames=tuple(frames)), now=0.01)
    node.on_timer(0.01)
    sent = dict(node.drain())["pcan_gps"]
    assert sent.frames == tuple(frames) and sent.stamp == 0.01
    node.shutdown()


def test_decoded_state_and_wheels() -> None:
    core = GatewayCore(source="gw")
    feed(core, 1.0,
         Vcu2AiStatus(handshake=True, as_state=2, ami_state=Ami.TRACKDRIVE, as_switch_status=True,
                      ts_switch_status=True, ai_comms_lost=True, bms_fault=True),
         Vcu2AiSteer(-4.5, 24.0, 0.0), Vcu2AiBrake(0, 0, 0, 0, 1, EbsStatus.ARMED))
    feed(core, 1.005, Vcu2AiSpeeds(10, 11, 12, 13))
    s = core.vcu_status(1.01)
    assert isinstance(s, VcuStatus)
    assert (s.as_state, s.ami, s.asms_on, s.tsms_on, s.handshake, s.ebs_armed) == (
        AsState.READY, Ami.TRACKDRIVE, True, True, True, True)
    assert s.faults == {"AI_COMMS_LOST", "BMS_FAULT"}
    assert s.steer_angle_max_rad == pytest.approx(math.radians(24.0))
    assert (s.stamp, s.trace, s.bus_ok) == (1.01, (("gw", 1.0),), True)
    w = core.wheel_speeds(1.02)
    assert isinstance(w, WheelSpeeds)
    assert (w.fl_rpm, w.fr_rpm, w.rl_rpm, w.rr_rpm) == (10, 11, 12, 13)
    assert w.steer_rad == pytest.approx(math.radians(-4.5))
    assert (w.stamp, w.trace) == (1.005, (("gw", 1.005),))
    assert not core.vcu_status(1.2).bus_ok  # stale


# --- node ----------------------------------------------------------------------------------------


def test_node_dataplane_mode() -> None:
    node = CanGatewayNode("can_gateway", {"cmd_timeout_s": 0.1})
    node.configure()
    node.activate()
    assert node.adapter is None and CanGatewayNode.period_s(node.params) == 0.01
    frames = tuple(VCU.encode(m, 0.0) for m in (
        Vcu2AiStatus(handshake=True, as_state=3, ami_state=Ami.ACCELERATION),
        Vcu2AiSpeeds(5, 5, 5, 5)))
    node.on_input("can_rx", CanFrames(stamp=0.0, frames=frames), now=0.0)
    node.on_input("as_status", AsStatus(stamp=0.0, state=AsState.DRIVING), now=0.0)
    cmd = ControlCommand(stamp=0.0, trace=(("camera", -0.05),), accel=1.0, target_speed=3.0)
    node.on_input("command", cmd, now=0.0)
    node.on_input("mission", MissionStatus(stamp=0.0, lap=2), now=0.0)
    node.on_timer(0.0)
    out_ = dict(node.drain())
    assert set(out_) == {"can_tx", "vcu", "wheels"}
    tx = out_["can_tx"]
    assert tx.trace == (("camera", -0.05),) and tx.stamp == 0.0
    status = VCU.decode(tx.frames[0])
    assert status.handshake and status.mission_status == MissionStatusCode.RUNNING
    assert status.lap_counter == 2
    assert out_["vcu"].as_state == AsState.DRIVING and out_["wheels"].rl_rpm == 5
    node.on_input("emergency", EmergencyRequest(stamp=0.1, reason="cone map lost",
                                                source="master"), now=0.1)
    node.on_timer(0.1)
    tx = dict(node.drain())["can_tx"]
    assert VCU.decode(tx.frames[0]).estop_request
    assert node.health()["estop_reason"] == "master: cone map lost"
    node.shutdown()


@pytest.mark.parametrize("bad", [
    {"interface": "nonsense"}, {"interface": "can0"}, {"cmd_timeout_s": 0.0}, {"master_timeout_s": -1},
    {"r2d_hold_s": 2.0}, {"bitrate": 0}, {"unknown": 1},
])
def test_node_params_are_validated(bad) -> None:
    with pytest.raises(ValidationError):
        CanGatewayNode("gw", bad)


# --- bus adapter ---------------------------------------------------------------------------------


def test_adapter_on_a_virtual_bus() -> None:
    ch = f"test_adapter_{os.getpid()}"
    peer = can.Bus(interface="virtual", channel=ch)
    core = GatewayCore()
    adapter = CanBusAdapter(core, "virtual", ch)
    adapter.start()
    try:
        seen: list[can.Message] = []
        assert wait_until(lambda: (m := peer.recv(0.05)) is not None and seen.append(m) is None
                     and len(seen) >= 15)
        assert {m.arbitration_id for m in seen} == {0x510, 0x511, 0x512, 0x513, 0x514}
        assert all(not m.is_extended_id for m in seen)
        msg = VCU.encode(Vcu2AiStatus(handshake=True, as_state=2, ami_state=Ami.SKIDPAD))
        peer.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data,
                              is_extended_id=False))

        def echoed() -> bool:
            m = peer.recv(0.05)
            return m is not None and m.arbitration_id == 0x510 and bool(m.data[0] & 1)

        assert wait_until(echoed)
        assert core.vcu_status(adapter.clock()).as_state == AsState.READY
        assert adapter.health()["tx_frames"] >= 15 and adapter.health()["send_errors"] == 0
        assert "tx" in adapter.thread_ids()
    finally:
        adapter.close()
        peer.shutdown()


class _DeadBus(can.BusABC):
    """A bus whose interface went down: every send fails."""

    def __init__(self) -> None:
        super().__init__(channel="dead")

    def send(self, msg, timeout=None) -> None:
        raise can.CanOperationError("Network is down [Error Code 100]")

    def _recv_internal(self, timeout):
        time.sleep(timeout or 0)
        return None, False


def test_adapter_reports_a_dead_bus() -> None:
    core = GatewayCore()
    adapter = CanBusAdapter(core, "virtual", "unused", bus=_DeadBus())
    adapter.start()
    try:
        assert wait_until(lambda: adapter.health()["bus_down"])
        h, ch = adapter.health(), core.health()
        assert h["send_errors"] >= 15 and h["tx_frames"] == 0
        assert ch["bus_down"] and ch["bus_errors"] >= 3 and "Network is down" in ch["last_error"]
    finally:
        adapter.close()


def test_node_on_a_bus_hands_pcan_gps_frames_on_the_run_clock() -> None:
    ch = f"test_pcan_{os.getpid()}"
    peer = can.Bus(interface="virtual", channel=ch)
    node = CanGatewayNode("gw", {"interface": "virtual", "channel": ch})
    node.configure()
    node.activate()
    try:
        peer.send(can.Message(arbitration_id=0x611, data=bytes(4), is_extended_id=False))
        got: list = []

        def handed_on() -> bool:
            node.on_timer(100.0)  # the run clock, far from the adapter's monotonic clock
            got.extend(m for port, m in node.drain() if port == "pcan_gps")
            return bool(got)

        assert wait_until(handed_on)
        (frame,) = got[0].frames
        assert frame.arbitration_id == 0x611 and 99.0 < frame.timestamp <= 100.0
    finally:
        node.shutdown()
        peer.shutdown()


def test_open_bus_takes_any_python_can_interface() -> None:
    with pytest.raises(ValueError, match="unknown CAN interface 'nonsense'.*kvaser.*vector"):
        open_bus("nonsense", "0")
    # kvaser, vector, gs_usb, ixxat... get as far as python-can's own driver (no hardware here)
    with pytest.raises(Exception) as e:
        open_bus("kvaser", "0")
    assert "unknown CAN interface" not in str(e.value)
    for iface in ("kvaser", "vector", "gs_usb", "ixxat", "pcan", "socketcan"):
        assert CanGatewayNode.Params(interface=iface).interface == iface


# --- values the DBC cannot carry -----------------------------------------------------------------


@pytest.mark.parametrize("vehicle, vcu_limits", [
    (VehicleParams(motor_rpm_max=5000.0), True),  # the VCU reports no motor-speed limit
    (VehicleParams(steer_max=math.radians(40.0)), False),  # nor, here, its ANGLE_MAX
    (VehicleParams(axle_torque_max=300.0), False),  # nor its AXLE_TRQ_MAX
])
def test_a_value_the_dbc_cannot_carry_sends_the_estop_not_an_exception(vehicle, vcu_limits):
    core = GatewayCore(vehicle)  # built in code, past the vehicle loader's checks
    feed(core, 0.0, Vcu2AiStatus(as_state=3, ami_state=Ami.AUTOCROSS), Vcu2AiSpeeds(0, 0, 0, 0))
    if vcu_limits:
        feed(core, 0.0, Vcu2AiSteer(0.0, 21.0, 0.0), Vcu2AiDriveR(0.0, 0.0, 195.0))
    cmd = ControlCommand(stamp=3.0, steer=0.69, accel=4.0, target_speed=40.0)
    alive(core, 3.0, cmd)
    o = out(core, 3.0)  # the first actuation: no EncodeError
    assert o[Ai2VcuStatus].estop_request
    assert (o[Ai2VcuDriveF], o[Ai2VcuDriveR]) == (Ai2VcuDriveF(0.0, 0.0), Ai2VcuDriveR(0.0, 0.0))
    assert (o[Ai2VcuSteer].steer_request_deg, o[Ai2VcuBrake].hyd_press_f_req_pct) == (0.0, 0.0)
    h = core.health()
    assert h["encode_errors"] == 1 and h["estop"] and "not encodable" in h["estop_reason"]
    alive(core, 3.01, cmd)
    assert out(core, 3.01)[Ai2VcuStatus].estop_request  # latched: idle frames from now on
    assert core.health()["encode_errors"] == 1


def test_the_tx_thread_outlives_an_encode_error_and_puts_the_estop_on_the_bus(monkeypatch):
    ch = f"test_tx_guard_{os.getpid()}"
    peer = can.Bus(interface="virtual", channel=ch)
    core = GatewayCore()
    adapter = CanBusAdapter(core, "virtual", ch)
    encode = core._codec.encode

    def broken(msg, stamp=0.0):  # injected into the TX path: Drive_R never encodes
        if isinstance(msg, Ai2VcuDriveR):
            raise EncodeError("injected")
        return encode(msg, stamp)

    monkeypatch.setattr(core._codec, "encode", broken)
    adapter.start()
    try:
        seen: dict[int, list[bytes]] = {}

        def estop_frames_seen() -> bool:
            while (m := peer.recv(0.01)) is not None:
                seen.setdefault(m.arbitration_id, []).append(bytes(m.data))
            return len(seen.get(0x510, ())) >= 20

        assert wait_until(estop_frames_seen)
        assert adapter._tx_thread.is_alive()
        h, ch_ = adapter.health(), core.health()
        assert h["tx_errors"] >= 20 and ch_["encode_errors"] >= 20
        assert "injected" in h["last_bus_error"] and ch_["estop"]
        for data in seen[0x510]:
            assert VCU.decode(CanFrame(0x510, data, 0.0)).estop_request
        for data in seen[0x512]:
            assert VCU.decode(CanFrame(0x512, data, 0.0)) == Ai2VcuDriveR(0.0, 0.0)
        monkeypatch.setattr(core._codec, "encode", encode)  # mended: the period's own frames
        n = adapter.health()["tx_errors"]
        assert wait_until(lambda: adapter.health()["tx_frames"] >= h["tx_frames"] + 50)
        assert adapter.health()["tx_errors"] <= n + 1 and adapter._tx_thread.is_alive()
    finally:
        adapter.close()
        peer.shutdown()


def test_node_with_a_real_bus_interface() -> None:
    ch = f"test_node_bus_{os.getpid()}"
    peer = can.Bus(interface="virtual", channel=ch)
    node = CanGatewayNode("gw", {"interface": "virtual", "channel": ch})
    node.configure()
    try:
        assert node.adapter is not None
        msg = VCU.encode(Vcu2AiStatus(as_state=2, ami_state=Ami.AUTOCROSS))
        peer.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data,
                              is_extended_id=False))
        assert wait_until(lambda: node.core.health()["frames_rx"] >= 1)
        node.on_timer(100.0)
        out_ = dict(node.drain())
        assert set(out_) == {"vcu", "wheels"}  # the adapter's thread transmits, not the node
        assert out_["vcu"].as_state == AsState.READY and out_["vcu"].stamp == 100.0
        assert out_["vcu"].trace[0][1] <= 100.0  # re-stamped onto the run clock
        assert peer.recv(1.0) is not None
    finally:
        node.shutdown()
        peer.shutdown()
    assert node.adapter is None


# --- across processes ----------------------------------------------------------------------------

_VCU_PROCESS = textwrap.dedent("""
    import sys, time
    import can
    from fsactors.hw.canbus import from_can_message, to_can_message
    from fsactors.messages import Ami, AsState
    from fsactors.sim.vcu import SimVcu

    group, port = sys.argv[1], int(sys.argv[2])
    bus = can.Bus(interface="udp_multicast", channel=group, port=port)
    vcu = SimVcu(ready_hold_s=0.3, comms_timeout_s=2.0)  # behaviour, not timing, is checked
    vcu.set_mission(Ami.AUTOCROSS)
    vcu.set_asms(True)
    vcu.set_tsms(True)
    t_ready = None
    deadline = time.monotonic()
    print("started", flush=True)
    while True:
        now = time.monotonic()
        while (m := bus.recv(0)) is not None:
            vcu.on_frame(from_can_message(m, now), now)
        if vcu.as_state == AsState.READY and t_ready is None:
            t_ready = now
        if t_ready is not None and now - t_ready > 0.6 and vcu.as_state == AsState.READY:
            vcu.press_go()
            t_ready = now
        for f in vcu.step(now, (0.0, 0.0, 0.0, 0.0), 0.0):
            bus.send(to_can_message(f))
        deadline += 0.01
        time.sleep(max(deadline - time.monotonic(), 0.0))
""")


def test_handshake_and_states_across_processes_on_udp_multicast() -> None:
    from can.interfaces.udp_multicast import UdpMulticastBus

    group = UdpMulticastBus.DEFAULT_GROUP_IPv4
    port = 40000 + os.getpid() % 20000
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c", _VCU_PROCESS, group, str(port)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    core = GatewayCore(cmd_timeout_s=2.0, master_timeout_s=2.0, vcu_timeout_s=2.0)
    adapter = CanBusAdapter(core, "udp_multicast", group, port=port)
    adapter.start()
    states: list[AsState] = []
    t_drive = t_finish_asked = t_finished = None
    try:
        end = time.monotonic() + 30.0
        while time.monotonic() < end and (not states or states[-1] != AsState.FINISHED):
            now = adapter.clock()
            core.master_alive(now)
            core.set_command(ControlCommand(stamp=now), now)
            s = core.vcu_status(now)
            if core.health()["frames_rx"] and (not states or states[-1] != s.as_state):
                states.append(s.as_state)
            # the master: SELECTED (every node ready) until DRIVING; there, at standstill, the
            # mission is complete at once but FINISHED only after standing still for 0.3 s
            status, complete = MissionStatusCode.SELECTED, False
            if s.as_state == AsState.DRIVING:
                t_drive = now if t_drive is None else t_drive
                complete = True
                if now - t_drive < 0.3:
                    status = MissionStatusCode.RUNNING
                else:
                    status = MissionStatusCode.FINISHED
                    t_finish_asked = now if t_finish_asked is None else t_finish_asked
            elif s.as_state == AsState.FINISHED:
                status, complete, t_finished = MissionStatusCode.FINISHED, True, now
            core.set_mission(MissionStatus(stamp=now, mission="autocross", status=status,
                                           complete=complete), now)
            time.sleep(0.02)
            assert proc.poll() is None, proc.stderr.read()
        h = core.health()
        assert states == [AsState.OFF, AsState.READY, AsState.DRIVING, AsState.FINISHED], h
        # complete with RUNNING kept the car in DRIVING: FINISHED came after the master's
        assert t_finish_asked is not None and t_finished > t_finish_asked >= t_drive + 0.3
        assert h["handshake_toggles"] >= 10 and h["bad_frames"] == 0
        assert core.vcu_status(adapter.clock()).faults == frozenset()
    finally:
        adapter.close()
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
