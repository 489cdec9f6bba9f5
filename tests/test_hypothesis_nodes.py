"""Property tests: the EKF, mapper, planner and CAN gateway nodes fed arbitrary messages (floats
from plausible to NaN, ±inf and 1e300; stamps from fresh to NaN and far ahead), delivered as the
host delivers them (:func:`fsactors.runtime.host.rejection` first). Whatever comes, every call
returns within a bound and every message the node emits is finite and would pass the next
node's own entry check.

Reproducible: a fixed seed (shown in each test's output, ``-s``) and no example database; a
failure prints the example's reproduction blob (``print_blob``)."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, note, seed, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fsactors.actors.base import NodeContext
from fsactors.actors.can_gateway import CanGatewayNode
from fsactors.actors.ekf import EkfNode
from fsactors.actors.mapper import MapperNode
from fsactors.actors.planner import PlannerNode
from fsactors.messages import (Ami, AsState, AsStatus, CanFrame, CanFrames, ConeObservations,
                               ControlCommand, EmergencyRequest, FixType, GnssFix, ImuBatch,
                               MagHeading, MapAwareness, MissionStatus, MissionStatusCode,
                               TrackBoundaries, VehicleState, WheelSpeeds)
from fsactors.runtime.inputs import rejection
from fsactors.sim.vcu import SimVcu

SEED = 20261222
STEP_S = 0.01
CALL_LIMIT_S = 1.0  # per callback; they take milliseconds, the rest is a loaded machine's margin
SETTINGS = settings(max_examples=40, deadline=None, database=None, print_blob=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

NASTY = st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 1e13, -5e-324])


def num(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Mostly plausible values in [lo, hi]; the rest nasty or any float at all."""
    plausible = st.floats(lo, hi)
    return st.one_of(plausible, plausible, plausible, NASTY, st.floats())


# stamp offsets from the run clock (s): mostly fresh, some NaN, infinite or far away
OFFSET = st.one_of(*[st.floats(-0.3, 0.0)] * 4, st.sampled_from([math.nan, math.inf, -math.inf,
                                                                  1000.0, -1000.0, 0.5]),
                   st.floats())


def floats_array(shape, lo: float, hi: float):
    """Mostly arrays of plausible values only; the rest with nasty ones among them."""
    plausible = arrays(np.float64, shape, elements=st.floats(lo, hi))
    return st.one_of(plausible, plausible, arrays(np.float64, shape, elements=num(lo, hi)))


def xy(n: int, lo: float = -30.0, hi: float = 30.0):
    return floats_array((n, 2), lo, hi)


def event(port: str, msg: st.SearchStrategy) -> st.SearchStrategy:
    return st.tuples(st.just(port), OFFSET, msg)


def deliver(node, port: str, msg, now: float) -> None:
    """As the host does: the check on entry, then the node's callback."""
    if not rejection(msg, now):
        node.on_input(port, msg, now)


def restamp(msg, stamp: float):
    """``msg`` stamped ``stamp``; an IMU batch's samples move with it."""
    if isinstance(msg, ImuBatch):
        return dataclasses.replace(msg, stamp=stamp, stamps=msg.stamps + (stamp - msg.stamp))
    return dataclasses.replace(msg, stamp=stamp)


def drive(node, events, extra=None, t0: float = 1.0) -> tuple[list, float]:
    """Feed ``events`` (port, stamp offset, message) one step apart from run-clock time ``t0``
    (s), the node's timer after each; ``extra(now)`` yields plausible (port, message) pairs
    delivered before each event (which the event, in a 'latest' input, then overrides).
    Returns what the node emitted and the longest callback (s)."""
    out, worst = [], 0.0
    for k, (port, offset, msg) in enumerate(events):
        now = t0 + k * STEP_S
        batch = list(extra(now)) if extra else []
        batch.append((port, restamp(msg, now + offset)))
        for p, m in batch:
            t0 = time.perf_counter()
            deliver(node, p, m, now)
            worst = max(worst, time.perf_counter() - t0)
        t0 = time.perf_counter()
        node.on_timer(now)
        worst = max(worst, time.perf_counter() - t0)
        out += [m for _, m in node.drain()]
    return out, worst


