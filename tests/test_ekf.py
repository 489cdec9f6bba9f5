"""EKF on a simulated lap (bicycle ground truth, IMU 400 Hz, wheels 100 Hz, GNSS 10 Hz)."""

import math

import numpy as np
import pytest

from fsactors.actors.base import NodeContext
from fsactors.actors.ekf import EkfNode
from fsactors.estimation.ekf import BicycleEkf, jacobian, propagate, wrap_angle
from fsactors.estimation.enu import EnuFrame
from fsactors.estimation.synthetic import GNSS_SIGMA_M, bicycle_lap, sensor_events
from fsactors.messages import (FixType, GnssFix, ImuBatch, MagHeading, VehicleState,
                               WheelSpeeds)

LAP = bicycle_lap(duration_s=30.0)


def rms(a) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def run(events, ekf: BicycleEkf, skip_s: float = 3.0, on_gnss=None):
    """Feed the events; at every GNSS epoch after ``skip_s`` record filter and raw errors."""
    est, raw, hdg, spd = [], [], [], []
    for t, sensor, val in events:
        if sensor == "imu":
            ekf.set_inputs(accel=val[1])
            ekf.update_yaw_rate(t, val[0])
        elif sensor == "wheels":
            ekf.update_wheels(t, *val)
        elif sensor == "heading":
            ekf.update_heading(t, *val)
        else:
            ekf.update_gnss(t, *val)
            if t < skip_s:
                continue
            x, y, yaw, _ = LAP.at(t)
            est.append(math.hypot(ekf.x[0] - x, ekf.x[1] - y))
            raw.append(math.hypot(val[0] - x, val[1] - y))
            hdg.append(math.degrees(wrap_angle(ekf.x[2] - yaw)))
            spd.append(np.linalg.eigvalsh(ekf.P).min())
            if on_gnss:
                on_gnss(t, ekf)
    return rms(est), rms(raw), rms(hdg), min(spd)


@pytest.mark.parametrize("mode", ["rtk", "float", "standalone"])
def test_lap_beats_raw_fixes(mode):
    ekf_rmse, raw_rmse, hdg_rmse, min_eig = run(sensor_events(LAP, GNSS_SIGMA_M[mode], seed=3),
                                                BicycleEkf())
    assert ekf_rmse <= 0.7 * raw_rmse, (ekf_rmse, raw_rmse)
    assert hdg_rmse <= 1.0
    assert min_eig > 0.0
    if mode == "rtk":
        assert ekf_rmse <= 0.03


def test_jacobian_matches_finite_differences():
    s, dt, a, d, l = np.array([3.0, -2.0, 2.5, 7.0]), 0.05, 1.2, 0.15, 1.53
    J = jacobian(s, dt, d, l)
    num = np.column_stack([(propagate(s + e, dt, a, d, l) - propagate(s - e, dt, a, d, l)) / 2e-6
                           for e in np.eye(4) * 1e-6])
    np.testing.assert_allclose(J, num, atol=1e-6)
    assert J[0, 2] == pytest.approx(-dt * 7.0 * math.sin(2.5))  # the term the paper omits
    # yaw CCW from +x: heading 90° moves north
    assert propagate(np.array([0, 0, math.pi / 2, 10.0]), 0.1, 0, 0, l)[:2] == pytest.approx([0, 1])


def test_gnss_dropout_bridged_with_growing_covariance():
    events = [e for e in sensor_events(LAP, GNSS_SIGMA_M["rtk"], seed=4)
              if not (e[1] == "gnss" and 15.0 < e[0] < 17.05)]
    ekf, seen = BicycleEkf(), {}
    for t, sensor, val in events:
        if sensor == "imu":
            ekf.set_inputs(accel=val[1])
            ekf.update_yaw_rate(t, val[0])
        elif sensor == "wheels":
            ekf.update_wheels(t, *val)
        elif sensor == "heading":
            ekf.update_heading(t, *val)
        else:
            ekf.update_gnss(t, *val)
        for mark in (15.6, 16.0, 16.99, 17.2):
            if mark not in seen and t >= mark:
                x, y, _, _ = LAP.at(t)
                seen[mark] = (ekf.dropout(), ekf.gnss_age_s(), np.trace(ekf.P[:2, :2]),
                              math.hypot(ekf.x[0] - x, ekf.x[1] - y))
    assert seen[15.6][0] and seen[16.99][0] and not seen[17.2][0]
    assert seen[16.99][1] == pytest.approx(1.99, abs=0.02)
    assert seen[15.6][2] < seen[16.0][2] < seen[16.99][2]  # covariance grows while bridging
    assert max(seen[m][3] for m in (15.6, 16.0, 16.99)) < 0.25  # dead reckoning holds the pose
    assert seen[17.2][3] < 0.05  # and the first fixes pull it back


