"""Modelled cone perception in its numpy formulation (every step an array operation over the
cones): the reference that tests/test_perception_fastpath.py compares
fsactors.sim.perception_model.ConePerceptionModel against. It follows the model's rules (a change
of rules changes both), never its optimisations: do not "optimise" it."""
from __future__ import annotations

import functools
import math

import numpy as np
from scipy.optimize import brentq
from scipy.stats import norm

from fsactors.messages import ConeColor, ConeObservations
from fsactors.sim.perception_model import PerceptionParams

_SWAP = {ConeColor.BLUE: ConeColor.YELLOW, ConeColor.YELLOW: ConeColor.BLUE,
         ConeColor.ORANGE: ConeColor.LARGE_ORANGE, ConeColor.LARGE_ORANGE: ConeColor.ORANGE,
         ConeColor.UNKNOWN: ConeColor.UNKNOWN}
_SWAP_LUT = np.array([_SWAP[ConeColor(i)] for i in range(len(ConeColor))], np.int64)
# plain ints: numpy compares and assigns an IntEnum member through a slow generic path
_BLUE, _UNKNOWN = int(ConeColor.BLUE), int(ConeColor.UNKNOWN)


class ReferencePerceptionModel:
    """Draws :class:`ConeObservations` (base_link) of a map-frame cone set for a given pose."""

    def __init__(self, params: PerceptionParams, cones_xy: np.ndarray, cones_color: np.ndarray,
                 rng: np.random.Generator, sensor: str = "camera"):
        xy = np.asarray(cones_xy, dtype=float).reshape(-1, 2)
        color = np.asarray(cones_color, dtype=np.int64).reshape(-1)
        if len(xy) != len(color):
            raise ValueError(f"cones_xy has {len(xy)} rows but cones_color {len(color)}")
        if not np.isfinite(xy).all():
            raise ValueError("cones_xy holds NaN or inf")
        if len(color) and (color.min() < 0 or color.max() >= len(ConeColor)):
            raise ValueError(f"cones_color outside ConeColor: {sorted(set(color.tolist()))}")
        if params.range_min_m >= params.range_max_m:
            raise ValueError("range_min_m must be below range_max_m")
        self.params, self.cones_xy, self.cones_color = params, xy, color
        self.rng, self.sensor = rng, sensor
        k = norm.ppf(params.underestimate_prob)
        # σ with median|N(−kσ, σ²)| = 1 (P(|u| < 1) falls monotonically with σ)
        self.u_sigma = brentq(lambda s: norm.cdf(1 / s + k) - norm.cdf(-1 / s + k) - 0.5,
                              1e-3, 1e3)
        self.u_mean = -k * self.u_sigma
        self._a = params.median_abs_error_at_7m_m / math.expm1(7.0 / params.error_growth_m)

    def range_scale(self, d: np.ndarray) -> np.ndarray:
        """s(d), the range-error scale (m) at true camera range d (m)."""
        return self._a * np.expm1(np.asarray(d) / self.params.error_growth_m)

    def colour_bias(self, d: np.ndarray, color: np.ndarray) -> np.ndarray:
        """c(d, colour): the extra range offset (m) of blue cones; 0 for the others."""
        p = self.params
        bump = -p.blue_extra_short_m * np.exp(-((np.asarray(d) - p.blue_bias_center_m)
                                                / p.blue_bias_width_m) ** 2)
        return np.where(np.asarray(color) == _BLUE, bump, 0.0)

    def detect_prob(self, d: np.ndarray) -> np.ndarray:
        """Probability (0..1) that a visible, unoccluded cone at range d (m) is detected."""
        p = self.params
        return p.detect_prob_near / (1.0 + np.exp((np.asarray(d) - p.detect_range_50_m)
                                                  / p.detect_falloff_m))

    @staticmethod
    @functools.lru_cache(maxsize=64)
    def _nearer(n: int) -> np.ndarray:
        """(n, n) bool, [i, j]: cone i is nearer than cone j (in a nearest-first list)."""
        return np.arange(n)[:, None] < np.arange(n)[None, :]

    def visible(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Indices of cones in the field of view and range, with their camera range (m) and
        bearing (rad, CCW from base_link x), occluded ones removed if enabled."""
        p = self.params
        c, s = math.cos(yaw), math.sin(yaw)
        cam = np.array([x + c * p.camera_xy[0] - s * p.camera_xy[1],
                        y + s * p.camera_xy[0] + c * p.camera_xy[1]])
        d_map = self.cones_xy - cam
        fwd = d_map @ np.array([c, s])
        left = d_map @ np.array([-s, c])
        rng_ = np.hypot(fwd, left)
        brg = np.arctan2(left, fwd)
        keep = ((rng_ >= p.range_min_m) & (rng_ <= p.range_max_m)
                & (np.abs(brg) <= math.radians(p.fov_deg) / 2))
        idx = np.flatnonzero(keep)
        idx = idx[np.argsort(rng_[idx], kind="stable")]  # nearest first
        rng_, brg = rng_[idx], brg[idx]
        if p.occlusion and len(idx) > 1:
            half = np.arctan2(p.cone_radius_m, rng_)  # angular half-width of each cone
            sep = np.abs(np.remainder(brg[None, :] - brg[:, None] + np.pi, 2 * np.pi) - np.pi)
            nearer = self._nearer(len(idx))
            shown = ~(nearer & (sep < half[:, None])).any(axis=0)  # [i, j]: i hides j
            idx, rng_, brg = idx[shown], rng_[shown], brg[shown]
        return idx, rng_, brg

    def observe(self, x: float, y: float, yaw: float, stamp: float) -> ConeObservations:
        """One frame seen from base_link pose (x, y, yaw) in the map frame at ``stamp`` (s)."""
        if not all(math.isfinite(v) for v in (x, y, yaw, stamp)):
            raise ValueError(f"non-finite pose or stamp: {(x, y, yaw, stamp)}")
        p, g = self.params, self.rng
        idx, d, brg = self.visible(x, y, yaw)
        u = g.random((2, len(idx)))  # detection, colour confusion
        z = g.standard_normal((2, len(idx)))  # range, bearing
        hit = u[0] < self.detect_prob(d)
        if hit.all():  # near cones mostly: no copies
            u = u[1]
        else:
            idx, d, brg, u, z = idx[hit], d[hit], brg[hit], u[1, hit], z[:, hit]
        true_color = self.cones_color[idx]
        s = self.range_scale(d)
        bias = self.colour_bias(d, true_color)
        err = s * (self.u_mean + self.u_sigma * z[0]) + bias
        d_est = d + np.maximum(err, -0.9 * d)
        sig_b = math.radians(p.bearing_noise_deg)
        b_est = brg + sig_b * z[1]
        n = len(idx)
        xy = np.empty((n, 2))
        xy[:, 0] = p.camera_xy[0] + d_est * np.cos(b_est)
        xy[:, 1] = p.camera_xy[1] + d_est * np.sin(b_est)
        color = np.where(u < p.p_swap + p.p_unknown, _SWAP_LUT[true_color], true_color)
        color[u < p.p_unknown] = _UNKNOWN
        # second moment of the error: radial E[e²] = (s·μ + c)² + s²σ², tangential
        # E[(d + e)²]·σ_b² (the bearing error acts at the estimated range)
        s_mean, s_var = s * self.u_mean, (s * self.u_sigma) ** 2
        var_r = (s_mean + bias) ** 2 + s_var
        var_t = ((d + s_mean + bias) ** 2 + s_var) * sig_b**2 + 1e-6
        cb, sb = np.cos(brg), np.sin(brg)  # R·diag(var_r, var_t)·Rᵀ, R the ray rotation
        cb2, sb2 = cb**2, sb**2
        cov = np.empty((n, 2, 2))
        cov[:, 0, 0] = var_r * cb2 + var_t * sb2
        cov[:, 0, 1] = cov[:, 1, 0] = (var_r - var_t) * cb * sb
        cov[:, 1, 1] = var_r * sb2 + var_t * cb2
        return ConeObservations(stamp=stamp, trace=((self.sensor, stamp),), xy=xy,
                                color=color, cov=cov)
