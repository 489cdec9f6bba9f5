"""Simulated u-blox receiver: encodes positions as the bytes a ZED-F9P sends (UBX NAV-PVT packed
with struct and checked against pyubx2 in the tests; NMEA GGA/RMC with pynmeagps in
high-precision mode), and a pseudo-terminal that stands in for its serial port, so the real
driver (:mod:`fsactors.hw.gnss`) reads the simulation through pyserial.

Positions are given in the map frame (local ENU, metres) and converted with
:class:`fsactors.hw.gnss.LocalEnu` at a reference point; ``course_rad`` is the map-frame
direction of motion (CCW from east).
"""

from __future__ import annotations

import itertools
import math
import os
import struct
import tty
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Literal

from pynmeagps import NMEAMessage
from pyubx2 import GET

from fsactors.hw.gnss import LocalEnu
from fsactors.messages import FixType

GPS_EPOCH = datetime(1980, 1, 6, tzinfo=timezone.utc)
GPS_LEAP_S = 18  # GPS − UTC since 2017
_LEAP = timedelta(seconds=GPS_LEAP_S)
_CARRIER = {FixType.RTK_FLOAT: 1, FixType.RTK_FIXED: 2}  # NAV-PVT carrSoln
DEFAULT_UTC0 = datetime(2026, 8, 1, 10, 0, 0, tzinfo=timezone.utc)

_GGA_QUALITY = {FixType.NONE: 0, FixType.STANDALONE: 1, FixType.DGPS: 2, FixType.RTK_FIXED: 4,
                FixType.RTK_FLOAT: 5}
_RMC_MODE = {FixType.NONE: "N", FixType.STANDALONE: "A", FixType.DGPS: "D",
             FixType.RTK_FIXED: "R", FixType.RTK_FLOAT: "F"}


def _heading_deg(course_rad: float) -> float:
    """Map-frame course (rad CCW from east) → receiver heading (deg clockwise from north)."""
    return (90.0 - math.degrees(course_rad)) % 360.0


_PVT = struct.Struct("<IHBBBBBBIiBBBBiiiiIIiiiiiIIHHIihH")  # UBX NAV-PVT payload, 92 bytes
_U4_MAX = 2**32 - 1


def _ubx_frame(cls: int, msg_id: int, payload: bytes) -> bytes:
    """A UBX frame: sync, class, id, length, payload, 8-bit Fletcher checksum."""
    body = bytes((cls, msg_id)) + len(payload).to_bytes(2, "little") + payload
    # CK_A is the byte sum, CK_B the sum of CK_A's running values, both mod 256
    return b"\xb5\x62" + body + bytes((sum(body) & 0xFF, sum(itertools.accumulate(body)) & 0xFF))


def nav_pvt(lat_deg: float, lon_deg: float, height_m: float, utc: datetime, *, fix: FixType,
            h_acc_m: float, num_sv: int = 24, speed_mps: float = 0.0,
            course_rad: float = 0.0) -> bytes:
    """One UBX NAV-PVT frame (the u-blox interface description's layout; byte-identical to
    pyubx2's ``UBXMessage("NAV", "NAV-PVT", GET, ...).serialize()``, much faster). ``height_m``
    is ellipsoidal (also sent as hMSL); NONE sends a no-fix report."""
    ok = fix is not FixType.NONE
    gps = utc + _LEAP - GPS_EPOCH
    itow_ms = round(gps.total_seconds() * 1000) % (7 * 86400 * 1000)
    # a receiver never reports 0 mm (the driver refuses it as no accuracy): 1 mm at the least
    h_acc_mm = min(max(round(h_acc_m * 1000), 1), _U4_MAX) if ok else _U4_MAX
    carr = _CARRIER.get(fix, 0)
    flags = int(ok) | int(fix >= FixType.DGPS) << 1 | carr << 6
    valid = 0b0111  # validDate, validTime, fullyResolved
    payload = _PVT.pack(
        itow_ms, utc.year, utc.month, utc.day, utc.hour, utc.minute, utc.second, valid,
        20, utc.microsecond * 1000, 3 if ok else 0, flags, 0, num_sv if ok else 0,
        round(lon_deg * 1e7), round(lat_deg * 1e7), round(height_m * 1000),
        round(height_m * 1000), h_acc_mm, min(2 * h_acc_mm, _U4_MAX),
        round(speed_mps * math.sin(course_rad) * 1000),
        round(speed_mps * math.cos(course_rad) * 1000), 0, round(speed_mps * 1000),
        round(_heading_deg(course_rad) * 1e5), 100, 100_000, 120, 0, 0, 0, 0, 0)
    return _ubx_frame(0x01, 0x07, payload)


