"""Speed profile: limits hold on every waypoint; closed loops, stops and the lap-time integral."""

import numpy as np
import pytest

from fsactors.planning.geometry import curvature, resample
from fsactors.planning.speed_profile import SpeedLimits, lap_time, oracle_lap_time, speed_profile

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
