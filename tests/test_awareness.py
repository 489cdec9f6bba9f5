"""Map awareness: laps, lap kind, finish, track limits, skidpad circles."""

import math

import numpy as np
import pytest

from fsactors.actors.awareness import AwarenessNode
from fsactors.actors.base import NodeContext
from fsactors.mapping.awareness import MapAwarenessTracker, gates_from_cones
from fsactors.mapping.synthetic import acceleration_layout, random_circuit, skidpad_layout
from fsactors.messages import ConeColor, ConeMap, MapAwareness, TrackBoundaries, VehicleState


def drive(tracker, pts):
    out = []
    for a, b in zip(pts, np.roll(pts, -1, axis=0)):
        yaw = math.atan2(b[1] - a[1], b[0] - a[0])
        s = tracker.update(float(a[0]), float(a[1]), yaw)
        out.append((s.laps_completed, s.lap_kind, s.finish_reached, s.near_finish,
                    s.out_of_track, s.skidpad_circle, s.central_crossings))
    return out


def test_trackdrive_laps_recon_timed_finish():
    circ = random_circuit(7)
    c = circ.centerline[::4]  # 1 m steps
    x0, y0, yaw = circ.start_pose
    approach = np.array([(x0 + k * math.cos(yaw), y0 + k * math.sin(yaw)) for k in range(6)])
    tr = MapAwarenessTracker("trackdrive")
    tr.update(x0, y0, yaw)
    cones = np.vstack([circ.left, circ.right, circ.orange])
    col = np.r_[np.zeros(len(circ.left)), np.ones(len(circ.right)), [3, 3]].astype(int)
    tr.set_cones(cones, col)
    tr.set_boundaries(circ.left, circ.right, True)
    states = drive(tr, np.vstack([approach] + [c] * 10 + [c[:5]]))[:-1]
    laps = [s[0] for s in states]
    assert laps[5] == 0 and states[10][1] == "recon"  # lap 1 started, recon
    assert max(laps) == 10 and laps[-1] == 10
    n = len(c)
    assert laps[6 + n + 3] == 1 and states[6 + n + 3][1] == "timed"
    assert not any(s[2] for s in states[: 6 + 10 * n]) and states[6 + 10 * n][2]  # after lap 10
    near = [i for i, s in enumerate(states) if s[3]]
    assert near and 6 + 10 * n - 12 < near[0] < 6 + 10 * n  # the last ~10 m of lap 10
    assert not any(s[4] for s in states)  # on the centre line: inside the track
    lap_m = np.sum(np.hypot(*np.diff(np.vstack([c, c[:1]]), axis=0).T))
    gap = np.hypot(*(c[0] - approach[-1]))
    assert tr.state.distance_m == pytest.approx(5 + 10 * lap_m + 4 + gap, rel=0.01)


def test_reverse_crossing_does_not_count_and_out_of_track():
    circ = random_circuit(8)
    tr = MapAwarenessTracker("trackdrive")
    x0, y0, yaw = circ.start_pose
    tr.update(x0, y0, yaw)
    tr.set_cones(circ.orange, np.full(2, ConeColor.LARGE_ORANGE))
    g = tr.start_gate
    mid = 0.5 * (g.p1 + g.p2)
    f = g.forward
    tr.update(*(mid + 1.0 * f), yaw)  # over the line: lap 1 starts
    tr.update(*(mid - 1.0 * f), yaw + math.pi)  # reversing back over it does not count
    assert tr._crossings == 1
    tr.update(*(mid + 1.0 * f), yaw)
    assert tr._crossings == 2 and tr.state.laps_completed == 1
    tr.set_boundaries(circ.left, circ.right, True)
    left = np.array([-f[1], f[0]])
    assert not tr.update(*(mid - 1.0 * f + 1.0 * left), yaw).out_of_track  # 1 m left: inside
    assert tr.update(*(mid - 1.0 * f + 2.3 * left), yaw).out_of_track  # 0.8 m past blue
    assert tr.update(*(mid - 1.0 * f - 2.3 * left), yaw).out_of_track  # past yellow


@pytest.mark.parametrize("finish_mapped", [True, False])
def test_acceleration_finish(finish_mapped):
    lay = acceleration_layout()
    tr = MapAwarenessTracker("acceleration")
    tr.update(*lay.start_pose)
    big = lay.color == ConeColor.LARGE_ORANGE
    xy = lay.xy[big] if finish_mapped else lay.xy[big & (lay.xy[:, 0] < 10)]
    tr.set_cones(xy, np.full(len(xy), ConeColor.LARGE_ORANGE))
    xs = np.arange(-0.4, 100.0, 0.5)
    states = drive(tr, np.column_stack([xs, np.zeros_like(xs)]))
    at = {round(x, 1): s for x, s in zip(xs, states)}
    assert at[60.1][3] is False and at[66.1][3] is True  # near finish within 10 m
    assert at[74.6][2] is False and at[75.1][2] is True and at[75.1][0] == 1
    assert len(gates_from_cones(lay.xy, lay.color, lay.start_pose)) == 2


