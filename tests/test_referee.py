"""Referee: laps on scripted drives (skidpad, acceleration, generated circuit), cones hit once,
off-course, DNF and the stop zone. The car is the simulator's bicycle model following the track's
centre line with pure pursuit; all timing is on the simulated clock."""

import math
from pathlib import Path

import numpy as np
import pytest

from fsactors.sim.referee import Referee
from fsactors.sim.track_formats import load_track
from fsactors.sim.tracks import acceleration, arc_length, generate, skidpad, transform
from fsactors.sim.vehicle import BicycleModel
from fsactors.vehicle import VehicleParams

P = VehicleParams()
DT = 0.02


def drive(track, line, v_ref, stop_s, t_max=200.0, look=4.0, laps=None, mission=None, offset=0.0):
    """Follow ``line`` (shifted ``offset`` m to the left) at ``v_ref`` m/s, brake to stop at arc
    length ``stop_s`` along it; returns (referee, trajectory (N,3) x, y, v)."""
    if offset:
        d = np.gradient(line, axis=0)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        line = line + offset * np.c_[-d[:, 1], d[:, 0]]
    s_line = arc_length(line)
    car = BicycleModel(P)
    car.reset(*track.start_pose)
    ref = Referee(track, mission, laps=laps)
    k, t, traj = 0, 0.0, []
    rpm = v_ref / (2 * math.pi * P.wheel_radius) * 60 * P.motor_ratio
    while t < t_max and not (ref.finished or ref.dnf_reason):
        s = car.state
        w = line[k:k + 12]  # progress only forward (the skidpad line overlaps itself)
        k += int(np.argmin(np.linalg.norm(w - [s.x, s.y], axis=1)))
        j = min(int(np.searchsorted(s_line, s_line[k] + look)), len(line) - 1)
        tx, ty = line[j]
        alpha = math.atan2(ty - s.y, tx - s.x) - s.yaw
        steer = math.atan2(2 * P.wheelbase * math.sin(alpha), max(math.hypot(tx - s.x, ty - s.y), 0.5))
        to_go = stop_s - s_line[k]
        if to_go <= s.v**2 / (2 * 4.0) + 0.2:
            car.step(DT, 0.0, 0.0, 0.0, 60.0, steer, False)  # 4.8 m/s²
        else:
            car.step(DT, 0.0, 195.0, rpm, 0.0, steer, False)
        t += DT
        ref.update(t, s.x, s.y, s.yaw, s.v)
        traj.append((s.x, s.y, s.v))
    return ref, np.array(traj)


def test_skidpad_four_laps_in_order_and_stop_in_zone():
    tr = transform(skidpad(), 40.0, -12.0, 0.8)  # not at the origin, not along +x
    line = tr.centerline
    stop_s = arc_length(line)[-1] - 6.0
    ref, traj = drive(tr, line, 5.0, stop_s)
    s = ref.summary()
    assert s["finished"], s
    assert [lap["circle"] for lap in s["laps"]] == ["right", "right", "left", "left"]
    assert [lap["timed"] for lap in s["laps"]] == [False, True, False, True]
    # the run time is the mean of the timed right and left laps (FS rules D 4.2.2)
    assert s["timed_s"] == pytest.approx((s["laps"][1]["time_s"] + s["laps"][3]["time_s"]) / 2)
    assert s["laps"][3]["end_s"] == pytest.approx(ref.status().lap_ends[3])
    # each lap is one circle of radius ~9.125 m at ~5 m/s: 57.3 m / 5 m/s ≈ 11.5 s
    for lap in s["laps"][1:]:
        assert lap["time_s"] == pytest.approx(2 * math.pi * 9.125 / 5.0, rel=0.04)
    assert s["cones_hit"] == 0 and s["off_course"] == 0 and not s["dnf"]
    assert s["stopped_in_zone"] and s["penalties_s"] == 0.0
    st = ref.status()
    assert st.finished and st.stopped and len(st.laps) == 4 and st.distance_m > 4 * 55


