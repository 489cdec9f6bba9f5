"""GNSS driver: ENU conversion, the UBX/NMEA stream parser, the simulated receiver, pyserial over a
pseudo-terminal (with unplug/replug), and the gnss node."""

from __future__ import annotations

import math
import time
from datetime import datetime, timezone

import numpy as np
import pytest
from pyubx2 import GET, UBXMessage
from scipy.integrate import quad

from fsactors.actors.base import NodeContext
from fsactors.actors.gnss import GnssNode
from fsactors.hw.gnss import (WGS84_A, WGS84_E2, GnssParser, LocalEnu, SerialGnss,
                              ecef_to_geodetic, geodetic_to_ecef)
from fsactors.messages import FixType, GnssFix, SerialChunk
from fsactors.sim.gnss_writer import GnssWriter, PtyPort, nav_pvt, nmea_gga, nmea_rmc

REF = (49.3267, 8.5656, 100.0)
UTC = datetime(2026, 8, 1, 10, 0, 0, tzinfo=timezone.utc)


# --- ENU -----------------------------------------------------------------------------------------


def test_enu_east_1km_matches_closed_form_to_a_millimetre():
    lat0, lon0, h = REF
    enu = LocalEnu(lat0, lon0, h)
    phi = math.radians(lat0)
    n = WGS84_A / math.sqrt(1 - WGS84_E2 * math.sin(phi) ** 2)
    r = (n + h) * math.cos(phi)  # radius of the parallel
    dlon = 1000.0 / r  # 1 km along the parallel
    e, no, u = enu.to_enu(lat0, lon0 + math.degrees(dlon), h)
    # a point on the same parallel: exact chord geometry, independent of the rotation matrix
    assert e == pytest.approx(r * math.sin(dlon), abs=1e-3)
    assert no == pytest.approx(-math.sin(phi) * r * (math.cos(dlon) - 1), abs=1e-3)
    assert u == pytest.approx(math.cos(phi) * r * (math.cos(dlon) - 1), abs=1e-3)
    assert no > 0.05 and u < -0.05  # the parallel curves north and down out of the plane


def test_enu_north_1km_matches_meridian_arc_to_a_millimetre():
    lat0, lon0, h = REF
    enu = LocalEnu(lat0, lon0, h)
    dlat = 1000.0 / 6_372_000.0  # ≈ 1 km
    e, n, u = enu.to_enu(lat0 + math.degrees(dlat), lon0, h)

    def meridian_radius(phi: float) -> float:
        return WGS84_A * (1 - WGS84_E2) / (1 - WGS84_E2 * math.sin(phi) ** 2) ** 1.5 + h

    phi0 = math.radians(lat0)
    arc = quad(meridian_radius, phi0, phi0 + dlat)[0]
    m = meridian_radius(phi0 + dlat / 2)
    assert arc == pytest.approx(1000.0, rel=2e-3)
    assert e == pytest.approx(0.0, abs=1e-6)
    assert n == pytest.approx(m * math.sin(arc / m), abs=1e-3)  # circle of the mean radius
    assert u == pytest.approx(-m * (1 - math.cos(arc / m)), abs=1e-3)


def test_enu_up_and_round_trips_within_a_millimetre():
    enu = LocalEnu(*REF)
    assert np.allclose(enu.to_enu(REF[0], REF[1], REF[2] + 1000.0), (0, 0, 1000.0), atol=1e-6)
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1000, 1000, (200, 3)) * [1, 1, 0.05]
    lat, lon, h = enu.to_geodetic(pts[:, 0], pts[:, 1], pts[:, 2])
    back = np.column_stack(enu.to_enu(lat, lon, h))
    assert np.abs(back - pts).max() < 1e-3
    # the ECEF → geodetic inverse agrees with the forward conversion to sub-mm
    x, y, z = geodetic_to_ecef(lat, lon, h)
    lat2, lon2, h2 = ecef_to_geodetic(x, y, z)
    assert np.abs(lat2 - lat).max() < 1e-9 and np.abs(lon2 - lon).max() < 1e-9
    assert np.abs(h2 - h).max() < 1e-4
    # the map frame is a rotation of ECEF: distances are preserved exactly
    d_ecef = np.linalg.norm(np.column_stack([x, y, z]) - np.array(geodetic_to_ecef(*REF)), axis=1)
    assert np.allclose(np.linalg.norm(pts, axis=1), d_ecef, atol=1e-6)