def test_outliers_are_gated_and_counted():
    events, bad = [], 0
    for e in sensor_events(LAP, GNSS_SIGMA_M["rtk"], seed=5):
        if e[1] == "gnss" and 10.0 < e[0] < 20.5 and round(e[0] * 10) % 10 == 0:
            e = (e[0], "gnss", (e[2][0] + 4.0, e[2][1] - 3.0, 0.02))  # 5 m jump, claims RTK
            bad += 1
        elif e[1] == "heading" and 12.05 < e[0] < 12.45:
            e = (e[0], "heading", (e[2][0] + 2.5, e[2][1]))
        events.append(e)
    ekf = BicycleEkf()
    ekf_rmse, _, hdg_rmse, _ = run(events, ekf)
    assert bad == 10
    assert ekf.counters.gated["gnss"] == 10
    assert ekf.counters.gated["heading"] == 4
    assert ekf_rmse < 0.6  # the outlier fixes themselves are in the raw metric; the estimate is not
    assert hdg_rmse < 1.0


def test_stale_and_invalid_samples_rejected():
    ekf = BicycleEkf()
    assert ekf.update_gnss(1.0, 10.0, 5.0, 0.02)
    assert ekf.update_wheels(1.1, 300.0, 300.0, 0.0)
    before = ekf.x
    assert not ekf.update_gnss(1.05, 11.0, 5.0, 0.02)
    assert not ekf.update_yaw_rate(1.2, float("nan"))
    assert not ekf.update_gnss(1.2, float("nan"), 5.0)
    assert ekf.counters.stale["gnss"] == 1
    assert ekf.counters.invalid["yaw_rate"] == 1 and ekf.counters.invalid["gnss"] == 1
    np.testing.assert_array_equal(ekf.x, before)


def test_heading_innovation_wraps_across_pi():
    ekf = BicycleEkf()
    ekf.initialize(0.0, 0.0, 0.0, math.pi - 0.02, 0.0, yaw_sigma=0.1)
    assert ekf.update_heading(0.1, -math.pi + 0.02, 0.05)  # 0.04 rad away, not 2π
    assert abs(abs(ekf.x[2]) - math.pi) < 0.02
    assert ekf.counters.gated["heading"] == 0


def imu_batch(stamps, gyro_z=0.0, accel_x=0.0) -> ImuBatch:
    """IMU samples at ``stamps`` (s) with the given yaw rate and forward specific force."""
    ts = np.asarray(stamps, float)
    gyro, accel = np.zeros((len(ts), 3)), np.zeros((len(ts), 3))
    gyro[:, 2], accel[:, 0], accel[:, 2] = gyro_z, accel_x, 9.81
    return ImuBatch(stamp=float(ts[-1]), trace=(("imu", float(ts[-1])),), stamps=ts, gyro=gyro,
                    accel=accel)


def test_node_publishes_state_with_trace_and_health():
    node = EkfNode("ekf", {"accel_source": "imu"})
    node.configure(NodeContext(seed=1))
    node.activate()
    node.on_timer(0.0)
    assert node.drain() == []  # nothing before the first fix
    for k in range(50):
        t = k * 0.01
        node.on_input("imu", imu_batch([t]), t)
        node.on_input("wheels", WheelSpeeds(stamp=t, trace=(("wheels", t),), rl_rpm=185.4,
                                            rr_rpm=185.4), t)
        if k % 10 == 0:
            node.on_input("heading", MagHeading(stamp=t, yaw=0.0, sigma=0.05), t)
            node.on_input("gnss", GnssFix(stamp=t, trace=(("gnss", t),), east=5.0 * t,
                                          north=0.0, fix=FixType.RTK_FIXED, h_acc_m=0.02), t)
        node.on_timer(t)
    node.on_input("gnss", GnssFix(stamp=0.5, east=1.0, fix=FixType.NONE), 0.5)
    out = node.drain()
    port, st = out[-1]
    assert port == "state" and isinstance(st, VehicleState)
    assert st.v == pytest.approx(185.4 * 2 * math.pi / 60 * 0.2575, abs=0.02)  # 5.0 m/s
    assert st.x == pytest.approx(5.0 * 0.49, abs=0.05) and abs(st.y) < 0.02
    assert dict(st.trace)["imu"] == pytest.approx(0.49) and "gnss" in dict(st.trace)
    h = node.health()
    assert h["rejected_fixes"] == 1 and h["dropout"] is False and h["gnss_age_s"] < 0.2
    node.on_params({"x0": 100.0, "y0": -3.0, "yaw0": 1.0})
    node.on_timer(0.5)
    st = node.drain()[-1][1]
    assert (st.x, st.y, st.yaw) == pytest.approx((100.0, -3.0, 1.0), abs=1e-6)