def skidpad_path(step=0.5):
    lay = skidpad_layout()
    rc, lc, r = lay.right_center, lay.left_center, 9.125
    pts = [(0.0, y) for y in np.arange(-18.0, 0.0, step)]
    a = np.arange(0, 4 * np.pi, step / r)
    pts += list(zip(rc[0] + r * np.cos(np.pi - a), r * np.sin(np.pi - a)))  # clockwise x2
    pts += list(zip(lc[0] + r * np.cos(a), r * np.sin(a)))  # counter-clockwise x2
    pts += [(0.0, y) for y in np.arange(0.0, 20.0, step)]
    return lay, np.array(pts)


def test_skidpad_circles_crossings_and_timed_laps():
    lay, pts = skidpad_path()
    tr = MapAwarenessTracker("skidpad")
    tr.set_skidpad(lay.right_center, lay.left_center)
    states = drive(tr, pts[:-1])
    circles = [s[5] for s in states]
    n_entry, n_circle = 36, len(np.arange(0, 4 * np.pi, 0.5 / 9.125))
    assert circles[n_entry - 2] == ""
    assert circles[n_entry + n_circle // 4] == "right"  # right, right
    assert circles[n_entry + n_circle + n_circle // 4] == "left"  # left, left
    assert circles[-1] == "exit" and states[-1][6] == 5 and states[-1][2]
    kinds = [s[1] for s in states]
    assert kinds[n_entry + 3 * n_circle // 4] == "timed"  # second right lap
    assert kinds[n_entry + n_circle // 4] == "recon"
    assert kinds[n_entry + n_circle + 3 * n_circle // 4] == "timed"  # second left lap
    assert not any(s[4] for s in states)
    tr2 = MapAwarenessTracker("skidpad")
    tr2.set_skidpad(lay.right_center, lay.left_center)
    drive(tr2, pts[: n_entry + 10])
    assert tr2.state.skidpad_circle == "right"
    assert tr2.update(9.125, 4.0, 0.0).out_of_track  # 4 m from the centre: inside the inner ring


def test_skidpad_crossings_follow_a_layout_that_moves_or_comes_late():
    """Vision may place the circles late or wrong on the entry lane: the crossings are those of
    the path driven against the circles as the latest layout has them, so the lap count never
    runs a circle out of step with where the car really crossed."""
    lay, pts = skidpad_path()
    rc, lc = np.asarray(lay.right_center), np.asarray(lay.left_center)
    n_entry = 36  # the entry lane's points: the central line is at y = 0
    short = np.array([0.0, -6.0])  # a first alignment 6 m short of the true line
    tr = MapAwarenessTracker("skidpad")
    tr.set_skidpad(rc + short, lc + short)
    drive(tr, pts[:n_entry - 8])  # to y = -4: past the misplaced line
    assert tr.state.central_crossings == 1
    tr.set_skidpad(rc, lc)  # the refined layout: the line is ahead of the car again
    assert tr.state.central_crossings == 0 and tr.state.skidpad_circle == ""
    states = drive(tr, pts[n_entry - 8:-1])
    assert states[-1][6] == 5 and states[-1][2]  # entry, right x2, left x2, exit: as on the road
    late = MapAwarenessTracker("skidpad")  # no layout until the car is on the right circle
    drive(late, pts[:n_entry + 10])
    assert late.state.central_crossings == 0
    late.set_skidpad(rc, lc)
    assert late.state.central_crossings == 1 and late.state.skidpad_circle == "right"


def test_node_emits_awareness_with_trace():
    circ = random_circuit(9)
    node = AwarenessNode("aw", {"path_mode": "autocross"})
    node.configure(NodeContext())
    x0, y0, yaw = circ.start_pose
    node.on_input("state", VehicleState(stamp=0.0, trace=(("gnss", 0.0),), x=x0, y=y0, yaw=yaw), 0)
    node.on_input("map", ConeMap(stamp=0.1, trace=(("camera", 0.1),), xy=circ.orange,
                                 color=np.full(2, ConeColor.LARGE_ORANGE)), 0.1)
    node.on_input("boundaries", TrackBoundaries(stamp=0.1, left=circ.left, right=circ.right,
                                                loop_closed=True), 0.1)
    c = circ.centerline[::4]
    for k, p in enumerate(np.vstack([c, c[:3]])):
        node.on_input("state", VehicleState(stamp=0.2 + k * 0.1, trace=(("gnss", 0.2 + k * 0.1),),
                                            x=p[0], y=p[1], yaw=yaw), 0.2 + k * 0.1)
    msgs = [m for _, m in node.drain()]
    assert all(isinstance(m, MapAwareness) for m in msgs)
    assert msgs[-1].laps_completed == 1 and msgs[-1].finish_reached  # autocross: one lap
    assert dict(msgs[-1].trace)["camera"] == pytest.approx(0.1)
    assert node.health()["gate_known"]


def _laps_along(tr, pts):
    """Feed the points as poses (heading along the path); the laps after each."""
    return [s[0] for s in drive(tr, pts)]


def test_laps_close_on_the_cars_own_track_without_orange_cones():
    """No orange cones (most real layouts): a start line is laid across the mapped lane where
    the car has driven ``lap_line_m``, and each later forward crossing after a loop counts a
    lap; the trackdrive finishes after 10, the autocross after one."""
    circ = random_circuit(7)
    c = circ.centerline[::4]  # 1 m steps, from the start
    n = len(c)
    tr = MapAwarenessTracker("trackdrive", lap_line_m=10.0)
    tr.set_boundaries(circ.left, circ.right, False)  # loop not yet closed by the mapper
    laps = _laps_along(tr, np.vstack([c] * 10 + [c[:15]]))
    assert tr.lap_mode == "loop" and tr.start_gate is None
    g = tr.lap_line
    d, along = g.p2 - g.p1, np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(c, axis=0).T))])
    k = [i for i, q in enumerate(c[:20]) if abs(d[0] * (q - g.p1)[1] - d[1] * (q - g.p1)[0]) < 1e-6]
    assert len(k) == 1 and 10.0 <= along[k[0]] < 11.5  # laid where the car had driven 10 m
    width = np.hypot(*(tr.lap_line.p1 - tr.lap_line.p2))
    assert 2.5 < width < 4.0  # across the 3 m lane, not beyond its cones
    first = laps.index(1)
    assert first in (n + k[0], n + k[0] + 1)  # at the line (laid through a pose), a loop on
    assert max(laps) == 10 and laps.index(10) == first + 9 * n
    assert tr.state.finish_reached
    ax = MapAwarenessTracker("autocross")
    ax.set_boundaries(circ.left, circ.right, True)
    states = drive(ax, np.vstack([c, c[:15]]))
    assert states[n + 8][0] == 0 and states[n + 13][0] == 1 and states[n + 13][2]
    near = [i for i, s in enumerate(states) if s[3]]
    assert near and n - 2 <= near[0] < n + 10  # within 10 m before the line


def test_laid_line_ignores_a_loop_too_short_and_crossings_before_it():
    """A figure that comes back over the laid line after less than ``min_lap_m`` (a car backing
    round a short detour) counts nothing; orange gates, when the car crosses one first, keep
    counting as before and no line is laid."""
    tr = MapAwarenessTracker("autocross", lap_line_m=10.0, min_lap_m=100.0)
    out = np.array([(x, 0.0) for x in np.arange(0.0, 20.0, 1.0)])
    th = np.linspace(-math.pi / 2, 1.5 * math.pi, 40)
    loop = np.column_stack([20 + 6 * np.cos(th), 6 + 6 * np.sin(th)])  # 38 m, back to (20, 0)
    back = np.array([(x, 0.0) for x in np.arange(20.0, 0.0, -1.0)])  # driving the other way
    laps = _laps_along(tr, np.vstack([out, loop, back, out[:12]]))
    assert tr.lap_line is not None and max(laps) == 0
    circ = random_circuit(3)
    c = circ.centerline[::4]
    g = MapAwarenessTracker("autocross")
    x0, y0, yaw = circ.start_pose
    g.update(x0, y0, yaw)
    g.set_cones(circ.orange, np.full(2, ConeColor.LARGE_ORANGE))
    approach = np.array([(x0 + k * math.cos(yaw), y0 + k * math.sin(yaw)) for k in range(6)])
    laps = _laps_along(g, np.vstack([approach, c, c[:5]]))
    assert g.lap_mode == "gate" and g.lap_line is None and laps[-1] == 1


def test_an_orange_gate_mapped_only_after_the_start_closes_the_first_lap():
    """The orange cones were missed at the start and are mapped on the way round: the first
    crossing of their gate, a loop after the start, closes lap 1 (it is not taken for the
    start)."""
    circ = random_circuit(5)
    c = circ.centerline[::4]
    x0, y0, yaw = circ.start_pose
    tr = MapAwarenessTracker("autocross", lap_line_m=200.0)  # no line laid before the gate
    tr.update(x0, y0, yaw)
    approach = np.array([(x0 + k * math.cos(yaw), y0 + k * math.sin(yaw)) for k in range(6)])
    drive(tr, np.vstack([approach, c[: len(c) // 2]]))
    tr.set_cones(circ.orange, np.full(2, ConeColor.LARGE_ORANGE))
    laps = _laps_along(tr, np.vstack([c[len(c) // 2:], c[:5]]))
    assert tr.lap_mode == "gate" and laps[-1] == 1 and tr.state.finish_reached