def nmea_gga(lat_deg: float, lon_deg: float, height_m: float, utc: datetime, *, fix: FixType,
             num_sv: int = 24, hdop: float = 0.8, geoid_sep_m: float = 47.0) -> bytes:
    """One $GNGGA sentence (7-decimal minutes); altitude is MSL = ``height_m`` − geoid sep."""
    return NMEAMessage(
        "GN", "GGA", GET, hpnmeamode=True, time=utc.time(), lat=lat_deg, lon=lon_deg,
        quality=_GGA_QUALITY[fix], numSV=num_sv, HDOP=hdop, alt=round(height_m - geoid_sep_m, 3),
        altUnit="M", sep=geoid_sep_m, sepUnit="M",
    ).serialize()


def nmea_rmc(lat_deg: float, lon_deg: float, utc: datetime, *, fix: FixType,
             speed_mps: float = 0.0, course_rad: float = 0.0) -> bytes:
    """One $GNRMC sentence: speed in knots, course in degrees true."""
    return NMEAMessage(
        "GN", "RMC", GET, hpnmeamode=True, time=utc.time(), date=utc.date(),
        status="A" if fix is not FixType.NONE else "V", lat=lat_deg, lon=lon_deg,
        spd=round(speed_mps * 3600.0 / 1852.0, 3), cog=round(_heading_deg(course_rad), 2),
        posMode=_RMC_MODE[fix],
    ).serialize()


Protocol = Literal["ubx", "nmea", "ubx+nmea"]


class GnssWriter:
    """Encodes map-frame positions as one receiver epoch of bytes.

    ``t`` (run-clock seconds) maps to UTC ``utc0 + t``; the epoch time is rounded to 10 ms, as a
    receiver's measurement epochs are. With both protocols, NAV-PVT comes first in each epoch.
    """

    def __init__(self, ref_lat_deg: float, ref_lon_deg: float, ref_alt_m: float = 0.0,
                 protocol: Protocol = "ubx", utc0: datetime = DEFAULT_UTC0):
        if protocol not in ("ubx", "nmea", "ubx+nmea"):
            raise ValueError(f"unknown GNSS protocol {protocol!r}")
        self.enu = LocalEnu(ref_lat_deg, ref_lon_deg, ref_alt_m)
        self.protocol = protocol
        self.utc0 = utc0

    def encode(self, t: float, east: float, north: float, up: float = 0.0, *,
               fix: FixType = FixType.RTK_FIXED, h_acc_m: float = 0.02, num_sv: int = 24,
               speed_mps: float = 0.0, course_rad: float = 0.0) -> bytes:
        """Bytes of one epoch at run time ``t`` for the position (east, north, up) in metres."""
        utc = self.utc0 + timedelta(milliseconds=round(t * 100) * 10)
        lat, lon, h = map(float, self.enu.to_geodetic(east, north, up))
        out = b""
        if "ubx" in self.protocol:
            out += nav_pvt(lat, lon, h, utc, fix=fix, h_acc_m=h_acc_m, num_sv=num_sv,
                           speed_mps=speed_mps, course_rad=course_rad)
        if "nmea" in self.protocol:
            out += nmea_rmc(lat, lon, utc, fix=fix, speed_mps=speed_mps, course_rad=course_rad)
            out += nmea_gga(lat, lon, h, utc, fix=fix, num_sv=num_sv)
        return out


class PtyPort:
    """A pseudo-terminal pair in raw mode: write receiver bytes to the master, and open
    :attr:`path` (the slave, or a symlink to it) with pyserial as if it were the device.

    With ``link``, the symlink is (re)pointed atomically at this pty's slave, so closing one
    ``PtyPort`` and opening another at the same ``link`` simulates unplugging and replugging.
    """

    def __init__(self, link: str | Path | None = None):
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no CR/LF translation: bytes pass unchanged
        self.slave_name = os.ttyname(self._slave)
        self.path = str(link) if link is not None else self.slave_name
        if link is not None:
            tmp = Path(f"{link}.tmp{os.getpid()}")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(self.slave_name)
            os.replace(tmp, link)
        self.closed = False

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self.master, view):]

    def close(self) -> None:
        """Close both ends: a reader of the slave sees the device disappear."""
        if not self.closed:
            os.close(self.master)
            os.close(self._slave)
            self.closed = True

    def __enter__(self) -> PtyPort:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
