"""Sides of colour-unknown cones from the lane's geometry (a real map: colours misread, layouts
with most of their cones colourless, colourless clutter beside the track).

The cones are triangulated (Delaunay); a lane is a strip of triangles, each with cones of both
boundaries. A walk starts at the lane's first cross-section ahead of the car's start pose (an
edge with one cone left and one right of the car's heading line, at a plausible track width) and
crosses the lane's triangles one after the other in the driving direction: each triangle past
the current cross-section (left cone A, right cone B) adds its third cone C to one boundary, and
the next cross-section is C–B (C left) or A–C (C right). C's side is its colour when it has one,
else the side on which it makes a lane of plausible width with the other boundary (at least
``width_min`` from that boundary's last cones, FS tracks being at least 3 m wide; at most
``width_max`` across from its course, the boundary's last step turned as it last turned) within a
step of at most ``step_max`` along its own boundary (FS: cones at most 5 m apart along a side);
where both sides are plausible, the one whose width is nearer the lane's width at A–B, unless
only the other lets the walk go on at the next triangle (a bend's turn reversing). A colourless
cone the walk cannot go on past (at the map's frontier, where clutter beside the lane can look
like its next cone) is left out and ends the walk. The walk
stops where neither side is plausible (the mapped lane ends; only clutter lies ahead, which forms
no lane with the track), at the edge of the map, or back at its first cross-section (the loop).

Map frame, metres, yaw CCW from +x.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import Delaunay, QhullError

from fsactors.messages import ConeColor

BLUE, YELLOW, UNKNOWN = int(ConeColor.BLUE), int(ConeColor.YELLOW), int(ConeColor.UNKNOWN)
MAX_TURN = math.pi / 4  # a boundary's course turns at most this much per cone (rad)


def assign_sides(xy: np.ndarray, color: np.ndarray, start_pose: tuple[float, float, float],
                 width_min: float = 2.5, width_max: float = 6.5, step_max: float = 6.5,
                 reach: float = 15.0) -> np.ndarray:
    """``color`` (N,) with the colour-unknown cones the walk from ``start_pose`` (x, y, yaw)
    reaches set to BLUE (left) or YELLOW (right); the others (clutter, cones past where the walk
    stopped) stay unknown. Widths and steps in m (see the module doc); ``reach``: how far ahead
    of the start the first cross-section may lie (m). Cones with a negative colour (masked by
    the caller) are left out."""
    out = np.asarray(color, np.int64).copy()
    usable = np.flatnonzero(out >= 0)
    if len(usable) < 3 or not (out[usable] == UNKNOWN).any():
        return out
    pts_arr = np.asarray(xy, float)[usable]
    try:
        tri = Delaunay(pts_arr)
    except QhullError:  # all cones on a line: no triangles
        return out
    first = _first_section(pts_arr, tri, start_pose, width_min, width_max, reach)
    if first is None:
        return out
    walk = _Walk([tuple(p) for p in pts_arr.tolist()], out[usable].tolist(),
                 (math.cos(start_pose[2]), math.sin(start_pose[2])), width_min, width_max,
                 step_max)
    (a, b), s = first
    left, right = [a], [b]
    seen = {(a, b)}
    simplices, neighbors = tri.simplices.tolist(), tri.neighbors.tolist()
    def dead_end(go_left: bool) -> bool:
        """Whether putting c on that side leaves no plausible side for the next triangle (or
        none: the map's edge)."""
        kept, dropped = (b, a) if go_left else (a, b)
        nxt = neighbors[s][simplices[s].index(dropped)]
        if nxt < 0:
            return True
        d = next(v for v in simplices[nxt] if v != c and v != kept)
        trial = (left + [c], right) if go_left else (left, right + [c])
        return walk.side_of(d, *trial) is None

    while s >= 0 and len(seen) <= 2 * len(usable):
        c = next(v for v in simplices[s] if v != a and v != b)
        go_left = walk.side_of(c, left, right)
        if go_left is None:
            break
        if walk.tied and dead_end(go_left) and not dead_end(not go_left):
            go_left = not go_left  # both sides fit here; only the other leads on
        elif walk.col[c] != BLUE and walk.col[c] != YELLOW and dead_end(go_left):
            break  # a colourless cone the lane does not go on past: clutter, or the frontier
        dropped = a if go_left else b  # the cone the new cross-section leaves behind
        (left if go_left else right).append(c)
        a, b = left[-1], right[-1]
        if (a, b) in seen:  # round the loop
            break
        seen.add((a, b))
        s = neighbors[s][simplices[s].index(dropped)]  # the triangle past the new section
    col = out[usable]
    for chain, other, value in ((right, left, YELLOW), (left, right, BLUE)):
        ch = np.asarray(chain, np.int64)
        ch = ch[col[ch] == UNKNOWN]
        # a cone nearer the other boundary than the narrowest lane is a ghost in the lane
        # (the map's, e.g. a far, range-biased look), not a boundary cone
        ch = ch[_to_polyline(pts_arr[ch], pts_arr[np.asarray(other, np.int64)]) >= width_min]
        col[ch] = value
    out[usable] = col
    return out


def _to_polyline(p: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance (m) from each point (N,2) to the polyline (M,2) (its points if M < 2)."""
    if len(line) < 2:
        return np.hypot(*(p[:, None, :] - line[None, :, :]).transpose(2, 0, 1)).min(axis=1)
    a, seg = line[:-1], np.diff(line, axis=0)
    t = np.einsum("nmk,mk->nm", p[:, None, :] - a[None], seg) / np.einsum("mk,mk->m", seg, seg)
    foot = a[None] + np.clip(t, 0.0, 1.0)[..., None] * seg[None]
    return np.hypot(*(p[:, None, :] - foot).transpose(2, 0, 1)).min(axis=1)


def _first_section(pts, tri, start_pose, width_min, width_max, reach):
    """The lane's first cross-section ahead of the start: ((left, right) vertex indices, the
    triangle past it, -1 if none), the edge of plausible width across the car's heading line
    whose midpoint is nearest ahead (at most ``reach``, at least 1 m behind), preferring edges
    within 45 degrees of square to the heading (staggered cones also join diagonally); None if
    none."""
    x0, y0, yaw = start_pose
    f = np.array([math.cos(yaw), math.sin(yaw)])
    rel = pts - (x0, y0)
    lat = rel[:, 0] * -f[1] + rel[:, 1] * f[0]
    edges = np.vstack([tri.simplices[:, [k, (k + 1) % 3]] for k in range(3)])  # (3T, 2)
    owner = np.tile(np.arange(len(tri.simplices)), 3)
    third = np.concatenate([tri.simplices[:, (k + 2) % 3] for k in range(3)])
    i, j = edges[:, 0], edges[:, 1]
    # one cone each side of the heading line, neither on it (the car stands in the lane)
    across = (lat[i] * lat[j] < 0) & (np.minimum(abs(lat[i]), abs(lat[j])) >= 0.25 * width_min)
    a, b = np.where(lat[i] > 0, i, j), np.where(lat[i] > 0, j, i)
    width = np.hypot(*(pts[a] - pts[b]).T)
    along = (0.5 * (pts[a] + pts[b]) - (x0, y0)) @ f
    ok = across & (width >= width_min) & (width <= width_max) & (along >= -1.0) & (along <= reach)
    square = ok & (abs((pts[a] - pts[b]) @ f) <= math.sqrt(0.5) * width)
    ok = square if square.any() else ok
    if not ok.any():
        return None
    k = int(np.flatnonzero(ok)[np.argmin(along[ok])])
    a_k, b_k, s = int(a[k]), int(b[k]), int(owner[k])
    d = pts[a_k] - pts[b_k]
    if (pts[third[k]] - pts[b_k]) @ (d[1], -d[0]) <= 0:  # that triangle is behind the edge
        s = int(tri.neighbors[s][list(tri.simplices[s]).index(int(third[k]))])
    return (a_k, b_k), s


class _Walk:
    """Side decisions on plain floats (the walk takes one per cone)."""

    def __init__(self, pts, col, heading, width_min, width_max, step_max):
        self.pts, self.col, self.heading = pts, col, heading
        self.width_min, self.width_max, self.step_max = width_min, width_max, step_max
        self.tied = False  # whether the last decision had both sides plausible

    def course(self, chain: list) -> tuple[float, float]:
        """Where a boundary goes on from its last cone (unit vector): its last step turned by
        as much as it turned at its last cone (at most ``MAX_TURN``); its last step while it
        has two cones; the start heading while it has one."""
        if len(chain) < 2:
            return self.heading
        p = self.pts
        (x2, y2), (x1, y1) = p[chain[-1]], p[chain[-2]]
        ux, uy = _unit(x2 - x1, y2 - y1)
        if len(chain) < 3:
            return ux, uy
        x0, y0 = p[chain[-3]]
        vx, vy = _unit(x1 - x0, y1 - y0)
        turn = max(-MAX_TURN, min(MAX_TURN, math.atan2(vx * uy - vy * ux, vx * ux + vy * uy)))
        c, s = math.cos(turn), math.sin(turn)
        return c * ux - s * uy, s * ux + c * uy

    def side_of(self, c: int, left: list, right: list) -> bool | None:
        """Whether cone c goes on the ``left`` (True) or ``right`` (False) boundary (the walk's
        cone indices so far); None when neither is plausible."""
        self.tied = False
        if self.col[c] in (BLUE, YELLOW):  # a colour seen is trusted
            return self.col[c] == BLUE
        p = self.pts
        (ax, ay), (bx, by), (cx, cy) = p[left[-1]], p[right[-1]], p[c]
        lx, ly = self.course(left)
        rx, ry = self.course(right)
        lat_l = rx * (cy - by) - ry * (cx - bx)  # c as a left cone: across from the right
        lat_r = -(lx * (cy - ay) - ly * (cx - ax))
        as_left = self._lane(c, right, lat_l, ax, ay)
        as_right = self._lane(c, left, lat_r, bx, by)
        self.tied = as_left and as_right
        if as_left and as_right:
            width = 0.5 * ((rx * (ay - by) - ry * (ax - bx)) - (lx * (by - ay) - ly * (bx - ax)))
            return abs(lat_l - width) <= abs(lat_r - width)
        if as_left or as_right:
            return as_left
        return None

    def _lane(self, c: int, other: list, lat: float, ex: float, ey: float) -> bool:
        """Whether cone c makes a lane with the ``other`` boundary: at least ``width_min`` from
        its last two cones (in a bend the other's straight course cuts the lane, so its cones
        bound the width from below), at most ``width_max`` across from its course (``lat``,
        > 0 on c's side), and within ``step_max`` of its own boundary's end (ex, ey)."""
        cx, cy = self.pts[c]
        near = min(math.hypot(cx - self.pts[o][0], cy - self.pts[o][1]) for o in other[-2:])
        return (near >= self.width_min and -self.width_max < lat <= self.width_max
                and math.hypot(cx - ex, cy - ey) <= self.step_max)


def _unit(x: float, y: float) -> tuple[float, float]:
    n = math.hypot(x, y)
    return (x / n, y / n) if n > 1e-9 else (0.0, 0.0)
