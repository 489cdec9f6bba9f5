"""The PCAN-GPS decoder: frames encoded with cantools from the official DBC decode to SI values;
mounting, standstill calibration, magnetometer and GPS-course headings; bad frames counted."""

import math
import struct
from pathlib import Path

import cantools
import numpy as np
import pytest

from fsactors.hw.pcan_gps import (G0, MagCalibration, PcanGpsDecoder, PcanGpsEncoder,
                                  field_for_yaw, is_pcan_gps, pcan_gps_db)
from fsactors.messages import CanFrame

REFERENCE_DBC = Path(__file__).parents[1] / "../shared/reference/ads-dv/ADS-DV_2026_CAN1.dbc"
SHIPPED_DBC = Path(__file__).parents[1] / "fsactors/hw/ADS-DV_2026_CAN1.dbc"


@pytest.fixture(scope="module")
def official():
    path = REFERENCE_DBC if REFERENCE_DBC.is_file() else SHIPPED_DBC
    return cantools.database.load_file(path, encoding="latin-1")


def frame(db, name, t=0.0, **values):
    m = db.get_message_by_name(name)
    return CanFrame(arbitration_id=m.frame_id, data=bytes(m.encode(values)), timestamp=t)


def imu_frames(db, t, acc_mg, rot_dps):
    return [frame(db, "BMC_Acceleration", t, Acceleration_X=acc_mg[0], Acceleration_Y=acc_mg[1],
                  Acceleration_Z=acc_mg[2], Temperature=24.0, VerticalAxis=3, Orientation=0),
            frame(db, "L3GD20_Rotation_A", t, Rotation_X=rot_dps[0], Rotation_Y=rot_dps[1]),
            frame(db, "L3GD20_Rotation_B", t, Rotation_Z=rot_dps[2])]


def feed(dec, frames, t):
    for f in frames:
        dec.on_frame(f, t)


def test_shipped_dbc_is_the_official_one():
    if REFERENCE_DBC.is_file():
        assert SHIPPED_DBC.read_bytes() == REFERENCE_DBC.read_bytes()


def test_official_encodes_decode_to_si(official):
    dec = PcanGpsDecoder()
    # 256 bits of 3.91 mG, float32-exact rates
    feed(dec, imu_frames(official, 1.5, (3.91 * 256, -3.91 * 128, 3.91 * 2508),
                         (90.0, -45.0, 180.0)), 1.5)
    b = dec.take_imu()
    assert b.stamps.tolist() == [1.5] and b.stamp == 1.5 and not b.problem()
    np.testing.assert_allclose(b.accel[0], np.array([256, -128, 2508]) * 3.91e-3 * G0, rtol=1e-9)
    np.testing.assert_allclose(b.gyro[0], [math.pi / 2, -math.pi / 4, math.pi], rtol=1e-7)
    assert dec.take_imu() is None  # taken
    # declination 0: north to the right is facing west (yaw pi), north ahead facing north
    dec.on_frame(frame(official, "BMC_MagneticField", MagneticField_X=0.0,
                       MagneticField_Y=-20.1, MagneticField_Z=-44.1), 2.0)
    dec.on_frame(frame(official, "BMC_MagneticField", MagneticField_X=20.1,
                       MagneticField_Y=0.0, MagneticField_Z=-44.1), 2.1)
    (west, north) = dec.take_headings()
    assert west.stamp == 2.0 and abs(abs(west.yaw) - math.pi) < 1e-9
    assert north.yaw == pytest.approx(math.pi / 2, abs=1e-9)
    assert dec.health()["bad_frames"] == 0 and dec.health()["samples"] == 1


def test_sample_waits_for_all_three_frames(official):
    dec = PcanGpsDecoder()
    acc, rot_a, rot_b = imu_frames(official, 0.0, (0, 0, 1000), (1, 2, 3))
    dec.on_frame(acc, 0.10)
    dec.on_frame(rot_a, 0.11)
    assert dec.take_imu() is None
    dec.on_frame(rot_b, 0.12)
    assert dec.take_imu().stamps.tolist() == [0.12]  # stamped at the last part


