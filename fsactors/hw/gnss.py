"""u-blox ZED-F9P RTK-GNSS driver: a byte-stream parser (UBX NAV-PVT, NMEA GGA/RMC fallback),
WGS84 geodetic ↔ local ENU conversion, and a pyserial reader with reconnect.

Frames: the map frame is local ENU (x east, y north, z up, metres) with its origin at a reference
point, by default the first valid fix. ``course_rad`` of a :class:`GnssFix` is the direction of
motion in the map frame, counter-clockwise from east (the receiver reports clockwise from north).
Heights are ellipsoidal (WGS84), so the ENU conversion is exact.
"""

from __future__ import annotations

import collections
import io
import math
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import serial
from pynmeagps import NMEAMessage
from pyubx2 import (ERR_RAISE, GET, NMEA_PROTOCOL, SET_LAYER_RAM, TXN_NONE, UBX_PROTOCOL,
                    UBXMessage, UBXReader)
from pyubx2.ubxtypes_core import UBX_CLASSES

from fsactors.messages import FixType, GnssFix

# --- WGS84 geodesy -------------------------------------------------------------------------------

WGS84_A = 6378137.0  # semi-major axis, m
WGS84_F = 1.0 / 298.257223563  # flattening
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared


def _xp(*values):
    """``math`` for scalars (fast), ``numpy`` for arrays; the formulas below work with both."""
    return math if all(type(v) is float or np.ndim(v) == 0 for v in values) else np


def geodetic_to_ecef(lat_deg, lon_deg, h_m):
    """WGS84 latitude/longitude (deg) and ellipsoidal height (m) → ECEF x, y, z (m)."""
    xp = _xp(lat_deg, lon_deg, h_m)
    if xp is np:
        lat_deg, lon_deg, h_m = np.broadcast_arrays(*(np.asarray(v, float)
                                                      for v in (lat_deg, lon_deg, h_m)))
    lat, lon = xp.radians(lat_deg), xp.radians(lon_deg)
    n = WGS84_A / xp.sqrt(1.0 - WGS84_E2 * xp.sin(lat) ** 2)
    x = (n + h_m) * xp.cos(lat) * xp.cos(lon)
    y = (n + h_m) * xp.cos(lat) * xp.sin(lon)
    z = (n * (1.0 - WGS84_E2) + h_m) * xp.sin(lat)
    return x, y, z


def ecef_to_geodetic(x, y, z):
    """ECEF (m) → WGS84 latitude, longitude (deg), ellipsoidal height (m). Fixed-point iteration
    on latitude; converges below 1e-12 rad within a few steps for points near the surface."""
    xp = _xp(x, y, z)
    if xp is np:
        x, y, z = np.broadcast_arrays(*(np.asarray(v, float) for v in (x, y, z)))
    p = xp.hypot(x, y)
    lat = xp.atan2(z, p * (1.0 - WGS84_E2))
    h = 0.0 * p
    for _ in range(6):
        n = WGS84_A / xp.sqrt(1.0 - WGS84_E2 * xp.sin(lat) ** 2)
        h = p / xp.cos(lat) - n
        lat = xp.atan2(z, p * (1.0 - WGS84_E2 * n / (n + h)))
    return xp.degrees(lat), xp.degrees(xp.atan2(y, x)), h


