"""Mission paths and the planner/controller nodes, closed loop on a kinematic bicycle."""

import dataclasses
import math

import numpy as np
import pytest

from fsactors.actors.base import NodeContext
from fsactors.actors.controller import ControllerNode
from fsactors.actors.planner import PlannerNode
from fsactors.messages import MapAwareness, Path, TrackBoundaries, VehicleState
from fsactors.planning.missions import (
    InspectionSequence,
    acceleration_path,
    driving_phase,
    skidpad_from_start,
    skidpad_path,
)

DT = 0.01


def _nodes(mission, **pp):
    planner = PlannerNode("planner", {"path_mode": mission, **pp})
    ctrl = ControllerNode("controller", {"path_mode": mission})
    for n in (planner, ctrl):
        n.configure(NodeContext(seed=3))
    return planner, ctrl


def _closed_loop(planner, ctrl, x, y, yaw, seconds, boundaries=None):
    """Kinematic bicycle (rear axle, 60 °/s steering rate) driven by the nodes."""
    v, steer, t, traj = 0.0, 0.0, 0.0, []
    for i in range(int(seconds / DT)):
        st = VehicleState(stamp=t, trace=(("gnss", t),), x=x, y=y, yaw=yaw, v=v)
        if i % 10 == 0:
            planner.on_input("state", st, t)
            if boundaries is not None:
                planner.on_input("boundaries", boundaries, t)
            planner.on_timer(t)
            for _, p in planner.drain():
                ctrl.on_input("path", p, t)
        ctrl.on_input("state", st, t)
        ctrl.on_timer(t)
        (_, cmd), = ctrl.drain()
        steer += float(np.clip(cmd.steer - steer, -math.radians(60) * DT, math.radians(60) * DT))
        v = max(0.0, v + cmd.accel * DT)
        yaw += v * math.tan(steer) / 1.53 * DT
        x, y = x + v * math.cos(yaw) * DT, y + v * math.sin(yaw) * DT
        t += DT
        traj.append((t, x, y, v))
    return np.array(traj)


def test_skidpad_sequence_geometry():
    cr, cl, d = skidpad_from_start((5.0, -2.0, math.radians(30)), entry_length=15.0)
    mp = skidpad_path(cr, cl, d, stop_after=12.0)
    c = 0.5 * (cr + cl)
    assert np.allclose(c, [5 + 15 * math.cos(math.radians(30)), -2 + 15 * math.sin(math.radians(30))])
    names = [n for n, _ in mp.sections]
    assert names == ["entry", "right_1", "right_2", "left_1", "left_2", "exit"]
    s = dict(mp.sections)
    circ = 2 * math.pi * 9.125
    assert s["right_1"] == pytest.approx(15.0)
    for a, b in (("right_1", "right_2"), ("right_2", "left_1"), ("left_1", "left_2"),
                 ("left_2", "exit")):
        assert s[b] - s[a] == pytest.approx(circ, rel=1e-4)
    arc = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(mp.xy, axis=0).T))))
    on_right = (arc > s["right_1"] + 0.1) & (arc < s["left_1"] - 0.1)
    on_left = (arc > s["left_1"] + 0.1) & (arc < s["exit"] - 0.1)
    assert np.allclose(np.hypot(*(mp.xy[on_right] - cr).T), 9.125, atol=1e-6)
    assert np.allclose(np.hypot(*(mp.xy[on_left] - cl).T), 9.125, atol=1e-6)
    assert np.all(mp.curvature[on_right] < 0) and np.all(mp.curvature[on_left] > 0)
    assert d[0] * (cr - c)[1] - d[1] * (cr - c)[0] < 0  # the right circle is on the right of the entry
    assert np.allclose(mp.xy[-1], c + 25.0 * d)  # exit along the entry direction
    assert mp.stop_s == pytest.approx(s["exit"] + 12.0)
    with pytest.raises(ValueError, match="apart"):
        skidpad_path(cr, cr + [1.0, 0.0], d)
    with pytest.raises(ValueError, match="right"):
        skidpad_path(cl, cr, d)


