"""Racing line: the midline between the blue (left) and yellow (right) cone boundaries.

Each boundary is an independent 2-D cubic spline through its ordered cones (chord-length
parametrisation, periodic when the circuit is closed), densely resampled. Points of the boundary
with more cones are paired with the nearest point of the other one; a pair is rejected when it is much
wider than the track, ends on an open end of the other boundary, or its connecting segment
crosses a boundary (the hairpin case: it would pair across the hairpin). Where no pair is valid
(one-sided stretches) the reference boundary is offset inwards by half the track width. The
midpoints are smoothed, resampled into waypoints and checked: the line never crosses a cone
boundary (a local line is cut before the first crossing). Pairs narrower than the median width
divided by the same factor are rejected too (a boundary spline bridging a gap of missing cones).

The global line is driven lap after lap from one map, so it must not jump when the map moves
by a millimetre: its one-sided points keep the width of the valid pairs around them (not the
median, which makes a step wherever the track is wider or narrower), and its smoother is a
fixed linear filter (a periodic Whittaker smoother, second differences) instead of FITPACK's
smoothing spline, whose knots it picks from the data (a knot more or less after a 1 mm change
of a cone moved the peak curvature by 15%).

Two modes: :func:`local_racing_line` (discovery lap: cones near and ahead of the car, the path
starts at the car) and :func:`racing_line` with ``closed=True`` (global: the whole mapped circuit,
computed once after loop closure). Map frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.interpolate import CubicSpline, PPoly, splev, splprep
from scipy.linalg.lapack import dgtsv
from scipy.sparse.linalg import splu

from fsactors.planning.geometry import (
    arc_length,
    as_points,
    crossings,
    curvature,
    drop_duplicates,
    grid,
    median,
    nearest,
    polyline_length,
    resample,
    segments,
)


@dataclass(frozen=True)
class LineParams:
    """Tuning of the racing line (metres)."""

    spacing: float = 0.5  # waypoint spacing
    sample: float = 0.25  # boundary spline resampling step
    track_width: float = 3.0  # nominal width, used for one-sided offsets
    max_width_factor: float = 1.6  # reject pairs wider than this x the median pair width
    smoothing: float = 0.005  # open lines: 1-sigma (m) of midpoint noise the spline may take
    max_deviation: float = 0.25  # ... but never farther than this from a midpoint (any line)
    cross_margin: float = 0.3  # intersections this close to a pair's ends are not crossings
    # closed lines: the wavelength (m) of the wiggles the smoother halves (cone noise makes
    # wiggles of a few cone spacings; a hairpin's arc is ~10 m and keeps its shape)
    loop_wavelength: float = 6.0


@dataclass(frozen=True)
class RacingLine:
    """Waypoints (N,2) with arc length (N,) and signed curvature (N,), plus diagnostics:
    how many waypoints came from a one-sided offset and how many pairs were rejected."""

    xy: np.ndarray
    s: np.ndarray
    curvature: np.ndarray
    closed: bool
    n_offset: int = 0
    n_rejected: int = 0

    @property
    def length(self) -> float:
        return polyline_length(self.xy, self.closed)


EMPTY = RacingLine(np.zeros((0, 2)), np.zeros(0), np.zeros(0), False)


def boundary_spline(cones: np.ndarray, closed: bool, step: float) -> np.ndarray:
    """Densely resample one boundary: cubic spline through ``cones`` (N,2), chord-length
    parametrised, periodic if ``closed``; ``step`` metres between samples. Fewer than three
    cones give straight segments."""
    pts = drop_duplicates(as_points(cones, "boundary cones"))
    if closed and len(pts) > 2 and np.hypot(*(pts[0] - pts[-1])) < 1e-3:
        pts = pts[:-1]
    if len(pts) < 3:
        return resample(pts, step) if len(pts) == 2 else pts
    if closed:
        pts = np.vstack([pts, pts[:1]])
    u = arc_length(pts)
    n = max(int(np.ceil(u[-1] / step)), 2)
    uu = grid(float(u[-1]), n)
    if closed:
        return CubicSpline(u, pts, bc_type="periodic")(uu)[:-1]
    return natural_spline(u, pts)(uu)


def natural_spline(u: np.ndarray, pts: np.ndarray) -> PPoly:
    """``CubicSpline(u, pts, bc_type="natural")`` (``u`` (N,) increasing, ``pts`` (N,2), N ≥ 3)
    without its input checks and generic set-up, which cost several times the fit of a local
    line's ten-odd cones: the same tridiagonal system for the slopes, solved by the same LAPACK
    routine (gtsv), and the same Hermite coefficients, so the same numbers."""
    dx = u[1:] - u[:-1]
    dxr = dx[:, None]
    slope = (pts[1:] - pts[:-1]) / dxr
    n = len(u)
    diag = np.empty(n)
    diag[1:-1] = 2 * (dx[:-1] + dx[1:])
    diag[0], diag[-1] = 2 * dx[0], 2 * dx[-1]  # natural ends: zero second derivative
    upper = np.concatenate((dx[:1], dx[:-1]))
    lower = np.concatenate((dx[1:], dx[-1:]))
    rhs = np.empty((n, 2))
    rhs[1:-1] = 3 * (dxr[1:] * slope[:-1] + dxr[:-1] * slope[1:])
    rhs[0], rhs[-1] = 3 * (pts[1] - pts[0]), 3 * (pts[-1] - pts[-2])
    *_, s, info = dgtsv(lower, diag, upper, rhs, True, True, True, True)
    if info != 0:
        raise ValueError(f"natural_spline: singular slope system (gtsv info {info})")
    t = (s[:-1] + s[1:] - 2 * slope) / dxr
    c = np.stack((t / dxr, (slope - s[:-1]) / dxr - t, s[:-1], pts[:-1]))
    return PPoly.construct_fast(c, u)


def _normals(xy: np.ndarray, closed: bool) -> np.ndarray:
    """Unit left normals (N,2) of a polyline."""
    if closed:
        t = np.roll(xy, -1, axis=0) - np.roll(xy, 1, axis=0)
    else:  # np.gradient's differences: central inside, one-sided at the ends
        t = np.empty_like(xy)
        t[1:-1] = (xy[2:] - xy[:-2]) / 2.0
        t[0], t[-1] = xy[1] - xy[0], xy[-1] - xy[-2]
    t /= np.maximum(np.hypot(*t.T), 1e-12)[:, None]
    return np.column_stack([-t[:, 1], t[:, 0]])


def _smooth(mid: np.ndarray, closed: bool, params: LineParams) -> np.ndarray:
    """Smoothing cubic spline through the midpoints, resampled at the waypoint spacing; a
    closed line: :func:`_smooth_loop`."""
    mid = drop_duplicates(mid, 0.5 * params.sample)
    if closed and len(mid) > 4 and np.hypot(*(mid[0] - mid[-1])) < 0.5 * params.sample:
        mid = mid[:-1]
    if closed and len(mid) >= 5:
        return _smooth_loop(mid, params)
    if len(mid) < 5:
        return resample(mid, params.spacing, closed)
    pts = np.vstack([mid, mid[:1]]) if closed else mid
    u = arc_length(pts)
    # the budget bounds the sum of squared residuals, so one stretch could take all of it (a
    # corner cut): tighten it until no midpoint is left more than max_deviation away
    budget = len(pts) * params.smoothing**2
    for _ in range(5):
        tck, _ = splprep(pts.T, u=u, s=budget, per=int(closed), k=3)
        off = np.hypot(*(np.column_stack(splev(u, tck)) - pts).T).max()
        if off <= params.max_deviation:
            break
        budget *= 0.25
    n = max(int(np.ceil(u[-1] / params.spacing)), 2)
    uu = grid(float(u[-1]), n)
    out = np.column_stack(splev(uu, tck))
    return out[:-1] if closed else out


def _smooth_loop(mid: np.ndarray, params: LineParams, rounds: int = 4) -> np.ndarray:
    """A closed line through the midpoints (M,2): resampled at the waypoint spacing ``h`` and
    smoothed by minimising ``Σ w_i |z_i − y_i|² + λ Σ |z_{i−1} − 2 z_i + z_{i+1}|²`` (indices
    around the loop), whose response ``1 / (1 + λ (2 − 2 cos ω)²)`` is one half at the
    wavelength ``loop_wavelength``. The weights start at 1; where the line is more than
    ``max_deviation`` from its midpoint, ``rounds`` times ``w_i = (deviation /
    max_deviation)⁴`` pull it back (continuous in the data, unlike a threshold)."""
    y = resample(mid, params.spacing, closed=True)
    n = len(y)
    omega = 2.0 * np.pi * params.spacing / params.loop_wavelength
    lam = 1.0 / (2.0 - 2.0 * np.cos(min(omega, np.pi))) ** 2
    ones = np.ones(n)
    d = sparse.diags([ones[:-1], -2.0 * ones, ones[:-1]], [-1, 0, 1], format="lil")
    d[0, n - 1] = d[n - 1, 0] = 1.0
    d = d.tocsc()
    penalty = lam * (d.T @ d)
    w = ones
    for _ in range(rounds + 1):
        z = splu((sparse.diags(w) + penalty).tocsc()).solve(w[:, None] * y)
        dev = np.hypot(*(z - y).T) / params.max_deviation
        if dev.max() <= 1.0:
            break
        w = np.maximum(w, dev**4)
    return z


def _loop_half_widths(half: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Half-widths (N,) along a closed reference: the valid pairs' own, linearly interpolated
    (by index, around the loop) across the invalid ones."""
    idx, n = np.flatnonzero(valid), len(half)
    return np.interp(np.arange(n), np.r_[idx - n, idx, idx + n], np.tile(half[idx], 3))