def check(out, worst: float) -> None:
    assert worst < CALL_LIMIT_S, f"a callback took {worst:.3f} s"
    for msg in out:
        assert msg.problem() == "", (type(msg).__name__, msg.problem())


def started(node):
    node.configure(NodeContext(seed=1))
    node.activate()
    return node


@pytest.fixture(autouse=True, scope="module")
def _print_seed():
    print(f"\nhypothesis seed {SEED} (tests/test_hypothesis_nodes.py)")


def show_seed() -> None:
    note(f"hypothesis seed {SEED}")


def driving(now: float) -> VehicleState:
    """A plausible state: east along y = 0 at 5 m/s."""
    return VehicleState(stamp=now, x=5.0 * (now - 1.0), v=5.0)


# --- EKF --------------------------------------------------------------------------------------

EKF_EVENTS = st.one_of(
    event("imu", st.integers(1, 4).flatmap(lambda n: st.builds(
        ImuBatch, stamp=st.just(0.0), stamps=st.just(0.0025 * np.arange(1 - n, 1)),
        gyro=floats_array((n, 3), -2, 2), accel=floats_array((n, 3), -10, 11)))),
    event("gnss", st.builds(GnssFix, stamp=st.just(0.0), east=num(-50, 50), north=num(-50, 50),
                            lat_deg=num(-90, 90), lon_deg=num(-180, 180),
                            fix=st.sampled_from(FixType), h_acc_m=num(0.01, 3.0))),
    event("wheels", st.builds(WheelSpeeds, stamp=st.just(0.0), rl_rpm=num(0, 800),
                              rr_rpm=num(0, 800), steer_rad=num(-0.4, 0.4))),
    event("heading", st.builds(MagHeading, stamp=st.just(0.0), yaw=num(-4, 4),
                               sigma=num(0.01, 0.5))),
    event("command", st.builds(ControlCommand, stamp=st.just(0.0), steer=num(-0.5, 0.5),
                               accel=num(-8, 8), target_speed=num(0, 15))),
)


@seed(SEED)
@SETTINGS
@given(st.lists(EKF_EVENTS, min_size=5, max_size=60))
def test_ekf_node_stays_finite_and_responsive(events):
    show_seed()
    node = started(EkfNode("ekf", {"lag_s": 0.08}))
    out, worst = drive(node, events)
    # then plain driving: the node still publishes a state from it
    k0 = len(events)
    tail = [("gnss" if k % 10 == 0 else "wheels", 0.0,
             GnssFix(stamp=0.0, east=0.05 * k, fix=FixType.RTK_FIXED, h_acc_m=0.02)
             if k % 10 == 0 else WheelSpeeds(stamp=0.0, rl_rpm=200.0, rr_rpm=200.0))
            for k in range(k0, k0 + 60)]
    more, worst2 = drive(node, tail, t0=1.0 + k0 * STEP_S)
    check(out + more, max(worst, worst2))
    assert more and more[-1].stamp >= 1.0 + (k0 + 50) * STEP_S


# --- mapper -----------------------------------------------------------------------------------

CONES = st.integers(0, 10).flatmap(lambda n: st.builds(
    ConeObservations, stamp=st.just(0.0), xy=xy(n, -2.0, 12.0),
    color=arrays(np.int64, n, elements=st.integers(0, 4)),
    cov=floats_array((n, 2, 2), 0.0, 0.2)))
STATE = st.builds(VehicleState, stamp=st.just(0.0), x=num(-30, 30), y=num(-30, 30),
                  yaw=num(-4, 4), v=num(-1, 15), yaw_rate=num(-2, 2))


@seed(SEED)
@SETTINGS
@given(st.lists(st.one_of(event("cones", CONES), event("state", STATE)), min_size=5,
                max_size=40))
def test_mapper_node_stays_finite_and_responsive(events):
    show_seed()
    node = started(MapperNode("mapper", {"path_mode": "autocross"}))
    check(*drive(node, events, extra=lambda now: [("state", driving(now))]))