@pytest.mark.parametrize("lag_s", [0.0, 0.08])
def test_node_fuses_a_batch_sample_by_sample(lag_s):
    """An IMU batch is fused as its samples one after the other would be: one batch per 10 ms
    step or a batch per sample, the states are identical; a sample outside the stamp window is
    rejected on its own."""

    def states(batched: bool):
        node = EkfNode("ekf", {"accel_source": "imu", "lag_s": lag_s})
        node.configure(NodeContext(seed=1))
        node.activate()
        node.on_params({"x0": 0.0, "y0": 0.0, "yaw0": 0.0, "v0": 2.0})
        for k in range(1, 60):
            now = k * 0.01
            ts = now - 0.0075 + 0.0025 * np.arange(4)
            gz, ax = 0.2 * math.sin(now), 0.5 * math.cos(now)
            batches = [imu_batch(ts, gz, ax)] if batched else [imu_batch([t], gz, ax) for t in ts]
            for b in batches:
                node.on_input("imu", b, now)
            node.on_input("wheels", WheelSpeeds(stamp=now - 0.01, rl_rpm=74.2, rr_rpm=74.2), now)
            node.on_timer(now)
        node.on_input("imu", imu_batch([-0.5, 0.595]), 0.6)  # -0.5: older than max_age_s
        return [(st.x, st.y, st.yaw, st.v, st.yaw_rate) for _, st in node.drain()], node

    (a, node_a), (b, node_b) = states(True), states(False)
    assert len(a) == 59 and a == b
    assert node_a.health()["rejected"] == {"imu": 1} == node_b.health()["rejected"]


def test_node_latlon_fixes_become_local_enu():
    node = EkfNode("ekf", {"position_source": "latlon"})
    node.configure(NodeContext())
    lat0, lon0 = 48.0, 11.0
    dlat = 0.3 / 111_200  # ~0.3 m north
    # a standing car cannot jump 0.3 m: gated 10 times, then re-accepted (divergence guard)
    for k, lat in enumerate([lat0] + [lat0 + dlat] * 11):
        node.on_input("gnss", GnssFix(stamp=k * 0.1, lat_deg=lat, lon_deg=lon0,
                                      fix=FixType.RTK_FIXED, h_acc_m=0.01), k * 0.1)
    x = node.ekf.x
    assert node.ekf.counters.gated["gnss"] == 10
    assert x[1] == pytest.approx(EnuFrame(lat0, lon0).to_enu(lat0 + dlat, lon0)[1], abs=0.05)
    assert x[1] == pytest.approx(0.3, abs=0.05) and abs(x[0]) < 0.01
    with pytest.raises(ValueError):
        EnuFrame(float("nan"), 0.0)


def test_gnss_update_is_filterpys_to_the_last_bit():
    """The 2-D update (no inspection copies) gives exactly what filterpy's
    ExtendedKalmanFilter gives."""
    from filterpy.kalman import ExtendedKalmanFilter

    from fsactors.estimation.ekf import _BicycleEkf

    rng = np.random.default_rng(11)
    ours, ref = _BicycleEkf(), ExtendedKalmanFilter(dim_x=4, dim_z=2)
    A = rng.normal(size=(4, 4))
    ours.x, ref.x = np.array([1.0, -2.0, 0.3, 7.0]), np.array([1.0, -2.0, 0.3, 7.0])
    ours.P, ref.P = A @ A.T + np.eye(4), A @ A.T + np.eye(4)
    H, R = np.eye(2, 4), np.eye(2) * 0.04
    for k in range(50):
        z = ours.x[:2] + rng.normal(0, 0.2, 2)
        for f in (ours, ref):
            f.update(z, lambda _x: H, lambda s: H @ s, R=R)
        assert np.array_equal(ours.x, ref.x) and np.array_equal(ours.P, ref.P), k