def test_skidpad_closed_loop_times():
    planner, ctrl = _nodes("skidpad")
    planner.activate(), ctrl.activate()
    traj = _closed_loop(planner, ctrl, 0.0, 0.0, math.pi / 2, 55.0)
    t, x, y = traj[:, 0], traj[:, 1], traj[:, 2]
    up = np.flatnonzero((y[:-1] < 15.0) & (y[1:] >= 15.0) & (np.abs(x[1:]) < 3.0))
    assert len(up) == 5  # entry, 2 right, 2 left, exit through the centre line
    timed = [t[up[2]] - t[up[1]], t[up[4]] - t[up[3]]]
    assert 6.0 < np.mean(timed) < 6.5  # lateral limit 1 g: 6.06 s ideal
    r_err = np.hypot(x[up[1]:up[2]] - 9.125, y[up[1]:up[2]] - 15.0) - 9.125
    assert np.abs(r_err).max() < 0.3
    assert traj[-1, 3] < 0.05  # stopped


def test_acceleration_stops_inside_zone():
    planner, ctrl = _nodes("acceleration", accel_length=75.0, accel_stop=125.0)
    planner.activate(), ctrl.activate()
    traj = _closed_loop(planner, ctrl, 0.0, 0.0, 0.0, 30.0)
    x_end, v_end = traj[-1, 1], traj[-1, 3]
    assert v_end < 0.05
    assert 110.0 < x_end < 140.0  # exit zone 75 + [35, 65] m: stopped near its middle
    assert np.abs(traj[:, 2]).max() < 0.05
    finish = np.argmax(traj[:, 1] >= 75.0)
    assert 6.5 < traj[finish, 0] < 8.5  # 75 m standing start at <= 4 m/s² (6.1 s ideal)
    with pytest.raises(ValueError):
        acceleration_path((0, 0), (1, 0), length=75.0, stop_s=60.0)


def test_inspection_sweep_within_limits_and_no_motion():
    seq = InspectionSequence(steer_max=0.3665, steer_rate_max=1.0472)
    ts = np.arange(0.0, seq.duration + 1.0, 0.01)
    cmds = np.array([seq.command(t)[:3] for t in ts])
    sweep = ts < seq.sweep_s
    steer = cmds[:, 0]
    assert np.abs(steer).max() <= 0.3665 and np.abs(steer).max() > 0.3
    assert np.abs(np.diff(steer)).max() / 0.01 <= 1.0472
    assert np.all(cmds[sweep, 1:] == 0.0)  # zero motion command during the sweep
    spin = (ts >= seq.sweep_s) & (ts < seq.sweep_s + seq.spin_s)
    assert np.all(cmds[spin, 2] <= 1.0) and np.all(cmds[spin, 0] == 0.0)
    assert seq.command(seq.duration + 0.5) == (0.0, 0.0, 0.0, True)
    # the controller node produces it without a path
    _, ctrl = _nodes("inspection")
    ctrl.activate()
    out = []
    for k in range(300):
        ctrl.on_timer(10.0 + k * 0.01)
        out += [m for _, m in ctrl.drain()]
    assert len(out) == 300 and max(abs(m.steer) for m in out) > 0.2
    assert all(m.accel == 0.0 and m.target_speed == 0.0 for m in out)


def test_driving_phase_per_mission():
    assert driving_phase("autocross", 0, False, False) .mode == "local"
    assert driving_phase("autocross", 1, True, True).stop
    assert driving_phase("trackdrive", 0, False, True).mode == "local"
    assert driving_phase("trackdrive", 1, False, True) == driving_phase("trackdrive", 9, False, True)
    assert driving_phase("trackdrive", 1, False, True).mode == "global"
    assert not driving_phase("trackdrive", 9, False, True).stop
    assert driving_phase("trackdrive", 10, True, True).stop
    with pytest.raises(ValueError):
        driving_phase("drag_race", 0, False, False)