def test_enu_rejects_bad_reference():
    with pytest.raises(ValueError, match="finite"):
        LocalEnu(float("nan"), 8.0)
    with pytest.raises(ValueError, match="range"):
        LocalEnu(91.0, 8.0)


# --- parser --------------------------------------------------------------------------------------


def _pvt(t: float, fix=FixType.RTK_FIXED, east=0.0, north=0.0, h_acc=0.02, **kw) -> bytes:
    return GnssWriter(*REF).encode(t, east, north, fix=fix, h_acc_m=h_acc, **kw)


def test_nav_pvt_solution_types_and_accuracy():
    p = GnssParser(*REF)
    cases = [(FixType.RTK_FIXED, 0.014), (FixType.RTK_FLOAT, 0.25), (FixType.STANDALONE, 1.7),
             (FixType.DGPS, 0.6), (FixType.NONE, 1.0)]
    data = b"".join(_pvt(0.1 * i, fix, 3.0, 4.0, acc) for i, (fix, acc) in enumerate(cases))
    fixes = p.feed(data, stamp=7.5)
    assert [f.fix for f in fixes] == [c[0] for c in cases]
    for f, (fix, acc) in zip(fixes[:4], cases):
        assert f.h_acc_m == pytest.approx(acc, abs=1e-3)
        assert (f.east, f.north) == pytest.approx((3.0, 4.0), abs=0.012)  # 1e-7 deg LSB
    assert math.isinf(fixes[4].h_acc_m) and fixes[4].east == 0.0
    assert all(f.stamp == 7.5 and f.trace == (("gnss", 7.5),) for f in fixes)
    assert p.stats.parse_errors == 0 and p.stats.skipped_bytes == 0


def test_nav_pvt_speed_and_course_in_map_frame():
    p = GnssParser(*REF)
    f, = p.feed(_pvt(0.0, speed_mps=7.25, course_rad=math.radians(100.0)), 0.0)
    assert f.speed_mps == pytest.approx(7.25, abs=1e-3)
    assert f.course_rad == pytest.approx(math.radians(100.0), abs=1e-6)  # CCW from east
    raw = UBXMessage("NAV", "NAV-PVT", GET, fixType=3, gnssFixOk=1, lat=REF[0], lon=REF[1],
                     height=100_000, hAcc=20, headMot=90.0, gSpeed=1000).serialize()
    f, = p.feed(raw, 0.0)
    assert f.course_rad == pytest.approx(0.0, abs=1e-9)  # heading 90° (east) = map yaw 0


def test_nmea_gga_quality_and_rmc_speed():
    p = GnssParser(*REF)
    enu = LocalEnu(*REF)
    lat, lon, h = enu.to_geodetic(-20.0, 35.0, 0.5)
    fixes = []
    for i, (q, fix) in enumerate([(FixType.RTK_FIXED, FixType.RTK_FIXED),
                                  (FixType.RTK_FLOAT, FixType.RTK_FLOAT),
                                  (FixType.STANDALONE, FixType.STANDALONE)]):
        utc = UTC.replace(microsecond=100_000 * i)
        data = nmea_rmc(lat, lon, utc, fix=q, speed_mps=5.0, course_rad=-1.0)
        data += nmea_gga(lat, lon, h, utc, fix=q, hdop=0.8)
        got = p.feed(data, float(i))
        assert len(got) == 1
        fixes += got
    assert [f.fix for f in fixes] == [FixType.RTK_FIXED, FixType.RTK_FLOAT, FixType.STANDALONE]
    assert [f.h_acc_m for f in fixes] == [0.02, 0.2, 1.5]  # nominal × max(HDOP, 1)
    for f in fixes:
        assert (f.east, f.north, f.up) == pytest.approx((-20.0, 35.0, 0.5), abs=2e-3)
        assert f.speed_mps == pytest.approx(5.0, abs=1e-3)
        assert f.course_rad == pytest.approx(-1.0, abs=1e-3)
    # GGA quality 4 / 5 are RTK fixed / float on the wire
    assert b",4," in nmea_gga(lat, lon, h, UTC, fix=FixType.RTK_FIXED)
    assert b",5," in nmea_gga(lat, lon, h, UTC, fix=FixType.RTK_FLOAT)


