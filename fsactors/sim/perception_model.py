"""Modelled cone perception: what the camera → detector → positioning chain would report, drawn
from the error distribution the reference system measured on its stereo camera (paper, "Depth
calculation"): range error growing roughly exponentially with distance (median |error| 0.5 m at
7 m), mostly short (underestimated range), blue cones placed nearer than yellow around 3 m,
detections thinning out with distance, occasional colour confusion, and nearer cones hiding those
right behind them.

Range error model for a cone at true range d (m) from the camera::

    e(d) = s(d)·u + c(d, colour),   s(d) = a·(exp(d/λ) − 1),   u ~ N(μ, σ²)

σ and μ are fixed so that P(u < 0) = ``underestimate_prob`` and median |u| = 1; ``a`` so that
s(7 m) = ``median_abs_error_at_7m_m``. c is the blue-only extra shortening
−``blue_extra_short_m``·exp(−((d − ``blue_bias_center_m``)/``blue_bias_width_m``)²). Bearing has
white noise of ``bearing_noise_deg``. Covariances are the second moment of this error
(bias included), rotated into base_link.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.optimize import brentq
from scipy.stats import norm

from fsactors.messages import ConeColor, ConeObservations

_SWAP = {ConeColor.BLUE: ConeColor.YELLOW, ConeColor.YELLOW: ConeColor.BLUE,
         ConeColor.ORANGE: ConeColor.LARGE_ORANGE, ConeColor.LARGE_ORANGE: ConeColor.ORANGE,
         ConeColor.UNKNOWN: ConeColor.UNKNOWN}
_SWAP_LIST = [int(_SWAP[ConeColor(i)]) for i in range(len(ConeColor))]
_BLUE, _UNKNOWN = int(ConeColor.BLUE), int(ConeColor.UNKNOWN)
TWO_PI = 2 * math.pi


class PerceptionParams(BaseModel):
    """Modelled-perception parameters (metres, degrees where named, probabilities in [0, 1])."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = True
    rate_hz: float = Field(30.0, gt=0.0, le=200.0)
    latency_s: float = Field(0.1, ge=0.0, le=1.0)
    camera_xy: tuple[float, float] = (0.75, 0.0)  # camera position in base_link, m
    fov_deg: float = Field(120.0, gt=0.0, le=360.0)
    range_min_m: float = Field(0.5, ge=0.0)
    range_max_m: float = Field(15.0, gt=0.0, le=100.0)
    median_abs_error_at_7m_m: float = Field(0.5, gt=0.0, le=5.0)
    error_growth_m: float = Field(5.0, gt=0.1, le=100.0)  # λ, e-folding distance of the error
    underestimate_prob: float = Field(0.8, ge=0.5, lt=0.999)
    blue_extra_short_m: float = Field(0.15, ge=0.0, le=2.0)
    blue_bias_center_m: float = Field(3.0, ge=0.0)
    blue_bias_width_m: float = Field(1.5, gt=0.0)
    bearing_noise_deg: float = Field(0.3, ge=0.0, le=10.0)
    detect_prob_near: float = Field(0.98, ge=0.0, le=1.0)
    detect_range_50_m: float = Field(12.0, gt=0.0)  # detection probability halves here
    detect_falloff_m: float = Field(1.5, gt=0.0)  # logistic width of the fall-off
    p_unknown: float = Field(0.03, ge=0.0, le=1.0)  # colour reported UNKNOWN
    p_swap: float = Field(0.01, ge=0.0, le=1.0)  # blue↔yellow, orange↔large orange
    occlusion: bool = True
    cone_radius_m: float = Field(0.114, gt=0.0, le=1.0)


