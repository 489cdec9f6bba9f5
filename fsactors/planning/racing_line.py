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

Two modes: :func:`local_racing_line` (discovery lap: cones near and ahead of the car, the path
starts at the car) and :func:`racing_line` with ``closed=True`` (global: the whole mapped circuit,
computed once after loop closure). Map frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline, splev, splprep
from scipy.spatial import cKDTree

from fsactors.planning.geometry import (
    arc_length,
    as_points,
    crossings,
    curvature,
    drop_duplicates,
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
    smoothing: float = 0.005  # 1-sigma (m) of midpoint noise allowed to the smoothing spline
    max_deviation: float = 0.25  # ... but never farther than this from a midpoint
    cross_margin: float = 0.3  # intersections this close to a pair's ends are not crossings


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
    spline = CubicSpline(u, pts, bc_type="periodic" if closed else "natural")
    n = max(int(np.ceil(u[-1] / step)), 2)
    uu = np.linspace(0.0, u[-1], n + 1)
    out = spline(uu)
    return out[:-1] if closed else out


def _normals(xy: np.ndarray, closed: bool) -> np.ndarray:
    """Unit left normals (N,2) of a polyline."""
    if closed:
        t = np.roll(xy, -1, axis=0) - np.roll(xy, 1, axis=0)
    else:
        t = np.gradient(xy, axis=0)
    t /= np.maximum(np.hypot(*t.T), 1e-12)[:, None]
    return np.column_stack([-t[:, 1], t[:, 0]])


def _smooth(mid: np.ndarray, closed: bool, params: LineParams) -> np.ndarray:
    """Smoothing cubic spline through the midpoints, resampled at the waypoint spacing."""
    mid = drop_duplicates(mid, 0.5 * params.sample)
    if closed and len(mid) > 4 and np.hypot(*(mid[0] - mid[-1])) < 0.5 * params.sample:
        mid = mid[:-1]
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
    uu = np.linspace(0.0, u[-1], n + 1)
    out = np.column_stack(splev(uu, tck))
    return out[:-1] if closed else out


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
    valid = np.zeros(len(ref), bool)
    mid = np.zeros_like(ref)
    half = 0.5 * params.track_width
    if len(other) >= 2:
        dist, j = cKDTree(other).query(ref)
        valid = dist <= 2.5 * params.track_width
        if not closed:
            valid &= (j > 0) & (j < len(other) - 1)
        # The partner must be near a real cone (not on a spline bridging missing cones) ...
        if len(other_cones) >= 2:
            gap = float(np.median(np.hypot(*np.diff(other_cones, axis=0).T)))
            near_cone, _ = cKDTree(other_cones).query(other[j])
            valid &= near_cone <= max(gap, params.track_width)
        # ... on the inner side of the reference boundary ...
        valid &= ((other[j] - ref) * inward).sum(axis=1) > 0.0
        idx = np.flatnonzero(valid)
        bad = np.zeros(len(idx), bool)
        for wall in walls:  # ... and the pair must not cross a boundary (hairpins).
            c, d = segments(wall, closed)
            bad |= crossings(ref[idx], other[j[idx]], c, d, params.cross_margin)
        valid[idx[bad]] = False
        if valid.sum() >= 3:
            width = float(np.median(dist[valid]))
            f = params.max_width_factor
            valid &= (dist <= f * width) & (dist >= width / f)
            half = 0.5 * width
        mid[valid] = 0.5 * (ref[valid] + other[j[valid]])
    n_rejected = int((~valid).sum()) if len(other) >= 2 else 0
    mid[~valid] = ref[~valid] + half * inward[~valid]
    return mid, int((~valid).sum()), n_rejected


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


def _crossing_segments(xy: np.ndarray, walls, closed: bool) -> np.ndarray:
    a, b = segments(xy, closed)
    bad = np.zeros(len(a), bool)
    for wall in walls:
        c, d = segments(wall, closed and len(wall) >= 3)
        bad |= crossings(a, b, c, d)
    return bad


def _enforce_inside(xy, mid, walls, closed: bool, params: LineParams) -> np.ndarray:
    """Never a line through the cones: fall back to the unsmoothed midpoints where smoothing
    crossed a boundary, and cut an open line before its first remaining crossing."""
    if len(xy) < 2:
        return xy
    if _crossing_segments(xy, walls, closed).any():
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
    ahead = (line.xy - car) @ heading
    k = int(np.argmin(np.hypot(*(line.xy - car).T)))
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
    _, j = cKDTree(line.xy).query(xy[near])
    kappa[near] = line.curvature[j]
    return RacingLine(xy, s, kappa, False, line.n_offset, line.n_rejected)