class LocalEnu:
    """A local east-north-up tangent frame at a WGS84 reference point (deg, deg, m)."""

    def __init__(self, lat0_deg: float, lon0_deg: float, h0_m: float = 0.0):
        if not (math.isfinite(lat0_deg) and math.isfinite(lon0_deg) and math.isfinite(h0_m)):
            raise ValueError(f"ENU reference must be finite, got {lat0_deg}, {lon0_deg}, {h0_m}")
        if not (-90.0 <= lat0_deg <= 90.0 and -180.0 <= lon0_deg <= 180.0):
            raise ValueError(f"ENU reference out of range: lat {lat0_deg}, lon {lon0_deg}")
        self.lat0_deg, self.lon0_deg, self.h0_m = lat0_deg, lon0_deg, h0_m
        self._origin = geodetic_to_ecef(float(lat0_deg), float(lon0_deg), float(h0_m))
        sl, cl = math.sin(math.radians(lat0_deg)), math.cos(math.radians(lat0_deg))
        so, co = math.sin(math.radians(lon0_deg)), math.cos(math.radians(lon0_deg))
        # rows: east, north, up unit vectors in ECEF
        self._rot = ((-so, co, 0.0), (-sl * co, -sl * so, cl), (cl * co, cl * so, sl))

    def to_enu(self, lat_deg, lon_deg, h_m):
        """Geodetic (deg, deg, m) → (east, north, up) in metres; scalars or arrays."""
        x, y, z = geodetic_to_ecef(lat_deg, lon_deg, h_m)
        dx, dy, dz = x - self._origin[0], y - self._origin[1], z - self._origin[2]
        return tuple(r[0] * dx + r[1] * dy + r[2] * dz for r in self._rot)

    def to_geodetic(self, east, north, up=0.0):
        """(east, north, up) in metres → geodetic (lat deg, lon deg, h m); scalars or arrays."""
        if _xp(east, north, up) is np:
            east, north, up = np.broadcast_arrays(*(np.asarray(v, float)
                                                    for v in (east, north, up)))
        (e0, e1, e2), (n0, n1, n2), (u0, u1, u2) = self._rot  # ECEF = rotᵀ · enu + origin
        x = e0 * east + n0 * north + u0 * up + self._origin[0]
        y = e1 * east + n1 * north + u1 * up + self._origin[1]
        z = e2 * east + n2 * north + u2 * up + self._origin[2]
        return ecef_to_geodetic(x, y, z)


# --- stream parser -------------------------------------------------------------------------------

#: nominal horizontal 1-sigma (m) per solution type, used where the message carries no accuracy
#: (NMEA), scaled by max(HDOP, 1)
NOMINAL_H_ACC_M = {
    FixType.RTK_FIXED: 0.02,
    FixType.RTK_FLOAT: 0.2,
    FixType.DGPS: 0.7,
    FixType.STANDALONE: 1.5,
    FixType.NONE: float("inf"),
}
_GGA_QUALITY = {1: FixType.STANDALONE, 2: FixType.DGPS, 4: FixType.RTK_FIXED, 5: FixType.RTK_FLOAT}
_RMC_MODE = {"A": FixType.STANDALONE, "D": FixType.DGPS, "R": FixType.RTK_FIXED,
             "F": FixType.RTK_FLOAT}
_UBX_HDR = b"\xb5\x62"
MAX_UBX_PAYLOAD = 2048  # bytes; a longer declared length is taken as a false sync
MAX_NMEA_LEN = 256  # bytes; a '$' without a line end within this is taken as garbage
PVT_PRIORITY_S = 1.0  # NMEA epochs this close to the latest NAV-PVT epoch are not reported
_DAY = 8_640_000  # 10 ms units per day


class _Window(io.RawIOBase):
    """A read-only view of a bytearray from a position; records when a read ran past the end."""

    def __init__(self, buf: bytearray, pos: int):
        self.buf, self.pos, self.short = buf, pos, False

    def read(self, size: int = -1) -> bytes:
        end = len(self.buf) if size < 0 else self.pos + size
        if end > len(self.buf):
            self.short = True
        out = bytes(self.buf[self.pos : end])
        self.pos += len(out)
        return out

    def readline(self, size: int = -1) -> bytes:
        nl = self.buf.find(b"\n", self.pos)
        if nl < 0:
            self.short = True
            return self.read()
        return self.read(nl + 1 - self.pos)


def _epoch_key(hour: int, minute: int, second: float) -> int:
    """UTC time of day in units of 10 ms, to match one receiver epoch across protocols."""
    return round((hour * 3600 + minute * 60 + second) * 100) % _DAY


