"""Cone ordering (the paper's "Cone ordering algorithm"): each boundary is chained cone by cone.
From the previous cone, the next one is the nearest unused cone of the same colour inside a
triangular search area that opens along the vector from the cone before it (apex at the previous
cone, ``length`` m deep, ``half_angle`` wide); cones in no search area are ignored.

The chain starts at the orange start cone on that side (the big orange cones nearest the car at
the start), or at the car pose when there are none, heading along the car. When the area is
empty it tries a short, wide sector (a tight corner's next cone lies near but beside the heading:
a longer area would reach past it, and the chain come back through the corner in reverse), in a
bend the same area turned by the chain's last turn (constant curvature);
then (i) a longer, narrower area (missing cones), in a bend turned by 1.5 times the last turn;
(ii) along the direction of the opposite boundary nearby (one-sided visibility); (iii) a wide
sector (hairpin). A chain that still stops is resumed along the other boundary's chain. A chain
closes its loop when, after ``min_loop_m`` of travel, its first cone is the nearest cone in the
area.

A retry or resume step can reach a cone of our colour that belongs to a neighbouring stretch
(compact layouts, where the next true cone is not yet mapped): across the lane, or beyond the
gap between two stretches. So the chains are built twice when the first chaining has such a
step: the second time each side's retry and resume steps must keep to the lane the other side's
first chain shows (:class:`_Fence`: never cross its steps, and a cone beside its nearby steps
lies within ``width_max`` of them, half a retry step's length more beside a retry's step).
Steps the plain area finds are never fenced.

Colour-unknown cones first get a side from the lane's geometry where a walk across the lane's
triangles reaches them (:func:`fsactors.mapping.sides.assign_sides`); the rest, such as colourless
clutter beside the track, are ignored.

``bench/estimation.py`` measures the share of correct boundary segments on random circuits and
hairpin ovals with missing cones and noise (``ordering_correct_pct``).

Each cone's neighbours of its own colour within the plain search area's reach come from one
batched KD-tree ball query (cKDTree on all cones, built once), nearest first; a step scans the
nearest few in plain Python, and only the retries' larger areas query the tree again. Ordering
``n`` cones is O(n log n). Map frame, metres, yaw CCW from +x.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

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


class _Neighbours:
    """For each cone of a chain colour (blue, yellow), the cones of its colour within ``reach`` m
    (the plain search area's, which finds nearly every next cone): (index, dx, dy, distance)
    from it, nearest first (equal distances in the KD-tree's order, as a ball query returns
    them). A search area is then a short scalar loop over the nearest few cones, not a query
    and a dozen array operations; wider areas (retries) query the tree."""

    def __init__(self, xy: np.ndarray, color: np.ndarray, tree: cKDTree, reach: float):
        self.xy, self.color, self.tree, self.reach = xy, color, tree, reach
        own = np.flatnonzero(np.isin(color, (ConeColor.BLUE, ConeColor.YELLOW)))
        slot = np.full(len(xy), -1, np.int64)
        slot[own] = np.arange(len(own))
        self.slot = slot.tolist()  # cone -> its row (-1: not a chain colour)
        found = tree.query_ball_point(xy[own], reach, return_sorted=False) if len(own) else []
        counts = np.fromiter(map(len, found), np.int64, len(own))
        nb = np.fromiter(itertools.chain.from_iterable(found), np.int64, int(counts.sum()))
        at = np.repeat(np.arange(len(own)), counts)
        mine = color[nb] == color[own[at]]
        nb, at = nb[mine], at[mine]
        rel = xy[nb] - xy[own[at]]
        dist = np.hypot(rel[:, 0], rel[:, 1])
        order = np.lexsort((dist, at))  # stable: ties stay in the tree's order
        flat = list(zip(nb[order].tolist(), rel[order, 0].tolist(), rel[order, 1].tolist(),
                        dist[order].tolist()))
        ends = np.searchsorted(at[order], np.arange(len(own) + 1)).tolist()
        self.rows = [flat[i:j] for i, j in zip(ends, ends[1:])]

    def around(self, k: int | None, p: np.ndarray, want: int, r: float) -> list:
        """(index, dx, dy, distance) of the cones of colour ``want`` within ``r`` m of the apex
        ``p`` (cone ``k``, or None for a point that is no cone), nearest first; beyond
        ``reach`` the row may hold more, farther ones."""
        if k is not None and r <= self.reach and self.color[k] == want:
            return self.rows[self.slot[k]]
        nb = np.asarray(self.tree.query_ball_point(p, r), np.int64)
        nb = nb[self.color[nb] == want] if len(nb) else nb
        rel = self.xy[nb] - p
        dist = np.hypot(rel[:, 0], rel[:, 1])
        order = np.argsort(dist, kind="stable")
        return list(zip(nb[order].tolist(), rel[order, 0].tolist(), rel[order, 1].tolist(),
                        dist[order].tolist()))


class _Chainer:
    def __init__(self, xy: np.ndarray, color: np.ndarray, area: SearchArea):
        self.xy, self.color, self.area = xy, color, area
        self.tree = cKDTree(xy) if len(xy) else None
        self.near = (_Neighbours(xy, color, self.tree, area.length / math.cos(area.half_angle))
                     if len(xy) else None)

    def first(self, k, p, u, length, half_angle, want, used, sector=False, fence=None):
        """The nearest unused cone of colour ``want`` in the triangle with apex at ``p`` (cone
        ``k``, or None for a point that is no cone) along the unit vector ``u``, ``length``
        deep, or in the circular sector of radius ``length``: (index, dx, dy, distance from
        ``p``), or None if there is none. ``fence``: a :class:`_Fence` the step from ``p`` to the
        cone must keep to."""
        if self.near is None:
            return None
        r = length if sector else length / math.cos(half_angle)
        ux, uy, tan = float(u[0]), float(u[1]), math.tan(half_angle)
        for j, dx, dy, d in self.near.around(k, p, want, r):
            if d > r:
                break
            if used[j]:
                continue
            fwd = dx * ux + dy * uy
            lat = abs(dx * -uy + dy * ux)
            if sector:
                inside = d > 0.1 and math.atan2(lat, fwd) <= half_angle
            else:
                inside = 0.1 < fwd <= length and lat <= fwd * tan
            if inside and (fence is None or not fence.blocks(p, dx, dy)):
                return j, dx, dy, d
        return None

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
        """Grow a chain with search areas until none holds a cone or the loop closes. A step
        found by a retry (any area after the plain one) must keep to ``fence`` (a
        :class:`_Fence`); each step's retry flag goes into ``st.retried``."""
        a = self.area
        while not st.closed:
            p = self.xy[st.cones[-1]] if st.cones else st.p0
            first_ok = bool(st.cones) and st.travelled >= a.min_loop_m
            if first_ok:
                st.used[st.cones[0]] = False  # the first cone may close the loop
            last = st.cones[-1] if st.cones else None
            nxt, retry = None, False
            for i, (u, length, half_angle, sector) in enumerate(
                    self._attempts(p, st.u, st.turn, st.want, bool(st.cones))):
                retry = i > 0 or not st.cones
                nxt = self.first(last, p, u, length, half_angle, st.want, st.used, sector,
                                 fence if retry else None)
                if nxt is not None:
                    break
            if first_ok:
                st.used[st.cones[0]] = True
            if nxt is None:
                return
            if first_ok and nxt[0] == st.cones[0]:
                st.closed = True
                return
            st.append(*nxt, retried=retry)

    def resume(self, st: "_Chain", guide: np.ndarray, max_steps: int = 8, fence=None) -> bool:
        """Restart a stopped chain along the other boundary's chain ``guide``: walk the guide
        from its cone nearest the chain's end, and take the nearest unused cone of our colour
        within ``guide_radius`` of a guide cone and ahead of the end whose step keeps to
        ``fence`` (a :class:`_Fence`). True if one was found."""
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
            if fence is not None and len(idx):
                idx = idx[[not fence.blocks(p, *(self.xy[j] - p)) for j in idx.tolist()]]
            if len(idx):
                st.u = u
                j = int(idx[np.argmin(np.hypot(*(self.xy[idx] - g).T))])
                step = self.xy[j] - p
                st.append(j, float(step[0]), float(step[1]), float(np.hypot(*step)),
                          retried=True)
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
    retried: list = field(default_factory=list)  # per cone: reached by a retry or resume step

    def append(self, j: int, dx: float, dy: float, n: float, retried: bool = False) -> None:
        """Add cone ``j``, ``(dx, dy)`` from the chain's last cone, ``n`` m away; ``retried``:
        found by a retry area or a resume, not the plain search area."""
        if self.cones:
            ux, uy = dx / max(n, 1e-9), dy / max(n, 1e-9)
            vx, vy = float(self.u[0]), float(self.u[1])
            self.turn = math.atan2(vx * uy - vy * ux, vx * ux + vy * uy) \
                if len(self.cones) > 1 else 0.0
            self.travelled += n
            self.u = np.array([ux, uy])
        self.cones.append(int(j))
        self.retried.append(bool(retried))
        self.used[j] = True


def _segments(xy: np.ndarray, st: _Chain) -> tuple[np.ndarray, np.ndarray]:
    """A chain's steps as segments (M, 4) = (x0, y0, x1, y1), and whether each was a retry's."""
    c = np.asarray(st.cones, np.int64)
    return np.hstack([xy[c[:-1]], xy[c[1:]]]).reshape(-1, 4), np.asarray(st.retried[1:], bool)


def _crossings(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) bool: segment ``a[i]`` properly crosses ``b[j]`` (rows x0, y0, x1, y1)."""
    def side(s, px, py):  # sign of the turn from segment s to the points, (len(s), n)
        return np.sign((s[:, 2:3] - s[:, 0:1]) * (py - s[:, 1:2])
                       - (s[:, 3:4] - s[:, 1:2]) * (px - s[:, 0:1]))
    ab = side(a, b[None, :, 0], b[None, :, 1]) * side(a, b[None, :, 2], b[None, :, 3])
    ba = side(b, a[None, :, 0], a[None, :, 1]) * side(b, a[None, :, 2], a[None, :, 3])
    return (ab < 0) & (ba < 0).T


def _beside(line: np.ndarray, plain: np.ndarray, q: np.ndarray) -> float:
    """Distance (m) from point ``q`` to the polyline ``line`` (K >= 2, 2), less half the length
    of the nearest segment where that is not ``plain`` (K - 1,) (a retry's step may skip a cone
    and cut a corner: a hairpin's inner edge without its apex cone); 0 where the nearest point
    is one of the polyline's two ends (``q`` lies beyond it, not beside it)."""
    a, d = line[:-1], np.diff(line, axis=0)
    t = ((q - a) * d).sum(axis=1) / np.maximum((d * d).sum(axis=1), 1e-12)
    dist = np.hypot(*(a + np.clip(t, 0.0, 1.0)[:, None] * d - q).T)
    k = int(np.argmin(dist))
    beyond = (k == 0 and t[0] <= 0.0) or (k == len(d) - 1 and t[-1] >= 1.0)
    if beyond:
        return 0.0
    return float(dist[k]) - (0.0 if plain[k] else 0.5 * float(np.hypot(*d[k])))


@dataclass(frozen=True)
class _Fence:
    """What a side's retry and resume steps must keep to, from the first chaining of the other
    side: its steps (``segments`` (M, 4), never crossed), its cones in order (``line`` (K, 2))
    and which of its steps the plain search area found (``plain`` (K - 1,)). The other side's
    steps nearest the chain's end (from the cone before its nearest to ``ahead`` cones after
    it) are the lane's far edge there: a cone beside them must lie within ``width`` m of them
    (a neighbouring stretch's cone of our colour lies beyond, on the far side of the other
    boundary or of the gap between the stretches), with half a retry step's length more (it
    may skip a cone: :func:`_beside`); a cone beyond their ends is no evidence either way (the
    other side's chain lags, or bends)."""

    segments: np.ndarray
    line: np.ndarray
    plain: np.ndarray
    width: float
    ahead: int = 3

    def blocks(self, p: np.ndarray, dx: float, dy: float) -> bool:
        q = np.array([p[0] + dx, p[1] + dy])
        if len(self.segments) and _crossings(np.r_[p[:2], q][None], self.segments).any():
            return True
        i = int(np.argmin(np.hypot(*(self.line - p[:2]).T)))
        lo = max(i - 1, 0)
        near = self.line[lo: i + self.ahead + 1]
        if len(near) < 2:
            return False
        return _beside(near, self.plain[lo: lo + len(near) - 1], q) > self.width


def _fences(xy: np.ndarray, left: _Chain, right: _Chain, width: float) -> tuple | None:
    """Each side's :class:`_Fence` from the first chaining: the other side's steps, less its
    retry steps that cross one of this side's (of two crossing retry steps, neither can tell
    which is the lane's), and its cones; None when every retry step of either side keeps to its
    fence (chaining again would change nothing)."""
    (sl, rl), (sr, rr) = _segments(xy, left), _segments(xy, right)
    if not (len(sl) and len(sr)):
        return None
    x = _crossings(sl, sr)
    fences = (_Fence(sr[~(rr & x.any(axis=0))], xy[right.cones], ~rr, width),
              _Fence(sl[~(rl & x.any(axis=1))], xy[left.cones], ~rl, width))
    for st, fence, retried in ((left, fences[0], rl), (right, fences[1], rr)):
        for k in np.flatnonzero(retried):
            a, b = xy[st.cones[k]], xy[st.cones[k + 1]]
            if fence.blocks(a, *(b - a)):
                return fences
    return None


def _chain_both(ch: _Chainer, starts: list, u0: np.ndarray,
                fences: tuple = (None, None)) -> list[_Chain]:
    """The left (blue) and right (yellow) chains from their start points, each resumed along
    the other while one progresses; ``fences``: what each side's retry and resume steps must
    keep to (:class:`_Fence`)."""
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
    if fences is not None:  # a retry step left the lane: chain again, fenced
        chains = _chain_both(ch, starts, u0, fences)
    (left, right), (seed_l, seed_r) = chains, seeds
    return Ordering(np.asarray(seed_l + left.cones, np.int64),
                    np.asarray(seed_r + right.cones, np.int64), left.closed, right.closed)