def test_nodes_contract_and_bad_input():
    planner, ctrl = _nodes("trackdrive")
    assert not PlannerNode.autostart and not ControllerNode.autostart
    assert ControllerNode.period_s(ctrl.params) == pytest.approx(0.01)
    assert PlannerNode.period_s(planner.params) == pytest.approx(0.1)
    # inactive: nothing
    planner.on_timer(0.0)
    assert planner.drain() == []
    planner.activate()
    xs = np.arange(0.0, 40.0, 4.0)
    tb = TrackBoundaries(stamp=1.0, trace=(("camera", 0.9),),
                         left=np.column_stack([xs, np.full(len(xs), 1.5)]),
                         right=np.column_stack([xs, np.full(len(xs), -1.5)]))
    planner.on_input("state", VehicleState(stamp=1.0, trace=(("gnss", 0.95),), x=2.0, v=3.0),
                     1.0)
    planner.on_input("state", VehicleState(stamp=1.0, x=float("nan")), 1.0)  # rejected
    planner.on_input("boundaries", tb, 1.0)
    planner.on_input("awareness", MapAwareness(stamp=1.0), 1.0)
    planner.on_timer(1.05)
    (port, path), = planner.drain()
    assert port == "path" and path.mode == "local" and path.stamp == 1.05
    assert path.trace == (("camera", 0.9), ("gnss", 0.95))
    assert np.allclose(path.xy[0], [2.0, 0.0]) and np.abs(path.xy[:, 1]).max() < 0.05
    # the line's end is its sensing horizon: there the speed of the rules' tightest corner
    assert path.speed[-1] == pytest.approx(math.sqrt(planner.params.a_lat_max * 3.0))
    assert path.speed.max() > 5.0 and path.preview_speed[-1] > path.speed[-1]
    # a receding horizon runs ahead of the car (the controller previews no faster than the
    # bound where the car is)
    assert path.speed[0] > 5.0
    assert planner.health()["rejected_inputs"] == 1
    ctrl.activate()
    ctrl.on_timer(2.0)  # no state, no path: a stop command
    (_, cmd), = ctrl.drain()
    assert cmd.target_speed == 0.0 and cmd.steer == 0.0
    ctrl.on_input("path", Path(stamp=2.0, xy=np.array([[0.0, 0.0], [np.nan, 1.0]]),
                               speed=np.zeros(2)), 2.0)
    ctrl.on_input("state", VehicleState(stamp=2.0, x=2.0, y=0.3, v=3.0), 2.0)
    ctrl.on_input("path", path, 2.0)
    ctrl.on_timer(2.01)
    (_, cmd), = ctrl.drain()
    assert ctrl.health()["rejected_inputs"] == 1
    assert cmd.steer < 0 and cmd.accel > 0  # car left of the line: steer right, speed up


def test_acceleration_follows_the_mapped_lane_not_the_start_heading():
    """The car stands 2° off the lane axis and 0.3 m off its centre: the path is the lane fitted
    to the mapped cones (refitted as they arrive), so the car ends on the lane's midline."""
    a = math.radians(2.0)
    u, n = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    s = np.arange(0.0, 75.0, 5.0)
    lane = lambda side: (s[:, None] * u + side * 1.75 * n)  # noqa: E731
    planner, ctrl = _nodes("acceleration", accel_length=75.0, accel_stop=125.0)
    planner.activate(), ctrl.activate()
    start = 0.3 * n
    tb = TrackBoundaries(stamp=0.0, left=lane(1.0), right=lane(-1.0))
    traj = _closed_loop(planner, ctrl, start[0], start[1], 0.0, 30.0, boundaries=tb)
    rel = traj[:, 1:3]
    lateral = rel @ n
    along = rel @ u
    assert traj[-1, 3] < 0.05 and 110.0 < along[-1] < 140.0
    assert abs(lateral[along > 20.0]).max() < 0.1  # on the midline, not 2° off it
    # without a lane fit (no cones) the start heading is the lane: ~0.07 * 120 m = 4 m off
    assert abs(float(np.tan(a)) * 120.0) > 4.0