def test_skidpad_wrong_circle_is_dnf():
    tr = skidpad()
    # drive the left circle first: entry, then the left loop
    n_entry = int(np.argmin(np.linalg.norm(tr.centerline - [0.0, 0.0], axis=1)))
    loop = tr.centerline[n_entry:]
    n_loop = int(round(2 * math.pi * 9.125 / 0.5))  # centre-line points per circle
    left_loop = loop[2 * n_loop:3 * n_loop]
    line = np.vstack([tr.centerline[:n_entry], left_loop, left_loop])
    ref, _ = drive(tr, line, 5.0, arc_length(line)[-1])
    assert ref.summary()["dnf"]
    assert "lap 1 on the left circle" in ref.dnf_reason


def test_acceleration_run_time_and_stop_zone():
    tr = acceleration()
    stop_s = arc_length(tr.centerline)[-1] - 40.0
    ref, traj = drive(tr, tr.centerline, 14.0, stop_s, look=6.0)
    s = ref.summary()
    assert s["finished"] and s["stopped_in_zone"], s
    assert len(s["laps"]) == 1
    # start to finish from a standing start: v(t) from the model, time where x crosses 0 and 75
    x = traj[:, 0] + 0.5 * P.wheelbase
    t = (np.arange(len(traj)) + 1) * DT
    expected = np.interp(75.0, x, t) - np.interp(0.0, x, t)
    assert s["laps"][0]["time_s"] == pytest.approx(expected, abs=0.03)
    assert 5.5 < s["laps"][0]["time_s"] < 8.0


def test_circuit_laps_counted_and_timed():
    tr = transform(generate(7), -300.0, 120.0, -2.0)
    back = int(round(6.0 / 0.5))
    line = np.vstack([tr.centerline[-back:], tr.centerline, tr.centerline, tr.centerline[:60]])
    lap_len = arc_length(tr.centerline, closed=True)[-1]
    stop_s = back * 0.5 + 2 * lap_len + 15.0
    ref, traj = drive(tr, line, 8.0, stop_s, laps=2, mission="trackdrive", t_max=150)
    s = ref.summary()
    assert s["finished"] and not s["dnf"], s
    assert [lap["index"] for lap in s["laps"]] == [0, 1]
    # a flying lap at ~8 m/s (the model's speed limit) on a lap of known length
    assert s["laps"][1]["time_s"] == pytest.approx(lap_len / 8.0, rel=0.05)
    assert s["cones_hit"] == 0 and s["off_course"] == 0


def test_driving_through_a_cone_counts_it_once_and_penalises():
    tr = acceleration()
    # drive 1.4 m left of the centre line: the body (half-width 0.7) sweeps over the blue cones
    # at y = +1.75 (every 5 m from x = 5 to 70) but stays within the off-course tolerance
    stop_s = arc_length(tr.centerline)[-1] - 40.0
    ref, _ = drive(tr, tr.centerline, 10.0, stop_s, look=6.0, offset=1.4)
    s = ref.summary()
    blue = np.flatnonzero((tr.cones_color == 0) & (tr.cones_xy[:, 0] > 8.0) & (tr.cones_xy[:, 0] < 71.0))
    assert len(blue) == 13  # x = 10..70 (the car is still moving over at x = 5)
    assert set(blue) <= set(s["cones_hit_idx"])
    assert s["off_course"] == 0
    assert s["cones_hit"] == len(set(s["cones_hit_idx"]))
    assert s["penalties_s"] == pytest.approx(2.0 * s["cones_hit"] + 10.0 * s["off_course"])
    # the status message (what the run report reads) says where they stood
    assert np.allclose(ref.status().hit_xy, tr.cones_xy[s["cones_hit_idx"]])


