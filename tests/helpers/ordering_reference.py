"""Cone ordering as it was before the per-colour neighbour lists (commit 1f0220d: one KD-tree ball
query and a dozen array operations per search area): the reference that tests/test_ordering.py
compares fsactors.mapping.ordering.order_cones against. Kept verbatim apart from this docstring
and the fences (a retry or resume step keeps to the lane the other boundary's first chaining
shows: the second chaining that :func:`fsactors.mapping.ordering._fences` asks for); do not
"optimise" it."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from fsactors.mapping.ordering import _fences
from fsactors.mapping.sides import assign_sides
from fsactors.messages import ConeColor

ORANGES = (ConeColor.ORANGE, ConeColor.LARGE_ORANGE)


@dataclass(frozen=True)
class SearchArea:
    """Triangular search area: depth (m), half opening angle (rad), retry factors."""

    length: float = 6.0
    half_angle: float = math.radians(40.0)
    long_factor: float = 2.2  # (i) a longer, narrower area bridges missing cones
    long_half_angle: float = math.radians(25.0)
    wide_angle: float = math.radians(110.0)  # (iii) hairpin: a circular sector this wide
    wide_factor: float = 1.3  # and this deep (relative to length)
    # a near cone beside the heading (a tight corner's next cone, just outside the plain area)
    # before the longer areas reach past it: a sector this deep (relative to length), this wide
    near_factor: float = 0.5
    near_half_angle: float = math.radians(70.0)
    min_loop_m: float = 30.0
    start_half_angle: float = math.radians(85.0)  # first cone: a sector beside/ahead of start
    start_radius: float = 10.0  # orange start cones are looked for this near the start pose
    guide_radius: float = 6.0  # resuming along the other boundary: at most this far across
    # colour-unknown cones take a side where they form a lane this wide (m; FS: at least 3 m)
    width_min: float = 2.5
    width_max: float = 6.5


SEARCH_AREAS: dict[str, SearchArea] = {
    "autocross": SearchArea(),
    "trackdrive": SearchArea(),
    "acceleration": SearchArea(length=7.0, half_angle=math.radians(20.0),
                               wide_angle=math.radians(30.0)),
    "skidpad": SearchArea(length=5.0, half_angle=math.radians(35.0)),
}


@dataclass(frozen=True)
class Ordering:
    """Indices into the input cones: ordered left (blue) and right (yellow) chains."""

    left: np.ndarray
    right: np.ndarray
    left_closed: bool
    right_closed: bool

    @property
    def loop_closed(self) -> bool:
        return self.left_closed and self.right_closed


def _rotate(u: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * u[0] - s * u[1], s * u[0] + c * u[1]])


class _Chainer:
    def __init__(self, xy: np.ndarray, color: np.ndarray, area: SearchArea):
        self.xy, self.color, self.area = xy, color, area
        self.tree = cKDTree(xy) if len(xy) else None

    def candidates(self, p, u, length, half_angle, want, used, sector=False, fence=None):
        """Indices of unused cones of colour ``want`` in the triangle at ``p`` along ``u``
        (``length`` deep), or in the circular sector of radius ``length``, whose step from
        ``p`` keeps to ``fence``; nearest first."""
        if self.tree is None:
            return []
        r = length if sector else length / math.cos(half_angle)
        idx = np.asarray(self.tree.query_ball_point(p, r), np.int64)
        if not len(idx):
            return []
        idx = idx[(self.color[idx] == want) & ~used[idx]]
        rel = self.xy[idx] - p
        fwd = rel @ u
        lat = np.abs(rel[:, 0] * -u[1] + rel[:, 1] * u[0])
        dist = np.hypot(rel[:, 0], rel[:, 1])
        if sector:
            ok = (dist > 0.1) & (np.arctan2(lat, fwd) <= half_angle)
        else:
            ok = (fwd > 0.1) & (fwd <= length) & (lat <= fwd * math.tan(half_angle))
        if fence is not None:
            ok &= ~self.crossing(p, idx, fence)
        return list(idx[ok][np.argsort(dist[ok])])

    def crossing(self, p, idx, fence):
        """Per cone of ``idx``: whether ``fence`` blocks the step from ``p`` to it."""
        return np.array([fence.blocks(p, *(self.xy[j] - p)) for j in idx], bool)

    def opposite_direction(self, p, u, want):
        """Local direction of the other boundary near ``p`` (principal axis of its cones within
        ``length``), signed to agree with ``u``; None if fewer than two such cones."""
        other = ConeColor.YELLOW if want == ConeColor.BLUE else ConeColor.BLUE
        idx = np.asarray(self.tree.query_ball_point(p, self.area.length), np.int64)
        idx = idx[self.color[idx] == other] if len(idx) else idx
        if len(idx) < 2:
            return None
        pts = self.xy[idx] - self.xy[idx].mean(axis=0)
        d = np.linalg.svd(pts, full_matrices=False)[2][0]
        return d if d @ u >= 0 else -d

    def _attempts(self, p, u, turn, want, started):
        """Search areas in order: (direction, length, half-angle, sector?). ``turn`` (rad) is
        the heading change between the chain's last two segments."""
        a = self.area
        if not started:  # first cone: beside or ahead of the start point
            yield u, a.length * a.long_factor, a.start_half_angle, True
            return
        yield u, a.length, a.half_angle, False
        yield u, a.length * a.near_factor, a.near_half_angle, True
        bend = abs(turn) > a.long_half_angle / 2
        if bend:  # constant-curvature guess: the next chord turns as much as the last one did
            yield _rotate(u, turn), a.length, a.half_angle, False
        yield u, a.length * a.long_factor, a.long_half_angle, False
        if bend:  # a missing cone in a bend: the one after lies 1.5 turns round
            yield _rotate(u, 1.5 * turn), a.length * a.long_factor, a.long_half_angle, False
        v = self.opposite_direction(p, u, want)
        if v is not None:
            yield v, a.length * a.long_factor, a.long_half_angle, False
        yield u, a.length * a.wide_factor, a.wide_angle, True

    def extend(self, st: "_Chain", fence=None) -> None:
        """Grow a chain with search areas until none holds a cone or the loop closes."""
        a = self.area
        while not st.closed:
            p = self.xy[st.cones[-1]] if st.cones else st.p0
            first_ok = bool(st.cones) and st.travelled >= a.min_loop_m
            if first_ok:
                st.used[st.cones[0]] = False  # the first cone may close the loop
            nxt = None
            for i, area in enumerate(self._attempts(p, st.u, st.turn, st.want, bool(st.cones))):
                retry = i > 0 or not st.cones
                c = self.candidates(p, *area[:3], st.want, st.used, sector=area[3],
                                    fence=fence if retry else None)
                if c:
                    nxt = c[0]
                    break
            if first_ok:
                st.used[st.cones[0]] = True
            if nxt is None:
                return
            if first_ok and nxt == st.cones[0]:
                st.closed = True
                return
            st.append(nxt, self.xy, retry)

    def resume(self, st: "_Chain", guide: np.ndarray, max_steps: int = 8, fence=None) -> bool:
        """Restart a stopped chain along the other boundary's chain ``guide``: walk the guide
        from its cone nearest the chain's end, and take the nearest unused cone of our colour
        within ``guide_radius`` of a guide cone and ahead of the end. True if one was found."""
        if not st.cones or len(guide) < 2:
            return False
        p = self.xy[st.cones[-1]]
        g0 = int(np.argmin(np.hypot(*(self.xy[guide] - p).T)))
        for k in range(g0 + 1, g0 + 1 + max_steps):
            if k >= len(guide):
                break
            g, g_prev = self.xy[guide[k]], self.xy[guide[k - 1]]
            u = (g - g_prev) / max(float(np.hypot(*(g - g_prev))), 1e-9)
            idx = np.asarray(self.tree.query_ball_point(g, self.area.guide_radius), np.int64)
            idx = idx[(self.color[idx] == st.want) & ~st.used[idx]] if len(idx) else idx
            idx = idx[(self.xy[idx] - p) @ u > 0.5] if len(idx) else idx
            if fence is not None:
                idx = idx[~self.crossing(p, idx, fence)]
            if len(idx):
                st.u = u
                st.append(int(idx[np.argmin(np.hypot(*(self.xy[idx] - g).T))]), self.xy, True)
                return True
        return False


