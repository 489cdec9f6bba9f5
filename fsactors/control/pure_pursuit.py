"""Regulated pure pursuit: steering towards a target point a lookahead ahead on the path.

The closest point is searched forward only from the previous one (so a self-crossing path, the
skidpad figure-eight, keeps its progress), within ``search_m`` metres. A new path (the skidpad's
layout placed again while the car drives it) continues that progress, from its point whose
stretch ``match_m`` behind and ahead lies best on the last path's stretch around the car: at the
skidpad's centre, where the entry, both circles and the exit meet with one heading, only that
stretch tells them apart (the nearest point alone puts a car a metre off the line on the closing
arc of the right circle, and so on the left one next). The target point lies the lookahead ``l``
further along the path (interpolated; an open path is extended along its last segment). With
``α`` the bearing of the target in base_link (rear axle) and ``d`` its distance,
``δ = atan2(2 W sin α, d)`` (the paper's formula; ``d`` equals ``l`` on the path, and using the
true distance makes a circle an exact fixed point), clamped to the steer limit.

Lookahead modes:

* ``"speed"`` (Nav2's regulated pure pursuit): ``l = clip(v · t_lookahead, l_min, l_max)``;
* ``"speed_error"`` (the paper, read as a clamp, DESIGN.md §7): ``l = clip(k_error · |v_t − v|,
  l_low, l_high)``. The paper gives no values for L_l, L_h; the defaults here are ours.

Default ``"speed_error"``, by measured tracking error: on bench/driving.py (seeded circuits and
the skidpad, kinematic car with a steering-rate limit and steering lag) its cross-track RMSE
was clearly below ``"speed"``'s at equal lap times (figures: bench/README.md). Under
state-estimate noise a longer lookahead may be the better choice: re-measure with the estimator
in the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fsactors.planning.geometry import arc_length, project

MATCH_STEP_M = 0.5  # m between the points of the stretches matched on a new path
MATCH_FIT_M = 2.0  # m RMS: a new path none of whose stretches lies this near does not continue
MATCH_BACK_M = 2.0  # m: the search on a continued path starts this far before the best match


@dataclass(frozen=True)
class PursuitParams:
    """Geometry (m, rad), lookahead settings (m, s, m per m/s)."""

    wheelbase: float = 1.53
    steer_max: float = 0.3665
    mode: str = "speed_error"  # "speed_error" | "speed"
    t_lookahead: float = 0.35
    l_min: float = 2.0
    l_max: float = 8.0
    k_error: float = 1.0
    l_low: float = 2.5
    l_high: float = 6.0
    search_m: float = 6.0
    match_m: float = 8.0  # a new path: the stretch behind and ahead of the car matched to the old

    def __post_init__(self) -> None:
        if self.mode not in ("speed", "speed_error"):
            raise ValueError(f"lookahead mode must be 'speed' or 'speed_error', got {self.mode!r}")


@dataclass(frozen=True)
class PursuitOutput:
    """Steering (rad, + left, clamped), arc length (m) of and path speed (m/s) at the closest
    point, lookahead (m), target point (map, m), signed cross-track error (m, + = car left of
    the path) and whether the end of an open path has been passed."""

    steer: float
    s: float
    target_speed: float
    lookahead: float
    target_xy: tuple[float, float]
    cross_track: float
    at_end: bool


class PurePursuit:
    """Stateful tracker of one path at a time (remembers progress along it)."""

    def __init__(self, params: PursuitParams = PursuitParams()):
        self.p = params
        self._xy: np.ndarray | None = None
        self._s = np.zeros(0)
        self._total = 0.0
        self._closed = False
        self._seg = 0
        # of the current path, for every compute: its waypoints and arc lengths with the first
        # point again at the end on a closed path (at ``_total``), its median spacing (m)
        self._pts = np.zeros((0, 2))
        self._sp = np.zeros(0)
        self._step = 1e-3
        self._s_car: float | None = None  # m, the car's progress along the path
        self._before: tuple[np.ndarray, np.ndarray] | None = None  # the last path's stretch

    def set_path(self, xy: np.ndarray, closed: bool) -> None:
        """Use a new path (N,2, N ≥ 2). The same waypoints again keep the progress."""
        xy = np.asarray(xy, float)
        if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 2 or not np.isfinite(xy).all():
            raise ValueError(f"path must be a finite (N≥2, 2) array, got shape {xy.shape}")
        if self._xy is not None and self._xy.shape == xy.shape and self._closed == closed and (
            np.array_equal(self._xy, xy)
        ):
            return
        if self._xy is not None and self._s_car is not None:  # the stretch around the car
            offsets = np.arange(-self.p.match_m, self.p.match_m + 1e-9, MATCH_STEP_M)
            self._before = (offsets, self._points_at(self._s_car + offsets))
        # else the stretch of a path before this one, not yet driven on, still says where the car is
        self._xy, self._closed = xy, closed
        self._s = arc_length(xy)
        self._total = self._s[-1] + (float(np.hypot(*(xy[0] - xy[-1]))) if closed else 0.0)
        self._pts = np.vstack([xy, xy[:1]]) if closed else xy
        self._sp = np.append(self._s, self._total) if closed else self._s
        self._step = max(float(np.median(np.diff(self._s))), 1e-3)
        self._seg = -1  # search the whole path once
        self._s_car = None

    def lookahead(self, v: float, v_target: float) -> float:
        p = self.p
        if p.mode == "speed":
            return float(np.clip(v * p.t_lookahead, p.l_min, p.l_max))
        return float(np.clip(p.k_error * abs(v_target - v), p.l_low, p.l_high))

    def _points_at(self, s: np.ndarray) -> np.ndarray:
        """Points (..., 2) at arc lengths ``s`` (m): wrapped on a closed path, held at the ends
        of an open one."""
        sp, pts = self._sp, self._pts
        if self._closed:
            s = np.mod(s, self._total)
        return np.stack([np.interp(s, sp, pts[:, 0]), np.interp(s, sp, pts[:, 1])], axis=-1)

    def _continued(self) -> int:
        """The segment to search a new path forward from: where the stretch around the car on
        the last path lies best on it (a little before, as the search runs forward only); -1
        (search it whole) where no stretch of it lies within ``MATCH_FIT_M`` (RMS) of that one."""
        offsets, before = self._before
        after = self._points_at(self._s[:, None] + offsets)  # (N, K, 2)
        cost = ((after - before) ** 2).sum(axis=-1).mean(axis=-1)
        best = int(np.argmin(cost))
        if cost[best] > MATCH_FIT_M**2:
            return -1
        s = self._s[best] - MATCH_BACK_M
        if self._closed:
            s %= self._total
        return max(int(np.searchsorted(self._s, s, side="right")) - 1, 0)

    def _point_at(self, s: float) -> np.ndarray:
        pts, sp = self._pts, self._sp
        if self._closed:
            s = s % self._total
        elif s > sp[-1]:
            d = pts[-1] - pts[-2]
            return pts[-1] + d / max(np.hypot(*d), 1e-12) * (s - sp[-1])
        return np.array([np.interp(s, sp, pts[:, 0]), np.interp(s, sp, pts[:, 1])])

    def speed_at(self, speed: np.ndarray, s):
        """Path speed (m/s) at arc length ``s`` (m, a scalar or an array of them); an open path
        keeps its last value beyond its end."""
        return self._interp(np.asarray(speed, float), s)

    def _interp(self, values: np.ndarray, s):
        if self._closed:
            return np.interp(np.asarray(s) % self._total, self._sp, np.append(values, values[0]))
        return np.interp(s, self._s, values)

    def _closest(self, p: np.ndarray) -> float:
        n = len(self._xy)
        if self._seg < 0 and self._before is not None:
            self._seg = self._continued()
            self._before = None
        if self._seg < 0:
            lo, hi = 0, n if self._closed else n - 1
        else:
            lo, hi = self._seg, self._seg + int(self.p.search_m / self._step) + 2
            if not self._closed:
                hi = min(hi, n - 1)
        s, _, seg = project(self._xy, self._s, p, lo, hi, self._closed)
        self._seg = seg
        self._s_car = s
        return s

    def compute(
        self, x: float, y: float, yaw: float, v: float, speed: np.ndarray
    ) -> PursuitOutput:
        """Steering for base_link at (x, y, yaw) (map, m, rad) moving at ``v`` m/s on the current
        path, whose target speeds are ``speed`` (N,) m/s."""
        if self._xy is None:
            raise RuntimeError("PurePursuit.compute before set_path")
        p = np.array([x, y])
        s0 = self._closest(p)
        v_t = float(self._interp(speed, s0))
        l = self.lookahead(v, v_t)
        target = self._point_at(s0 + l)
        foot = self._point_at(s0)
        tangent = self._point_at(s0 + 0.1) - foot
        offset = p - foot
        cross_track = float((tangent[0] * offset[1] - tangent[1] * offset[0])
                            / max(np.hypot(*tangent), 1e-12))
        dx, dy = target - p
        alpha = math.atan2(dy, dx) - yaw
        alpha = math.atan2(math.sin(alpha), math.cos(alpha))
        d = max(math.hypot(dx, dy), 1e-6)
        steer = math.atan2(2.0 * self.p.wheelbase * math.sin(alpha), d)
        steer = float(np.clip(steer, -self.p.steer_max, self.p.steer_max))
        at_end = (not self._closed) and s0 >= self._s[-1] - 1e-6
        return PursuitOutput(steer, s0, v_t, l, (float(target[0]), float(target[1])),
                             cross_track, at_end)
