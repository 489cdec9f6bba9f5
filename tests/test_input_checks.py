"""Every message is checked where it enters a node: its stamp against the run clock, its values
against its type (:meth:`Message.problem`). A rejected message is counted in the node's health
and never reaches the node nor holds up the others; input buffers are bounded."""

from __future__ import annotations

import collections
import dataclasses
import inspect
import math
import time

import numpy as np
import pytest

from fsactors import messages as m
from fsactors.actors.testing import Probe
from fsactors.runtime.inputs import STAMP_AHEAD_S, STAMP_MAX_AGE_S, rejection

NAN, INF = math.nan, math.inf


def _message_classes() -> list[type]:
    return [c for _, c in inspect.getmembers(m, inspect.isclass)
            if issubclass(c, m.Message) and c is not m.Message] + [Probe]


# --- Message.problem --------------------------------------------------------------------------


@pytest.mark.parametrize("cls", _message_classes(), ids=lambda c: c.__name__)
def test_every_message_type_with_its_defaults_is_valid(cls):
    assert cls(stamp=1.5, trace=(("sensor", 1.4),)).problem() == ""


@pytest.mark.parametrize("msg, why", [
    (m.ControlCommand(stamp=NAN), "stamp nan"),
    (m.ControlCommand(stamp=INF), "stamp inf"),
    (m.ControlCommand(stamp=1.0, trace=(("gnss", NAN),)), "trace stamp nan of 'gnss'"),
    (m.ControlCommand(stamp=1.0, accel=1e300), "accel 1e+300 outside [-100, 100]"),
    (m.ControlCommand(stamp=1.0, steer=NAN), "steer nan"),
    (m.ControlCommand(stamp=1.0, steer=1e13), "steer 10000000000000.0 outside"),
    (m.ImuSample(stamp=1.0, gyro=(0.0, 0.0, INF)), "gyro inf"),
    (m.ImuSample(stamp=1.0, accel=(900.0, 0.0, 0.0)), "accel 900.0 outside [-200, 200]"),
    (m.ImuBatch(stamp=1.0, stamps=np.array([0.9, 1.0]), gyro=np.array([[0, 0, 60.0], [0, 0, 0]]),
                accel=np.zeros((2, 3))), "gyro 60.0 outside [-50, 50]"),
    (m.ImuBatch(stamp=1.0, stamps=np.array([1.0]), gyro=np.zeros((1, 3)),
                accel=np.array([[NAN, 0, 9.8]])), "accel: not finite"),
    (m.ImuBatch(stamp=1.0, stamps=np.array([1.0]), gyro=np.zeros((2, 3)),
                accel=np.zeros((1, 3))), "shapes stamps (1,), gyro (2, 3)"),
    (m.ImuBatch(stamp=1.0, stamps=np.array([1.0, 0.9]), gyro=np.zeros((2, 3)),
                accel=np.zeros((2, 3))), "stamps must rise"),
    (m.ImuBatch(stamp=1.5, stamps=np.array([1.0]), gyro=np.zeros((1, 3)),
                accel=np.zeros((1, 3))), "the newest equal to stamp"),
    (m.GnssFix(stamp=1.0, lat_deg=150.0, fix=m.FixType.RTK_FIXED, h_acc_m=0.02), "lat_deg 150"),
    (m.GnssFix(stamp=1.0, lon_deg=-181.0, fix=m.FixType.RTK_FIXED, h_acc_m=0.02), "lon_deg"),
    (m.GnssFix(stamp=1.0, fix=m.FixType.RTK_FIXED, h_acc_m=NAN), "h_acc_m nan"),
    (m.GnssFix(stamp=1.0, fix=m.FixType.RTK_FIXED), "h_acc_m inf with fix RTK_FIXED"),
    (m.GnssFix(stamp=1.0, h_acc_m=0.5), "h_acc_m 0.5 with fix NONE"),
    (m.WheelSpeeds(stamp=1.0, steer_rad=math.pi / 2), "steer_rad"),
    (m.WheelSpeeds(stamp=1.0, rl_rpm=-INF), "rl_rpm -inf"),
    (m.MagHeading(stamp=1.0, sigma=-1.0), "sigma -1.0"),
    (m.ConeObservations(stamp=1.0, xy=np.array([[1.0, NAN]])), "xy: not finite"),
    (m.ConeObservations(stamp=1.0, cov=np.full((1, 2, 2), INF)), "cov: not finite"),
    (m.VehicleState(stamp=1.0, cov=np.eye(4) * 1e300), "cov: not finite or beyond"),
    (m.TrackBoundaries(stamp=1.0, left=np.array([[1e13, 0.0]])), "left: not finite or beyond"),
    (m.MissionStatus(stamp=1.0, lap_times_s=(12.0, NAN)), "lap_times_s nan"),
    (m.ControlCommand(stamp=1.0, steer="left"), "malformed ControlCommand: TypeError"),
    (m.ConeObservations(stamp=1.0, xy=[[1.0, 2.0]]), "malformed ConeObservations"),
])
def test_problem_names_the_field_and_the_value(msg, why):
    assert why in msg.problem()