def test_discovery_start_drives_straight_until_the_cones_give_a_line():
    """Autocross before the car moves: only the orange start cones are mapped (one per side),
    no line yet: a straight, slow path along the start heading that ends at rest; once the car
    is past it (still no line) there is no path."""
    planner, _ = _nodes("autocross", start_straight_m=8.0, start_speed=3.0)
    planner.activate()
    tb = TrackBoundaries(stamp=0.0, left=np.array([[5.5, 1.7]]), right=np.array([[5.5, -1.7]]))
    planner.on_input("state", VehicleState(stamp=0.0, x=0.0, y=0.0, yaw=0.0), 0.0)
    planner.on_input("boundaries", tb, 0.0)
    planner.on_timer(0.0)
    (_, path), = planner.drain()
    assert np.allclose(path.xy[:, 1], 0.0) and path.xy[-1, 0] == pytest.approx(8.0)
    assert path.speed.max() <= 3.0 + 1e-9 and path.speed[-1] == 0.0
    planner.on_input("state", VehicleState(stamp=1.0, x=5.0, y=0.0, yaw=0.0, v=2.0), 1.0)
    planner.on_timer(1.0)
    (_, path), = planner.drain()
    assert path.xy[0, 0] == pytest.approx(5.0) and path.xy[-1, 0] == pytest.approx(8.0)
    planner.on_input("state", VehicleState(stamp=2.0, x=7.8, y=0.0, yaw=0.0, v=0.5), 2.0)
    planner.on_timer(2.0)
    assert planner.drain() == [] and planner.health()["no_path"] == 1


def test_discovery_end_speed_is_the_rules_corner_speed_or_a_stop():
    xs = np.arange(0.0, 40.0, 4.0)
    tb = TrackBoundaries(stamp=0.0, left=np.column_stack([xs, np.full(len(xs), 1.5)]),
                         right=np.column_stack([xs, np.full(len(xs), -1.5)]))
    for params, end in (({}, math.sqrt(9.81 * 3.0)), ({"min_corner_radius": 5.0}, math.sqrt(9.81 * 5)),
                        ({"local_end_speed": 0.0}, 0.0)):
        planner, _ = _nodes("autocross", a_lat_max=9.81, **params)
        planner.activate()
        planner.on_input("state", VehicleState(stamp=0.0, x=1.0), 0.0)
        planner.on_input("boundaries", tb, 0.0)
        planner.on_timer(0.0)
        (_, path), = planner.drain()
        assert path.speed[-1] == pytest.approx(end), params
        assert (path.speed <= path.preview_speed + 1e-9).all()


def _straight(x_end, step=4.0):
    """Left and right cones of a 3 m wide straight along +x from 0 to ``x_end`` (m)."""
    xs = np.arange(0.0, x_end + 1e-9, step)
    return np.column_stack([xs, np.full(len(xs), 1.5)]), np.column_stack([xs, np.full(len(xs), -1.5)])


def test_discovery_end_speed_rises_where_far_looks_show_the_track_going_on():
    """Mapped cones to 8 m, far looks to 16 m: the line still ends at the mapped cones, but its
    end speed is what the far looks' line allows there (slowing to the corner speed at ITS
    end), not the corner speed. A far-look line that strays across the track, or is stale, or
    comes after loop closure, changes nothing."""
    v_corner = math.sqrt(9.81 * 3.0)
    near = TrackBoundaries(stamp=1.0, left=_straight(8.0)[0], right=_straight(8.0)[1])

    def end_speed(far=None, **bnd):
        planner, _ = _nodes("autocross", a_lat_max=9.81, a_brake=6.0)
        planner.activate()
        planner.on_input("state", VehicleState(stamp=1.0, x=0.5), 1.0)
        planner.on_input("boundaries", dataclasses.replace(near, **bnd), 1.0)
        if far is not None:
            planner.on_input("far_boundaries", far, 1.0)
        planner.on_timer(1.0)
        (_, path), = planner.drain()
        return path, planner.health()

    path, health = end_speed()
    assert path.speed[-1] == pytest.approx(v_corner) and health["far_used"] == 0
    far = TrackBoundaries(stamp=1.0, left=_straight(16.0)[0], right=_straight(16.0)[1])
    with_far, health = end_speed(far)
    assert np.allclose(with_far.xy, path.xy)  # the geometry is the mapped cones'
    extra = 16.0 - path.xy[-1, 0]  # about where the far looks' line ends past this one
    assert v_corner + 1.0 < with_far.speed[-1] <= math.sqrt(v_corner**2 + 2 * 6.0 * extra) + 0.1
    assert health["far_used"] == 1
    a = math.radians(25.0)  # far looks turned 25 deg about the car: 3 m off at the line's end
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    turned = [(b - (0.5, 0.0)) @ rot.T + (0.5, 0.0) for b in _straight(16.0)]
    strayed, health = end_speed(TrackBoundaries(stamp=1.0, left=turned[0], right=turned[1]))
    assert strayed.speed[-1] == pytest.approx(v_corner) and health["far_rejected"] == 1
    stale, _ = end_speed(dataclasses.replace(far, stamp=0.2))
    closed, _ = end_speed(far, loop_closed=True)
    # (closed: the far looks are not used; the wrapped line may end slower than the corner
    # speed, as fast as the drive envelope gets the car there)
    assert stale.speed[-1] == pytest.approx(v_corner) and closed.speed[-1] <= v_corner + 1e-9