def test_rmc_only_stream_gives_fixes_after_first_epoch():
    p = GnssParser(*REF)
    fixes = []
    for i in range(4):
        lat, lon, _ = LocalEnu(*REF).to_geodetic(float(i), 0.0)
        fixes += p.feed(nmea_rmc(lat, lon, UTC.replace(microsecond=100_000 * i),
                                 fix=FixType.RTK_FIXED, speed_mps=2.0), float(i))
    assert [round(f.east, 2) for f in fixes] == [1.0, 2.0, 3.0]
    assert all(f.fix is FixType.RTK_FIXED for f in fixes)


def test_ubx_and_nmea_of_the_same_epochs_report_each_epoch_once():
    w = GnssWriter(*REF, protocol="ubx+nmea")
    p = GnssParser(*REF)
    fixes = []
    for k in range(10):
        fixes += p.feed(w.encode(0.1 * k, 0.5 * k, 0.0, speed_mps=5.0), 0.1 * k)
    assert len(fixes) == 10
    assert [round(f.east, 1) for f in fixes] == [0.5 * k for k in range(10)]
    assert p.stats.ubx_messages == 10 and p.stats.nmea_messages == 20
    assert p.stats.duplicate_epochs == 20
    # NMEA takes over when NAV-PVT stops for more than a second
    wn = GnssWriter(*REF, protocol="nmea")
    assert p.feed(wn.encode(1.5, 9.0, 0.0), 1.5) == []
    late, = p.feed(wn.encode(2.5, 9.0, 0.0), 2.5)
    assert late.east == pytest.approx(9.0, abs=2e-3)


def _mixed_stream() -> tuple[bytes, int]:
    """UBX and NMEA epochs with garbage, a truncated UBX, a truncated NMEA, a corrupt
    checksum and a false UBX sync with a huge length; returns (bytes, valid epoch count)."""
    wu, wn = GnssWriter(*REF, protocol="ubx"), GnssWriter(*REF, protocol="nmea")
    parts = [b"\x00\xffjunk\xb5", wu.encode(0.0, 1.0, 0.0)]
    parts += [b"$$\xb5\x62", wu.encode(0.1, 2.0, 0.0)[:40]]  # truncated UBX
    parts += [wu.encode(0.2, 3.0, 0.0), b"$GNGGA,100000.30,49"]  # truncated NMEA
    parts += [wn.encode(3.3, 4.0, 0.0)]  # RMC + GGA (3 s later: NMEA fallback)
    bad = bytearray(wu.encode(3.4, 5.0, 0.0))
    bad[20] ^= 0xFF  # corrupt payload: checksum fails
    parts += [bytes(bad), b"\xb5\x62\x01\x07\xff\xff", wu.encode(3.5, 6.0, 0.0)]
    parts += [b"\r\n\r\n$GPXYZ,1*00\r\n", wn.encode(6.6, 7.0, 0.0), b"\xd3\x00\x13garbage"]
    parts += [wu.encode(6.7, 8.0, 0.0)]
    return b"".join(parts), 6


@pytest.mark.parametrize("chunk", [1, 7, 64, 100_000])
def test_mixed_stream_with_garbage_and_truncation_loses_no_valid_message(chunk):
    data, n_valid = _mixed_stream()
    p = GnssParser(*REF)
    fixes = []
    for i in range(0, len(data), chunk):
        fixes += p.feed(data[i : i + chunk], float(i))
    assert [round(f.east, 2) for f in fixes] == [1.0, 3.0, 4.0, 6.0, 7.0, 8.0]
    assert len(fixes) == n_valid
    assert p.stats.ubx_messages == 4 and p.stats.nmea_messages == 4
    assert p.stats.parse_errors >= 5  # $$, truncated UBX, truncated NMEA, checksum, $GPXYZ...
    assert p.stats.skipped_bytes > 10
    assert p.last_error


