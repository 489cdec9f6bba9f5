"""Simulator vehicle: kinematic bicycle on the rear axle with ADS-DV actuator semantics."""

import math

import numpy as np
import pytest

from fsactors.sim.vehicle import BicycleModel, BicycleState, footprint_corners
from fsactors.vehicle import VehicleParams

P = VehicleParams()
G = 9.81


def rpm_for(v, p=P):
    """Motor rpm at speed v (m/s)."""
    return v / (2 * math.pi * p.wheel_radius) * 60 * p.motor_ratio


def fit_circle(xy):
    """Least-squares circle (centre, radius) through points (N,2)."""
    A = np.c_[2 * xy, np.ones(len(xy))]
    b = (xy**2).sum(1)
    cx, cy, c = np.linalg.lstsq(A, b, rcond=None)[0]
    return np.array([cx, cy]), math.sqrt(c + cx * cx + cy * cy)


@pytest.mark.parametrize("delta", [0.05, 0.15, math.radians(21.0)])
def test_steady_state_circle_radius(delta):
    car = BicycleModel(P)
    car.reset(3.0, -2.0, 0.7, v=5.0)
    pts = []
    for i in range(1500):
        car.step(0.01, 0.0, 195.0, rpm_for(5.0), 0.0, delta, False)
        if i > 300:  # steering settled
            pts.append((car.state.x, car.state.y))
    _, r = fit_circle(np.array(pts))
    assert r == pytest.approx(P.wheelbase / math.tan(delta), rel=0.02)
    assert car.yaw_rate == pytest.approx(car.state.v * math.tan(delta) / P.wheelbase, rel=1e-9)
    assert car.ay == pytest.approx(car.state.v**2 * math.tan(delta) / P.wheelbase, rel=1e-9)


def test_steering_rate_and_limit():
    car = BicycleModel(P)
    car.reset(0, 0, 0, v=2.0)
    car.step(0.1, 0, 0, 0, 0, 1.0, False)  # request far beyond the limit
    assert car.state.steer == pytest.approx(P.steer_rate_max * 0.1, rel=1e-6)
    car.step(2.0, 0, 0, 0, 0, 1.0, False)
    assert car.state.steer == pytest.approx(P.steer_max, rel=1e-9)
    car.step(0.05, 0, 0, 0, 0, -1.0, False)
    assert car.state.steer == pytest.approx(P.steer_max - P.steer_rate_max * 0.05, rel=1e-6)


@pytest.mark.parametrize("v0", [10.0, 20.0])
def test_ebs_stopping_distance(v0):
    # no drag / rolling resistance: the stop is pure EBS deceleration
    p = VehicleParams(drag_coeff=0.0, rolling_coeff=0.0)
    car = BicycleModel(p)
    car.reset(-4.0, 7.0, 1.2, v=v0)
    for _ in range(400):
        car.step(0.01, 0.0, 195.0, 4000.0, 0.0, 0.0, True)  # EBS cuts the torque
    d = math.hypot(car.state.x + 4.0, car.state.y - 7.0)
    assert car.state.v == 0.0
    assert d == pytest.approx(v0**2 / (2 * p.ebs_decel), rel=0.02)
    # with the default resistances the car stops a little sooner, not later
    car2 = BicycleModel(P)
    car2.reset(0, 0, 0, v=v0)
    for _ in range(400):
        car2.step(0.01, 0, 0, 0, 0, 0, True)
    assert 0.85 * v0**2 / (2 * P.ebs_decel) < car2.state.x < v0**2 / (2 * P.ebs_decel)


def test_hydraulic_brake_decel_and_no_reversing():
    p = VehicleParams(drag_coeff=0.0, rolling_coeff=0.0)
    car = BicycleModel(p)
    car.reset(0, 0, 0, v=8.0)
    car.step(0.5, 0, 0, 0, 50.0, 0, False)
    assert car.state.v == pytest.approx(8.0 - 0.5 * p.brake_decel_max * 0.5, abs=1e-9)
    assert car.ax == pytest.approx(-0.5 * p.brake_decel_max, rel=1e-9)
    for _ in range(100):
        car.step(0.05, 0, 0, 0, 100.0, 0, False)
    assert car.state.v == 0.0
    x_stop = car.state.x
    car.step(1.0, 0, 0, 0, 100.0, 0, False)
    assert car.state.x == x_stop  # stays put, never reverses


def test_torque_drag_equilibrium_speed():
    torque = 50.0  # below the speed limit: drag decides the top speed
    car = BicycleModel(P)
    car.reset(0, 0, 0, v=10.0)
    for _ in range(6000):
        car.step(0.02, 0.0, torque, 4000.0, 0.0, 0.0, False)
    v_eq = math.sqrt((torque / P.wheel_radius - P.rolling_coeff * P.mass * G) / P.drag_coeff)
    assert car.state.v == pytest.approx(v_eq, rel=0.01)
    assert abs(car.ax) < 1e-3


