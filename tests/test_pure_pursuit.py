"""Pure pursuit and the longitudinal split, closed loop on a kinematic bicycle."""

import math

import numpy as np
import pytest

from fsactors.control.longitudinal import SpeedController, split_demand
from fsactors.control.pure_pursuit import PurePursuit, PursuitParams
from fsactors.vehicle import VehicleParams

DT = 0.01


def _drive(pp, path_speed, x, y, yaw, v, seconds, lag=0.03, rate=math.radians(60)):
    """Kinematic bicycle at the rear axle (steering lag and rate limit); constant speed."""
    steer, xte = 0.0, []
    for _ in range(int(seconds / DT)):
        out = pp.compute(x, y, yaw, v, path_speed)
        steer += np.clip((out.steer - steer) * DT / lag, -rate * DT, rate * DT)
        yaw += v * math.tan(steer) / 1.53 * DT
        x += v * math.cos(yaw) * DT
        y += v * math.sin(yaw) * DT
        xte.append(out.cross_track)
    return np.array(xte), (x, y, yaw)


@pytest.mark.parametrize("mode", ["speed", "speed_error"])
@pytest.mark.parametrize("v", [4.0, 9.0])
def test_circle_steady_state_error_below_5cm(mode, v):
    R = 12.0
    th = np.linspace(0, 2 * np.pi, int(2 * np.pi * R / 0.5), endpoint=False)
    circle = R * np.column_stack([np.cos(th), np.sin(th)])
    pp = PurePursuit(PursuitParams(mode=mode))
    pp.set_path(circle, closed=True)
    # start 0.5 m outside the circle, tangent to it
    xte, (x, y, _) = _drive(pp, np.full(len(circle), v), R + 0.5, 0.0, math.pi / 2, v, 30.0)
    assert abs(xte[0]) == pytest.approx(0.5, abs=0.02)
    assert np.abs(xte[-500:]).max() <= 0.05
    assert abs(math.hypot(x, y) - R) <= 0.05


def test_forward_only_search_keeps_progress_on_a_figure_eight():
    t = np.linspace(0, 2 * np.pi, 400)
    right = np.column_stack([10 - 10 * np.cos(t), 10 * np.sin(t)])  # clockwise round (10, 0)
    left = np.column_stack([-10 + 10 * np.cos(t), 10 * np.sin(t)])  # anticlockwise round (-10,0)
    path = np.vstack([right, left[1:]])
    speed = np.full(len(path), 5.0)
    pp = PurePursuit()
    pp.set_path(path, closed=False)
    out = pp.compute(0.0, 0.0, math.pi / 2, 5.0, speed)
    assert out.s < 0.5 and out.steer < 0  # start of the right circle: steer right
    x, y, yaw, s_trace = 0.0, 0.0, math.pi / 2, []
    for _ in range(int(1.9 * 2 * np.pi * 10 / 5.0 / DT)):
        pp.set_path(path.copy(), closed=False)  # re-sent each step, like the planner does
        out = pp.compute(x, y, yaw, 5.0, speed)
        yaw += 5.0 * math.tan(out.steer) / 1.53 * DT
        x, y = x + 5.0 * math.cos(yaw) * DT, y + 5.0 * math.sin(yaw) * DT
        s_trace.append(out.s)
    s_trace = np.array(s_trace)
    assert np.diff(s_trace).min() > -0.05  # never jumps back through the crossing
    assert s_trace[-1] == pytest.approx(1.9 * 2 * np.pi * 10, abs=1.0)
    assert out.steer > 0  # on the left circle now


def test_lookahead_modes_and_clamps():
    pp = PurePursuit(PursuitParams(mode="speed", t_lookahead=0.5, l_min=2.0, l_max=8.0))
    assert pp.lookahead(1.0, 5.0) == 2.0 and pp.lookahead(10.0, 0.0) == 5.0
    assert pp.lookahead(30.0, 0.0) == 8.0
    pe = PurePursuit(PursuitParams(mode="speed_error", k_error=1.0, l_low=2.5, l_high=6.0))
    assert pe.lookahead(5.0, 5.0) == 2.5 and pe.lookahead(1.0, 5.0) == 4.0
    assert pe.lookahead(0.0, 20.0) == 6.0
    with pytest.raises(ValueError):
        PursuitParams(mode="bogus")
    # a target far to the left saturates at the steer limit
    pp.set_path(np.array([[0.0, 0.0], [0.0, 10.0]]), closed=False)
    out = pp.compute(0.0, 0.0, 0.0, 1.0, np.array([3.0, 3.0]))
    assert out.steer == pytest.approx(0.3665)
    with pytest.raises(ValueError):
        pp.set_path(np.array([[0.0, np.nan], [1.0, 1.0]]), closed=False)


def test_speed_controller_and_demand_split():
    sc = SpeedController(gain=0.5)
    assert sc.accel(4.0, 10.0) == pytest.approx(3.0)
    assert sc.accel(0.0, 20.0) == 4.0 and sc.accel(20.0, 0.0) == -6.0
    ff = SpeedController(gain=0.5, feedforward=True, t_preview=0.5)
    # on a braking ramp of 6 m/s² the preview term asks for the ramp's deceleration
    v = 10.0
    d = ff.preview_distance(v)
    assert ff.accel(v, v, math.sqrt(v * v - 2 * 6.0 * d)) == pytest.approx(-6.0)
    ramp = np.sqrt(v * v - 2 * 3.0 * ff.preview_points(v))  # previewed at every point: the same
    assert ff.accel(v, v, ramp) == pytest.approx(-3.0)
    # over the bound at a corner's apex, the exit faster: the preview of the end point alone
    # would accelerate the car; the nearer points keep it braking back under the bound
    v, apex = 11.4, np.array([10.5, 10.5, 11.0, 12.0])
    assert ff.accel(v, apex[0], apex[-1]) > 0.5
    assert ff.accel(v, apex[0], apex) < -3.0
    veh = VehicleParams()
    for a in np.linspace(-8, 5, 27):
        for v in (0.0, 5.0, 15.0):
            dd = split_demand(float(a), v, veh)
            assert dd.axle_torque_nm == 0.0 or dd.brake_pct == 0.0
            assert 0 <= dd.brake_pct <= 100 and 0 <= dd.axle_torque_nm <= 195.0
    drive = split_demand(1.0, 0.0, veh)
    assert drive.axle_torque_nm == pytest.approx((320 * 1.0 + 0.015 * 320 * 9.81) * 0.2575)
    brake = split_demand(-4.0, 10.0, veh)
    expected = 100 * (4.0 - (0.6 * 100 + 0.015 * 320 * 9.81) / 320) / 8.0
    assert brake.axle_torque_nm == 0.0 and brake.brake_pct == pytest.approx(expected)
    with pytest.raises(ValueError):
        split_demand(float("nan"), 1.0)
