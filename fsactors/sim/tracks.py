"""Tracks for the simulator: the :class:`Track` layout, the FS rule layouts (skidpad,
acceleration), a seeded circuit generator and plane-geometry helpers shared by the loaders and
the referee.

All coordinates are in the map frame (local ENU, metres); yaw is CCW from +x. A gate is a pair
of posts ``(p1, p2)`` with ``p1`` on the car's left and ``p2`` on its right, so the driving
direction through it is ``rot90(p2 - p1)`` (see :func:`gate_forward`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from fsactors.messages import ConeColor
# the rule layouts' dimensions and lines live with the mapping cores (the mapper aligns them too)
from fsactors.mapping.rule_layouts import (ACCEL_BRAKE_LEN, ACCEL_LANE_WIDTH, ACCEL_LENGTH,  # noqa: F401
                                           SKIDPAD_EXIT_LEN, SKIDPAD_R_CENTER, SKIDPAD_R_INNER,
                                           SKIDPAD_R_OUTER, SKIDPAD_START_DIST)

KINDS = ("skidpad", "acceleration", "autocross", "trackdrive", "custom")
FRONT_OVERHANG_M = 0.5  # front axle to front wing (ADS-DV, approximate)

START_LINE_GAP = 0.3  # front wing behind the start line at a standing start (m)

# generator limits
MIN_RADIUS = 4.5  # centre line, m
MIN_WIDTH = 3.0  # track width, m
MAX_SPACING = 5.0  # cone spacing along a boundary, m
CORNER_SAG = 0.1  # max sagitta (m) of the chord between two boundary cones: sets spacing in corners


@dataclass
class Track:
    """A cone layout with its driving geometry (see the module doc for frames and gates).

    ``centerline`` is the driving line in driving order (skidpad: entry → right x2 → left x2 →
    exit; acceleration: start pose → end of the braking zone; circuits: one lap from the
    start/finish gate, not repeating its first point). ``left``/``right`` hold the ordered
    boundary cones (blue/yellow) in driving order. ``meta`` carries loader notes (source file,
    ignored rows)."""

    name: str
    kind: str
    cones_xy: np.ndarray
    cones_color: np.ndarray
    start_pose: tuple[float, float, float]
    gates: list[tuple[np.ndarray, np.ndarray]]
    closed: bool
    centerline: np.ndarray
    left: np.ndarray
    right: np.ndarray
    stop_zone: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"track {self.name!r}: kind {self.kind!r} not in {KINDS}")
        self.cones_xy = _points(self.cones_xy, "cones_xy", self.name)
        self.cones_color = np.asarray(self.cones_color, np.int64).reshape(-1)
        if len(self.cones_color) != len(self.cones_xy):
            raise ValueError(f"track {self.name!r}: {len(self.cones_xy)} cones but "
                             f"{len(self.cones_color)} colours")
        if len(self.cones_color) and not np.isin(self.cones_color, list(map(int, ConeColor))).all():
            raise ValueError(f"track {self.name!r}: cone colour outside ConeColor")
        self.centerline = _points(self.centerline, "centerline", self.name)
        self.left = _points(self.left, "left", self.name)
        self.right = _points(self.right, "right", self.name)
        if self.stop_zone is not None:
            self.stop_zone = _points(self.stop_zone, "stop_zone", self.name)
        self.gates = [(_points(a, "gate", self.name)[0], _points(b, "gate", self.name)[0])
                      for a, b in self.gates]
        sp = tuple(float(v) for v in self.start_pose)
        if len(sp) != 3 or not all(map(math.isfinite, sp)):
            raise ValueError(f"track {self.name!r}: start_pose must be 3 finite numbers, got {sp}")
        self.start_pose = sp

    def cones_of(self, *colors: ConeColor) -> np.ndarray:
        """Positions (N,2) of the cones of the given colours."""
        return self.cones_xy[np.isin(self.cones_color, [int(c) for c in colors])]


def _points(a, what: str, name: str) -> np.ndarray:
    arr = np.asarray(a, float).reshape(-1, 2)
    if not np.isfinite(arr).all():
        raise ValueError(f"track {name!r}: non-finite value in {what}")
    return arr


# --- geometry helpers ----------------------------------------------------------------------------


def rot90(v: np.ndarray) -> np.ndarray:
    """Rotate 2-vectors (…,2) by +90° (CCW)."""
    v = np.asarray(v, float)
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def gate_forward(gate: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Unit driving direction through a gate (p1 left post, p2 right post)."""
    d = rot90(np.asarray(gate[1]) - np.asarray(gate[0]))
    return d / np.linalg.norm(d)