@dataclass
class _Chain:
    want: int
    p0: np.ndarray
    u: np.ndarray
    used: np.ndarray
    cones: list = field(default_factory=list)
    travelled: float = 0.0
    closed: bool = False
    turn: float = 0.0  # heading change between the last two segments, rad
    retried: list = field(default_factory=list)

    def append(self, j: int, xy: np.ndarray, retried: bool = False) -> None:
        if self.cones:
            step = xy[j] - xy[self.cones[-1]]
            n = float(np.hypot(*step))
            u = step / max(n, 1e-9)
            self.turn = math.atan2(self.u[0] * u[1] - self.u[1] * u[0], self.u @ u) \
                if len(self.cones) > 1 else 0.0
            self.travelled += n
            self.u = u
        self.cones.append(int(j))
        self.retried.append(retried)
        self.used[j] = True


def _chain_both(ch, starts, u0, fences=(None, None)):
    chains = []
    for want, p0, fence in zip((ConeColor.BLUE, ConeColor.YELLOW), starts, fences):
        st = _Chain(int(want), p0, u0.copy(), np.zeros(len(ch.xy), bool))
        ch.extend(st, fence)
        chains.append(st)
    for _ in range(len(ch.xy)):  # each resume adds a cone, so this terminates
        progressed = False
        for (st, other), fence in zip(((chains[0], chains[1]), (chains[1], chains[0])), fences):
            if not st.closed and ch.resume(st, np.asarray(other.cones, np.int64), fence=fence):
                ch.extend(st, fence)
                progressed = True
        if not progressed:
            break
    return chains