def test_nan_where_a_type_allows_it_and_non_float_arrays_pass():
    depth = np.full(3, NAN)
    assert m.TrackedDetections(stamp=0.0, depth_m=depth).problem() == ""
    assert m.ConeMap(stamp=0.0, ids=np.array([1, 2]), visible=np.array([True, False])).problem() == ""
    assert m.StereoFrame(stamp=0.0, left=np.zeros((4, 4, 3), np.uint8)).problem() == ""


@pytest.mark.parametrize("stamp, ok", [
    (10.0, True), (10.0 + STAMP_AHEAD_S, True), (10.0 - STAMP_MAX_AGE_S, True),
    (10.0 + STAMP_AHEAD_S + 1e-6, False), (1010.0, False), (10.0 - STAMP_MAX_AGE_S - 1e-6, False),
    (NAN, False), (-INF, False)])
def test_rejection_holds_stamps_to_the_run_clock_window(stamp, ok):
    why = rejection(m.ControlCommand(stamp=stamp), now=10.0)
    assert (why == "") is ok
    assert ok or "outside" in why and "of the run clock" in why


def test_rejection_of_a_foreign_object_is_one_line():
    assert rejection(object(), 0.0) == "not a message: object (AttributeError)"


def test_check_costs_a_few_microseconds_per_message():
    """Micro-benchmark of the check every delivery runs, on the hot path's message mix."""
    rng = np.random.default_rng(0)
    trace = (("gnss", 0.99), ("imu", 1.0), ("wheels", 0.995))
    mix = {
        "imu": m.ImuSample(stamp=1.0, trace=trace[1:2], gyro=(0.0, 0.0, 0.3),
                           accel=(1.0, 0.1, 9.8)),
        "wheels": m.WheelSpeeds(stamp=1.0, fl_rpm=300.0, fr_rpm=301.0, rl_rpm=299.0,
                                rr_rpm=300.5, steer_rad=0.1),
        "gnss": m.GnssFix(stamp=1.0, trace=trace[:1], lat_deg=49.3, lon_deg=8.6, alt_m=100.0,
                          east=3.0, north=4.0, fix=m.FixType.RTK_FIXED, h_acc_m=0.02, num_sv=20),
        "state": m.VehicleState(stamp=1.0, trace=trace, x=1.0, y=2.0, v=5.0, cov=np.eye(4)),
        "command": m.ControlCommand(stamp=1.0, trace=trace, steer=0.1, accel=1.0),
        "cones": m.ConeObservations(stamp=1.0, trace=trace, xy=rng.normal(size=(12, 2)),
                                    color=np.zeros(12, np.int64), cov=np.ones((12, 2, 2))),
        "path": m.Path(stamp=1.0, trace=trace, xy=rng.normal(size=(60, 2)), speed=np.ones(60),
                       curvature=np.zeros(60), preview_speed=np.ones(60)),
    }
    n = 2000
    cost_us = {}
    for name, msg in mix.items():
        assert rejection(msg, 1.0) == ""
        best = math.inf
        for _ in range(5):
            t0 = time.process_time()  # CPU time: what the check costs, not the neighbours
            for _ in range(n):
                rejection(msg, 1.0)
            best = min(best, time.process_time() - t0)
        cost_us[name] = best / n * 1e6
    print("check per message (us):", {k: round(v, 2) for k, v in cost_us.items()})
    # scalars cost well under a microsecond each, arrays ~1-2 us each (the Path has four);
    # the bound leaves room for a loaded machine
    assert max(cost_us.values()) < 40.0 and np.median(list(cost_us.values())) < 10.0


# --- through a host: rejected, counted, the node keeps publishing -------------------------------

# (node, input, topic that feeds it, the node's output)
FED = [("ekf", "gnss", "gnss/fix", "ekf/state"),
       ("mapper", "cones", "sim/cones", "mapper/map"),
       ("planner", "state", "ekf/state", "planner/path"),
       ("can_gateway", "command", "controller/command", "can_gateway/can_tx")]


