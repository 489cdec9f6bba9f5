"""Speed profile: limits hold on every waypoint; closed loops, stops and the lap-time integral."""

import numpy as np
import pytest

from fsactors.planning.geometry import curvature, resample
from fsactors.planning.speed_profile import (
    DriveLimit,
    SpeedLimits,
    lap_time,
    oracle_lap_time,
    planning_curvature,
    speed_profile,
)
from fsactors.vehicle import VehicleParams

LIM = SpeedLimits(v_max=20.0, a_lat_max=8.0, a_accel=4.0, a_brake=6.0)


def _wiggle(n=800, closed=False):
    s = np.linspace(0, 2 * np.pi, n, endpoint=not closed)
    if closed:
        r = 30 + 6 * np.cos(3 * s)
        return resample(np.column_stack([r * np.cos(s), r * np.sin(s)]), 0.5, closed=True)
    return resample(np.column_stack([40 * s, 8 * np.sin(3 * s)]), 0.5)


@pytest.mark.parametrize("closed", [False, True])
def test_limits_hold_everywhere(closed):
    xy = _wiggle(closed=closed)
    prof = speed_profile(xy, LIM, closed=closed)
    v, k, s = prof.speed, curvature(xy, closed), prof.s
    assert v.max() <= LIM.v_max + 1e-9
    assert np.all(v**2 * np.abs(k) <= LIM.a_lat_max * (1 + 1e-9))
    # steering rate over the profile's window
    delta = np.arctan(LIM.wheelbase * k)
    h = LIM.rate_window / 2
    inner = (s > h) & (s < s[-1] - h)
    rate = np.abs(np.interp(s + h, s, delta) - np.interp(s - h, s, delta)) / (2 * h)
    assert np.all(v[inner] * rate[inner] <= LIM.steer_rate_max * (1 + 1e-6))
    acc = np.diff(v**2) / (2 * np.diff(s))
    assert acc.max() <= LIM.a_accel + 1e-6 and acc.min() >= -LIM.a_brake - 1e-6
    assert v.min() > 3.0  # it is a drivable profile, not all zeros
    if closed:  # the wrap is consistent too
        ds = np.hypot(*(xy[0] - xy[-1]))
        a_wrap = (v[0] ** 2 - v[-1] ** 2) / (2 * ds)
        assert -LIM.a_brake - 1e-6 <= a_wrap <= LIM.a_accel + 1e-6


def test_stop_and_standing_start_match_kinematics():
    xy = resample(np.array([[0.0, 0.0], [200.0, 0.0]]), 0.5)
    prof = speed_profile(xy, LIM, v_start=0.0, stop_s=150.0)
    assert prof.speed[0] == 0.0 and np.all(prof.speed[prof.s >= 150.0] == 0.0)
    # peak speed: v_max reached after 50 m (20²/8), braking takes 33.3 m (20²/12)
    assert prof.speed.max() == pytest.approx(20.0)
    assert np.interp(100.0, prof.s, prof.speed) == pytest.approx(20.0)
    assert np.interp(140.0, prof.s, prof.speed) == pytest.approx(np.sqrt(2 * 6 * 10), rel=1e-3)
    # standing start to a stop at 150 m: 5 s up (50 m), 66.7 m cruise, 3.33 s braking (33.3 m)
    t = lap_time(prof.s[prof.s <= 150.0], prof.speed[prof.s <= 150.0])
    assert t == pytest.approx(5.0 + (150 - 50 - 400 / 12) / 20 + 20 / 6, rel=1e-3)


def test_circle_oracle_is_constant_speed():
    th = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    circle = 15 * np.column_stack([np.cos(th), np.sin(th)])
    v = np.sqrt(LIM.a_lat_max * 15)
    assert oracle_lap_time(circle, LIM) == pytest.approx(2 * np.pi * 15 / v, rel=2e-3)
    # a standing start loses v / (2 a) against the flying lap
    standing = oracle_lap_time(circle, LIM, v_start=0.0)
    assert standing == pytest.approx(2 * np.pi * 15 / v + 0.5 * v / LIM.a_accel, rel=2e-3)


def test_bad_input():
    with pytest.raises(ValueError):
        speed_profile(np.array([[0.0, 0.0], [np.nan, 1.0]]))
    with pytest.raises(ValueError):
        SpeedLimits(v_max=-1.0)
    with pytest.raises(ValueError):
        speed_profile(np.zeros((5, 2)) + np.arange(5)[:, None], kappa=np.zeros(3))


CAR = VehicleParams()
DRIVE = DriveLimit.of(CAR)


def test_drive_envelope_is_the_simulated_cars_full_torque():
    """The planner's envelope is what the simulator's car does at full torque: run the vehicle
    model at its torque limit from rest and compare its acceleration at 0-12 m/s."""
    from fsactors.sim.vehicle import BicycleModel

    car = BicycleModel(CAR)
    while car.state.v < 12.0:
        v = car.state.v
        car.step(0.01, 0.0, CAR.axle_torque_max, CAR.motor_rpm_max, 0.0, 0.0, False)
        assert car.ax == pytest.approx(float(DRIVE.accel(v)), abs=0.01)
    assert float(DRIVE.accel(0.0)) == pytest.approx(2.22, abs=0.01)  # 195 N·m / 0.2575 m / 320 kg
    assert float(DRIVE.accel(CAR.v_max_drivetrain + 0.1)) == 0.0