def order_cones(xy: np.ndarray, color: np.ndarray, start_pose: tuple[float, float, float],
                area: SearchArea | None = None, include_start: bool = False) -> Ordering:
    """Order the blue (left) and yellow (right) cones of a map, with the colour-unknown ones the
    lane's geometry gives a side (see the module doc). ``start_pose`` = (x, y, yaw) of
    the car at the start (map frame); the orange cones near it, if any, seed each side. A side
    whose chain stops early is resumed along the other side's chain (long gaps, one-sided
    visibility). ``include_start``: each side's orange seed cone leads its boundary (it is a
    boundary cone at the timing line; before the car moves it may be the only one in range)."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    color = np.asarray(color, np.int64).reshape(-1)
    if len(xy) != len(color):
        raise ValueError(f"{len(xy)} cone positions but {len(color)} colours")
    finite = np.isfinite(xy).all(axis=1)
    color = np.where(finite, color, -1)
    xy = np.where(finite[:, None], xy, 0.0)
    area = area or SearchArea()
    color = assign_sides(xy, color, start_pose, area.width_min, area.width_max)
    ch = _Chainer(xy, color, area)
    x0, y0, yaw0 = start_pose
    u0 = np.array([math.cos(yaw0), math.sin(yaw0)])
    orange = np.flatnonzero(np.isin(color, ORANGES)
                            & (np.hypot(xy[:, 0] - x0, xy[:, 1] - y0) <= area.start_radius))
    starts, seeds = [], []
    for side in (1.0, -1.0):
        p0 = np.array([x0, y0], float)
        seed: list[int] = []
        if len(orange):
            rel = xy[orange] - p0
            mine = orange[(rel[:, 0] * -u0[1] + rel[:, 1] * u0[0]) * side > 0]
            if len(mine):
                seed = [int(mine[np.argmin(np.hypot(*(xy[mine] - p0).T))])]
                p0 = xy[seed[0]]
        starts.append(p0)
        seeds.append(seed if include_start else [])
    chains = _chain_both(ch, starts, u0)
    fences = _fences(xy, *chains, area.width_max)
    if fences is not None:
        chains = _chain_both(ch, starts, u0, fences)
    (left, right), (seed_l, seed_r) = chains, seeds
    return Ordering(np.asarray(seed_l + left.cones, np.int64),
                    np.asarray(seed_r + right.cones, np.int64), left.closed, right.closed)