class ConePerceptionModel:
    """Draws :class:`ConeObservations` (base_link) of a map-frame cone set for a given pose.

    A frame holds a handful of cones, so past the rotation into the camera frame (numpy over
    every cone: its BLAS dot product sets the bits the rest builds on) each cone is a few float
    operations in Python, where numpy's per-call overhead would be most of the cost; only cones
    near the camera's grid cell (:meth:`_candidates`) are looked at."""

    #: the grid's cell (m): a camera cell's candidates cover the cell grown by the range
    CELL_M = 2.5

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
        self._colors = color.tolist()
        #: what :meth:`_visible` reads of the parameters, once
        self._view = (*params.camera_xy, params.range_min_m, params.range_max_m,
                      math.radians(params.fov_deg) / 2, params.occlusion, params.cone_radius_m)
        sig_b = math.radians(params.bearing_noise_deg)
        #: what :meth:`observe` reads of the parameters, once
        self._consts = (params.detect_prob_near, params.detect_range_50_m,
                        params.detect_falloff_m, self._a, params.error_growth_m, self.u_mean,
                        self.u_sigma, -params.blue_extra_short_m, params.blue_bias_center_m,
                        params.blue_bias_width_m, sig_b, sig_b**2, *params.camera_xy,
                        params.p_unknown, params.p_swap + params.p_unknown)
        self._cand: dict[tuple[int, int], tuple[np.ndarray, list[int]]] = {}
        # the cones as complex x + iy: one subtraction of the camera's position is a
        # contiguous array minus a scalar (the same floats as the (N,2) rows minus (x, y),
        # at a fraction of the broadcast's cost), into a scratch array whose (N,2) view the
        # rotation reads
        self._cones_c = xy.copy().view(complex).reshape(-1)
        self._d_c = np.empty_like(self._cones_c)
        self._d_map = self._d_c.view(float).reshape(-1, 2)
        self._vec = np.zeros(2)  # scratch: a rotation row
        self._fwd, self._left = np.empty(len(xy)), np.empty(len(xy))  # scratch: the rotation

    def detect_prob(self, d: np.ndarray) -> np.ndarray:
        """Probability (0..1) that a visible, unoccluded cone at range d (m) is detected."""
        p = self.params
        return p.detect_prob_near / (1.0 + np.exp((np.asarray(d) - p.detect_range_50_m)
                                                  / p.detect_falloff_m))

    def _candidates(self, cx: float, cy: float) -> tuple[np.ndarray, list[int]]:
        """Indices (rising, as an array and a list) of the cones that can be within
        ``range_max_m`` of a camera at (cx, cy): those within range + half a cell (per axis,
        with a margin far above round-off) of the centre of the camera's grid cell; computed
        once per cell."""
        g = self.CELL_M
        key = (math.floor(cx / g), math.floor(cy / g))
        cand = self._cand.get(key)
        if cand is None:
            reach = self.params.range_max_m + 0.5 * g + 1e-3
            d = np.abs(self.cones_xy - [(key[0] + 0.5) * g, (key[1] + 0.5) * g])
            idx = np.flatnonzero((d <= reach).all(axis=1))
            cand = (idx, idx.tolist())
            if len(self._cand) > 10_000:
                self._cand.clear()
            self._cand[key] = cand
        return cand

    def _visible(self, x: float, y: float, yaw: float) -> list[tuple[float, int, float]]:
        """(camera range m, cone index, bearing rad CCW from base_link x) of the cones in the
        field of view and range, nearest first (ties by index), occluded ones removed if
        enabled: a cone is hidden when a nearer one (hidden or not) covers its bearing."""
        cam_x, cam_y, lo, hi, half_fov, occlusion, rad = self._view
        c, s = math.cos(yaw), math.sin(yaw)
        cx = x + c * cam_x - s * cam_y
        cy = y + s * cam_x + c * cam_y
        cand, cand_list = self._candidates(cx, cy)
        if not cand_list:
            return []
        v, fwd, left = self._vec, self._fwd, self._left
        np.subtract(self._cones_c, complex(cx, cy), out=self._d_c)
        d_map = self._d_map
        v[0], v[1] = c, s
        d_map.dot(v, out=fwd)  # the same BLAS call and bits as ``@``, at less dispatch cost
        v[0], v[1] = -s, c
        d_map.dot(v, out=left)
        fwd, left = fwd[cand], left[cand]
        atan2 = math.atan2
        seen = []
        for i, r, f, lf in zip(cand_list, np.hypot(fwd, left).tolist(), fwd.tolist(),
                               left.tolist()):
            if lo <= r <= hi:
                b = atan2(lf, f)
                if abs(b) <= half_fov:
                    seen.append((r, i, b))
        seen.sort()
        if not occlusion or len(seen) < 2:
            return seen
        pi = math.pi
        front: list[tuple[float, float]] = []  # (bearing, angular half-width) of nearer cones
        shown = []
        for e in seen:
            b = e[2]
            for bi, half in front:  # a loop, not any(): a generator costs more than it tests
                if abs((b - bi + pi) % TWO_PI - pi) < half:
                    break
            else:
                shown.append(e)
            front.append((b, atan2(rad, e[0])))
        return shown

    def visible(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Indices of cones in the field of view and range, with their camera range (m) and
        bearing (rad, CCW from base_link x), nearest first, occluded ones removed if enabled."""
        seen = self._visible(x, y, yaw)
        return (np.array([e[1] for e in seen], np.int64), np.array([e[0] for e in seen], float),
                np.array([e[2] for e in seen], float))

    def observe(self, x: float, y: float, yaw: float, stamp: float) -> ConeObservations:
        """One frame seen from base_link pose (x, y, yaw) in the map frame at ``stamp`` (s)."""
        if not all(map(math.isfinite, (x, y, yaw, stamp))):
            raise ValueError(f"non-finite pose or stamp: {(x, y, yaw, stamp)}")
        g = self.rng
        seen = self._visible(x, y, yaw)
        n = len(seen)
        (u_det, u_col), (z_rng, z_brg) = g.random((2, n)).tolist(), \
            g.standard_normal((2, n)).tolist()  # detection, colour confusion; range, bearing
        exp, cos, sin, expm1 = math.exp, math.cos, math.sin, math.expm1
        (near, d50, fall, a, growth, u_mean, u_sigma, neg_short, center, width, sig_b, sig_b2,
         cam_x, cam_y, p_unknown, p_confused) = self._consts
        colors, swap = self._colors, _SWAP_LIST
        xy, color, cov = [], [], []  # flat: x, y per cone; cov row-major per cone
        for (d, i, brg), ud, uc, zr, zb in zip(seen, u_det, u_col, z_rng, z_brg):
            if ud >= near / (1.0 + exp((d - d50) / fall)):
                continue
            true_color = colors[i]
            s = a * expm1(d / growth)
            if true_color == _BLUE:
                q = (d - center) / width
                bias = neg_short * exp(-(q * q))
            else:
                bias = 0.0
            err = s * (u_mean + u_sigma * zr) + bias
            lo = -0.9 * d
            d_est = d + (lo if lo > err else err)  # max(err, lo), the same float
            b_est = brg + sig_b * zb
            xy += (cam_x + d_est * cos(b_est), cam_y + d_est * sin(b_est))
            if uc < p_unknown:
                color.append(_UNKNOWN)
            else:
                color.append(swap[true_color] if uc < p_confused else true_color)
            # second moment of the error: radial E[e²] = (s·μ + c)² + s²σ², tangential
            # E[(d + e)²]·σ_b² (the bearing error acts at the estimated range)
            s_mean, s_dev = s * u_mean, s * u_sigma
            s_var = s_dev * s_dev
            q = s_mean + bias
            var_r = q * q + s_var
            q = d + s_mean + bias
            var_t = (q * q + s_var) * sig_b2 + 1e-6
            cb, sb = cos(brg), sin(brg)  # R·diag(var_r, var_t)·Rᵀ, R the ray rotation
            cb2, sb2 = cb * cb, sb * sb
            off = (var_r - var_t) * cb * sb
            cov += (var_r * cb2 + var_t * sb2, off, off, var_r * sb2 + var_t * cb2)
        m = len(color)
        # flat lists: numpy reads them several times faster than nested ones
        return ConeObservations(stamp=stamp, trace=((self.sensor, stamp),),
                                xy=np.array(xy, float).reshape(m, 2),
                                color=np.array(color, np.int64),
                                cov=np.array(cov, float).reshape(m, 2, 2))
