"""A cone source's calibrated range error: the mean and spread of its range error against the
range, per reported colour, as a team measures it (cones at surveyed positions seen from known
poses; the paper's stereo error study), and the correction of observations by it.

Positions in base_link (x forward, y left), ranges from the camera, all in metres. A stereo
camera's range error is mostly a bias (short), so an observation corrected by the calibrated
mean lies on its cone up to the calibrated spread; a rigid fit of cones that are all seen short
along the same direction cannot tell that bias from a shift.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fsactors.messages import ConeColor

SD_FLOOR_M = 0.02  # the spread's floor (m): no calibration places a cone better than this


@dataclass(frozen=True)
class RangeCalibration:
    """``tables``: colour name (``ConeColor`` member, lower case) or ``"default"`` → rows
    ``(range m, mean error m, error sd m)`` with ranges increasing; the error is measured minus
    true range (< 0: seen short), interpolated linearly and held beyond the table's ends.
    ``camera_xy``: the camera in base_link (m), where ranges are measured from."""

    tables: dict[str, np.ndarray]
    camera_xy: np.ndarray

    @classmethod
    def of(cls, tables: dict[str, list], camera_xy=(0.75, 0.0)) -> RangeCalibration:
        """Validated from plain rows (as a graph's parameters hold them). ValueError on an
        unknown colour, a table without ``default``, rows that are not (range, mean, sd) or
        ranges that do not increase."""
        names = {c.name.lower() for c in ConeColor} | {"default"}
        if "default" not in tables:
            raise ValueError("a range calibration needs a 'default' table")
        out = {}
        for name, rows in tables.items():
            if name not in names:
                raise ValueError(f"range calibration: unknown colour {name!r} "
                                 f"(one of {', '.join(sorted(names))})")
            a = np.asarray(rows, float)
            if a.ndim != 2 or a.shape[1] != 3 or len(a) < 2 or not np.isfinite(a).all():
                raise ValueError(f"range calibration {name!r}: needs two or more finite rows "
                                 f"(range m, mean error m, sd m)")
            if np.any(np.diff(a[:, 0]) <= 0) or np.any(a[:, 2] < 0):
                raise ValueError(f"range calibration {name!r}: ranges must increase, sd >= 0")
            out[name] = a
        return cls(out, np.asarray(camera_xy, float).reshape(2))

    def correct(self, xy: np.ndarray, color: np.ndarray) -> np.ndarray:
        """Observations ``xy`` (N,2, base_link) of reported colours ``color`` (N,) moved out
        along their rays by the calibrated mean error at their range."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        color = np.asarray(color).reshape(-1)
        ray = xy - self.camera_xy
        r = np.hypot(ray[:, 0], ray[:, 1])
        mean = np.zeros(len(r))
        for name, m in self._which(color).items():
            # the tables are against the true range: the seen range less the mean at the seen
            # range is within a centimetre of it (the mean changes slowly with range)
            rm = r[m]
            mean[m] = self._at(self.tables[name], rm - self._at(self.tables[name], rm)[0])[0]
        scale = np.where(r > 1e-9, (r - mean) / np.maximum(r, 1e-9), 1.0)
        return self.camera_xy + ray * scale[:, None]

    def variance(self, r: np.ndarray, color: np.ndarray) -> np.ndarray:
        """The calibrated range variance (m², at least SD_FLOOR_M²) at true ranges ``r`` (N,)
        of cones of colours ``color`` (N,)."""
        r, color = np.asarray(r, float).reshape(-1), np.asarray(color).reshape(-1)
        sd = np.zeros(len(r))
        for name, m in self._which(color).items():
            sd[m] = self._at(self.tables[name], r[m])[1]
        return np.maximum(sd, SD_FLOOR_M) ** 2

    def _which(self, color: np.ndarray) -> dict[str, np.ndarray]:
        """Table name -> which of the colours it holds (the default: those without their own)."""
        which = {name: color == ConeColor[name.upper()] for name in self.tables if name != "default"}
        which["default"] = (~np.any(list(which.values()), axis=0) if len(which)
                            else np.ones(len(color), bool))
        return which

    @staticmethod
    def _at(table: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.interp(r, table[:, 0], table[:, 1]), np.interp(r, table[:, 0], table[:, 2])