def _midpoints(
    ref: np.ndarray,
    other: np.ndarray,
    other_cones: np.ndarray,
    ref_is_left: bool,
    walls: tuple[np.ndarray, np.ndarray],
    closed: bool,
    params: LineParams,
) -> tuple[np.ndarray, int, int]:
    """Midpoints along ``ref``: paired with ``other`` where valid, offset otherwise."""
    normal = _normals(ref, closed)
    inward = -normal if ref_is_left else normal
    half = 0.5 * params.track_width
    if len(other) < 2:
        return ref + half * inward, len(ref), 0
    dist, j = nearest(other, ref)
    partner = other[j]
    valid = dist <= 2.5 * params.track_width
    if not closed:
        valid &= (j > 0) & (j < len(other) - 1)
    # The partner must be near a real cone (not on a spline bridging missing cones) ...
    if len(other_cones) >= 2:
        step = other_cones[1:] - other_cones[:-1]
        gap = median(np.hypot(step[:, 0], step[:, 1]))
        near_cone, _ = nearest(other_cones, partner)
        valid &= near_cone <= max(gap, params.track_width)
    # ... on the inner side of the reference boundary ...
    across = partner - ref
    valid &= across[:, 0] * inward[:, 0] + across[:, 1] * inward[:, 1] > 0.0
    idx = np.flatnonzero(valid)
    c, d = _wall_segments(walls, closed)  # ... and the pair must not cross a boundary
    valid[idx[crossings(ref[idx], partner[idx], c, d, params.cross_margin)]] = False
    if np.count_nonzero(valid) >= 3:
        width = median(dist[valid])
        f = params.max_width_factor
        valid &= (dist <= f * width) & (dist >= width / f)
        half = 0.5 * width
        if closed and valid.any():
            half = _loop_half_widths(0.5 * dist, valid)[:, None]
    offset = ~valid
    mid = np.where(valid[:, None], 0.5 * (ref + partner), ref + half * inward)
    n_offset = int(np.count_nonzero(offset))
    return mid, n_offset, n_offset