def test_false_sync_with_huge_length_does_not_stall_the_stream():
    p = GnssParser(*REF)
    fixes = p.feed(b"\xb5\x62\x01\x07\xff\xff" + _pvt(0.0, east=2.0), 0.0)
    assert len(fixes) == 1 and fixes[0].east == pytest.approx(2.0, abs=0.01)
    assert p.stats.parse_errors == 1


def test_reference_defaults_to_first_fix():
    p = GnssParser()
    w = GnssWriter(*REF)
    f0, = p.feed(w.encode(0.0, 100.0, -50.0, 2.0), 0.0)
    f1, = p.feed(w.encode(0.1, 103.0, -46.0, 2.0), 0.1)
    assert (f0.east, f0.north, f0.up) == (0.0, 0.0, 0.0)
    assert (f1.east, f1.north) == pytest.approx((3.0, 4.0), abs=0.015)
    assert p.enu is not None and p.enu.lat0_deg == pytest.approx(f0.lat_deg)


# --- serial over a pseudo-terminal ---------------------------------------------------------------


def _wait(pred, timeout_s=10.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False


def test_serial_over_pty_parses_mixed_stream_and_recovers_after_replug(tmp_path):
    link = tmp_path / "ttyGNSS"
    pty = PtyPort(link)
    reader = SerialGnss(str(link), 115200, GnssParser(*REF), backoff_s=0.02, backoff_max_s=0.1)
    reader.start()
    try:
        assert _wait(lambda: reader.connected)
        data, n_valid = _mixed_stream()
        pty.write(data)
        got: list[GnssFix] = []
        assert _wait(lambda: got.extend(reader.poll()) or len(got) >= n_valid)
        assert [round(f.east, 2) for f in got] == [1.0, 3.0, 4.0, 6.0, 7.0, 8.0]
        assert reader.health()["fix"] == "RTK_FIXED" and reader.health()["connected"]

        pty.close()  # unplug
        assert _wait(lambda: not reader.connected)
        assert reader.disconnects == 1
        time.sleep(0.2)  # a few failed reopen attempts with backoff
        assert reader.reconnects == 0
        pty = PtyPort(link)  # replug: a new device at the same path
        assert _wait(lambda: reader.connected)
        assert reader.reconnects == 1
        pty.write(_pvt(10.0, east=42.0))
        after: list[GnssFix] = []
        assert _wait(lambda: after.extend(reader.poll()) or len(after) >= 1)
        assert after[0].east == pytest.approx(42.0, abs=0.01)
        h = reader.health()
        assert h["reconnects"] == 1 and h["parse_errors"] >= 5 and 0 <= h["fix_age_s"] < 10
    finally:
        reader.stop()
        pty.close()


# --- node ----------------------------------------------------------------------------------------


def test_gnss_node_dataplane_keeps_chunk_stamp_and_trace():
    node = GnssNode("gnss", {"ref_lat_deg": REF[0], "ref_lon_deg": REF[1], "ref_alt_m": REF[2]})
    node.configure(NodeContext(seed=1))
    assert GnssNode.period_s(node.params) is None
    w = GnssWriter(*REF)
    chunk = SerialChunk(stamp=1.0, trace=(("gnss", 1.0),), data=w.encode(1.0, 5.0, 6.0))
    node.on_input("serial", chunk, now=1.05)
    assert node.drain() == []  # inactive: no output
    node.activate()
    data = w.encode(1.1, 5.5, 6.0, fix=FixType.RTK_FLOAT, h_acc_m=0.3)
    node.on_input("serial", SerialChunk(stamp=1.1, trace=(("gnss", 1.1),), data=data[:30]), 1.15)
    node.on_input("serial", SerialChunk(stamp=1.2, trace=(("gnss", 1.2),), data=data[30:]), 1.25)
    (port, fix), = node.drain()
    assert port == "fix" and fix.fix is FixType.RTK_FLOAT
    assert fix.stamp == 1.2 and fix.trace == (("gnss", 1.2),)
    assert (fix.east, fix.north) == pytest.approx((5.5, 6.0), abs=0.012)
    h = node.health()
    assert h["fix"] == "RTK_FLOAT" and h["fix_age_s"] == pytest.approx(0.05)
    assert h["h_acc_m"] == pytest.approx(0.3) and h["fixes"] == 2 and h["parse_errors"] == 0


def test_gnss_node_serial_mode_reads_pty(tmp_path):
    pty = PtyPort(tmp_path / "tty0")
    node = GnssNode("rtk", {"source": "serial", "port": pty.path, "rate_hz": 20.0,
                            "reconnect_backoff_s": 0.02})
    assert GnssNode.period_s(node.params) == pytest.approx(0.05)
    node.configure(NodeContext())
    node.activate()
    try:
        assert _wait(lambda: node.reader.connected)
        pty.write(_pvt(0.0, east=1.0) + _pvt(0.1, east=2.0))
        out = []

        def tick():
            node.on_timer(now=100.0)
            out.extend(node.drain())
            return len(out) >= 2

        assert _wait(tick)
        assert [round(m.east, 2) for _, m in out] == [0.0, 1.0]  # origin at the first fix
        assert all(m.stamp <= 100.0 and m.trace == (("rtk", m.stamp),) for _, m in out)
        h = node.health()
        assert h["connected"] and h["reconnects"] == 0 and h["fix"] == "RTK_FIXED"
    finally:
        node.shutdown()
        pty.close()
    assert node.reader._thread is None


def test_gnss_node_rejects_bad_params():
    with pytest.raises(ValueError):
        GnssNode("g", {"ref_lat_deg": 123.0})
    with pytest.raises(ValueError):
        GnssNode("g", {"source": "usb"})


def test_nav_pvt_bytes_match_pyubx2_serialisation():
    lat, lon, h = 49.3267123, 8.5656789, 123.456
    utc = datetime(2026, 8, 1, 10, 20, 30, 400_000, tzinfo=timezone.utc)
    ours = nav_pvt(lat, lon, h, utc, fix=FixType.RTK_FLOAT, h_acc_m=0.153, num_sv=17,
                   speed_mps=3.21, course_rad=math.radians(30.0))
    lat_i, lon_i = round(lat * 1e7), round(lon * 1e7)
    head_i = round(60.0 * 1e5)  # course 30° CCW from east = heading 60° from north
    # GPS time of week: 2026-08-01 is a Saturday; 10:20:30.4 UTC + 18 leap seconds
    itow = ((6 * 24 + 10) * 3600 + 20 * 60 + 48) * 1000 + 400
    # pyubx2 truncates scaled values: give it the middle of each integer step
    ref = UBXMessage(
        "NAV", "NAV-PVT", GET, iTOW=itow,
        year=2026, month=8, day=1, hour=10, min=20, second=30, nano=400_000_000, validDate=1,
        validTime=1, fullyResolved=1, tAcc=20, fixType=3, gnssFixOk=1, diffSoln=1, carrSoln=1,
        numSV=17, lon=(lon_i + 0.5) * 1e-7, lat=(lat_i + 0.5) * 1e-7, height=123456,
        hMSL=123456, hAcc=153, vAcc=306, velN=round(3210 * math.sin(math.radians(30))),
        velE=round(3210 * math.cos(math.radians(30))), velD=0, gSpeed=3210,
        headMot=(head_i + 0.5) * 1e-5, sAcc=100, headAcc=1.0 + 5e-6, pDOP=1.2 + 5e-3,
    ).serialize()
    assert ours == ref


def test_simulated_receiver_through_gnss_node_matches_truth():
    from fsactors.sim.sensors import SensorsConfig, SensorSuite, Truth

    cfg = SensorsConfig(**{k: {"enabled": k == "gnss"} for k in ("imu", "mag", "wheels",
                                                                  "perception")},
                        gnss={"protocol": "ubx+nmea", "sigma_fixed_m": 1e-3})
    g = cfg.gnss
    suite = SensorSuite(cfg, np.random.default_rng(0))
    node = GnssNode("gnss", {"ref_lat_deg": g.ref_lat_deg, "ref_lon_deg": g.ref_lon_deg,
                             "ref_alt_m": g.ref_alt_m})
    node.configure(NodeContext())
    node.activate()
    for k in range(0, 101):
        t = 0.01 * k
        for m in suite.sample(t, Truth(x=100.0 + 5.0 * t, y=-30.0, yaw=0.0, v=5.0)):
            node.on_input("serial", m, now=t)
    fixes = [m for _, m in node.drain()]
    assert len(fixes) == 10  # 10 Hz, 50 ms dead time: stamps 0.0 … 0.9
    for f in fixes:
        assert f.trace == (("gnss", f.stamp),) and f.fix is FixType.RTK_FIXED
        assert (f.east, f.north) == pytest.approx((100.0 + 5.0 * f.stamp, -30.0), abs=0.012)
        assert f.speed_mps == pytest.approx(5.0, abs=0.2)
    assert node.parser.stats.duplicate_epochs == 20 and node.parser.stats.parse_errors == 0


# --- out-of-range fixes ----------------------------------------------------------------------


@pytest.mark.parametrize("lat, lon, why", [(150.0, 8.5, "latitude"), (99.0, 8.5, "latitude"),
                                           (-90.5, 8.5, "latitude"), (49.3, 200.0, "longitude")])
def test_nav_pvt_with_a_position_off_the_globe_is_refused_and_counted(lat, lon, why):
    p = GnssParser(*REF)
    bad = nav_pvt(lat, lon, 100.0, UTC, fix=FixType.RTK_FIXED, h_acc_m=0.02)
    good = _pvt(1.0, east=2.0)
    fixes = p.feed(bad + good, 0.5)
    assert [f.east for f in fixes] == [pytest.approx(2.0, abs=0.01)]  # the next one still comes
    assert p.stats.invalid_fixes == 1 and p.stats.parse_errors == 0
    assert why in p.last_error and "RTK_FIXED" in p.last_error


def test_simulated_receiver_reports_at_least_a_millimetre_so_no_fix_is_refused():
    p = GnssParser(*REF)
    lat, lon, h = LocalEnu(*REF).to_geodetic(1.0, 2.0, 0.0)
    f, = p.feed(nav_pvt(lat, lon, h, UTC, fix=FixType.RTK_FIXED, h_acc_m=1e-4), 0.0)
    assert f.h_acc_m == pytest.approx(1e-3) and p.stats.invalid_fixes == 0


@pytest.mark.parametrize("hdop", [float("nan"), float("inf")])
def test_gga_with_a_non_finite_hdop_is_refused_not_given_a_nan_accuracy(hdop):
    p = GnssParser(*REF)
    lat, lon, h = LocalEnu(*REF).to_geodetic(1.0, 2.0, 0.0)
    assert p.feed(nmea_gga(lat, lon, h, UTC, fix=FixType.RTK_FIXED, hdop=hdop), 0.0) == []
    assert p.stats.invalid_fixes == 1 and "accuracy" in p.last_error
    f, = p.feed(nmea_gga(lat, lon, h, UTC.replace(second=1), fix=FixType.RTK_FIXED), 1.0)
    assert f.h_acc_m == pytest.approx(0.02)


def test_gnss_node_reports_invalid_fixes_in_its_health():
    node = GnssNode("gnss", {"ref_lat_deg": REF[0], "ref_lon_deg": REF[1], "ref_alt_m": REF[2]})
    node.configure(NodeContext())
    node.activate()
    bad = nav_pvt(99.0, REF[1], 100.0, UTC, fix=FixType.RTK_FIXED, h_acc_m=0.02)
    node.on_input("serial", SerialChunk(stamp=0.0, data=bad + _pvt(0.1)), now=0.0)
    assert len(node.drain()) == 1 and node.health()["invalid_fixes"] == 1
