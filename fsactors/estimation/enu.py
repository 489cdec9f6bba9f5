"""WGS84 geodetic coordinates to a local ENU plane (x east, y north, z up; metres)."""

from __future__ import annotations

import math

import numpy as np

_A = 6378137.0  # WGS84 semi-major axis, m
_E2 = 6.69437999014e-3  # first eccentricity squared


def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    """Earth-centred, earth-fixed coordinates (m)."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    n = _A / math.sqrt(1 - _E2 * math.sin(lat) ** 2)
    return np.array([(n + alt_m) * math.cos(lat) * math.cos(lon),
                     (n + alt_m) * math.cos(lat) * math.sin(lon),
                     (n * (1 - _E2) + alt_m) * math.sin(lat)])


class EnuFrame:
    """A local tangent plane fixed at a reference fix (degrees, metres)."""

    def __init__(self, lat0_deg: float, lon0_deg: float, alt0_m: float = 0.0):
        if not (math.isfinite(lat0_deg) and math.isfinite(lon0_deg) and abs(lat0_deg) <= 90):
            raise ValueError(f"invalid ENU reference lat={lat0_deg} lon={lon0_deg}")
        lat, lon = math.radians(lat0_deg), math.radians(lon0_deg)
        self._origin = geodetic_to_ecef(lat0_deg, lon0_deg, alt0_m)
        self._rot = np.array([
            [-math.sin(lon), math.cos(lon), 0.0],
            [-math.sin(lat) * math.cos(lon), -math.sin(lat) * math.sin(lon), math.cos(lat)],
            [math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)],
        ])

    def to_enu(self, lat_deg: float, lon_deg: float, alt_m: float = 0.0) -> np.ndarray:
        """(east, north, up) in metres from the reference."""
        return self._rot @ (geodetic_to_ecef(lat_deg, lon_deg, alt_m) - self._origin)