def racing_line(
    left: np.ndarray, right: np.ndarray, closed: bool, params: LineParams = LineParams()
) -> RacingLine:
    """Midline waypoints between ordered ``left`` (blue) and ``right`` (yellow) cones (N,2 each,
    map frame, driving order). ``closed`` for a whole circuit. Returns :data:`EMPTY` when neither
    boundary has two cones."""
    left, right = as_points(left, "left cones"), as_points(right, "right cones")
    closed_l = closed and len(left) >= 3
    closed_r = closed and len(right) >= 3
    bl = boundary_spline(left, closed_l, params.sample)
    br = boundary_spline(right, closed_r, params.sample)
    if len(bl) < 2 and len(br) < 2:
        if len(bl) == 1 and len(br) == 1:
            mid = 0.5 * (bl + br)
            return RacingLine(mid, np.zeros(1), np.zeros(1), False)
        return EMPTY
    # Reference: the boundary with more cones (a gap of missing cones makes a long chord).
    ref_is_left = (len(left), polyline_length(bl, closed_l)) >= (
        len(right), polyline_length(br, closed_r))
    ref, other = (bl, br) if ref_is_left else (br, bl)
    ref_closed = closed_l if ref_is_left else closed_r
    ref = resample(ref, params.spacing, ref_closed)
    walls = (left, right)
    other_cones = right if ref_is_left else left
    mid, n_offset, n_rejected = _midpoints(ref, other, other_cones, ref_is_left, walls,
                                           ref_closed, params)
    xy = _smooth(mid, ref_closed, params)
    xy = _enforce_inside(xy, mid, walls, ref_closed, params)
    return RacingLine(
        xy, arc_length(xy), curvature(xy, ref_closed), ref_closed, n_offset, n_rejected
    )