def _course_map(course_deg_cw_north: float) -> float:
    """Receiver course (deg clockwise from north) → map-frame course (rad CCW from east, ±π)."""
    return math.remainder(math.pi / 2 - math.radians(course_deg_cw_north), 2 * math.pi)


@dataclass
class ParserStats:
    """Counters of a :class:`GnssParser`."""

    ubx_messages: int = 0
    nmea_messages: int = 0
    fixes: int = 0
    parse_errors: int = 0  # framed messages rejected (checksum, bad header, bad field)
    skipped_bytes: int = 0  # bytes outside any message (garbage, unsupported protocols)
    duplicate_epochs: int = 0  # NMEA messages not reported because NAV-PVT covers the epoch
    invalid_fixes: int = 0  # well-formed fixes refused: position or accuracy out of range


class GnssParser:
    """Feed raw receiver bytes, get :class:`GnssFix` messages.

    UBX NAV-PVT is the primary source. NMEA GGA (with speed/course from the RMC of the same
    epoch) is the fallback, reported only for epochs more than ``PVT_PRIORITY_S`` from the
    latest NAV-PVT epoch, so a stream carrying both reports each epoch once (NAV-PVT first in an
    epoch, as the simulated receiver sends it). RMC alone gives fixes in a stream without GGA
    (noticed when an epoch's RMC is not followed by its GGA: the first such epoch is lost).
    Garbage bytes are skipped; a rejected or truncated message costs one byte of
    resynchronisation, so a valid message that follows is
    never lost. An incomplete message at the end of the data waits for the next :meth:`feed`
    (a false sync of a known class and plausible length can delay, not lose, what follows).

    ``ref_*``: the map-frame origin; parts left ``None`` are taken from the first valid fix.
    """

    def __init__(self, ref_lat_deg: float | None = None, ref_lon_deg: float | None = None,
                 ref_alt_m: float | None = None, sensor: str = "gnss"):
        self._ref = (ref_lat_deg, ref_lon_deg, ref_alt_m)
        self.enu: LocalEnu | None = None
        if ref_lat_deg is not None and ref_lon_deg is not None and ref_alt_m is not None:
            self.enu = LocalEnu(ref_lat_deg, ref_lon_deg, ref_alt_m)
        self.sensor = sensor
        self.stats = ParserStats()
        self.last_error = ""
        self._buf = bytearray()
        self._pvt_epoch: int | None = None
        self._rmc: dict[int, tuple[float, float]] = {}  # epoch → (speed m/s, course rad)
        self._seen_gga = False
        self._rmc_only = False

    def feed(self, data: bytes, stamp: float) -> list[GnssFix]:
        """Parse ``data`` (appended to any incomplete remainder); fixes are stamped ``stamp``
        (run-clock seconds at which the bytes arrived) with the trace ``((sensor, stamp),)``."""
        self._buf += data
        fixes: list[GnssFix] = []
        pos = 0
        while True:
            pos = self._next_sync(pos)
            if pos >= len(self._buf):
                break
            win = _Window(self._buf, pos)
            reader = UBXReader(win, protfilter=UBX_PROTOCOL | NMEA_PROTOCOL,
                               quitonerror=ERR_RAISE, msgmode=GET)
            try:
                _, parsed = reader.read()
            except Exception as err:  # noqa: BLE001 - pyubx2/pynmeagps raise many types
                if win.short and not self._overlong(pos):
                    break  # incomplete: wait for more bytes
                self._reject(err)
                pos += 1
                continue
            if win.short:  # ran out of bytes mid-message
                if self._overlong(pos):
                    self._reject(ValueError("over-long message"))
                    pos += 1
                    continue
                break
            try:
                fix = self._handle(parsed, stamp)
            except (TypeError, ValueError, AttributeError) as err:
                self._reject(err)
                pos += 1
                continue
            pos = win.pos
            if fix is not None:
                fixes.append(fix)
        del self._buf[:pos]
        return fixes

    # --- framing -------------------------------------------------------------------------------

    def _next_sync(self, pos: int) -> int:
        """Position of the next UBX sync pair or '$' at or after ``pos`` (skipped bytes counted)."""
        candidates = [i for i in (self._buf.find(_UBX_HDR, pos), self._buf.find(b"$", pos))
                      if i >= 0]
        nxt = min(candidates) if candidates else len(self._buf)
        if not candidates and self._buf.endswith(b"\xb5"):
            nxt = len(self._buf) - 1  # a sync pair may be split across feeds
        self.stats.skipped_bytes += nxt - pos
        return nxt

    def _overlong(self, pos: int) -> bool:
        """True if the incomplete message at ``pos`` can never be valid (false sync: unknown
        UBX class or implausible length, or a '$' without a line end)."""
        if self._buf.startswith(_UBX_HDR, pos):
            if len(self._buf) - pos < 3:
                return False
            if bytes(self._buf[pos + 2 : pos + 3]) not in UBX_CLASSES:
                return True
            if len(self._buf) - pos < 6:
                return False
            return int.from_bytes(self._buf[pos + 4 : pos + 6], "little") > MAX_UBX_PAYLOAD
        return len(self._buf) - pos > MAX_NMEA_LEN

    def _reject(self, err: Exception) -> None:
        self.stats.parse_errors += 1
        self.last_error = f"{type(err).__name__}: {err}"

    # --- decoding ------------------------------------------------------------------------------

    def _handle(self, msg: Any, stamp: float) -> GnssFix | None:
        if isinstance(msg, UBXMessage):
            self.stats.ubx_messages += 1
            return self._from_pvt(msg, stamp) if msg.identity == "NAV-PVT" else None
        if isinstance(msg, NMEAMessage):
            self.stats.nmea_messages += 1
            if msg.msgID == "GGA":
                return self._from_gga(msg, stamp)
            if msg.msgID == "RMC":
                return self._from_rmc(msg, stamp)
        return None

    def _from_pvt(self, m: UBXMessage, stamp: float) -> GnssFix:
        self._pvt_epoch = _epoch_key(m.hour, m.min, m.second + m.nano * 1e-9)
        if not m.gnssFixOk or m.fixType not in (2, 3, 4):
            fix = FixType.NONE
        elif m.carrSoln == 2:
            fix = FixType.RTK_FIXED
        elif m.carrSoln == 1:
            fix = FixType.RTK_FLOAT
        else:
            fix = FixType.DGPS if m.diffSoln else FixType.STANDALONE
        return self._make(stamp, m.lat, m.lon, m.height * 1e-3, fix,
                          h_acc=m.hAcc * 1e-3 if fix else float("inf"), num_sv=m.numSV,
                          speed=m.gSpeed * 1e-3, course=_course_map(m.headMot))

    def _nmea_epoch(self, m: NMEAMessage) -> int | None:
        """Epoch key of an NMEA message, or None while NAV-PVT reports the epochs."""
        t = m.time
        key = _epoch_key(t.hour, t.minute, t.second + t.microsecond * 1e-6)
        if self._pvt_epoch is not None and abs(
                (key - self._pvt_epoch + _DAY // 2) % _DAY - _DAY // 2) <= PVT_PRIORITY_S * 100:
            self.stats.duplicate_epochs += 1
            return None
        return key

    def _from_gga(self, m: NMEAMessage, stamp: float) -> GnssFix | None:
        self._seen_gga = True
        key = self._nmea_epoch(m)
        if key is None:
            return None
        fix = _GGA_QUALITY.get(int(m.quality or 0), FixType.NONE)
        speed, course = self._rmc.pop(key, (0.0, 0.0))
        self._rmc.clear()
        hdop = float(m.HDOP) if m.HDOP != "" else 1.0
        alt = float(m.alt or 0.0) + float(m.sep or 0.0)  # MSL + geoid separation = ellipsoidal
        return self._make(stamp, m.lat, m.lon, alt, fix,
                          h_acc=NOMINAL_H_ACC_M[fix] * max(hdop, 1.0),
                          num_sv=int(m.numSV or 0), speed=speed, course=course)

    def _from_rmc(self, m: NMEAMessage, stamp: float) -> GnssFix | None:
        key = self._nmea_epoch(m)
        if key is None:
            return None
        fix = _RMC_MODE.get(m.posMode, FixType.NONE) if m.status == "A" else FixType.NONE
        speed = float(m.spd or 0.0) * 1852.0 / 3600.0  # knots → m/s
        course = _course_map(float(m.cog or 0.0))
        if not self._rmc_only:
            # a previous epoch's RMC never met its GGA: this stream carries no GGA
            self._rmc_only = not self._seen_gga and bool(self._rmc) and key not in self._rmc
        if not self._rmc_only:  # the GGA of this epoch reports the position
            self._rmc = {key: (speed, course)}
            return None
        alt = self.enu.h0_m if self.enu else 0.0
        return self._make(stamp, m.lat, m.lon, alt, fix, h_acc=NOMINAL_H_ACC_M[fix],
                          num_sv=0, speed=speed, course=course)

    def _make(self, stamp: float, lat: Any, lon: Any, alt: float, fix: FixType, *, h_acc: float,
              num_sv: int, speed: float, course: float) -> GnssFix | None:
        """The fix, or None (counted in ``invalid_fixes``, ``last_error`` says why) when its
        latitude is outside [-90, 90]°, its longitude outside [-180, 180]°, a value is not
        finite or its accuracy not positive."""
        if fix is FixType.NONE or lat == "" or lon == "":
            fix, lat, lon, east, north, up = FixType.NONE, 0.0, 0.0, 0.0, 0.0, 0.0
            h_acc = float("inf")
        else:
            lat, lon = float(lat), float(lon)
            why = _fix_problem(lat, lon, alt, h_acc, speed, course)
            if why:
                self.stats.invalid_fixes += 1
                self.last_error = f"invalid {fix.name} fix: {why}"
                return None
            if self.enu is None:
                r_lat, r_lon, r_alt = self._ref
                self.enu = LocalEnu(lat if r_lat is None else r_lat,
                                    lon if r_lon is None else r_lon,
                                    alt if r_alt is None else r_alt)
            east, north, up = self.enu.to_enu(lat, lon, alt)
        self.stats.fixes += 1
        return GnssFix(stamp=stamp, trace=((self.sensor, stamp),), lat_deg=lat, lon_deg=lon,
                       alt_m=alt if fix else 0.0, east=east, north=north, up=up, fix=fix,
                       h_acc_m=h_acc, num_sv=num_sv, speed_mps=speed, course_rad=course)


def _fix_problem(lat: float, lon: float, alt: float, h_acc: float, speed: float,
                 course: float) -> str:
    """What is wrong with a fix's values ("" if nothing); comparisons fail on NaN."""
    if not -90.0 <= lat <= 90.0:
        return f"latitude {lat!r} deg outside [-90, 90]"
    if not -180.0 <= lon <= 180.0:
        return f"longitude {lon!r} deg outside [-180, 180]"
    if not math.isfinite(alt):
        return f"height {alt!r} m"
    if not 0.0 < h_acc < math.inf:
        return f"accuracy {h_acc!r} m not finite and positive"
    if not (math.isfinite(speed) and math.isfinite(course)):
        return f"speed {speed!r} m/s, course {course!r} rad"
    return ""


# --- receiver configuration ----------------------------------------------------------------------


def receiver_config(rate_hz: float = 10.0) -> bytes:
    """UBX CFG-VALSET (u-blox generation 9, e.g. ZED-F9P; RAM layer, so a power cycle restores
    the receiver's own settings) for NAV-PVT at ``rate_hz`` on USB and UART1."""
    if not 0.1 <= rate_hz <= 25.0:
        raise ValueError(f"rate_hz must be in [0.1, 25] (the F9P's range), got {rate_hz}")
    return UBXMessage.config_set(SET_LAYER_RAM, TXN_NONE, [
        ("CFG_RATE_MEAS", round(1000.0 / rate_hz)),  # ms between measurements
        ("CFG_RATE_NAV", 1),  # a solution per measurement
        ("CFG_MSGOUT_UBX_NAV_PVT_USB", 1),  # every solution
        ("CFG_MSGOUT_UBX_NAV_PVT_UART1", 1),
    ]).serialize()


# --- serial reader -------------------------------------------------------------------------------


class SerialGnss:
    """Reads a receiver on a serial port in a background thread, with reconnect.

    The port is (re)opened by path, so a device that disappears (unplugged, USB re-enumeration,
    a re-pointed symlink) is picked up again; reconnect attempts back off exponentially from
    ``backoff_s`` to ``backoff_max_s``. Fixes are stamped with ``clock()`` at arrival and
    collected until :meth:`poll`. ``init_bytes`` (e.g. :func:`receiver_config`) are written
    after every open, so a receiver that was power-cycled is configured again.
    """

    def __init__(self, port: str, baud: int = 115200, parser: GnssParser | None = None, *,
                 read_timeout_s: float = 0.05, backoff_s: float = 0.05,
                 backoff_max_s: float = 2.0, clock: Callable[[], float] = time.monotonic,
                 max_queue: int = 1000, init_bytes: bytes = b""):
        self.port, self.baud = port, baud
        self.init_bytes = init_bytes
        self.parser = parser or GnssParser()
        self.clock = clock
        self.read_timeout_s, self.backoff_s, self.backoff_max_s = (
            read_timeout_s, backoff_s, backoff_max_s)
        self.connected = False
        self.connects = 0
        self.disconnects = 0
        self.last_io_error = ""
        self.last_fix: GnssFix | None = None
        self._queue: collections.deque[GnssFix] = collections.deque(maxlen=max_queue)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def reconnects(self) -> int:
        """Successful opens after the first."""
        return max(self.connects - 1, 0)

    def start(self) -> None:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=f"gnss:{self.port}",
                                            daemon=True)
            self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def poll(self) -> list[GnssFix]:
        """Take the fixes parsed since the last poll, oldest first."""
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out

    def health(self, now: float | None = None) -> dict[str, Any]:
        """Connection state, counters and the latest fix quality and age (s, on ``clock``)."""
        now = self.clock() if now is None else now
        f = self.last_fix
        return {
            "connected": self.connected,
            "reconnects": self.reconnects,
            "fix": f.fix.name if f else FixType.NONE.name,
            "fix_age_s": round(now - f.stamp, 3) if f else None,
            "h_acc_m": f.h_acc_m if f and math.isfinite(f.h_acc_m) else None,
            "parse_errors": self.parser.stats.parse_errors,
            "invalid_fixes": self.parser.stats.invalid_fixes,
            "skipped_bytes": self.parser.stats.skipped_bytes,
            "last_io_error": self.last_io_error,
        }

    def _run(self) -> None:
        backoff = self.backoff_s
        while not self._stop.is_set():
            try:
                ser = serial.Serial(self.port, self.baud, timeout=self.read_timeout_s)
            except (serial.SerialException, OSError) as err:
                self.last_io_error = str(err)
                self._stop.wait(backoff)
                backoff = min(backoff * 2.0, self.backoff_max_s)
                continue
            backoff = self.backoff_s
            self.connected = True
            self.connects += 1
            try:
                if self.init_bytes:
                    ser.write(self.init_bytes)
                self._read_loop(ser)
            except (serial.SerialException, OSError) as err:
                self.last_io_error = str(err)
                self.disconnects += 1
            finally:
                self.connected = False
                ser.close()

    def _read_loop(self, ser: serial.Serial) -> None:
        while not self._stop.is_set():
            data = ser.read(max(ser.in_waiting, 1))
            if not data:
                continue
            fixes = self.parser.feed(data, self.clock())
            if fixes:
                with self._lock:
                    self._queue.extend(fixes)
                self.last_fix = fixes[-1]