def test_profile_under_the_drive_envelope_never_asks_more_than_the_car_gives():
    lim = SpeedLimits(v_max=20.0, a_lat_max=8.0, a_accel=4.0, a_brake=6.0, drive=DRIVE)
    xy = _wiggle()
    prof = speed_profile(xy, lim, v_start=0.0)
    v, s = prof.speed, prof.s
    acc = np.diff(v**2) / (2 * np.diff(s))
    assert np.all(acc <= DRIVE.accel(v[:-1]) + 1e-9)
    # where it accelerates out of a bend it does so at full torque (the envelope, not less)
    full = acc > 0.9 * DRIVE.accel(v[:-1])
    assert full.sum() > 0.2 * len(acc)
    # a standing 75 m at full torque: the exact solution of m dv/dt = F - c v² - c_rr m g
    straight = resample(np.array([[0.0, 0.0], [75.0, 0.0]]), 0.5)
    t = oracle_lap_time(straight, lim, closed=False, v_start=0.0)
    a0, b = DRIVE.force / DRIVE.mass - DRIVE.rolling, DRIVE.drag / DRIVE.mass
    v_inf = np.sqrt(a0 / b)
    # distance x(t) = ln(cosh(t sqrt(a0 b))) / b: solve x = 75 m for t
    t_exact = np.arccosh(np.exp(75.0 * b)) / np.sqrt(a0 * b)
    assert t == pytest.approx(t_exact, rel=2e-3) and t > oracle_lap_time(straight, LIM, False, 0.0)
    assert v_inf > 20.0  # the cap that binds here is torque, not drag
    # a_accel still caps the envelope
    slow = SpeedLimits(v_max=20.0, a_accel=1.0, drive=DRIVE)
    acc = np.diff(speed_profile(straight, slow, v_start=0.0).speed ** 2) / 1.0
    assert acc.max() <= 1.0 + 1e-9


def test_drive_envelope_rejects_a_car_that_cannot_move():
    with pytest.raises(ValueError, match="cannot move"):
        DriveLimit(force=10.0, mass=320.0, rolling=0.15)
    with pytest.raises(ValueError):
        DriveLimit(force=float("nan"), mass=320.0)


def _hooked_line():
    """A straight 12 m line whose last 1.2 m hook left at a 0.6 m radius (a discovery line's
    freshly mapped end)."""
    straight = np.c_[np.arange(0.0, 12.01, 0.5), np.zeros(25)]
    th = np.arange(1, 5) * 0.5 / 0.6
    hook = np.c_[12.0 + 0.6 * np.sin(th), 0.6 - 0.6 * np.cos(th)]
    return np.vstack([straight, hook])


def test_a_hook_at_the_lines_end_is_not_braked_for_below_the_tightest_corner():
    xy = _hooked_line()
    raw = speed_profile(xy, LIM, v_end=5.4)
    assert raw.speed[-6:].min() < 2.5  # the hook's own radius: sqrt(8 * 0.6)
    lim = SpeedLimits(v_max=20.0, a_lat_max=8.0, kappa_max=1 / 3.0, curvature_window=2.0)
    prof = speed_profile(xy, lim, v_end=5.4)
    k = planning_curvature(prof.s, curvature(xy), lim, False, prof.s[-1])
    assert np.abs(k).max() <= 1 / 3.0 + 1e-12
    # the lateral limit no lower than the rules' tightest corner's; the steering-rate limit of
    # the curvature the car drives (no flip of full lock between two waypoints)
    assert prof.speed.min() >= 0.999 * np.sqrt(8.0 / 3.0) and prof.speed[-1] == pytest.approx(
        min(5.4, prof.limit[-1]))
    assert prof.speed[:10].max() > 9.0  # and no braking for it 5 m before it


def test_curvature_window_is_the_heading_change_across_it():
    th = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    circle = 15 * np.column_stack([np.cos(th), np.sin(th)])
    lim = SpeedLimits(curvature_window=3.0)
    s = np.arange(400) * 2 * np.pi * 15 / 400
    k = planning_curvature(s, np.full(400, 1 / 15), lim, True, 2 * np.pi * 15)
    assert np.allclose(k, 1 / 15)  # a circle stays a circle, across the closing segment too
    assert oracle_lap_time(circle, lim) == pytest.approx(oracle_lap_time(circle), rel=1e-9)
    # a curvature step (skidpad circle to circle): a linear ramp across the window
    s = np.arange(41) * 0.5
    step = np.where(s < 10.0, 0.1, -0.1)
    k = planning_curvature(s, step, lim, False, s[-1])
    assert k[0] == pytest.approx(0.1) and k[-1] == pytest.approx(-0.1)
    # (the step lies between the waypoints at 9.5 and 10 m: the ramp is symmetric about 9.75 m)
    assert k[19] == pytest.approx(-k[20], abs=1e-12) and np.all(np.diff(k) <= 1e-12)
    assert k[16] == pytest.approx(0.1) and 0.0 < k[18] < 0.1
    with pytest.raises(ValueError):
        SpeedLimits(curvature_window=-1.0)
    with pytest.raises(ValueError):
        SpeedLimits(kappa_max=0.0)