# --- planner ----------------------------------------------------------------------------------

BOUNDS = st.integers(0, 12).flatmap(lambda n: st.builds(
    TrackBoundaries, stamp=st.just(0.0), left=xy(n), right=xy(n), loop_closed=st.booleans()))
AWARE = st.builds(MapAwareness, stamp=st.just(0.0), laps_completed=st.integers(0, 12),
                  lap_kind=st.sampled_from(["recon", "timed"]), finish_reached=st.booleans(),
                  distance_m=num(0, 1000))


@seed(SEED)
@SETTINGS
@given(st.lists(st.one_of(event("state", STATE), event("boundaries", BOUNDS),
                          event("far_boundaries", BOUNDS), event("awareness", AWARE)),
                min_size=5, max_size=40))
def test_planner_node_stays_finite_and_responsive(events):
    show_seed()
    node = started(PlannerNode("planner", {"path_mode": "autocross", "rate_hz": 100.0}))
    x = np.arange(0.0, 30.0, 3.0)
    lane = TrackBoundaries(stamp=0.0, left=np.column_stack([x, np.full_like(x, 1.5)]),
                           right=np.column_stack([x, np.full_like(x, -1.5)]))

    def plausible(now: float):
        yield "state", driving(now)
        yield "boundaries", dataclasses.replace(lane, stamp=now)

    check(*drive(node, events, extra=plausible))


# --- CAN gateway ------------------------------------------------------------------------------

FRAMES = st.lists(st.builds(CanFrame, arbitration_id=st.integers(0, 0x7FF),
                            data=st.binary(max_size=8), timestamp=num(0, 10)), max_size=4)
GATEWAY_EVENTS = st.one_of(
    event("command", st.builds(ControlCommand, stamp=st.just(0.0), steer=num(-0.5, 0.5),
                               accel=num(-10, 10), target_speed=num(0, 20))),
    event("mission", st.builds(MissionStatus, stamp=st.just(0.0), mission=st.just("autocross"),
                               status=st.sampled_from(MissionStatusCode),
                               lap=st.integers(0, 20),
                               lap_times_s=st.lists(num(0, 100), max_size=3).map(tuple),
                               complete=st.booleans())),
    event("as_status", st.builds(AsStatus, stamp=st.just(0.0), state=st.sampled_from(AsState),
                                 mission=st.just("autocross"))),
    event("emergency", st.builds(EmergencyRequest, stamp=st.just(0.0), reason=st.text(max_size=8),
                                 source=st.just("test"))),
    event("can_rx", st.builds(CanFrames, stamp=st.just(0.0), frames=FRAMES.map(tuple))),
)


@seed(SEED)
@SETTINGS
@given(st.lists(GATEWAY_EVENTS, min_size=5, max_size=60))
def test_can_gateway_node_stays_finite_and_responsive(events):
    """The simulated VCU on the other end of the bus: its frames every step, the gateway's
    frames back to it."""
    show_seed()
    node = started(CanGatewayNode("can_gateway", {}))
    vcu = SimVcu()
    vcu.set_mission(Ami.AUTOCROSS)
    vcu.set_asms(True)
    vcu.set_tsms(True)
    sent: list[CanFrame] = []

    def bus(now: float):
        for frame in sent:
            vcu.on_frame(frame, now)
        sent.clear()
        yield "can_rx", CanFrames(stamp=now, frames=tuple(vcu.step(now, (0.0,) * 4, 0.0)))

    out, worst = [], 0.0
    for k, e in enumerate(events):  # one step at a time, so the VCU hears every tick's frames
        got, w = drive(node, [e], extra=bus, t0=1.0 + k * STEP_S)
        out += got
        worst = max(worst, w)
        sent += [f for m in got if isinstance(m, CanFrames) for f in m.frames]
    check(out, worst)
    assert all(len(f.data) <= 8 and 0 <= f.arbitration_id <= 0x7FF
               for m in out if isinstance(m, CanFrames) for f in m.frames)