def test_bad_frames_counted_never_raised(official):
    dec = PcanGpsDecoder()
    good = imu_frames(official, 0.0, (0, 0, 1000), (1, 2, 3))
    nan = struct.pack("<ff", float("nan"), 0.0)
    too_fast = struct.pack("<ff", 5000.0, 0.0)  # past the DBC's ±4000 °/s
    for f in (CanFrame(0x610, nan), CanFrame(0x610, too_fast),
              CanFrame(0x600, good[0].data[:6]),  # DLC 6, expected 8
              CanFrame(0x611, b"")):
        dec.on_frame(f, 0.0)
    dec.on_frame(CanFrame(0x600, b"", is_error_frame=True), 0.0)
    dec.on_frame(CanFrame(0x520, bytes(8)), 0.0)  # the VCU's frame: not ours
    h = dec.health()
    assert (h["bad_frames"], h["other_frames"], h["samples"]) == (4, 2, 0)
    assert "DLC" in h["last_error"] or "outside" in h["last_error"] or "nan" in h["last_error"]
    feed(dec, good, 0.0)  # the decoder goes on
    assert dec.take_imu() is not None


def test_mounting_rotation_applied():
    yaw90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # sensor x = body y
    enc, dec = PcanGpsEncoder(mounting=yaw90), PcanGpsDecoder(mounting=yaw90)
    feed(dec, enc.imu_frames(0.0, [0.0, 0.0, 0.3], [2.0, -1.0, G0]), 0.0)
    b = dec.take_imu()
    np.testing.assert_allclose(b.gyro[0], [0, 0, 0.3], atol=1e-6)
    np.testing.assert_allclose(b.accel[0], [2.0, -1.0, G0], atol=0.04)  # 3.91 mG steps
    dec.on_frame(enc.mag_frame(0.0, 0.4), 0.0)
    assert dec.take_headings()[0].yaw == pytest.approx(0.4, abs=0.03)
    with pytest.raises(ValueError):
        PcanGpsDecoder(mounting=np.diag([1.0, 2.0, 1.0]))


def test_standstill_estimates_gyro_bias_and_tilt():
    pitch = math.radians(4.0)  # the sensor mounted nose-up: gravity leans onto its -x axis
    tilt = np.array([[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0],
                     [-math.sin(pitch), 0, math.cos(pitch)]])
    enc = PcanGpsEncoder(mounting=tilt)
    dec = PcanGpsDecoder(calib_s=1.0)
    bias = np.array([0.01, -0.02, 0.005])  # rad/s, sensor frame
    t = 0.0
    dec.set_standstill(True, t)
    while not dec.calibrated:
        t += 0.01
        feed(dec, enc.imu_frames(t, tilt @ bias, [0.0, 0.0, G0]), t)
        assert t < 1.2
    dec.take_imu()
    np.testing.assert_allclose(dec.gyro_bias, bias, atol=1e-6)
    dec.set_standstill(False, t)
    feed(dec, enc.imu_frames(t + 0.01, tilt @ bias + [0, 0, 0.5], [3.0, 0.0, G0]), t + 0.01)
    b = dec.take_imu()
    np.testing.assert_allclose(b.gyro[0], [0, 0, 0.5], atol=1e-3)
    np.testing.assert_allclose(b.accel[0], [3.0, 0.0, G0], atol=0.05)


def test_standstill_interrupted_does_not_calibrate():
    enc, dec = PcanGpsEncoder(), PcanGpsDecoder(calib_s=1.0)
    dec.set_standstill(True, 0.0)
    for k in range(1, 90):
        feed(dec, enc.imu_frames(k * 0.01, [0, 0, 0.01], [0, 0, G0]), k * 0.01)
    dec.set_standstill(False, 0.9)
    dec.set_standstill(True, 0.95)
    for k in range(96, 150):
        feed(dec, enc.imu_frames(k * 0.01, [0, 0, 0.01], [0, 0, G0]), k * 0.01)
    assert not dec.calibrated  # two short windows are not one of 1 s


def test_magnetometer_calibration_and_declination():
    soft = np.array([[1.1, 0.05, 0.0], [0.05, 0.9, 0.0], [0.0, 0.0, 1.0]])
    hard = np.array([12.0, -7.0, 3.0])
    decl = math.radians(3.0)
    cal = MagCalibration(hard_iron_ut=hard, soft_iron=soft, declination_rad=decl)
    dec = PcanGpsDecoder(mag=cal)
    raw_dec = PcanGpsDecoder()
    db = pcan_gps_db()
    m = db.get_message_by_name("BMC_MagneticField")
    for yaw in (-2.5, -0.3, 0.0, 1.2, 3.0):
        raw = np.linalg.solve(soft, field_for_yaw(yaw, decl)) + hard  # what the sensor reads
        f = CanFrame(m.frame_id, bytes(m.encode(dict(zip(
            ("MagneticField_X", "MagneticField_Y", "MagneticField_Z"), raw)))))
        dec.on_frame(f, 0.0)
        raw_dec.on_frame(f, 0.0)
        got = dec.take_headings()[0].yaw
        assert abs(math.remainder(got - yaw, 2 * math.pi)) < 0.02
    raw_err = [abs(math.remainder(h.yaw - y, 2 * math.pi))
               for h, y in zip(raw_dec.take_headings(), (-2.5, -0.3, 0.0, 1.2, 3.0))]
    assert max(raw_err) > 0.2  # uncalibrated, the irons are far off: the calibration matters