def test_single_cone_hit_counted_once_while_in_contact():
    tr = acceleration()
    ref = Referee(tr)
    cone = tr.cones_xy[0]  # blue at (5, 1.75)
    # park the body on the cone for 50 updates, then move away
    yaw = 0.0
    for i in range(50):
        ref.update(0.01 * i, cone[0] - 0.5 * P.wheelbase, cone[1] - 0.3, yaw, 0.0)
    assert ref.cones_hit == 1
    assert ref.summary()["cones_hit_idx"] == [0]
    # a cone 0.7 + 0.11 + 0.05 m to the side is clear
    ref2 = Referee(tr)
    ref2.update(0.0, cone[0] - 0.5 * P.wheelbase, cone[1] - 0.86, yaw, 0.0)
    assert ref2.cones_hit == 0


def test_off_course_flagged_per_excursion_and_dnf_when_gone():
    tr = generate(3)
    ref = Referee(tr)
    c = tr.centerline
    d = np.gradient(c, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    nrm = np.c_[-d[:, 1], d[:, 0]]
    w = tr.meta["width_m"]
    t = 0.0
    for i in range(40, 140):  # along the line, with two excursions to the left
        lat = w / 2 + 1.2 if (60 <= i < 70 or 100 <= i < 110) else 0.0
        p = c[i] + lat * nrm[i]
        yaw = math.atan2(d[i, 1], d[i, 0])
        t += 0.05
        ref.update(t, p[0] - 0.765 * d[i, 0], p[1] - 0.765 * d[i, 1], yaw, 10.0)
    assert ref.off_course == 2
    assert not ref.dnf_reason
    assert ref.summary()["penalties_s"] == pytest.approx(20.0 + 2.0 * ref.cones_hit)
    # then 20 m away: DNF, left the track
    p = c[140] + 20.0 * nrm[140]
    ref.update(t + 0.05, p[0], p[1], 0.0, 5.0)
    assert ref.status().dnf and ref.dnf_reason == "left the track"


def test_timeout_is_dnf_and_bad_input_rejected():
    tr = skidpad()
    ref = Referee(tr, timeout_s=10.0)
    x, y, yaw = tr.start_pose
    ref.update(0.0, x, y, yaw, 0.0)
    ref.update(10.5, x, y, yaw, 0.0)
    assert ref.status().dnf and "timeout" in ref.dnf_reason
    with pytest.raises(ValueError):
        Referee(tr).update(0.0, float("nan"), 0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        Referee(tr, "rallycross")
    r = Referee(tr)
    r.update(1.0, x, y, yaw, 0.0)
    with pytest.raises(ValueError):
        r.update(0.5, x, y, yaw, 0.0)


def test_crossing_backwards_does_not_count():
    tr = generate(5)
    ref = Referee(tr, laps=1)
    (p1, p2) = tr.gates[0]
    mid = (p1 + p2) / 2
    fwd = np.array([-(p2 - p1)[1], (p2 - p1)[0]])
    fwd /= np.linalg.norm(fwd)
    yaw = math.atan2(fwd[1], fwd[0])
    rear = -0.5 * P.wheelbase * fwd
    # drive backwards across the line (car pointing forward, moving back): no lap start
    for i, s in enumerate(np.linspace(2.0, -2.0, 9)):
        q = mid + s * fwd + rear
        ref.update(0.1 * i, q[0], q[1], yaw, 1.0)
    assert ref._crossings == []
    # forwards: crossing at s = 0 interpolated between updates at s = -0.25 and s = +0.25
    ref2 = Referee(tr, laps=1)
    for i, s in enumerate(np.arange(-2.0, 2.01, 0.5)):
        q = mid + s * fwd + rear
        ref2.update(0.1 * i, q[0], q[1], yaw, 5.0)
    assert ref2._crossings == [pytest.approx(0.4)]


def test_plot_run_writes_a_png(tmp_path):
    import matplotlib.image as mpimg

    from fsactors.sim.plot import plot_run

    tr = skidpad()
    traj = np.c_[tr.centerline, np.linspace(0, 5, len(tr.centerline))]
    out = plot_run(tr, tr.centerline, traj[:, :2], traj[:, 2], tmp_path / "run.png")
    img = mpimg.imread(out)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 300
    assert img[..., :3].std() > 0.05  # not a blank canvas


# --- layouts as other simulators ship them; the footprint; penalties with place and time ------

DATA = Path(__file__).parent / "data" / "tracks"


def test_fssim_circuit_lap_is_timed_on_its_timekeeping_line():
    """FSSIM's circuit closed by a repeated cone (the referee timed no lap when the loader ran
    it backwards): one lap from the start 8 m behind the line, timed at the line, then a stop."""
    tr = load_track(DATA / "fssim_circuit.yaml", "autocross")
    back = int(round(8.5 / 0.5))
    line = np.vstack([tr.centerline[-back:], tr.centerline, tr.centerline[:80]])
    lap_len = arc_length(tr.centerline, closed=True)[-1]
    ref, _ = drive(tr, line, 8.0, back * 0.5 + lap_len + 20.0, t_max=150, mission="autocross")
    s = ref.summary()
    assert s["finished"] and len(s["laps"]) == 1, s
    assert s["laps"][0]["time_s"] == pytest.approx(lap_len / 8.0, rel=0.05)
    assert s["cones_hit"] == 0 and s["off_course"] == 0 and s["penalties"] == []


@pytest.mark.parametrize("name", ["pacsim_acceleration.yaml", "fssim_acceleration.yaml"])
def test_acceleration_file_run_is_timed_between_its_gates(name):
    """PacSim's acceleration file (start 1.98 m before the first of two gates; the referee timed
    nothing when the loader ran its lane backwards) and FSSIM's (turned 5 deg off the lane): the
    run is timed from gate to gate and the car stops in the braking zone (PacSim's ends at 150
    m)."""
    tr = load_track(DATA / name, "acceleration")
    ref, traj = drive(tr, tr.centerline, 14.0, 120.0, look=6.0)
    s = ref.summary()
    assert s["finished"] and s["stopped_in_zone"] and len(s["laps"]) == 1, s
    x = traj[:, 0] + 0.5 * P.wheelbase
    t = (np.arange(len(traj)) + 1) * DT
    assert s["laps"][0]["time_s"] == pytest.approx(np.interp(75.0, x, t) - np.interp(0.0, x, t), abs=0.03)
    assert s["cones_hit"] == 0 and s["off_course"] == 0
    assert max(ref._line_pt, key=lambda p: abs(p[1]))[1] == pytest.approx(0.0, abs=1e-9)  # the lane's middle


@pytest.mark.parametrize("name", ["pacsim_skidpad.yaml", "fssim_skidpad.yaml"])
def test_skidpad_file_four_laps_on_the_fitted_layout(name):
    """PacSim's skidpad (start 16.68 m before the centre, turned and shifted) and FSSIM's (its
    colours the other way round): driven along the layout placed from its cones, four laps in
    order, no cone, no excursion, stopped in the zone (the referee's cross-track error grew from
    the first metre, and the run ended in a DNF, when the layout was placed by the start pose)."""
    tr = load_track(DATA / name, "skidpad")
    line = tr.centerline
    ref, _ = drive(tr, line, 5.0, arc_length(line)[-1] - 7.0)
    s = ref.summary()
    assert s["finished"] and s["stopped_in_zone"], s
    assert [lap["circle"] for lap in s["laps"]] == ["right", "right", "left", "left"]
    assert s["cones_hit"] == 0 and s["off_course"] == 0 and not s["dnf"]


def _side_pose(lateral: float) -> tuple[float, float]:
    """base_link (x, y) of a car heading +x whose wheelbase midpoint is ``lateral`` m left of the
    acceleration lane's centre at x = 32.5 (between two cones)."""
    return 32.5 - 0.5 * P.wheelbase, lateral


def test_off_course_only_when_all_four_wheels_are_outside_the_lane():
    """The lane edge is 1.75 m left of the centre line: with the body centre 2.3 m out the
    right-hand wheels (0.6 m to its right) are still inside; at 2.45 m all four are out, which
    is one excursion, listed where the car was."""
    tr = acceleration()
    for lateral, off in ((2.3, 0), (2.45, 1)):
        ref = Referee(tr)
        x, y = _side_pose(lateral)
        ref.update(0.0, x, y, 0.0, 3.0)
        ref.update(0.1, x + 0.3, y, 0.0, 3.0)
        assert ref.off_course == off, lateral
        assert [k for k, *_ in ref.penalties] == ["off_course"] * off
    assert ref.penalties[0][1:] == pytest.approx((0.0, 32.5, 2.45))
    # a car with a wider track keeps its inner wheels in the lane where the default one is out
    wide = Referee(tr, vehicle=VehicleParams(track=2.0))
    wide.update(0.0, *_side_pose(2.7), 0.0, 3.0)
    narrow = Referee(tr)
    narrow.update(0.0, *_side_pose(2.7), 0.0, 3.0)
    assert wide.off_course == 0 and narrow.off_course == 1


def test_cone_hit_is_judged_on_the_vehicle_footprint():
    """A cone 1.3 m ahead of the body centre: inside a 3 m long footprint (+ the cone's radius),
    clear of the 2 m default one; the hit is listed with its time and the cone's position."""
    tr = acceleration()
    cone = tr.cones_xy[0]  # blue at (5, 1.75)
    x = cone[0] - 1.3 - 0.5 * P.wheelbase
    long_car, default = Referee(tr, vehicle=VehicleParams(length=3.0)), Referee(tr)
    for r in (long_car, default):
        r.update(0.5, x, cone[1], 0.0, 0.0)
    assert long_car.cones_hit == 1 and default.cones_hit == 0
    assert long_car.penalties == [("cone", 0.5, 5.0, pytest.approx(1.75))]
    assert long_car.summary()["penalties"] == [{"kind": "cone", "t": 0.5, "x": 5.0, "y": 1.75}]
    assert long_car.status().penalties == (("cone", 0.5, 5.0, 1.75),)


def test_penalties_do_not_change_finished():
    """Penalties are carried beside the result: a run through the cones still finishes."""
    tr = acceleration()
    ref, _ = drive(tr, tr.centerline, 10.0, arc_length(tr.centerline)[-1] - 40.0, look=6.0, offset=1.4)
    s = ref.summary()
    assert s["finished"] and s["cones_hit"] > 10
    assert [p["kind"] for p in s["penalties"]] == ["cone"] * s["cones_hit"]
    times = [p["t"] for p in s["penalties"]]
    assert times == sorted(times) and all(p["y"] == pytest.approx(1.75) for p in s["penalties"])


SHARED_TRACKS = Path(__file__).resolve().parents[2] / "shared" / "tracks"


@pytest.mark.skipif(not SHARED_TRACKS.is_dir(), reason="no development-set layouts here")
def test_development_set_laps_are_timed_on_their_timekeeping_lines():
    """Each real layout (PacSim format) driven once round its centre line from the start pose:
    the referee times the one lap at the file's timekeeping line (the lap length over the
    speed), and the car never has all four wheels out of the lane."""
    for f in sorted(SHARED_TRACKS.glob("*.yaml")):
        tr = load_track(f, "autocross")
        sx, sy, _ = tr.start_pose
        i0 = int(np.argmin(np.linalg.norm(tr.centerline - [sx, sy], axis=1)))
        line = np.vstack([[sx, sy], tr.centerline[i0:], tr.centerline, tr.centerline[:80]])
        lap = arc_length(tr.centerline, closed=True)[-1]
        to_line = arc_length(line[:len(tr.centerline) - i0 + 1])[-1]
        ref, _ = drive(tr, line, 6.0, to_line + lap + 20.0, t_max=200, mission="autocross", look=3.0)
        s = ref.summary()
        assert s["finished"] and len(s["laps"]) == 1, (f.name, s)
        assert s["laps"][0]["time_s"] == pytest.approx(lap / 6.0, rel=0.02), f.name
        assert s["off_course"] == 0, f.name