def test_preview_does_not_brake_for_a_receding_horizon():
    """On a local line the speed ramps down to the horizon; a car on that ramp is not asked to
    brake along it (the horizon moves on with the car), only held to it. The same path without
    ``preview_speed`` (a real stop ahead) brakes at the ramp's deceleration."""
    s = np.arange(0.0, 20.01, 0.5)
    xy = np.column_stack([s, np.zeros_like(s)])
    ramp = np.sqrt(2 * 6.0 * (20.0 - s))
    horizon = Path(stamp=0.0, xy=xy, speed=ramp, curvature=np.zeros_like(s),
                   preview_speed=np.full_like(s, 15.0))
    stop = Path(stamp=0.0, xy=xy, speed=ramp, curvature=np.zeros_like(s))
    accel = {}
    for name, path in (("horizon", horizon), ("stop", stop)):
        _, ctrl = _nodes("autocross")
        ctrl.activate()
        ctrl.on_input("path", path, 0.0)
        ctrl.on_input("state", VehicleState(stamp=0.0, x=5.0, v=float(np.sqrt(2 * 6.0 * 15.0))),
                      0.0)
        ctrl.on_timer(0.0)
        (_, cmd), = ctrl.drain()
        accel[name] = cmd.accel
    assert abs(accel["horizon"]) < 0.2 and accel["stop"] < -5.0
    # a preview of the wrong length is rejected with the path
    _, ctrl = _nodes("autocross")
    ctrl.on_input("path", Path(stamp=0.0, xy=xy, speed=ramp, preview_speed=np.ones(3)), 0.0)
    assert ctrl.health()["rejected_inputs"] == 1


def test_final_stop_on_the_global_line_brakes_within_reach_and_ends_away_from_the_car():
    """After the last lap the closed line is unrolled from just behind the car: its two ends
    never meet at the car (a controller would flip between them), and a car at 15 m/s is
    brought to rest within ``stop_within_m`` (harder than ``stop_decel`` if need be)."""
    th = np.linspace(0.0, 2 * np.pi, 60, endpoint=False)
    left = np.column_stack([28.5 * np.cos(th), 28.5 * np.sin(th)])  # counter-clockwise
    right = np.column_stack([31.5 * np.cos(th), 31.5 * np.sin(th)])
    planner, _ = _nodes("trackdrive", v_max=15.0, total_laps=2)
    planner.activate()
    car = VehicleState(stamp=0.0, x=30.0, y=0.0, yaw=math.pi / 2, v=15.0)
    planner.on_input("state", car, 0.0)
    planner.on_input("boundaries", TrackBoundaries(stamp=0.0, left=left, right=right,
                                                   loop_closed=True), 0.0)
    planner.on_input("awareness", MapAwareness(stamp=0.0, laps_completed=2), 0.0)
    planner.on_timer(0.0)
    (_, path), = planner.drain()
    assert not path.closed
    d = np.hypot(*(path.xy - [car.x, car.y]).T)
    assert d[0] < 3.0 and d[-1] > 5.0 and (path.xy[0] - [car.x, car.y])[1] < 0  # starts behind
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path.xy, axis=0).T))])
    k = int(np.argmin(d))
    s_rest = s[np.flatnonzero(path.speed == 0.0)[0]] - s[k]
    assert 15.0**2 / (2 * 6.0) <= s_rest <= planner.params.stop_within_m + 1.5
