"""Simulated sensors: exact schedules and dead times, noise statistics against the configuration,
GNSS modes/dropouts and its wire format, determinism and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsactors.hw.gnss import GnssParser
from fsactors.messages import (ConeObservations, FixType, GnssFix, ImuBatch, ImuSample,
                               MagHeading, SerialChunk, WheelSpeeds, digest)
from fsactors.sim.sensors import (SensorsConfig, SensorSuite, Truth,
                                  kinematic_wheel_rpm, load_sensors_config)
from fsactors.vehicle import VehicleParams

ONLY = {"gnss", "imu", "mag", "wheels", "perception"}


def config(only: set[str], **sections) -> SensorsConfig:
    """Default config with only the named sensors enabled; ``sections`` override fields."""
    data = {name: {"enabled": name in only} for name in ONLY}
    for name, fields in sections.items():
        data[name].update(fields)
    return SensorsConfig(**data)


def run(suite: SensorSuite, t_end: float, dt: float, truth_at=None):
    """Step the suite on a simulated clock; returns [(release time, message)], the IMU's
    batches as their single samples."""
    out = []
    n = round(t_end / dt)
    for k in range(n + 1):
        t = k * dt
        tr = truth_at(t) if truth_at else Truth(x=0.0, y=0.0, yaw=0.0)
        out += [(t, s) for m in suite.sample(t, tr) for s in singles(m)]
    return out


def singles(m):
    return m.samples() if isinstance(m, ImuBatch) else (m,)


def test_yaml_config_loads_and_matches_the_defaults():
    cfg = load_sensors_config()
    assert cfg == SensorsConfig()  # the file documents the defaults
    assert cfg.gnss.rate_hz == 10.0 and cfg.imu.rate_hz == 400.0 and cfg.wheels.rate_hz == 100.0
    assert cfg.perception.rate_hz == 30.0 and cfg.perception.fov_deg == 120.0


def test_bad_config_names_file_and_field(tmp_path):
    bad = tmp_path / "s.yaml"
    bad.write_text("imu:\n  rate_hz: -4\n")
    with pytest.raises(ValueError, match=r"(?s)s\.yaml.*imu\.rate_hz"):
        load_sensors_config(bad)
    bad.write_text("gnss:\n  dropouts: [[3.0, 0.0]]\n")
    with pytest.raises(ValueError, match="duration > 0"):
        load_sensors_config(bad)
    bad.write_text("gnss: [unclosed\n")
    with pytest.raises(ValueError, match="cannot read"):
        load_sensors_config(bad)
    with pytest.raises(ValueError, match="extra"):
        SensorsConfig(imu={"gyro_nosie_std": 0.1})


def test_rates_and_dead_times_are_exact():
    suite = SensorSuite(config(ONLY - {"perception"}), np.random.default_rng(1),
                        cones=None)
    dt = 0.001
    out = run(suite, 2.0, dt)
    cfg = suite.params
    for typ, p in [(ImuSample, cfg.imu), (WheelSpeeds, cfg.wheels), (MagHeading, cfg.mag),
                   (SerialChunk, cfg.gnss)]:
        got = [(t, m) for t, m in out if isinstance(m, typ)]
        stamps = np.array([m.stamp for _, m in got])
        k = np.arange(len(stamps))
        assert np.array_equal(stamps, k / p.rate_hz), typ  # exact sample times from t = 0
        assert stamps[-1] + p.latency_s <= 2.0 + 1e-9 < stamps[-1] + p.latency_s + 1 / p.rate_hz
        release = np.array([t for t, _ in got])
        lag = release - stamps - p.latency_s
        assert lag.min() >= -1e-9 and lag.max() < dt - 1e-9, typ  # first step at/after dead time
        assert all(m.trace == ((m.trace[0][0], m.stamp),) for _, m in got)
    for t in {t for t, _ in out}:  # each call returns its messages in stamp order
        stamps = [m.stamp for tr, m in out if tr == t]
        assert stamps == sorted(stamps)


def test_first_call_starts_at_the_next_tick_and_time_cannot_go_back():
    suite = SensorSuite(config({"gnss"}, gnss={"latency_s": 0.0, "output": "fix"}),
                        np.random.default_rng(0))
    first = suite.sample(5.05, Truth(0.0, 0.0, 0.0))
    assert first == []
    out = suite.sample(5.3, Truth(0.0, 0.0, 0.0))
    assert [m.stamp for m in out] == pytest.approx([5.1, 5.2, 5.3])
    with pytest.raises(ValueError, match="backwards"):
        suite.sample(5.2, Truth(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="NaN"):
        suite.sample(5.4, Truth(float("nan"), 0.0, 0.0))
    with pytest.raises(ValueError, match="NaN"):
        suite.sample(5.4, Truth(0.0, 0.0, 0.0, wheel_rpm=(0.0, float("inf"), 0.0, 0.0)))


def test_a_bad_step_of_several_instants_is_refused_by_what_is_wrong():
    """The quick test of a step's input (a sum of the truth, the ends of the times) lets no
    bad step through, names what is wrong, and refuses nothing that is only large."""
    suite = SensorSuite(config({"imu", "wheels"}), np.random.default_rng(0))
    row = Truth(1.0, 2.0, 0.3, v=5.0, wheel_rpm=(300.0, 301.0, 299.0, 300.5)).row()
    assert suite.step([0.0025, 0.005], [row, row])
    bad = {"backwards": ([0.009, 0.0075, 0.01], [row] * 3),
           "finite": ([0.0075, float("nan"), 0.01], [row] * 3),
           "NaN": ([0.0075, 0.01], [row, (*row[:5], float("-inf"), *row[6:])]),
           "as many truth rows": ([0.0075, 0.01], [row, row[:-1]])}
    for why, (times, rows) in bad.items():
        with pytest.raises(ValueError, match=why):
            suite.step(times, rows)
    with pytest.raises(ValueError, match="backwards"):
        suite.step([0.004], [row])  # before the last accepted instant
    huge = (1e308, 1e308, *row[2:])  # finite, though its sum is not
    assert [type(m) for m in suite.step([0.0075, 0.01], [row, huge])] == [ImuBatch]


def test_samples_measure_truth_interpolated_to_their_time():
    cfg = config({"gnss"}, gnss={"sigma_fixed_m": 1e-9, "speed_sigma_mps": 0.0,
                                 "output": "fix", "latency_s": 0.0})
    suite = SensorSuite(cfg, np.random.default_rng(0))
    out = run(suite, 1.0, 0.25, lambda t: Truth(x=3.0 * t, y=-t, yaw=math.pi - 0.1 + 0.4 * t,
                                                 v=3.0))
    fixes = [m for _, m in out]
    assert len(fixes) == 11
    for f in fixes:
        assert f.east == pytest.approx(3.0 * f.stamp, abs=1e-8)
        assert f.north == pytest.approx(-f.stamp, abs=1e-8)
        yaw = math.remainder(math.pi - 0.1 + 0.4 * f.stamp, 2 * math.pi)
        assert math.remainder(f.course_rad - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_imu_noise_and_bias_match_config():
    imu = {"gyro_noise_std": 0.003, "accel_noise_std": 0.08, "gyro_bias": (0.001, -0.002, 0.004),
           "accel_bias": (0.1, -0.05, 0.02)}
    suite = SensorSuite(config({"imu"}, imu=imu), np.random.default_rng(7))
    truth = Truth(x=0.0, y=0.0, yaw=0.0, v=5.0, yaw_rate=0.3, ax=1.5, ay=-2.0)
    out = run(suite, 50.0, 1.0, lambda t: truth)  # the sample at 50.0 is not out yet
    gyro = np.array([m.gyro for _, m in out])
    acc = np.array([m.accel for _, m in out])
    n = len(gyro)
    assert n == 20000
    g_err = gyro - [0.0, 0.0, 0.3]
    a_err = acc - [1.5, -2.0, 9.80665]
    for err, bias, std in [(g_err, imu["gyro_bias"], 0.003), (a_err, imu["accel_bias"], 0.08)]:
        assert np.allclose(err.mean(0), bias, atol=4 * std / math.sqrt(n))
        assert np.allclose(err.std(0), std, rtol=0.03)
        assert abs(np.corrcoef(err[:-1, 2], err[1:, 2])[0, 1]) < 0.03  # white


def test_imu_bias_random_walk_grows_as_sqrt_time():
    suite = SensorSuite(config({"imu"}, imu={"gyro_noise_std": 0.0, "gyro_bias": (0, 0, 0),
                                             "gyro_bias_rw": 0.01}), np.random.default_rng(2))
    finals = []
    for seed in range(150):
        s = SensorSuite(suite.params, np.random.default_rng(seed))
        out = s.sample(0.0, Truth(0, 0, 0)) + s.sample(1.0, Truth(0, 0, 0))
        finals.append(out[-1].gyro[-1, 2])
    # bias after 1 s (400 steps): σ = 0.01 rad/s
    assert np.std(finals) == pytest.approx(0.01, rel=0.2)
    assert abs(np.mean(finals)) < 3 * 0.01 / math.sqrt(150)


def test_magnetometer_noise_bias_and_wrap():
    suite = SensorSuite(config({"mag"}, mag={"yaw_noise_std": 0.05, "yaw_bias": 0.02}),
                        np.random.default_rng(3))
    out = [m for _, m in run(suite, 100.0, 1.0, lambda t: Truth(0.0, 0.0, math.pi - 0.01))]
    yaw = np.array([m.yaw for m in out])
    assert yaw.max() <= math.pi and yaw.min() < -3.0  # wrapped across ±π
    err = np.remainder(yaw - (math.pi - 0.01) + math.pi, 2 * math.pi) - math.pi
    assert err.mean() == pytest.approx(0.02, abs=4 * 0.05 / math.sqrt(len(err)))
    assert err.std() == pytest.approx(0.05, rel=0.03)
    assert all(m.sigma == 0.05 for m in out)


def test_wheel_speed_noise_and_quantisation():
    wheels = {"rpm_noise_std": 2.0, "rpm_resolution": 1.0, "steer_noise_std": 0.003}
    suite = SensorSuite(config({"wheels"}, wheels=wheels), np.random.default_rng(4))
    truth = Truth(0.0, 0.0, 0.0, steer=0.1, wheel_rpm=(300.3, 310.7, 295.5, 305.2))
    out = [m for _, m in run(suite, 100.0, 1.0, lambda t: truth)]
    rpm = np.array([[m.fl_rpm, m.fr_rpm, m.rl_rpm, m.rr_rpm] for m in out])
    assert len(rpm) == 10000
    assert np.array_equal(rpm, np.round(rpm))  # 1 rpm resolution, like VCU2AI_Speeds
    err = rpm - truth.wheel_rpm
    assert np.allclose(err.mean(0), 0.0, atol=0.1)
    assert np.allclose(err.std(0), math.sqrt(2.0**2 + 1 / 12), rtol=0.03)  # noise ⊕ rounding
    steer = np.array([m.steer_rad for m in out])
    q = math.radians(0.1)
    assert np.allclose(steer / q, np.round(steer / q), atol=1e-6)
    assert steer.mean() == pytest.approx(0.1, abs=2e-4)
    assert steer.std() == pytest.approx(math.sqrt(0.003**2 + q**2 / 12), rel=0.05)
    stopped = SensorSuite(config({"wheels"}), np.random.default_rng(4))
    assert min(m.rl_rpm for _, m in run(stopped, 5.0, 1.0)) == 0.0  # unsigned: never < 0


@pytest.mark.parametrize("mode,sigma,fix", [("fixed", 0.02, FixType.RTK_FIXED),
                                            ("float", 0.2, FixType.RTK_FLOAT),
                                            ("standalone", 1.5, FixType.STANDALONE)])
def test_gnss_noise_per_mode_and_reported_accuracy(mode, sigma, fix):
    suite = SensorSuite(config({"gnss"}, gnss={"mode": mode, "output": "fix"}),
                        np.random.default_rng(5))
    out = [m for _, m in run(suite, 500.0, 5.0, lambda t: Truth(10.0, -4.0, 0.3, v=2.0))]
    assert len(out) == 5000 and all(isinstance(m, GnssFix) for m in out)
    en = np.array([[m.east, m.north] for m in out]) - [10.0, -4.0]
    assert np.allclose(en.mean(0), 0.0, atol=4 * sigma / math.sqrt(len(en)))
    assert np.allclose(en.std(0), sigma, rtol=0.04)
    assert all(m.fix is fix and m.h_acc_m == sigma for m in out)


def test_gnss_mode_changes_dropouts_and_antenna_offset():
    gnss = {"mode_changes": [(1.0, "float"), (2.0, "fixed")], "dropouts": [(2.5, 0.3)],
            "output": "fix", "latency_s": 0.0, "antenna_xy": (1.0, 0.0)}
    suite = SensorSuite(config({"gnss"}, gnss=gnss), np.random.default_rng(6))
    out = {round(m.stamp, 3): m for _, m in run(suite, 3.0, 0.1,
                                                lambda t: Truth(0.0, 0.0, math.pi / 2))}
    assert [out[t].fix for t in (0.9, 1.0, 1.9, 2.0, 2.4, 2.5, 2.7, 2.8)] == [
        FixType.RTK_FIXED, FixType.RTK_FLOAT, FixType.RTK_FLOAT, FixType.RTK_FIXED,
        FixType.RTK_FIXED, FixType.NONE, FixType.NONE, FixType.RTK_FIXED]
    assert out[1.5].h_acc_m == 0.2 and math.isinf(out[2.6].h_acc_m)
    # antenna 1 m ahead of base_link, car facing north: the fix is 1 m north of base_link
    assert out[0.5].north == pytest.approx(1.0, abs=0.1) and abs(out[0.5].east) < 0.1
    silent = SensorSuite(config({"gnss"}, gnss={**gnss, "dropout_output": "silent"}),
                         np.random.default_rng(6))
    stamps = {round(m.stamp, 3) for _, m in run(silent, 3.0, 0.1, lambda t: Truth(0, 0, 0))}
    assert {2.5, 2.6, 2.7} & stamps == set() and {2.4, 2.8} <= stamps


def test_gnss_gauss_markov_correlation():
    suite = SensorSuite(config({"gnss"}, gnss={"correlation_time_s": 0.5, "output": "fix",
                                               "mode": "float"}), np.random.default_rng(8))
    e = np.array([m.east for _, m in run(suite, 500.0, 10.0)])
    assert len(e) == 5000
    assert np.corrcoef(e[:-1], e[1:])[0, 1] == pytest.approx(math.exp(-0.2), abs=0.02)
    assert e.std() == pytest.approx(0.2, rel=0.1)  # stationary σ is the configured one


@pytest.mark.parametrize("protocol", ["ubx", "nmea", "ubx+nmea"])
def test_gnss_serial_output_parses_to_the_modelled_fix(protocol):
    gnss = {"protocol": protocol, "mode": "float", "antenna_xy": (0.5, 0.2)}
    serial = SensorSuite(config({"gnss"}, gnss=gnss), np.random.default_rng(9))
    direct = SensorSuite(config({"gnss"}, gnss={**gnss, "output": "fix"}),
                         np.random.default_rng(9))
    truth = lambda t: Truth(5.0 + 2.0 * t, 3.0, 0.7, v=2.0)  # noqa: E731
    chunks = [m for _, m in run(serial, 2.0, 0.05, truth)]
    fixes = [m for _, m in run(direct, 2.0, 0.05, truth)]
    g = serial.params.gnss
    parser = GnssParser(g.ref_lat_deg, g.ref_lon_deg, g.ref_alt_m)
    parsed = [f for c in chunks for f in parser.feed(c.data, c.stamp)]
    assert len(parsed) == len(fixes) == 20 and parser.stats.parse_errors == 0
    for p, f in zip(parsed, fixes):
        assert p.stamp == f.stamp and p.fix is f.fix is FixType.RTK_FLOAT
        assert (p.east, p.north) == pytest.approx((f.east, f.north), abs=0.012)  # wire LSB
        assert p.speed_mps == pytest.approx(f.speed_mps, abs=2e-3)


def test_same_seed_same_messages_other_seed_differs():
    cones = (np.array([[6.0, 1.5], [6.0, -1.5], [10.0, 1.5]]), np.array([0, 1, 0]))

    def msgs(seed):
        suite = SensorSuite(SensorsConfig(), np.random.default_rng(seed), cones=cones)
        return [digest(m) for _, m in run(suite, 0.5, 0.01,
                                          lambda t: Truth(x=t, y=0.0, yaw=0.0, v=1.0))]

    a, b, c = msgs(11), msgs(11), msgs(12)
    assert a == b and a != c and len(a) > 250


def test_suite_includes_modelled_perception_on_the_camera_schedule():
    cones = (np.array([[6.0, 1.5], [6.0, -1.5]]), np.array([0, 1]))
    suite = SensorSuite(config({"perception"}), np.random.default_rng(1), cones=cones)
    out = run(suite, 1.0, 0.01, lambda t: Truth(0.0, 0.0, 0.0))
    obs = [m for _, m in out if isinstance(m, ConeObservations)]
    assert len(obs) == 28  # 30 Hz, stamps ≤ 1.0 − 0.1 s dead time
    assert obs[1].stamp == pytest.approx(1 / 30) and obs[0].trace == (("camera", 0.0),)
    assert SensorSuite(config({"perception"}), np.random.default_rng(1)).sensors == []


def wavy(t: float) -> Truth:
    """A car weaving across the yaw wrap at ±π, its wheels and steering changing."""
    return Truth(x=5.0 * t, y=math.sin(t), yaw=math.remainder(3.0 + 1.5 * t, 2 * math.pi),
                 v=5.0 + math.sin(t), yaw_rate=0.3 * math.cos(t), ax=0.2, ay=0.5,
                 steer=0.05 * math.sin(3 * t),
                 wheel_rpm=(300 + t, 301 - t, 299.4 + 10 * math.sin(t), 0.3 * math.sin(9 * t)))


def test_a_step_of_many_instants_gives_what_its_instants_one_by_one_give():
    """The simulator passes a step's physics substeps at once: every message, bit for bit,
    is what the same instants passed one call each give (the noise is drawn in the same order
    across the 4096-number blocks, the truth interpolated the same way; bias random walk and
    Gauss-Markov GNSS on, perception between substeps), and each step sends its IMU samples
    as one batch."""
    cones = (np.array([[x, y] for x in range(2, 60, 3) for y in (-2.0, 2.0)]),
             np.array([0, 1] * 20))
    cfg = SensorsConfig(imu={"gyro_bias_rw": 0.01, "accel_bias_rw": 0.02},
                        gnss={"correlation_time_s": 0.5, "dropouts": [(0.7, 0.3)]})
    single = SensorSuite(cfg, np.random.default_rng(3), cones=cones)
    stepped = SensorSuite(cfg, np.random.default_rng(3), cones=cones)
    a, b, batches = [], [], []
    for k in range(1, 301):  # 3 s: 1200 IMU samples, the block boundary after 341 of them
        times = [(k - 1) * 0.01 + (i + 1) * 0.0025 for i in range(4)]
        for t in times:
            a += [digest(s) for m in single.sample(t, wavy(t)) for s in singles(m)]
        out = stepped.step(times, [wavy(t).row() for t in times])
        batches += [m for m in out if isinstance(m, ImuBatch)]
        b += [digest(s) for m in out for s in singles(m)]
    assert sorted(a) == sorted(b) and len(a) > 1500
    assert len(batches) == 300 and all(len(m) == 4 for m in batches[1:])
    assert all(m.problem() == "" and m.stamp == m.stamps[-1] for m in batches)
    assert np.array_equal(np.concatenate([m.stamps for m in batches]),
                          np.arange(1, 1200) / 400.0)  # the sample at 3.0 s is not out yet


def test_skipping_sensors_until_they_wake_changes_nothing():
    """A step that ends before a sensor's next sample and release skips it (``wake``): steps
    of irregular length, some far shorter than any sensor's period and some spanning several,
    give the same messages in the same order as the same suite made to visit every sensor on
    every step."""
    cones = (np.array([[x, y] for x in range(2, 60, 3) for y in (-2.0, 2.0)]),
             np.array([0, 1] * 20))
    cfg = SensorsConfig(gnss={"dropouts": [(0.7, 0.3)], "latency_s": 0.0},
                        mag={"rate_hz": 37.0}, perception={"latency_s": 0.0})
    lazy = SensorSuite(cfg, np.random.default_rng(5), cones=cones)
    eager = SensorSuite(cfg, np.random.default_rng(5), cones=cones)
    rng = np.random.default_rng(0)
    t, a, b, skipped = 0.0, [], [], 0
    while t < 3.0:
        t += float(rng.choice([1e-4, 0.0011, 0.01, 0.037]))
        skipped += sum(s.wake > t + 1e-9 for s in lazy.sensors)
        for s in eager.sensors:
            s.wake = -math.inf
        a += [digest(m) for m in lazy.sample(t, wavy(t))]
        b += [digest(m) for m in eager.sample(t, wavy(t))]
    assert a == b and len(a) > 500 and skipped > 500


def test_kinematic_wheel_rpm():
    veh = VehicleParams()
    straight = kinematic_wheel_rpm(10.0, 0.0, 0.0, veh)
    assert straight == pytest.approx((10.0 / (2 * math.pi * veh.wheel_radius) * 60,) * 4)
    fl, fr, rl, rr = kinematic_wheel_rpm(5.0, 1.0, 0.3, veh)  # left turn, R = 5 m
    assert rl < rr and fl < fr and fl > rl  # inner slower; front wheels on a larger radius
    assert (rl + rr) / 2 == pytest.approx(straight[0] / 2)