def test_speed_limited_torque_holds_the_limit_and_regen_brakes():
    car = BicycleModel(P)
    car.reset(0, 0, 0)
    for _ in range(1500):
        car.step(0.01, 0.0, 195.0, rpm_for(8.0), 0.0, 0.0, False)
    assert car.state.v == pytest.approx(8.0, rel=0.01)
    # a lower limit with torque brakes (regen) down to it
    for _ in range(500):
        car.step(0.01, 0.0, 195.0, rpm_for(4.0), 0.0, 0.0, False)
    assert car.state.v == pytest.approx(4.0, rel=0.01)
    # zero torque coasts: only drag and rolling resistance act
    v = car.state.v
    car.step(0.01, 0.0, 0.0, rpm_for(4.0), 0.0, 0.0, False)
    decel = (P.drag_coeff * v * v + P.rolling_coeff * P.mass * G) / P.mass
    assert car.ax == pytest.approx(-decel, rel=0.01)
    # front torque is ignored on the rear-driven ADS-DV, used on an AWD car
    rwd, awd = BicycleModel(P), BicycleModel(VehicleParams(driven_axles=("front", "rear")))
    for c in (rwd, awd):
        c.step(1.0, 195.0, 0.0, 4000.0, 0.0, 0.0, False)
    assert rwd.state.v == 0.0
    assert awd.state.v == pytest.approx((195 / P.wheel_radius / P.mass - P.rolling_coeff * G) * 1.0, rel=0.02)


def test_substeps_make_large_dt_match_small_dt():
    a, b = BicycleModel(P), BicycleModel(P)
    for c in (a, b):
        c.reset(0, 0, 0, v=6.0)
    for _ in range(10):
        a.step(0.1, 0, 195, rpm_for(6.0), 0, 0.2, False)
    for _ in range(400):
        b.step(0.0025, 0, 195, rpm_for(6.0), 0, 0.2, False)
    assert a.state.x == pytest.approx(b.state.x, abs=1e-9)
    assert a.state.yaw == pytest.approx(b.state.yaw, abs=1e-9)
    with pytest.raises(ValueError):
        BicycleModel(P, internal_hz=100.0)


def test_wheel_speeds_straight_and_turning():
    car = BicycleModel(P)
    car.reset(0, 0, 0, v=10.0)
    fl, fr, rl, rr = car.wheel_rpm()
    wheel = 10.0 / (2 * math.pi * P.wheel_radius) * 60
    assert all(w == pytest.approx(wheel, rel=1e-9) for w in (fl, fr, rl, rr))
    car.reset(0, 0, 0, v=10.0, steer=0.2)
    fl, fr, rl, rr = car.wheel_rpm()
    w = 10.0 * math.tan(0.2) / P.wheelbase
    k = 60 / (2 * math.pi * P.wheel_radius)
    assert rr - rl == pytest.approx(w * P.track * k, rel=1e-9)  # left turn: outer right faster
    assert fl == pytest.approx(math.hypot(10.0 - w * P.track / 2, w * P.wheelbase) * k, rel=1e-9)
    assert fr > fl > rl and fr > rr


def test_footprint_and_bad_input():
    car = BicycleModel(P)
    car.reset(1.0, 2.0, math.pi / 2)
    fp = car.footprint()
    centre = fp.mean(axis=0)
    assert centre == pytest.approx([1.0, 2.0 + P.wheelbase / 2])
    assert np.ptp(fp[:, 0]) == pytest.approx(1.4) and np.ptp(fp[:, 1]) == pytest.approx(2.0)
    assert np.allclose(footprint_corners(0, 0, 0, 2.0, 4.0, 2.0)[0], [3.0, 1.0])
    with pytest.raises(ValueError):
        car.step(0.01, 0.0, float("nan"), 0.0, 0.0, 0.0, False)
    with pytest.raises(ValueError, match="non-finite"):
        car.step(0.01, 1e308, 1e308, float("-inf"), 0.0, 0.0, False)
    car.step(0.01, 1e308, 1e308, 0.0, 0.0, 0.0, False)  # large, finite: their sum is not
    with pytest.raises(ValueError):
        car.step(-0.01, 0.0, 0.0, 0.0, 0.0, 0.0, False)
    truth = car.truth(3.5)
    assert truth.stamp == 3.5 and truth.trace == (("sim_vehicle", 3.5),) and truth.y == 2.0


def test_held_requests_and_truth_row_give_the_same_floats_as_a_fresh_model():
    """A model that keeps what a held request sets (the simulator's substeps) steps to the same
    bits as one set up anew each step, through request changes, signed zeros, EBS and a params
    swap; truth_row is the accessors' values."""
    rng = np.random.default_rng(3)
    kept = BicycleModel(P)
    kept.reset(1.0, 2.0, 0.3)
    top = 0.0
    draw = [lambda: float(rng.choice([0.0025, 0.01, 0.05])),
            lambda: float(rng.choice([0.0, -0.0, rng.uniform(-50, 250)])),
            lambda: float(rng.choice([0.0, rng.uniform(-50, 250)])),
            lambda: float(rng.choice([-0.0, rng.uniform(-100, 6000)])),
            lambda: float(rng.choice([0.0, 0.0, 0.0, rng.uniform(-10, 120)])),
            lambda: float(rng.uniform(-0.6, 0.6)), lambda: bool(rng.random() < 0.05)]
    args = [f() for f in draw]
    for k in range(1000):
        if k % 4 == 0:  # now and then all of them, else one: each must end what was kept
            for i in (range(len(draw)) if k % 40 == 0 else [int(rng.integers(len(draw)))]):
                args[i] = draw[i]()
        dt, *req = args
        if k == 200:
            kept.p = VehicleParams(driven_axles=("front", "rear"))
        fresh = BicycleModel(kept.p, state=BicycleState(**vars(kept.state)))
        fresh._ax = kept.ax
        kept.step(dt, *req)
        fresh.step(dt, *req)
        assert vars(kept.state) == vars(fresh.state) and kept.ax == fresh.ax
        s = kept.state
        row = (s.x, s.y, s.yaw, s.v, kept.yaw_rate, kept.ax, kept.ay, s.steer, *kept.wheel_rpm())
        assert [v.hex() for v in kept.truth_row()] == [v.hex() for v in row]
        top = max(top, s.v)
    assert top > 0.5  # not vacuous: the car drove