def test_the_written_out_filter_agrees_with_filterpys():
    """BicycleEkf's prediction and scalar updates (on floats) against filterpy's
    ExtendedKalmanFilter with the same F, Q, H and R, over a random drive of every sensor:
    the same state and covariance to rounding, the same gate decisions."""
    from filterpy.kalman import ExtendedKalmanFilter

    rng = np.random.default_rng(7)
    ekf = BicycleEkf(gate_prob=0.999999)
    l, n = ekf.wheelbase, ekf.noise
    ekf.initialize(0.0, 1.0, -2.0, 0.3, 7.0, pos_sigma=0.3, yaw_sigma=0.1, v_sigma=0.5)
    ref = ExtendedKalmanFilter(dim_x=4, dim_z=1)
    ref.x, ref.P = ekf.x, ekf.P
    ref.predict_x = lambda u: setattr(ref, "x", propagate(ref.x, *u, l))
    t = 0.0
    for k in range(400):
        accel, steer = rng.uniform(-3, 3), rng.uniform(-0.3, 0.3)
        ekf.set_inputs(accel=accel, steer=steer)
        dt = float(rng.uniform(0.001, 0.02))  # one prediction step (max_step_s)
        t += dt
        ref.F = jacobian(ref.x, dt, steer, l)
        ref.Q = np.diag([n.q_pos**2, n.q_pos**2, n.q_yaw**2, n.q_v**2]) * (dt / 0.1)
        ref.predict(u=(dt, accel, steer))
        sensor = ("yaw_rate", "speed", "heading", "gnss")[k % 4]
        if sensor == "yaw_rate":
            c = math.tan(steer) / l
            r = n.r_yaw_rate**2 + (ekf.x[3] / (l * math.cos(steer) ** 2) * n.r_steer) ** 2
            H, R, z = np.array([[0.0, 0.0, 0.0, c]]), np.array([[r]]), ref.x[3] * c + 0.01
            ok = ekf.update_yaw_rate(t, float(z))
        elif sensor == "speed":
            H, R, z = np.array([[0.0, 0.0, 0.0, 1.0]]), np.array([[n.r_v**2]]), ref.x[3] + 0.02
            rpm = z / (2 * math.pi * ekf.wheel_radius) * 60
            ok = ekf.update_wheels(t, rpm, rpm, steer)
            z = (rpm + rpm) / 2 * 2 * math.pi / 60 * ekf.wheel_radius
        elif sensor == "heading":
            H, R = np.array([[0.0, 0.0, 1.0, 0.0]]), np.array([[0.05**2]])
            z = wrap_angle(ref.x[2] + 0.03)
            ok = ekf.update_heading(t, z, 0.05)
        else:
            H, R = np.eye(2, 4), np.eye(2) * 0.1**2
            z = ref.x[:2] + rng.normal(0, 0.1, 2)
            ok = ekf.update_gnss(t, *z, 0.1)
        assert ok, (k, sensor)
        ref.update(np.atleast_1d(z), lambda _x, H=H: H, lambda s, H=H: H @ s, R=R,
                   residual=lambda a, b: wrap_angle(a - b) if sensor == "heading" else a - b)
        ref.x[2] = wrap_angle(ref.x[2])
        ref.P = 0.5 * (ref.P + ref.P.T)
        assert np.allclose(ekf.x, ref.x, rtol=1e-9, atol=1e-12), (k, sensor)
        assert np.allclose(ekf.P, ref.P, rtol=1e-7, atol=1e-15), (k, sensor)
        assert np.array_equal(ekf.P, ekf.P.T)
    assert sum(ekf.counters.accepted.values()) == 400 and not ekf.counters.gated


# --- no input can freeze or blow up the filter ------------------------------------------------


def _moving_ekf() -> BicycleEkf:
    """A filter initialised at the origin, driving east at 5 m/s."""
    ekf = BicycleEkf()
    rpm = 5.0 / (2 * math.pi * ekf.wheel_radius) * 60
    ekf.update_wheels(0.0, rpm, rpm)
    ekf.update_gnss(0.0, 0.0, 0.0, 0.02)
    return ekf