def _wall_segments(walls, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points of the segments of both cone boundaries, one array each (a
    boundary of fewer than three cones is never closed)."""
    ends = [segments(wall, closed and len(wall) >= 3) for wall in walls]
    return np.concatenate([c for c, _ in ends]), np.concatenate([d for _, d in ends])


def _crossing_segments(xy: np.ndarray, walls, closed: bool) -> np.ndarray:
    a, b = segments(xy, closed)
    return crossings(a, b, *_wall_segments(walls, closed))


def _enforce_inside(xy, mid, walls, closed: bool, params: LineParams) -> np.ndarray:
    """Never a line through the cones: fall back to the unsmoothed midpoints where smoothing
    crossed a boundary, and cut an open line before its first remaining crossing."""
    if len(xy) < 2:
        return xy
    bad = _crossing_segments(xy, walls, closed)
    if bad.any():
        xy = resample(drop_duplicates(mid, 0.5 * params.sample), params.spacing, closed)
        bad = _crossing_segments(xy, walls, closed)
    if bad.any() and not closed:
        xy = xy[: int(np.argmax(bad)) + 1]
    return xy


def local_window(
    cones: np.ndarray,
    pose: tuple[float, float, float],
    horizon: float,
    behind: int = 1,
    wrap: bool = False,
) -> np.ndarray:
    """The ordered cones that matter for a local line: from ``behind`` cones before the one
    nearest the car, forward while they stay within ``horizon`` metres of the car. ``wrap``: the
    boundary is a closed loop (the window may run past its last cone to its first)."""
    cones = as_points(cones, "cones")
    n = len(cones)
    if n == 0:
        return cones
    d = np.hypot(*(cones - np.array(pose[:2])).T)
    i0 = int(np.argmin(d))
    start = i0 - behind if wrap else max(i0 - behind, 0)
    end = i0
    while end + 1 - start < n and (wrap or end + 1 < n) and d[(end + 1) % n] <= horizon:
        end += 1
    return cones[np.arange(start, end + 1) % n]


def local_racing_line(
    left: np.ndarray,
    right: np.ndarray,
    pose: tuple[float, float, float],
    horizon: float = 20.0,
    join: float = 1.5,
    params: LineParams = LineParams(),
    wrap: bool = False,
) -> RacingLine:
    """Discovery-lap line from the cones within ``horizon`` m of the car (``pose`` = x, y, yaw
    of base_link, map frame). The line starts at the car and joins the midline ``join`` m ahead
    of the car's projection on it; the join carries the midline's curvature (see below).
    ``wrap``: the boundaries are closed loops."""
    lw = local_window(left, pose, horizon, wrap=wrap)
    rw = local_window(right, pose, horizon, wrap=wrap)
    line = racing_line(lw, rw, closed=False, params=params)
    car = np.array(pose[:2], float)
    if len(line.xy) == 0:
        return EMPTY
    heading = np.array([np.cos(pose[2]), np.sin(pose[2])])
    rel = line.xy - car
    ahead = rel @ heading
    k = int(np.argmin(np.hypot(rel[:, 0], rel[:, 1])))
    keep = (line.s >= line.s[k] + join) & (ahead > 0.0)
    if not keep.any():
        return EMPTY
    j0 = int(np.argmax(keep))
    xy = np.vstack([car, line.xy[j0:]])
    xy = resample(xy, params.spacing)
    walls = (lw, rw)
    bad = _crossing_segments(xy, walls, False)
    if bad.any():
        xy = xy[: int(np.argmax(bad)) + 1]
    s = arc_length(xy)
    kappa = curvature(xy, False)
    # The join is a convergence the controller flies at its own lookahead l (curvature about
    # 2·offset/l², 0.03 1/m for 0.2 m at 4 m), not a corner: its waypoints and the kink where
    # it meets the midline take the midline's curvature, else a car a few cm off a noisy
    # midline would brake for a phantom bend 2 m ahead of it
    near = s <= float(np.hypot(*(line.xy[j0] - car))) + params.spacing
    _, j = nearest(line.xy, xy[near])
    kappa[near] = line.curvature[j]
    return RacingLine(xy, s, kappa, False, line.n_offset, line.n_rejected)