def orient_gate(p1, p2, forward) -> tuple[np.ndarray, np.ndarray]:
    """The gate with its posts ordered (left, right) for travel along ``forward``."""
    p1, p2 = np.asarray(p1, float), np.asarray(p2, float)
    return (p1, p2) if np.dot(rot90(p2 - p1), forward) >= 0 else (p2, p1)


def arc_length(pts: np.ndarray, closed: bool = False) -> np.ndarray:
    """Cumulative arc length along a polyline: (N,) values, or (N+1,) when ``closed`` (the last
    one is then the length including the closing segment)."""
    q = np.vstack([pts, pts[:1]]) if closed else pts
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))]
    return s


def resample(pts: np.ndarray, ds: float, closed: bool = False) -> np.ndarray:
    """Points every ~``ds`` metres along a polyline (linear interpolation)."""
    pts = np.asarray(pts, float)
    if len(pts) < 2:
        return pts.copy()
    q = np.vstack([pts, pts[:1]]) if closed else pts
    s = arc_length(q)
    n = max(2, int(math.ceil(s[-1] / ds)) + (0 if closed else 1))
    t = np.linspace(0.0, s[-1], n, endpoint=not closed)
    return np.c_[np.interp(t, s, q[:, 0]), np.interp(t, s, q[:, 1])]


def tangents(pts: np.ndarray, closed: bool = False) -> np.ndarray:
    """Unit tangents (N,2) of a polyline by central differences."""
    if closed:
        d = np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)
    else:
        d = np.gradient(pts, axis=0)
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)


def point_polyline_distance(p: np.ndarray, poly: np.ndarray, closed: bool = False) -> np.ndarray:
    """Distance (N,) from points (N,2) to a polyline (M,2)."""
    p = np.atleast_2d(np.asarray(p, float))
    q = np.vstack([poly, poly[:1]]) if closed else np.asarray(poly, float)
    if len(q) == 1:
        return np.linalg.norm(p - q[0], axis=1)
    a, b = q[:-1], q[1:]
    ab = b - a
    t = np.einsum("nmk,mk->nm", p[:, None, :] - a[None], ab) / np.maximum((ab**2).sum(1), 1e-12)
    t = np.clip(t, 0.0, 1.0)
    proj = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(p[:, None, :] - proj, axis=2).min(axis=1)