@pytest.mark.parametrize("t", [math.inf, -math.inf, math.nan])
def test_predict_to_a_non_finite_time_returns_at_once_and_changes_nothing(t):
    ekf = _moving_ekf()
    x, t0 = ekf.x, ekf.t
    assert ekf.predict_to(t) is False
    assert ekf.t == t0 and np.array_equal(ekf.x, x)
    assert ekf.update_gnss(t, 1.0, 0.0, 0.02) is False and ekf.update_yaw_rate(t, 0.0) is False
    assert ekf.update_wheels(t, 0.0, 0.0) is False and ekf.update_heading(t, 0.0) is False
    assert ekf.t == t0 and ekf.health()["invalid"] == {"gnss": 1, "heading": 1, "speed": 1,
                                                       "yaw_rate": 1}


def test_a_stamp_far_ahead_resets_in_bounded_time_and_the_next_fix_starts_again():
    import time

    ekf = _moving_ekf()
    t0 = time.perf_counter()
    assert ekf.update_yaw_rate(1000.0, 0.0) is False  # 1000 s ahead: no 50 000 steps
    assert time.perf_counter() - t0 < 0.05
    assert not ekf.initialized and ekf.resets == 1 and "max_gap_s" in ekf.last_reset
    assert ekf.health()["resets"] == 1 and ekf.health()["gnss_age_s"] is None
    assert ekf.update_gnss(1000.1, 3.0, 4.0, 0.02) and ekf.t == 1000.1
    assert ekf.x[:2] == pytest.approx([3.0, 4.0])
    # the longest allowed prediction still runs, in steps of max_step_s
    assert ekf.predict_to(ekf.t + ekf.max_gap_s) and ekf.resets == 1


def test_inputs_are_clamped_so_the_state_stays_finite_and_bounded():
    ekf = _moving_ekf()
    ekf.set_inputs(accel=1e300, steer=math.pi / 2)
    assert ekf.accel == ekf.accel_max and ekf.steer == ekf.steer_max
    ekf.predict_to(0.1)
    assert np.isfinite(ekf.x).all() and np.isfinite(ekf.P).all()
    # 0.1 s at 5 m/s + 2 m/s after 0.1 s of 20 m/s²: no 1e7 m jump
    assert math.hypot(*ekf.x[:2]) < 0.8
    ekf.predict_to(4.0)
    assert abs(ekf.x[3]) <= ekf.v_max and np.isfinite(ekf.x).all()
    ekf.set_inputs(accel=-1e300, steer=-1e300)
    assert ekf.accel == -ekf.accel_max and ekf.steer == -ekf.steer_max


def test_speed_and_yaw_rate_past_their_physical_range_are_rejected():
    ekf = _moving_ekf()
    v = ekf.x[3]
    assert ekf.update_wheels(0.1, 1e6, 1e6) is False
    assert ekf.update_yaw_rate(0.1, 1e3) is False and ekf.update_yaw_rate(0.1, -math.inf) is False
    h = ekf.health()["invalid"]
    assert h["speed"] == 1 and h["yaw_rate"] == 2 and ekf.x[3] == v


def test_node_rejects_stale_future_and_nan_stamps_and_keeps_fusing():
    """A NaN-stamped fix once froze fusion: every later sample queued behind it, unbounded."""
    node = EkfNode("ekf", {"lag_s": 0.08})
    node.configure(NodeContext())
    node.activate()
    bad = {"nan": math.nan, "ahead": 1000.0, "old": -50.0}
    for k in range(200):
        t = 0.01 * k
        node.on_input("wheels", WheelSpeeds(stamp=t, rl_rpm=100.0, rr_rpm=100.0), t)
        if k % 10 == 0:
            node.on_input("gnss", GnssFix(stamp=t, east=2.7 * t, fix=FixType.RTK_FIXED,
                                          h_acc_m=0.02), t)
        if k == 50:
            for stamp in bad.values():
                node.on_input("gnss", GnssFix(stamp=stamp, fix=FixType.RTK_FIXED,
                                              h_acc_m=0.02), t)
        node.on_timer(t)
    assert node.health()["rejected"] == {"gnss": 3}
    assert len(node._pending) < 20  # noqa: SLF001 - what waits for lag_s, no more
    assert node.ekf.counters.accepted["gnss"] >= 18  # fused to the end
    states = [m for _, m in node.drain()]
    # from the first fix fused (lag_s after it) on, one state per timer call
    assert len(states) == 192 and states[-1].x == pytest.approx(2.7 * 1.99, abs=0.3)