def _out_of_range(msg: m.Message) -> m.Message:
    """``msg`` with one value outside its type's range (finite, so only the range catches it)."""
    if isinstance(msg, m.GnssFix):
        return dataclasses.replace(msg, lat_deg=150.0)
    if isinstance(msg, m.ConeObservations):
        return dataclasses.replace(msg, xy=np.full((3, 2), 1e300), color=np.zeros(3, np.int64),
                                   cov=np.ones((3, 2, 2)))
    if isinstance(msg, m.VehicleState):
        return dataclasses.replace(msg, v=1e300)
    return dataclasses.replace(msg, accel=500.0)


@pytest.fixture(scope="module")
def skidpad():
    """The skidpad graph in one process, driving (planner and controller active)."""
    from fsactors.app.mission_run import RunOptions
    from fsactors.graph.loader import build_graph
    from fsactors.runtime.inprocess import InProcess

    g, data = build_graph(RunOptions(mission="skidpad"))
    latest: dict[str, m.Message] = {}
    counts: collections.Counter = collections.Counter()
    outputs: list[tuple[str, m.Message]] = []

    def seen(topic: str, msg: m.Message) -> None:
        latest[topic] = msg
        counts[topic] += 1
        outputs.append((topic, msg))

    run = InProcess(data, g.path, on_message=seen)
    try:
        run.run_for(7.0, until=lambda r: r.nodes["planner"].active and counts["planner/path"] > 5)
        assert run.nodes["planner"].active
        yield run, latest, counts, outputs
    finally:
        run.close()


@pytest.mark.parametrize("node, port, topic, out", FED, ids=[f[0] for f in FED])
def test_a_nan_stamped_a_far_future_and_an_out_of_range_message_are_rejected(skidpad, node, port,
                                                                             topic, out):
    run, latest, counts, outputs = skidpad
    slot = next(s for s in run.host.slots if s.name == node)
    now = run.step * run.run.step_s
    good = latest[topic]
    bad = [dataclasses.replace(good, stamp=NAN), dataclasses.replace(good, stamp=now + 1000.0),
           _out_of_range(dataclasses.replace(good, stamp=now))]
    before_rejected, before_out, before_in = slot.rejected, counts[out], slot.inputs[port].count
    # each as the newest message of the last step ('latest' inputs deliver only the newest)
    last = run.step - 1
    for msg in bad:
        slot.inputs[port].push((last, msg), slot)
        run.host.run_slot(slot, last, last * run.run.step_s)  # its delivery
    assert slot.rejected == before_rejected + 3
    del outputs[:]
    run.run_for(0.3)
    assert slot.last_rejected.startswith(f"{port}: ")
    hb = slot.heartbeat(run.step * run.run.step_s)
    assert hb.rejected == slot.rejected and hb.last_rejected == slot.last_rejected
    assert run.host.stats()[node]["rejected"] == slot.rejected
    # the node went on: the good messages of its input delivered, its output published, finite
    assert slot.inputs[port].count > before_in and counts[out] >= before_out + 2
    assert slot.errors == 0 and all(msg.problem() == "" for _, msg in outputs)


def test_the_wall_clock_path_rejects_the_same_way(skidpad):
    """Wall mode delivers whatever is buffered (no step limit): the same check applies."""
    run, latest, counts, _ = skidpad
    slot = next(s for s in run.host.slots if s.name == "ekf")
    now = run.step * run.run.step_s
    before = slot.rejected
    st = slot.inputs["gnss"]
    st.push((-1, dataclasses.replace(latest["gnss/fix"], stamp=NAN)), slot)
    st.push((-1, dataclasses.replace(latest["gnss/fix"], stamp=now)), slot)
    count = st.count
    run.host.run_slot(slot, None, now)  # the wall loop's delivery
    assert slot.rejected == before + 1 and st.count == count + 1


def test_an_input_buffer_is_bounded_and_counts_what_it_drops(skidpad):
    run, latest, _, _ = skidpad
    slot = next(s for s in run.host.slots if s.name == "mapper")
    st = slot.inputs["state"]
    saved, drops = list(st.buf), slot.drops
    try:
        st.buf.clear()
        for k in range(st.cap + 10):
            st.push((run.step + 1_000_000 + k, latest["ekf/state"]), slot)
        assert len(st.buf) == st.cap and slot.drops == drops + 10
        assert st.buf[0][0] == run.step + 1_000_010  # the oldest went
    finally:
        st.buf.clear()
        st.buf.extend(saved)
        slot.drops = drops


def test_the_health_table_shows_rejections():
    from rich.console import Console

    from fsactors.dashboard.server import format_health_table

    node = {"name": "ekf", "group": "core", "status": "ok", "drops": 0, "errors": 0,
            "last_error": "", "rejected": 7, "last_rejected": "gnss: stamp nan outside"}
    console = Console(record=True, width=200)
    console.print(format_health_table({"nodes": [node]}))
    text = console.export_text()
    assert "rejected" in text and " 7 " in text and "gnss: stamp nan" in text
