"""The paper's perception error model, for testing and benchmarking the mapper without cameras.

Range is underestimated by an error that grows about exponentially with distance (median 0.5 m at
7 m); blue cones are placed closer than yellow ones at medium range (around 3 m); bearing noise
is small. Cones are seen inside the camera's field of view and range, with a detection
probability and a small colour confusion. All positions in base_link (x forward, y left), m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fsactors.messages import ConeColor


@dataclass(frozen=True)
class PerceptionErrorModel:
    """Range bias ``−b·(exp(d/τ) − 1)`` with ``b`` set so the bias is ``median_at_7m`` at 7 m;
    range noise ``σ = rel_sigma·|bias| + 0.02`` m; bearing noise ``bearing_sigma`` (rad)."""

    tau_m: float = 4.0
    median_at_7m: float = 0.5
    rel_sigma: float = 0.3
    blue_extra_m: float = 0.05  # additional underestimation of blue cones, peaking at 3 m
    bearing_sigma: float = math.radians(0.5)
    fov_half: float = math.radians(55.0)
    max_range: float = 12.0
    min_range: float = 1.0
    p_detect: float = 0.95
    p_color_swap: float = 0.03  # reported as UNKNOWN

    def bias(self, d: np.ndarray, color: np.ndarray) -> np.ndarray:
        """Signed range error (m, negative = closer than true) at true range ``d``."""
        b = self.median_at_7m / (math.exp(7.0 / self.tau_m) - 1.0)
        extra = self.blue_extra_m * np.exp(-(((d - 3.0) / 1.5) ** 2)) * (color == ConeColor.BLUE)
        return -(b * (np.exp(d / self.tau_m) - 1.0) + extra)

    def sigma(self, d: np.ndarray, color: np.ndarray) -> np.ndarray:
        """Range noise 1-sigma (m)."""
        return self.rel_sigma * np.abs(self.bias(d, color)) + 0.02

    def observe(self, cones_xy: np.ndarray, cones_color: np.ndarray,
                pose: tuple[float, float, float], rng: np.random.Generator
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Observe map-frame cones from ``pose`` (x, y, yaw). Returns base_link xy (N,2), colours
        (N,), covariance (N,2,2) as perception would report it, and the indices of the true
        cones."""
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        rel = cones_xy - (x, y)
        xb, yb = c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]
        d, bearing = np.hypot(xb, yb), np.arctan2(yb, xb)
        idx = np.flatnonzero((d >= self.min_range) & (d <= self.max_range)
                             & (np.abs(bearing) <= self.fov_half))
        idx = idx[rng.random(len(idx)) < self.p_detect]
        col = np.asarray(cones_color)[idx].astype(np.int64)
        sig = self.sigma(d[idx], col)
        r = d[idx] + self.bias(d[idx], col) + rng.normal(0.0, 1.0, len(idx)) * sig
        b = bearing[idx] + rng.normal(0.0, self.bearing_sigma, len(idx))
        xy = np.column_stack([r * np.cos(b), r * np.sin(b)])
        reported = np.where(rng.random(len(idx)) < self.p_color_swap, ConeColor.UNKNOWN, col)
        ub = np.column_stack([np.cos(b), np.sin(b)])
        var_r, var_t = sig**2, (r * self.bearing_sigma) ** 2
        cov = (var_r[:, None, None] * ub[:, :, None] * ub[:, None, :]
               + var_t[:, None, None] * (np.eye(2) - ub[:, :, None] * ub[:, None, :]))
        return xy, reported.astype(np.int64), cov, idx
