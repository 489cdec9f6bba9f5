"""The runner without a simulator (issue 29, Deliver 3), in one process: the CAN gateway node on
a python-can ``virtual`` bus with a simulated VCU on the other end. The run ends on the VCU's
AS state as the gateway reports it, the E-stop time is the gateway's own, laps come from map
awareness, and the report keeps its keys with ``null`` (and the reason) for the referee's."""

from __future__ import annotations

import os
import time
from types import SimpleNamespace

import can
import pytest

from fsactors.actors.can_gateway import CanGatewayNode
from fsactors.app.awareness_laps import AwarenessLaps
from fsactors.app.mission_run import NO_REFEREE, RunOptions, _Monitor, _report, past_limit
from fsactors.hw.canbus import from_can_message, to_can_message
from fsactors.messages import (
    Ami,
    AsState,
    AsStatus,
    ControlCommand,
    MapAwareness,
    MissionStatus,
    MissionStatusCode,
    VehicleState,
)
from fsactors.missions import get_mission
from fsactors.sim.vcu import SimVcu

GW_TOPICS = {"vcu": "can_gateway/vcu", "wheels": "can_gateway/wheels"}


class Car:
    """A gateway node on a virtual bus and a simulated VCU on its other end, stepped together
    every 10 ms of wall time (the gateway's adapter transmits on its own thread)."""

    def __init__(self, mission: str = "skidpad"):
        ch = f"car_runner_{os.getpid()}_{time.monotonic_ns()}"
        self.peer = can.Bus(interface="virtual", channel=ch)
        self.node = CanGatewayNode("can_gateway", {"interface": "virtual", "channel": ch,
                                                   "cmd_timeout_s": 1.0, "master_timeout_s": 1.0})
        self.node.configure()
        self.node.activate()
        self.vcu = SimVcu(ready_hold_s=0.3, comms_timeout_s=2.0)  # behaviour, not timing
        self.mon = _Monitor(wheel_radius_m=0.2575)
        self.end = get_mission(mission).run_end()
        self.t0 = time.monotonic()
        self.rpm = (0.0, 0.0, 0.0, 0.0)
        self.mission_status = MissionStatusCode.SELECTED

    def step(self) -> bool:
        """One 10 ms cycle; True once the run is over by the mission's rule."""
        now = time.monotonic() - self.t0
        while (m := self.peer.recv(0)) is not None:
            self.vcu.on_frame(from_can_message(m, now), now)
        for f in self.vcu.step(now, self.rpm, 0.0):
            self.peer.send(to_can_message(f))
        gw = self.node
        gw.on_input("as_status", AsStatus(stamp=now, state=self.mon.vcu_state or AsState.OFF), now)
        gw.on_input("mission", MissionStatus(stamp=now, status=self.mission_status), now)
        gw.on_input("command", ControlCommand(stamp=now), now)
        gw.on_timer(now)
        for port, msg in gw.drain():
            if port in GW_TOPICS:
                self.mon.on_message(GW_TOPICS[port], 0, msg)
        time.sleep(0.01)
        return self.end(now, self.mon.as_state, self.mon.vcu_state,
                        self.mon.vcu_emergency_t is not None, self.mon.wheel_speed, False,
                        asms_off=self.mon.asms_off)

    def until(self, cond, timeout_s: float = 20.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            ended = self.step()
            if cond(ended):
                return True
        return False

    def close(self) -> None:
        self.node.shutdown()
        self.peer.shutdown()


@pytest.fixture
def car():
    c = Car()
    c.vcu.set_mission(Ami.SKIDPAD)
    c.vcu.set_asms(True)
    c.vcu.set_tsms(True)
    yield c
    c.close()


def test_run_ends_on_the_vcus_finished_from_the_gateway(car):
    assert car.until(lambda _: car.mon.vcu_state is AsState.READY)
    assert car.mon.left_off_t is not None and not car.step()  # READY: not over
    time.sleep(0.35)  # past the VCU's ready hold
    car.vcu.press_go()
    assert car.until(lambda _: car.mon.vcu_state is AsState.DRIVING)
    car.mission_status = MissionStatusCode.FINISHED  # at standstill: the VCU finishes
    assert car.until(lambda ended: ended)
    assert car.mon.vcu_state is AsState.FINISHED and car.mon.estop_request_t is None


def test_emergency_then_standstill_with_the_gateways_estop_time(car):
    assert car.until(lambda _: car.mon.vcu_state is AsState.READY)
    now = time.monotonic() - car.t0
    car.node.on_input("emergency", SimpleNamespace(source="master", reason="test"), now)
    assert car.until(lambda _: car.mon.vcu_state is AsState.EMERGENCY)
    # the gateway's own report: when it latched the request (its clock put on the run clock)
    assert car.mon.estop_request_t == pytest.approx(now, abs=0.02)
    assert car.mon.vcu_emergency_t >= car.mon.estop_request_t
    car.rpm = (200.0,) * 4  # still rolling: not over
    for _ in range(20):
        assert not car.step()
    assert car.mon.wheel_speed == pytest.approx(200 * 2 * 3.14159 / 60 * 0.2575, rel=1e-3)
    car.rpm = (0.0,) * 4
    t = time.monotonic()
    assert car.until(lambda ended: ended)
    assert time.monotonic() - t >= 1.0  # the mission's standstill_s at rest


def test_asms_off_ends_the_run_but_not_before_it_was_on():
    c = Car()
    try:
        for _ in range(10):  # AS Off, ASMS off from the start: the car waits, no end
            assert not c.step()
        assert c.mon.left_off_t is None and not c.mon.asms_off
        c.vcu.set_asms(True)
        assert c.until(lambda _: c.mon.asms_seen_on)
        c.vcu.set_asms(False)
        assert c.until(lambda ended: ended, timeout_s=5.0) and c.mon.asms_off
    finally:
        c.close()


def _aw(t: float, n: int, **kw) -> MapAwareness:
    return MapAwareness(stamp=t, **kw)


def test_skidpad_laps_from_map_awareness():
    laps = AwarenessLaps()
    laps.on_speed(5.0, 1.0)
    for t, n in ((6.0, 0), (8.0, 1), (13.0, 2), (18.5, 3), (24.0, 4), (29.0, 5), (30.0, 5)):
        laps.on_awareness(_aw(t, n, central_crossings=n, laps_completed=min(max(n - 1, 0), 4),
                              lap_kind="timed" if n in (2, 4) else "recon"))
    got = laps.laps()
    assert [lap["time_s"] for lap in got] == [5.0, 5.5, 5.5, 5.0]
    assert [lap["timed"] for lap in got] == [False, True, False, True]
    assert [lap["end_s"] for lap in got] == [13.0, 18.5, 24.0, 29.0]


def test_skidpad_lap_one_starts_at_the_crossing_a_moved_layout_keeps():
    laps = AwarenessLaps()
    laps.on_awareness(_aw(7.0, 1, central_crossings=1))  # on a line placed short of the true one
    laps.on_awareness(_aw(7.5, 0, central_crossings=0))  # the refined layout: not crossed yet
    for t, n in ((8.0, 1), (14.0, 2)):
        laps.on_awareness(_aw(t, n, central_crossings=n, laps_completed=n - 1))
    assert [(lap["time_s"], lap["end_s"]) for lap in laps.laps()] == [(6.0, 14.0)]


def test_loop_laps_start_at_the_first_motion():
    laps = AwarenessLaps()
    laps.on_awareness(_aw(1.0, 0))
    laps.on_speed(2.0, 0.2)
    laps.on_speed(3.0, 0.6)  # moving from here
    laps.on_awareness(_aw(40.0, 0, laps_completed=1, lap_kind="timed"))
    laps.on_awareness(_aw(70.0, 0, laps_completed=2, lap_kind="timed"))
    assert [(lap["time_s"], lap["timed"]) for lap in laps.laps()] == [(37.0, False), (30.0, True)]


def test_report_without_a_referee_keeps_its_keys_with_reasons():
    mon = _Monitor(0.2575)
    mon.on_message("master/as_status", 0, AsStatus(stamp=0.0, state=AsState.FINISHED))
    for t, n in ((1.0, 1), (2.0, 2), (3.0, 3), (4.0, 4), (5.0, 5)):
        mon.on_message("awareness/awareness", 0, _aw(t, n, central_crossings=n,
                                                     laps_completed=min(n - 1, 4)))
    mon.on_message("ekf/state", 0, VehicleState(stamp=5.0, x=1.0))
    driver = SimpleNamespace(latest={}, t=30.0, run=SimpleNamespace(clock="wall", step_s=0.01),
                             stats=SimpleNamespace(steps=0, events=[], wall_s=30.0),
                             placement=lambda: {}, dataplane=lambda: {}, last_realtime=None)
    graph = SimpleNamespace(spec=SimpleNamespace(nodes={}))
    rep = _report(RunOptions(), graph, get_mission("skidpad"), driver, mon, 31.0, {}, (), None)
    assert rep["completed"] and rep["laps_from"] == "map awareness" and len(rep["laps"]) == 4
    for key in ("cones_hit", "cones_hit_xy", "off_course", "penalties", "dnf", "score"):
        assert rep[key] is None and rep["null_reasons"][key] == NO_REFEREE
    assert rep["localisation"] is None and "ground truth" in rep["null_reasons"]["localisation"]
    assert rep["stop_distance_m"] is None and rep["ebs_triggered"] is False


def test_no_time_limit_while_the_car_waits_in_as_off():
    assert not past_limit(1e6, None, 120.0)  # AS Off for days: still waiting
    assert not past_limit(200.0, 100.0, 120.0) and past_limit(220.5, 100.0, 120.0)