def test_gps_course_heading_only_when_moving():
    enc, dec = PcanGpsEncoder(), PcanGpsDecoder(course_min_speed_mps=3.0)
    dec.on_frame(enc.course_frame(1.0, 0.5, 2.0), 1.0)  # too slow: course is noise
    assert dec.take_headings() == []
    dec.on_frame(enc.course_frame(2.0, 0.5, 8.0), 2.0)
    (h,) = dec.take_headings()
    assert h.yaw == pytest.approx(0.5, abs=1e-5) and h.sigma == dec.course_sigma_rad


def test_pcan_gps_id_range():
    assert is_pcan_gps(0x600) and is_pcan_gps(0x628) and is_pcan_gps(0x621)
    assert not is_pcan_gps(0x520) and not is_pcan_gps(0x501)


def test_heading_at_ready_from_the_simulated_magnetometer():
    """Simulated magnetometer -> PCAN-GPS frames (with a calibrated iron distortion and
    declination) -> pcan_gps node -> the EKF starts at that yaw (not 0 +- pi), and waits for it
    with init_needs_heading."""
    from fsactors.actors.base import NodeContext
    from fsactors.actors.ekf import EkfNode
    from fsactors.actors.pcan_gps import PcanGpsNode
    from fsactors.messages import CanFrames, FixType, GnssFix, MagHeading
    from fsactors.sim.pcan_gps import SimPcanGps

    yaw_true, decl = 2.3, math.radians(4.0)
    hard = np.array([5.0, -3.0, 1.0])
    sim = SimPcanGps(declination_rad=decl)
    frames, rest = sim.encode([MagHeading(stamp=0.1 * k, yaw=yaw_true, sigma=0.03)
                               for k in range(1, 4)])
    assert rest == [] and len(frames) == 3
    m = pcan_gps_db().get_message_by_frame_id(0x628)
    distorted = []
    for f in frames:  # the car's hard iron added to what the sensor reads
        v = m.decode(f.data)
        raw = np.array([v["MagneticField_X"], v["MagneticField_Y"], v["MagneticField_Z"]]) + hard
        distorted.append(CanFrame(0x628, bytes(m.encode(dict(zip(v, raw)))), f.timestamp))
    node = PcanGpsNode("imu", {"mag_hard_iron_ut": tuple(hard), "declination_deg": 4.0})
    node.configure(NodeContext())
    ekf = EkfNode("ekf", {"init_needs_heading": True})
    ekf.configure(NodeContext())
    fix = GnssFix(stamp=0.05, east=1.0, north=2.0, fix=FixType.RTK_FIXED, h_acc_m=0.02)
    ekf.on_input("gnss", fix, 0.05)  # before any heading: waits
    assert not ekf.ekf.initialized and ekf.health()["fixes_before_heading"] == 1
    node.on_input("can_rx", CanFrames(stamp=0.3, frames=tuple(distorted)), 0.3)
    headings = [msg for port, msg in node.drain() if port == "heading"]
    assert len(headings) == 3
    for h in headings:
        assert abs(math.remainder(h.yaw - yaw_true, 2 * math.pi)) < 0.03
        ekf.on_input("heading", h, h.stamp)
    ekf.on_input("gnss", GnssFix(stamp=0.35, east=1.0, north=2.0, fix=FixType.RTK_FIXED,
                                 h_acc_m=0.02), 0.35)
    assert ekf.ekf.initialized
    assert abs(math.remainder(ekf.ekf.x[2] - yaw_true, 2 * math.pi)) < 0.03
    assert ekf.ekf.P[2, 2] < 0.1  # a real prior, not +-pi


def test_node_params_are_validated():
    from pydantic import ValidationError

    from fsactors.actors.pcan_gps import PcanGpsNode

    for bad in ({"mag_soft_iron": ((1, 0, 0), (2, 0, 0), (0, 0, 1))},
                {"mounting_rpy_deg": (0.0, 0.0)}, {"calib_s": 0.0}, {"declination_deg": 200}):
        with pytest.raises(ValidationError):
            PcanGpsNode("imu", bad)
