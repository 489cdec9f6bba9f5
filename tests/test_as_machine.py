"""AS state machine (FS T14.8 + ADS-DV VCU): nominal runs per mission, every emergency cause,
Go and VCU-agreement rules, bad input, and properties over random event sequences."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fsactors.hw.can_gateway import GatewayCore
from fsactors.messages import Ami, AsState, ControlCommand, MissionStatus, MissionStatusCode
from fsactors.sim.vcu import SimVcu
from fsactors.statemachine import AsInputs, AsStateMachine

EPS = 1e-9
NOMINAL = dict(mission_selected=True, asms_on=True, ts_active=True, ebs_armed=True, go=False,
               res_estop=False, mission_complete=False, standstill=True, critical_failure=False,
               all_nodes_ready=True)
FLAGS = tuple(NOMINAL)


def inp(**kw) -> AsInputs:
    return AsInputs(**{**NOMINAL, **kw})


def to_ready(m: AsStateMachine, t: float = 0.0) -> float:
    assert m.update(t, inp()) == ["off->ready"]
    return t


def to_driving(m: AsStateMachine, t_ready: float = 0.0, go_after: float = 5.2) -> float:
    """OFF → READY at t_ready, Go edge ``go_after`` later; returns the DRIVING entry time."""
    to_ready(m, t_ready)
    t = t_ready + go_after
    assert m.update(t, inp(go=True, standstill=True)) == ["ready->driving"]
    return t


def to_running(m: AsStateMachine) -> float:
    t = to_driving(m)
    assert m.update(t + 3.0, inp(go=True, standstill=False)) == ["waiting->running"]
    return t + 3.0


# --- nominal runs ------------------------------------------------------------------------------

# (mission, drive time until the completion rule says done, braking time to standstill)
MISSIONS = [
    ("acceleration", 5.5, 2.0),
    ("skidpad", 24.0, 1.5),
    ("autocross", 45.0, 2.5),
    ("trackdrive", 310.0, 2.5),
    ("static_inspection_a", 12.0, 0.5),
    ("autonomous_demo", 30.0, 1.0),
]


@pytest.mark.parametrize("mission,drive_s,brake_s", MISSIONS)
def test_nominal_run(mission: str, drive_s: float, brake_s: float) -> None:
    """Timed script at 20 Hz; the VCU echoes our state one step late (50 ms < vcu_mismatch_s)."""
    dt = 0.05
    m = AsStateMachine()
    log: list[tuple[float, str]] = []
    statuses: list[MissionStatusCode] = []
    vcu = AsState.OFF
    t_ready = 1.0
    t_go = t_ready + 6.0
    t_done = t_go + 3.0 + drive_s
    t_stop = t_done + brake_s
    t_asms_off = t_stop + 4.0
    first_motion = None
    k = 0
    while (t := k * dt) < t_asms_off + 1.0:
        i = inp(mission_selected=t >= t_ready - 0.5, all_nodes_ready=t >= t_ready,
                go=t >= t_go, asms_on=t < t_asms_off,
                mission_complete=t >= t_done, standstill=not (t_go + 3.0 < t < t_stop),
                vcu_as_state=vcu)
        log += [(t, tr) for tr in m.update(t, i)]
        statuses.append(m.mission_status())
        if first_motion is None and m.motion_allowed(t):
            first_motion = t
        vcu = m.state
        k += 1
    assert [tr for _, tr in log] == ["off->ready", "ready->driving", "waiting->running",
                                     "running->stopping", "driving->finished", "finished->off"]
    times = [t for t, _ in log]
    np.testing.assert_allclose(times, [t_ready, t_go, t_go + 3.0, t_done, t_stop, t_asms_off],
                               atol=1e-6)
    assert first_motion == pytest.approx(t_go + 3.0, abs=1e-6)
    # what goes on the wire, in order (runs of equal values collapsed)
    runs = [s for j, s in enumerate(statuses) if j == 0 or s != statuses[j - 1]]
    assert runs == [MissionStatusCode.NOT_SELECTED, MissionStatusCode.SELECTED,
                    MissionStatusCode.RUNNING, MissionStatusCode.FINISHED,
                    MissionStatusCode.SELECTED]  # back in OFF, the mission still selected
    assert m.state is AsState.OFF and m.emergency_reason == "" and m.counters["go_early"] == 0


def test_ebs_test_mission_ends_in_emergency_then_off_after_15_s() -> None:
    m = AsStateMachine()
    t_run = to_running(m)
    assert m.update(t_run + 4.0, inp(go=True, standstill=False, res_estop=True)) == \
        ["driving->emergency"]
    t_e = t_run + 4.0
    assert (m.emergency_reason, m.request_estop()) == ("res_estop", False)
    assert m.mission_status() is MissionStatusCode.NOT_SELECTED
    assert not m.motion_allowed(t_e)
    for t in np.arange(t_e, t_e + 15.0 - 0.01, 0.5):  # ASMS off early: still held
        assert m.update(float(t), inp(asms_on=False, res_estop=True)) == []
    assert m.update(t_e + 15.0, inp(asms_on=False)) == ["emergency->off"]
    assert (m.state, m.emergency_reason, m.entered_at) == (AsState.OFF, "", t_e + 15.0)


# --- emergency causes ---------------------------------------------------------------------------


@pytest.mark.parametrize("change,reason", [
    (dict(res_estop=True), "res_estop"),
    (dict(asms_on=False), "asms_off"),
    (dict(ts_active=False), "ts_inactive"),
    (dict(ebs_armed=False), "ebs_unavailable"),
    (dict(go=False), "go_off"),
    (dict(critical_failure=True), "critical_failure"),
    (dict(vcu_as_state=AsState.EMERGENCY), "vcu_mismatch:EMERGENCY"),
])
@pytest.mark.parametrize("sub", ["waiting", "running", "stopping"])
def test_driving_emergency_causes(change: dict, reason: str, sub: str) -> None:
    m = AsStateMachine()
    t = to_driving(m)
    if sub != "waiting":
        m.update(t + 3.0, inp(go=True, standstill=False))
        t += 3.0
    if sub == "stopping":
        m.update(t + 1.0, inp(go=True, standstill=False, mission_complete=True))
        t += 1.0
    assert m.substate == sub
    assert m.update(t + 0.5, inp(**{"go": True, "standstill": False, **change})) == \
        ["driving->emergency"]
    assert (m.state, m.emergency_reason, m.substate) == (AsState.EMERGENCY, reason, "")
    assert m.request_estop() is (reason in ("critical_failure", "vcu_mismatch:EMERGENCY"))
    assert not m.motion_allowed(t + 10.0)


def test_res_estop_from_ready_and_finished_not_from_off() -> None:
    m = AsStateMachine()
    assert m.update(0.0, inp(res_estop=True)) == []  # no READY with the E-stop pressed
    assert m.state is AsState.OFF and m.emergency_reason == ""
    assert m.update(0.1, inp()) == ["off->ready"]
    assert m.update(0.2, inp(res_estop=True)) == ["ready->emergency"]
    m = AsStateMachine()
    t = to_running(m)
    m.update(t + 1.0, inp(go=True, standstill=False, mission_complete=True))
    m.update(t + 2.0, inp(go=True, mission_complete=True))
    assert m.state is AsState.FINISHED
    assert m.update(t + 3.0, inp(go=True, mission_complete=True, res_estop=True)) == \
        ["finished->emergency"]
    assert (m.emergency_reason, m.request_estop()) == ("res_estop", False)


def test_critical_failure_before_driving_is_no_emergency_and_blocks_go() -> None:
    m = AsStateMachine()
    assert m.update(0.0, inp(critical_failure=True)) == ["off->ready"]
    assert m.update(6.0, inp(critical_failure=True, go=True)) == []
    assert m.state is AsState.READY and m.counters["go_not_ready"] == 1
    assert m.update(6.5, inp()) == []
    assert m.update(7.0, inp(go=True)) == ["ready->driving"]


def test_asms_off_leaves_ready_and_finished_to_off() -> None:
    m = AsStateMachine()
    to_ready(m)
    assert m.update(1.0, inp(asms_on=False)) == ["ready->off"]
    t = to_running(m := AsStateMachine())
    m.update(t + 1.0, inp(go=True, mission_complete=True))  # complete and stopped at once
    assert m.state is AsState.FINISHED
    assert m.update(t + 2.0, inp(go=True, asms_on=False)) == ["finished->off"]


# --- Go and R2D rules ---------------------------------------------------------------------------


def test_go_needs_a_rising_edge_after_5_s_in_ready() -> None:
    m = AsStateMachine()
    assert m.update(0.0, inp(go=True, ebs_armed=False)) == []  # Go already high in OFF
    t_ready = 0.3
    assert m.update(t_ready, inp(go=True)) == ["off->ready"]
    assert m.update(t_ready + 4.0, inp(go=True)) == []  # held high from before: no edge
    assert m.update(t_ready + 4.5, inp()) == []
    assert m.counters == {"go_early": 0, "go_not_ready": 0}
    m2 = AsStateMachine()
    to_ready(m2, t_ready)
    assert m2.update(t_ready + 4.99, inp(go=True)) == []  # early edge: ignored, counted
    assert m2.counters == {"go_early": 1, "go_not_ready": 0}
    assert m2.update(t_ready + 5.5, inp(go=True)) == []  # and holding it does not count later
    assert m2.update(t_ready + 5.6, inp()) == []
    assert m2.update(t_ready + 5.7, inp(go=True)) == ["ready->driving"]
    # the edge exactly 5 s after READY counts (0.3 + 5.0 is 5.300000000000001 in floats)
    assert m.update(t_ready + 5.0, inp(go=True)) == ["ready->driving"]
    assert m.entered_at == t_ready + 5.0


def test_restarted_master_rejoins_a_ready_vcu_and_takes_its_go() -> None:
    """A master restarted while the car is in READY enters READY with the VCU already there: it
    cannot know for how long, the VCU enforces its own 5 s, so the VCU's Go is taken at once
    (a fresh 5 s hold would turn the VCU's DRIVING into a mismatch emergency)."""
    m = AsStateMachine()
    assert m.update(20.0, inp(vcu_as_state=AsState.READY)) == ["off->ready"]
    assert m.update(21.0, inp(go=True, vcu_as_state=AsState.READY)) == ["ready->driving"]
    fresh = AsStateMachine()  # a normal start: the VCU follows us into READY
    assert fresh.update(20.0, inp(vcu_as_state=AsState.OFF)) == ["off->ready"]
    assert fresh.update(21.0, inp(go=True, vcu_as_state=AsState.READY)) == []
    assert fresh.counters["go_early"] == 1


def test_go_ignored_while_nodes_not_ready_but_ready_kept() -> None:
    m = AsStateMachine()
    to_ready(m)
    assert m.mission_status() is MissionStatusCode.SELECTED
    assert m.update(5.5, inp(all_nodes_ready=False)) == []
    assert m.state is AsState.READY
    assert m.mission_status() is MissionStatusCode.NOT_SELECTED
    assert m.update(6.0, inp(all_nodes_ready=False, go=True)) == []
    assert (m.state, m.counters["go_not_ready"]) == (AsState.READY, 1)


def test_no_motion_in_first_3_s_of_driving() -> None:
    m = AsStateMachine()
    t = to_driving(m, go_after=5.0)
    for dt in (0.0, 1.0, 2.999):
        assert m.update(t + dt, inp(go=True)) == []
        assert (m.substate, m.motion_allowed(t + dt)) == ("waiting", False)
    assert m.mission_status() is MissionStatusCode.RUNNING
    assert m.motion_allowed(t + 3.0)  # allowed by time alone, before the next update
    assert m.update(t + 3.0, inp(go=True)) == ["waiting->running"]


def test_finished_needs_complete_and_standstill() -> None:
    m = AsStateMachine()
    t = to_running(m)
    assert m.update(t + 1.0, inp(go=True, standstill=True)) == []  # stopped, not complete
    assert m.substate == "running"
    assert m.update(t + 2.0, inp(go=True, standstill=False, mission_complete=True)) == \
        ["running->stopping"]
    assert m.mission_status() is MissionStatusCode.RUNNING
    assert m.update(t + 3.0, inp(go=True, standstill=False, mission_complete=True)) == []
    assert m.update(t + 4.0, inp(go=True, standstill=True, mission_complete=True)) == \
        ["driving->finished"]
    assert m.mission_status() is MissionStatusCode.FINISHED and not m.motion_allowed(t + 4.0)


def test_chained_transitions_in_one_update() -> None:
    m = AsStateMachine()
    t = to_driving(m)
    assert m.update(t + 3.5, inp(go=True, mission_complete=True)) == \
        ["waiting->running", "running->stopping", "driving->finished"]


# --- agreement with the VCU ---------------------------------------------------------------------


def test_vcu_lag_tolerated_then_mismatch_after_100_ms() -> None:
    m = AsStateMachine()
    to_ready(m)
    t = 5.2
    assert m.update(t, inp(go=True, vcu_as_state=AsState.READY)) == ["ready->driving"]
    assert m.update(t + 0.05, inp(go=True, vcu_as_state=AsState.READY)) == []
    assert m.update(t + 0.1, inp(go=True, vcu_as_state=AsState.READY)) == []
    assert m.update(t + 0.11, inp(go=True, vcu_as_state=AsState.READY)) == ["driving->emergency"]
    assert (m.emergency_reason, m.request_estop()) == ("vcu_mismatch:READY", True)


def test_vcu_mismatch_timer_restarts_after_agreement() -> None:
    m = AsStateMachine()
    t = to_running(m)
    for dt, vcu in [(0.0, AsState.OFF), (0.09, AsState.FINISHED), (0.1, AsState.DRIVING),
                    (0.15, AsState.OFF), (0.24, AsState.OFF)]:
        assert m.update(t + dt, inp(go=True, vcu_as_state=vcu)) == []
    assert m.update(t + 0.26, inp(go=True, vcu_as_state=AsState.OFF)) == ["driving->emergency"]
    assert m.emergency_reason == "vcu_mismatch:OFF"


@pytest.mark.parametrize("where", ["off", "ready_nodes_not_ready", "ready_critical"])
def test_vcu_driving_while_we_cannot_drive_is_immediate_fault(where: str) -> None:
    m = AsStateMachine()
    kw = {}
    if where != "off":
        to_ready(m)
        kw = dict(all_nodes_ready=False) if where == "ready_nodes_not_ready" else \
            dict(critical_failure=True)
    else:
        kw = dict(mission_selected=False)
    taken = m.update(6.0, inp(go=True, vcu_as_state=AsState.DRIVING, **kw))
    assert taken == [f"{'off' if where == 'off' else 'ready'}->emergency"]
    assert (m.emergency_reason, m.request_estop()) == ("vcu_mismatch:DRIVING", True)


def test_vcu_driving_without_our_go_faults_after_100_ms() -> None:
    m = AsStateMachine()
    to_ready(m)
    assert m.update(6.0, inp(vcu_as_state=AsState.DRIVING)) == []
    assert m.update(6.1, inp(vcu_as_state=AsState.DRIVING)) == []
    assert m.update(6.2, inp(vcu_as_state=AsState.DRIVING)) == ["ready->emergency"]


def test_follow_vcu_into_emergency_and_stay_until_it_leaves() -> None:
    m = AsStateMachine()
    assert m.update(0.0, inp(vcu_as_state=AsState.EMERGENCY)) == ["off->emergency"]
    off = dict(asms_on=False)
    assert m.update(20.0, inp(vcu_as_state=AsState.EMERGENCY, **off)) == []
    assert m.update(20.1, inp(vcu_as_state=AsState.OFF, **off)) == ["emergency->off"]
    assert m.update(20.2, inp(vcu_as_state=AsState.OFF, asms_on=True)) == ["off->ready"]


def test_emergency_to_off_needs_15_s_and_asms_off() -> None:
    m = AsStateMachine()
    t = to_running(m)
    m.update(t, inp(go=True, critical_failure=True))
    assert m.request_estop()
    assert m.update(t + 14.99, inp(asms_on=False)) == []
    assert m.update(t + 20.0, inp(asms_on=True)) == []
    assert m.request_estop()  # still requested while in EMERGENCY
    assert m.update(t + 21.0, inp(asms_on=False)) == ["emergency->off"]
    assert not m.request_estop()


def test_mission_status_in_off() -> None:
    m = AsStateMachine()
    assert m.mission_status() is MissionStatusCode.NOT_SELECTED  # before any update
    m.update(0.0, inp(mission_selected=False))
    assert m.mission_status() is MissionStatusCode.NOT_SELECTED
    m.update(0.1, inp(all_nodes_ready=False))
    assert (m.state, m.mission_status()) == (AsState.OFF, MissionStatusCode.NOT_SELECTED)
    m.update(0.2, inp(asms_on=False))
    assert (m.state, m.mission_status()) == (AsState.OFF, MissionStatusCode.SELECTED)


# --- closed loop with the simulated ADS-DV VCU ------------------------------------------------


class Loop:
    """Our machine as a master would drive it, against the project's GatewayCore and SimVcu
    (frames passed directly, 10 ms steps) and a point-mass car; an acceleration run."""

    DT, R_WHEEL = 0.01, 0.2575

    def __init__(self) -> None:
        self.m, self.gw, self.vcu = AsStateMachine(), GatewayCore(), SimVcu()
        self.k, self.v, self.x = 0, 0.0, 0.0
        self.ours: list[AsState] = [AsState.OFF]
        self.theirs: list[AsState] = [AsState.OFF]
        self.critical = False
        self.first_motion: float | None = None

    @property
    def t(self) -> float:
        return self.k * self.DT

    def rpm(self) -> float:
        return self.v / (2 * math.pi * self.R_WHEEL) * 60

    def step(self) -> None:
        t, gw, m = self.t, self.gw, self.m
        for f in gw.tick(t):
            self.vcu.on_frame(f, t)
        for f in self.vcu.step(t, (self.rpm(),) * 4, 0.0):
            gw.on_frame(f, t)
        vs = gw.vcu_status(t)
        complete = self.x >= 75.0
        m.update(t, AsInputs(
            mission_selected=vs.ami == Ami.ACCELERATION, asms_on=vs.asms_on,
            ts_active=vs.tsms_on, ebs_armed=vs.ebs_armed, go=vs.go, res_estop=False,
            mission_complete=complete, standstill=self.rpm() < 10.0,
            critical_failure=self.critical, all_nodes_ready=True, vcu_as_state=vs.as_state))
        gw.master_alive(t)
        gw.set_mission(MissionStatus(stamp=t, mission="acceleration",
                                     status=m.mission_status(), complete=complete), t)
        if m.request_estop():
            gw.request_estop(m.emergency_reason, t)
        if m.state is AsState.DRIVING:  # the gateway expects commands from DRIVING entry on
            brake = complete or not m.motion_allowed(t)
            gw.set_command(ControlCommand(stamp=t, accel=-8.0 if brake else 4.0,
                                          target_speed=0.0 if brake else 15.0), t)
        act = self.vcu.actuation()
        drive = act.rear_torque_nm / self.R_WHEEL / 320.0
        if self.rpm() * 3.5 >= act.motor_speed_max_rpm[1]:
            drive = 0.0
        decel = 9.0 if act.ebs_active else act.brake_pct / 100 * 8.0
        v_new = max(self.v + (drive - decel) * self.DT, 0.0)
        if v_new > 0 and self.first_motion is None:
            self.first_motion = t
        self.x += self.v * self.DT
        self.v = v_new
        for log, st_now in ((self.ours, m.state), (self.theirs, self.vcu.as_state)):
            if st_now != log[-1]:
                log.append(st_now)
        self.k += 1

    def run(self, seconds: float, until=lambda: False) -> None:
        for _ in range(round(seconds / self.DT)):
            if until():
                return
            self.step()

    def to_driving(self) -> float:
        """Arm, wait until the VCU is READY, Go exactly 5.0 s later; returns the Go time."""
        self.vcu.set_mission(Ami.ACCELERATION)
        self.vcu.set_asms(True)
        self.vcu.set_tsms(True)
        while self.vcu.as_state is not AsState.READY:
            self.step()
        t_go = self.t + 5.0  # our READY began no later than the VCU's: both accept it
        self.run(5.0)
        self.vcu.press_go()
        self.step()
        return t_go


def test_closed_loop_acceleration_agrees_with_the_vcu() -> None:
    lp = Loop()
    t_go = lp.to_driving()
    assert (lp.m.state, lp.vcu.as_state) == (AsState.DRIVING, AsState.DRIVING)
    lp.run(25.0, until=lambda: lp.m.state is lp.vcu.as_state is AsState.FINISHED)
    lp.run(0.5)
    assert lp.ours == lp.theirs == [AsState.OFF, AsState.READY, AsState.DRIVING, AsState.FINISHED]
    assert lp.first_motion is not None and lp.first_motion - t_go >= 3.0 - 1e-9
    assert lp.x >= 75.0 and lp.rpm() < 10.0 and lp.vcu.faults == frozenset()
    assert lp.m.counters == {"go_early": 0, "go_not_ready": 0}
    lp.vcu.set_asms(False)
    lp.run(0.1)
    assert lp.ours[-1] is AsState.OFF and lp.theirs[-1] is AsState.OFF


def test_closed_loop_critical_failure_brakes_the_car() -> None:
    lp = Loop()
    lp.to_driving()
    lp.run(4.0)
    assert lp.v > 1.5  # moving
    lp.critical = True
    lp.run(0.05)
    assert lp.m.emergency_reason == "critical_failure" and lp.m.request_estop()
    assert lp.vcu.as_state is AsState.EMERGENCY and "AI_ESTOP_REQUEST" in lp.vcu.faults
    lp.run(1.0)
    assert lp.v == 0.0 and lp.ours == lp.theirs
    assert lp.ours[-1] is AsState.EMERGENCY


# --- bad input ----------------------------------------------------------------------------------


def test_bad_input_is_rejected_clearly() -> None:
    m = AsStateMachine()
    m.update(1.0, inp())
    with pytest.raises(ValueError, match="non-finite"):
        m.update(float("nan"), inp())
    with pytest.raises(ValueError, match="backwards"):
        m.update(0.5, inp())
    with pytest.raises(TypeError, match="AsInputs"):
        m.update(2.0, dict(NOMINAL))
    with pytest.raises(TypeError, match="asms_on"):
        inp(asms_on=None)
    with pytest.raises(ValueError, match="unknown AS state"):
        inp(vcu_as_state=0)
    with pytest.raises(ValueError, match="ebs_hold_s"):
        AsStateMachine(ebs_hold_s=float("nan"))
    assert inp(vcu_as_state=3).vcu_as_state is AsState.DRIVING
    assert inp(go=np.bool_(True)).go is True
    assert m.state is AsState.READY  # the rejected calls changed nothing


# --- properties over random event sequences -----------------------------------------------------

AI_SIDE = ("critical_failure", "vcu_mismatch:")


def check_run(initial: dict, steps: list) -> dict[str, int]:
    """Drive a machine through ``steps`` = [(dt, flips, vcu)], where ``vcu`` is an AsState, None
    or "echo" (our state after the previous update), asserting the invariants after each update.
    Returns how often each interesting transition happened."""
    m = AsStateMachine()
    flags = dict(initial)
    t, prev_go, prev_state = 0.0, None, AsState.OFF
    since: dict[AsState, float] = {}
    mismatch_since = None
    seen = dict(driving=0, finished=0, crit_emergency=0, emergency_off=0, vcu_fault=0)
    for dt, flips, vcu in steps:
        t += dt
        for f in flips:
            flags[f] = not flags[f]
        i = AsInputs(**flags, vcu_as_state=prev_state if vcu == "echo" else vcu)
        taken = m.update(t, i)
        s, edge = m.state, i.go and prev_go is False
        for tr in taken:
            src, dst = tr.split("->")
            if tr == "ready->driving":
                assert edge and t - since[AsState.READY] >= 5.0 - EPS
                assert i.all_nodes_ready and not i.critical_failure
                seen["driving"] += 1
            if dst == "finished":
                assert src == "driving" and i.mission_complete and i.standstill
                seen["finished"] += 1
            if tr == "emergency->off":
                assert t - since[AsState.EMERGENCY] >= 15.0 - EPS and not i.asms_on
                assert i.vcu_as_state is not AsState.EMERGENCY
                seen["emergency_off"] += 1
            if dst in ("off", "ready", "driving", "finished", "emergency"):
                since[AsState[dst.upper()]] = t
            if dst == "ready" and i.vcu_as_state is AsState.READY:
                since[AsState.READY] = t - 5.0  # rejoining a ready VCU: its 5 s count
        if taken:
            assert m.entered_at == since.get(s, m.entered_at)
        if prev_state is AsState.DRIVING and i.critical_failure:
            assert s is AsState.EMERGENCY
            seen["crit_emergency"] += m.emergency_reason == "critical_failure"
        if i.vcu_as_state is AsState.EMERGENCY:
            assert s is AsState.EMERGENCY
        # DRIVING never lasts while the VCU disagrees for more than vcu_mismatch_s
        if s is AsState.DRIVING and i.vcu_as_state not in (None, AsState.DRIVING):
            if mismatch_since is None or prev_state is not AsState.DRIVING:
                mismatch_since = t
            assert t - mismatch_since <= 0.1 + EPS
        else:
            mismatch_since = None
        seen["vcu_fault"] += m.emergency_reason.startswith("vcu_mismatch") and "->emergency" in \
            "".join(taken)
        in_driving = s is AsState.DRIVING
        assert not in_driving or not i.critical_failure
        assert (m.substate != "") is in_driving
        if in_driving:
            held = t - since[AsState.DRIVING]
            assert m.motion_allowed(t) is (held >= 3.0 - EPS)
            assert (m.substate == "waiting") is (held < 3.0 - EPS)
        else:
            assert not m.motion_allowed(t)
        for probe in (0.0, 1.0, 2.9, 3.0, 10.0):  # motion never within 3 s of entering DRIVING
            if m.motion_allowed(t + probe):
                assert in_driving and t + probe - since[AsState.DRIVING] >= 3.0 - EPS
        ms = m.mission_status()
        assert (ms is MissionStatusCode.FINISHED) is (s is AsState.FINISHED)
        assert (ms is MissionStatusCode.RUNNING) is in_driving
        assert (m.emergency_reason != "") is (s is AsState.EMERGENCY)
        assert m.request_estop() is (s is AsState.EMERGENCY
                                     and m.emergency_reason.startswith(AI_SIDE))
        prev_go, prev_state = i.go, s
    return seen


DTS = [0.0, 0.01, 0.05, 0.1, 0.5, 1.0, 2.5, 3.0, 5.0, 15.0]
VCU_CHOICES = ["echo"] * 8 + [None] + list(AsState)
# flips weighted towards the signals of a mission's progress (Go, completion, standstill)
FLIP_WEIGHTS = dict(mission_selected=1, asms_on=2, ts_active=1, ebs_armed=1, go=6,
                    res_estop=1, mission_complete=4, standstill=4, critical_failure=1,
                    all_nodes_ready=2)
WEIGHTED_FLAGS = [f for f, w in FLIP_WEIGHTS.items() for _ in range(w)]
flag_st = st.sampled_from(WEIGHTED_FLAGS)
initial_st = st.fixed_dictionaries(
    {f: st.sampled_from([v, v, v, not v]) for f, v in NOMINAL.items()})
step_st = st.tuples(st.one_of(st.sampled_from(DTS), st.floats(0.0, 20.0)),
                    st.lists(flag_st, max_size=2),
                    st.sampled_from(VCU_CHOICES))


@settings(max_examples=250, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(initial_st, st.lists(step_st, max_size=40), st.booleans())
def test_properties_random_sequences(initial: dict, steps: list, with_vcu: bool) -> None:
    if not with_vcu:
        steps = [(dt, flips, None) for dt, flips, _ in steps]
    check_run(initial, steps)


FAULTY = FLAGS + ("critical_failure",) * 4  # fault injection favours the supervisor's signal


def scripted_steps(rng: np.random.Generator) -> tuple[dict, list]:
    """A nominal mission with random timings (Go sometimes early), 0-2 random faults injected
    at random times (mostly while driving), and the VCU either unknown or echoing our state one
    step late (with an occasional random report)."""
    t_ready = rng.uniform(0.0, 2.0)
    t_go = t_ready + rng.uniform(3.5, 7.0)
    t_done = t_go + rng.uniform(2.0, 12.0)
    t_stop = t_done + rng.uniform(0.0, 3.0)
    t_end = t_stop + rng.uniform(1.0, 20.0)
    faults = [(rng.uniform(t_go, t_stop + 1.0) if rng.random() < 0.6 else rng.uniform(0, t_end),
               rng.uniform(0.0, 5.0), str(rng.choice(FAULTY)))
              for _ in range(rng.integers(0, 3))]
    echo = rng.random() < 0.5

    def flags_at(t: float) -> dict:
        f = dict(NOMINAL, all_nodes_ready=t >= t_ready, go=t >= t_go,
                 mission_complete=t >= t_done, standstill=not (t_go + 3.0 < t < t_stop),
                 asms_on=t < t_end)
        for t0, length, name in faults:
            if t0 <= t < t0 + length:
                f[name] = not f[name]
        return f

    steps, t, prev = [], 0.0, flags_at(0.0)
    while t < t_end + 16.0:
        dt = float(rng.choice([0.05, 0.1, 0.5, 1.0]))
        t += dt
        cur = flags_at(t)
        vcu = None if not echo else "echo" if rng.random() < 0.97 else AsState(rng.integers(1, 6))
        steps.append((dt, [k for k in FLAGS if cur[k] != prev[k]], vcu))
        prev = cur
    return flags_at(0.0), steps


def test_scripted_runs_with_faults_reach_every_rule() -> None:
    """The same invariants on seeded mission scripts with faults; they must exercise the rules
    they check (DRIVING, FINISHED, critical failure, EMERGENCY → OFF, VCU disagreement)."""
    rng = np.random.default_rng(11)
    total = dict.fromkeys(("driving", "finished", "crit_emergency", "emergency_off",
                           "vcu_fault"), 0)
    for _ in range(100):
        for k, v in check_run(*scripted_steps(rng)).items():
            total[k] += v
    assert all(v >= 5 for v in total.values()), total


def test_inputs_are_a_frozen_dataclass() -> None:
    i = inp()
    with pytest.raises(dataclasses.FrozenInstanceError):
        i.go = True  # type: ignore[misc]