def segments_intersect(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> float | None:
    """Fraction ``u`` in [0,1] along p→q where it crosses segment a–b, or None."""
    r, s = q - p, b - a
    den = r[0] * s[1] - r[1] * s[0]
    if abs(den) < 1e-12:
        return None
    w = a - p
    u = (w[0] * s[1] - w[1] * s[0]) / den
    t = (w[0] * r[1] - w[1] * r[0]) / den
    return float(u) if 0.0 <= u <= 1.0 and 0.0 <= t <= 1.0 else None


def polyline_self_intersects(pts: np.ndarray, closed: bool = True) -> bool:
    """True if any two non-adjacent segments of the polyline cross (vectorised O(n²))."""
    q = np.vstack([pts, pts[:1]]) if closed else np.asarray(pts, float)
    a, b = q[:-1], q[1:]
    n = len(a)

    def orient(p, q_, r):
        return np.sign((q_[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                       - (q_[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))

    A, B = a[:, None], b[:, None]
    C, D = a[None], b[None]
    cross = (orient(A, B, C) * orient(A, B, D) < 0) & (orient(C, D, A) * orient(C, D, B) < 0)
    i, j = np.triu_indices(n, k=2)
    keep = ~(closed & (i == 0) & (j == n - 1))
    return bool(cross[i[keep], j[keep]].any())


def point_in_polygon(p, poly: np.ndarray) -> bool:
    """Even-odd rule test of point ``p`` against a polygon (K,2)."""
    x, y = float(p[0]), float(p[1])
    px, py = poly[:, 0], poly[:, 1]
    qx, qy = np.roll(px, -1), np.roll(py, -1)
    crosses = ((py > y) != (qy > y)) & (x < (qx - px) * (y - py) / np.where(qy != py, qy - py, 1e-300) + px)
    return bool(np.count_nonzero(crosses) % 2)


def order_boundary(points: np.ndarray, start_xy, heading: float) -> np.ndarray:
    """Order cones (N,2) by a nearest-neighbour chain from the cone nearest ``start_xy``, preferring
    cones ahead of it along ``heading`` (rad) for the first step."""
    pts = np.asarray(points, float)
    if len(pts) <= 1:
        return pts.copy()
    fwd = np.array([math.cos(heading), math.sin(heading)])
    rel = pts - np.asarray(start_xy, float)
    along = rel @ fwd
    dist = np.linalg.norm(rel, axis=1) + np.where(along < -1.0, 1e3, 0.0)
    order = [int(np.argmin(dist))]
    left = set(range(len(pts))) - {order[0]}
    while left:
        idx = np.fromiter(left, int)
        cur = pts[order[-1]]
        d = np.linalg.norm(pts[idx] - cur, axis=1)
        if len(order) == 1:  # first step: go forward, not back across the start
            d = d + np.where((pts[idx] - cur) @ fwd < 0, 1e3, 0.0)
        nxt = int(idx[np.argmin(d)])
        order.append(nxt)
        left.remove(nxt)
    return pts[order]


def midline(left: np.ndarray, right: np.ndarray, closed: bool, ds: float = 0.5) -> np.ndarray:
    """Driving line between two ordered boundaries: midpoints between each densely resampled
    boundary point and its nearest point on the other boundary, ordered along ``left``."""
    if len(left) < 2 or len(right) < 2:
        raise ValueError("midline needs at least two cones on each boundary")
    L, R = resample(left, ds, closed), resample(right, ds, closed)
    tree_l, tree_r = cKDTree(L), cKDTree(R)
    _, jr = tree_r.query(L)
    _, jl = tree_l.query(R)
    mids = np.vstack([(L + R[jr]) / 2, (R + L[jl]) / 2])
    keys = np.r_[np.arange(len(L)), jl].astype(float)  # position along the left boundary
    mids = mids[np.argsort(keys, kind="stable")]
    # smooth the merge of the two sets and resample evenly
    k = 5
    if closed:
        pad = np.vstack([mids[-k:], mids, mids[:k]])
        sm = np.array([pad[i:i + 2 * k + 1].mean(0) for i in range(len(mids))])
    else:
        sm = np.array([mids[max(0, i - k):i + k + 1].mean(0) for i in range(len(mids))])
        sm[0], sm[-1] = mids[0], mids[-1]
    return resample(sm, ds, closed)


def transform(track: Track, x: float, y: float, yaw: float) -> Track:
    """The track moved rigidly: rotated by ``yaw`` (rad, CCW) about the origin, then shifted by
    ``(x, y)`` (m)."""
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s], [s, c]])

    def tf(a):
        return None if a is None else np.asarray(a, float).reshape(-1, 2) @ R.T + [x, y]

    sx, sy, syaw = track.start_pose
    p = tf([[sx, sy]])[0]
    return replace(
        track,
        cones_xy=tf(track.cones_xy),
        cones_color=track.cones_color.copy(),
        start_pose=(float(p[0]), float(p[1]), math.remainder(syaw + yaw, 2 * math.pi)),
        gates=[(tf(a)[0], tf(b)[0]) for a, b in track.gates],
        centerline=tf(track.centerline),
        left=tf(track.left),
        right=tf(track.right),
        stop_zone=tf(track.stop_zone),
        meta=dict(track.meta),
    )


# --- FS rule layouts -----------------------------------------------------------------------------


def _circle_pts(c, r, n, a0=0.0, a1=2 * math.pi, endpoint=False):
    a = np.linspace(a0, a1, n, endpoint=endpoint)
    return np.c_[c[0] + r * np.cos(a), c[1] + r * np.sin(a)]


def skidpad(name: str = "skidpad") -> Track:
    """The FS skidpad: two circles (centres 18.25 m apart) tangent at the timing line, which is
    the origin; the car enters along +x from 15 m behind it, drives the right circle twice
    (clockwise), the left circle twice (counter-clockwise) and leaves along +x into the exit
    lane, stopping in the stop zone at its end. Right circle inner / left circle outer cones are
    yellow (the car's right), the others blue; entry and exit lanes orange; four big orange
    cones at the timing line."""
    R, Ri, Ro = SKIDPAD_R_CENTER, SKIDPAD_R_INNER, SKIDPAD_R_OUTER
    c_right, c_left = np.array([0.0, -R]), np.array([0.0, R])
    # inner circles: 16 cones, ~3 m apart, in driving order from the timing line
    off = math.pi / 16
    right_inner = _circle_pts(c_right, Ri, 16, math.pi / 2 - off, math.pi / 2 - off - 2 * math.pi)
    left_inner = _circle_pts(c_left, Ri, 16, -math.pi / 2 + off, 3 * math.pi / 2 + off)
    # outer arcs: 13 cones each, clear of the other circle's lane (the crossing stays open); the
    # arcs end where the two outer circles meet, at (±5.44, 0)
    a_open = math.asin(R / Ro)
    right_outer = _circle_pts(c_right, Ro, 15, a_open, a_open - 2 * math.pi + (math.pi - 2 * a_open),
                              endpoint=True)[1:-1]
    left_outer = _circle_pts(c_left, Ro, 15, -a_open, math.pi + a_open, endpoint=True)[1:-1]
    # lanes: cones each 2.5 m at y = ±1.5, only where they clear the circles' lanes (|x| > 7.4 m)
    half = R - Ri
    entry_x = np.arange(-SKIDPAD_START_DIST - 1.0, -8.4, 2.5)
    exit_x = np.arange(8.5, SKIDPAD_EXIT_LEN + 0.01, 2.5)
    lane_x = np.r_[entry_x, exit_x]
    orange = np.r_[np.c_[lane_x, np.full_like(lane_x, half)], np.c_[lane_x, np.full_like(lane_x, -half)]]
    big = np.array([[-0.6, half + 0.02], [0.6, half + 0.02], [-0.6, -half - 0.02], [0.6, -half - 0.02]])
    # driving order: left boundary = right-circle outer (blue) then left-circle inner (blue)
    left = np.vstack([right_outer, left_inner])
    right = np.vstack([right_inner, left_outer])
    cones = np.vstack([left, right, orange, big])
    colors = np.r_[np.full(len(left), ConeColor.BLUE), np.full(len(right), ConeColor.YELLOW),
                   np.full(len(orange), ConeColor.ORANGE), np.full(len(big), ConeColor.LARGE_ORANGE)]
    ds = 0.5
    n_circ = int(round(2 * math.pi * R / ds))
    th = np.linspace(0, 2 * math.pi, n_circ, endpoint=False)
    right_loop = np.c_[R * np.sin(th), -R + R * np.cos(th)]  # clockwise from the origin
    left_loop = np.c_[R * np.sin(th), R - R * np.cos(th)]  # counter-clockwise from the origin
    entry = np.c_[np.arange(-SKIDPAD_START_DIST, 0.0, ds), np.zeros(int(SKIDPAD_START_DIST / ds))]
    exit_ = np.c_[np.arange(0.0, SKIDPAD_EXIT_LEN + ds / 2, ds), np.zeros(int(SKIDPAD_EXIT_LEN / ds) + 1)]
    centerline = np.vstack([entry, right_loop, right_loop, left_loop, left_loop, exit_])
    stop_zone = np.array([[12.0, -half], [SKIDPAD_EXIT_LEN, -half], [SKIDPAD_EXIT_LEN, half], [12.0, half]])
    gate = (np.array([0.0, half]), np.array([0.0, -half]))
    return Track(name, "skidpad", cones, colors, (-SKIDPAD_START_DIST, 0.0, 0.0), [gate], False,
                 centerline, left, right, stop_zone)


def acceleration(lane_width: float = ACCEL_LANE_WIDTH, wheelbase: float = 1.53,
                 name: str = "acceleration") -> Track:
    """The FS acceleration run along +x: start line at x = 0, finish at 75 m, then a 100 m braking
    zone (orange cones) that is the stop zone. Blue cones left (y > 0), yellow right, every 5 m;
    big orange pairs at the start and finish lines. The car starts with its front wing 0.3 m
    behind the start line."""
    if lane_width < MIN_WIDTH:
        raise ValueError(f"lane_width must be >= {MIN_WIDTH} m, got {lane_width}")
    h = lane_width / 2
    xs = np.arange(5.0, ACCEL_LENGTH, 5.0)
    xb = np.arange(ACCEL_LENGTH + 5.0, ACCEL_LENGTH + ACCEL_BRAKE_LEN + 0.01, 5.0)
    left = np.c_[xs, np.full_like(xs, h)]
    right = np.c_[xs, np.full_like(xs, -h)]
    orange = np.r_[np.c_[xb, np.full_like(xb, h)], np.c_[xb, np.full_like(xb, -h)]]
    big = np.array([[x, s * h] for x in (0.0, ACCEL_LENGTH) for s in (1, -1)])
    behind = np.array([[-5.0, h], [-5.0, -h]])  # lane behind the start
    cones = np.vstack([left, right, orange, big, behind])
    colors = np.r_[np.full(len(xs), ConeColor.BLUE), np.full(len(xs), ConeColor.YELLOW),
                   np.full(len(orange), ConeColor.ORANGE), np.full(4, ConeColor.LARGE_ORANGE),
                   [ConeColor.BLUE, ConeColor.YELLOW]]
    x0 = -(START_LINE_GAP + FRONT_OVERHANG_M + wheelbase)
    end = ACCEL_LENGTH + ACCEL_BRAKE_LEN
    cl_x = np.linspace(x0, end, int(round((end - x0) / 0.5)) + 1)
    gates = [(np.array([0.0, h]), np.array([0.0, -h])),
             (np.array([ACCEL_LENGTH, h]), np.array([ACCEL_LENGTH, -h]))]
    stop_zone = np.array([[ACCEL_LENGTH, -h], [end, -h], [end, h], [ACCEL_LENGTH, h]])
    return Track(name, "acceleration", cones, colors, (x0, 0.0, 0.0), gates, False,
                 np.c_[cl_x, np.zeros_like(cl_x)], np.vstack([behind[:1], left]),
                 np.vstack([behind[1:], right]), stop_zone)


# --- generated circuits --------------------------------------------------------------------------


def _candidate(rng: np.random.Generator, length: float, ds: float):
    """A random smooth closed curve (perturbed polar control points through a periodic cubic
    spline) scaled to ``length`` metres, sampled every ~``ds`` m: points, curvature (1/m)."""
    n = int(rng.integers(10, 17))
    ang = 2 * math.pi * (np.arange(n) + rng.uniform(-0.3, 0.3, n)) / n
    r = rng.uniform(0.35, 1.0, n)
    ctrl = np.c_[r * np.cos(ang), r * np.sin(ang)]
    q = np.vstack([ctrl, ctrl[:1]])
    t = arc_length(q)
    cs = CubicSpline(t, q, bc_type="periodic")
    tt = np.linspace(0.0, t[-1], 4000, endpoint=False)
    pts, d1, d2 = cs(tt), cs(tt, 1), cs(tt, 2)
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.linalg.norm(d1, axis=1) ** 3
    scale = length / arc_length(pts, closed=True)[-1]
    pts, kappa = pts * scale, kappa / scale
    # even arc-length resampling, keeping curvature
    s = arc_length(pts, closed=True)
    m = int(round(s[-1] / ds))
    u = np.linspace(0.0, s[-1], m, endpoint=False)
    qq = np.vstack([pts, pts[:1]])
    kk = np.r_[kappa, kappa[:1]]
    out = np.c_[np.interp(u, s, qq[:, 0]), np.interp(u, s, qq[:, 1])]
    return out, np.interp(u, s, kk)


def _clear(center: np.ndarray, width: float, ds: float, gap: float = 2.0) -> bool:
    """No two parts of the corridor come within ``gap`` m of each other (so no self-intersection)."""
    r = width + gap
    pairs = cKDTree(center).query_pairs(r, output_type="ndarray")
    if len(pairs) == 0:
        return True
    n = len(center)
    di = np.abs(pairs[:, 0] - pairs[:, 1])
    arc = np.minimum(di, n - di) * ds
    return bool((arc <= 1.6 * r).all())


def _place_cones(boundary: np.ndarray, s0: float, s1: float) -> np.ndarray:
    """Cone positions along a closed boundary polyline from arc position s0 (included) towards s1
    (m, excluded), spaced at most MAX_SPACING, tighter where it bends (chord sagitta ≤ CORNER_SAG)."""
    s = arc_length(boundary, closed=True)
    total = s[-1]
    q = np.vstack([boundary, boundary[:1]])
    tan = tangents(boundary, closed=True)
    nxt = np.roll(tan, -1, axis=0)
    turn = np.arctan2(tan[:, 0] * nxt[:, 1] - tan[:, 1] * nxt[:, 0], (tan * nxt).sum(1))
    seg = np.linalg.norm(np.diff(q, axis=0), axis=1)
    kappa = np.abs(turn) / np.maximum(seg, 1e-9)
    # spacing from the tightest curvature within a few metres (look-ahead smoothing)
    win = max(1, int(3.0 / max(np.median(seg), 1e-3)))
    kmax = np.array([kappa[np.arange(i - win, i + win + 1) % len(kappa)].max() for i in range(len(kappa))])
    spacing = np.minimum(MAX_SPACING, np.sqrt(8 * CORNER_SAG / np.maximum(kmax, 1e-9)))
    pos = [s0]
    while True:
        i = int(np.searchsorted(s, pos[-1] % total, side="right") - 1) % len(spacing)
        nxt = pos[-1] + spacing[i]
        if nxt >= s1:
            break
        pos.append(nxt)
    # shrink evenly so the last gap (to s1) is no longer than the others
    pos = np.array(pos)
    pos = s0 + (pos - s0) * (s1 - s0) / (pos[-1] - s0 + spacing[i])
    pos = pos % total
    return np.c_[np.interp(pos, s, q[:, 0]), np.interp(pos, s, q[:, 1])]


def generate(
    seed: int,
    kind: str = "trackdrive",
    *,
    length_m: tuple[float, float] | None = None,
    width_m: tuple[float, float] = (3.3, 4.0),
    min_radius_m: float = MIN_RADIUS,
    stop_zone_m: float = 30.0,
    start_behind_m: float = 6.0,
    max_attempts: int = 2000,
    name: str | None = None,
) -> Track:
    """A seeded random closed circuit: same seed and arguments → identical track.

    Smooth closed centre line (periodic spline through perturbed polar control points), lap length
    drawn from ``length_m`` (trackdrive 200-400 m, autocross 300-600 m by default), constant width
    drawn from ``width_m``, centre-line radius ≥ ``min_radius_m`` everywhere, corridor clear of
    itself. Blue cones left, yellow right (≤ 5 m apart, tighter in corners), four big orange cones
    and the timekeeping gate at the start/finish line on the straightest stretch, driven
    counter-clockwise. The car starts ``start_behind_m`` before the line; the stop zone is the
    corridor ``stop_zone_m`` after it."""
    if kind not in ("trackdrive", "autocross"):
        raise ValueError(f"kind must be 'trackdrive' or 'autocross', got {kind!r}")
    if width_m[0] < MIN_WIDTH or width_m[1] < width_m[0]:
        raise ValueError(f"width_m must be an ordered range starting >= {MIN_WIDTH} m, got {width_m}")
    if length_m is None:
        length_m = (200.0, 400.0) if kind == "trackdrive" else (300.0, 600.0)
    rng = np.random.default_rng(seed)
    ds = 0.5
    for _ in range(max_attempts):
        length = float(rng.uniform(*length_m))
        width = float(rng.uniform(*width_m))
        center, kappa = _candidate(rng, length, ds)
        if np.abs(kappa).max() > 1.0 / min_radius_m or not _clear(center, width, ds):
            continue
        break
    else:
        raise RuntimeError(f"no valid track after {max_attempts} attempts (seed {seed})")
    # drive counter-clockwise (positive area), start on the straightest 30 m
    area = 0.5 * np.sum(center[:, 0] * np.roll(center[:, 1], -1) - np.roll(center[:, 0], -1) * center[:, 1])
    if area < 0:
        center, kappa = center[::-1].copy(), -kappa[::-1]
    win = int(30.0 / ds)
    score = np.array([np.abs(kappa[np.arange(i - win, i + win) % len(kappa)]).sum() for i in range(len(kappa))])
    i0 = int(np.argmin(score))
    center, kappa = np.roll(center, -i0, axis=0), np.roll(kappa, -i0)
    tan = tangents(center, closed=True)
    nrm = rot90(tan)
    left_b, right_b = center + nrm * width / 2, center - nrm * width / 2
    lap = arc_length(center, closed=True)[-1]
    # big orange at s = ±0.5 m each side; regular cones from there around to the other side
    big = np.vstack([_place_at(left_b, [0.5, -0.5]), _place_at(right_b, [0.5, -0.5])])
    sl, sr = arc_length(left_b, closed=True)[-1], arc_length(right_b, closed=True)[-1]
    left = _place_cones(left_b, 0.5, sl - 0.5)[1:]  # [0] is the big orange cone itself
    right = _place_cones(right_b, 0.5, sr - 0.5)[1:]
    cones = np.vstack([left, right, big])
    colors = np.r_[np.full(len(left), ConeColor.BLUE), np.full(len(right), ConeColor.YELLOW),
                   np.full(4, ConeColor.LARGE_ORANGE)]
    gate = (left_b[0].copy(), right_b[0].copy())
    back = center[-int(round(start_behind_m / ds))]
    bt = tan[-int(round(start_behind_m / ds))]
    start = (float(back[0]), float(back[1]), math.atan2(bt[1], bt[0]))
    nz = int(round(stop_zone_m / ds)) + 1
    stop_zone = np.vstack([left_b[:nz], right_b[:nz][::-1]])
    meta = {"seed": seed, "width_m": width, "lap_length_m": float(lap), "min_radius_m": float(1 / np.abs(kappa).max())}
    return Track(name or f"{kind}_{seed}", kind, cones, colors, start, [gate], True, center,
                 left, right, stop_zone, meta)


def _place_at(boundary: np.ndarray, s_list) -> np.ndarray:
    """Points on a closed boundary at arc positions (m, may be negative)."""
    s = arc_length(boundary, closed=True)
    q = np.vstack([boundary, boundary[:1]])
    u = np.asarray(s_list, float) % s[-1]
    return np.c_[np.interp(u, s, q[:, 0]), np.interp(u, s, q[:, 1])]
