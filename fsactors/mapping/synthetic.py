"""Synthetic closed circuits (map frame, m) for testing and benchmarking mapping and ordering:
a centre line, ordered left (blue) and right (yellow) cones, and big orange start cones."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fsactors.messages import ConeColor


@dataclass(frozen=True)
class Circuit:
    """``left``/``right``: ordered boundary cones (driving order, counter-clockwise circuit);
    ``orange``: big orange cones of the start line; ``start_pose``: (x, y, yaw) behind it."""

    centerline: np.ndarray
    left: np.ndarray
    right: np.ndarray
    orange: np.ndarray
    start_pose: tuple[float, float, float]


def _resample(poly: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` m along a closed polyline."""
    closed = np.vstack([poly, poly[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(closed, axis=0).T))])
    n = max(3, int(round(s[-1] / spacing)))
    q = np.linspace(0.0, s[-1], n, endpoint=False)
    return np.column_stack([np.interp(q, s, closed[:, 0]), np.interp(q, s, closed[:, 1])])


def make_circuit(centerline: np.ndarray, width: float = 3.0, spacing: float = 4.0) -> Circuit:
    """Cones every ``spacing`` m on both boundaries of a closed, counter-clockwise centre line."""
    c = _resample(centerline, 0.25)
    tang = np.roll(c, -1, axis=0) - np.roll(c, 1, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    normal = np.column_stack([-tang[:, 1], tang[:, 0]])  # points left
    left = _resample(c + normal * width / 2, spacing)
    right = _resample(c - normal * width / 2, spacing)
    # rotate each boundary so it starts at the cone nearest to (just after) the start line
    for k, b in enumerate((left, right)):
        rel = (b - c[0]) @ tang[0]
        start = int(np.argmin(np.where(rel > 0.3, np.hypot(*(b - c[0]).T), np.inf)))
        if k == 0:
            left = np.roll(b, -start, axis=0)
        else:
            right = np.roll(b, -start, axis=0)
    orange = np.array([c[0] + normal[0] * (width / 2 + 0.3), c[0] - normal[0] * (width / 2 + 0.3)])
    yaw = math.atan2(tang[0, 1], tang[0, 0])
    back = c[0] - 6.0 * tang[0]
    return Circuit(c, left, right, orange, (float(back[0]), float(back[1]), yaw))


def random_circuit(seed: int, radius: float = 40.0, **kw) -> Circuit:
    """A smooth random loop: polar radius with a few random harmonics."""
    rng = np.random.default_rng(seed)
    th = np.linspace(0, 2 * np.pi, 800, endpoint=False)
    r = np.full_like(th, radius)
    for k in (2, 3, 4, 5):
        r += radius * rng.uniform(0.02, 0.1) / k * np.cos(k * th + rng.uniform(0, 2 * np.pi))
    return make_circuit(np.column_stack([r * np.cos(th), r * np.sin(th)]), **kw)


def circuit_cones(circ: Circuit) -> tuple[np.ndarray, np.ndarray]:
    """Every cone of a circuit (left, right, orange) as (xy (N, 2) m, colour codes (N,))."""
    xy = np.vstack([circ.left, circ.right, circ.orange])
    col = np.r_[np.full(len(circ.left), ConeColor.BLUE), np.full(len(circ.right), ConeColor.YELLOW),
                np.full(len(circ.orange), ConeColor.LARGE_ORANGE)].astype(np.int64)
    return xy, col


def lap_poses(circ: Circuit, step: int = 1):
    """(x m, y m, yaw rad) along the centre line, every ``step``-th point, heading along it."""
    c = circ.centerline
    for i in range(0, len(c), step):
        t = c[(i + 1) % len(c)] - c[i - 1]
        yield float(c[i, 0]), float(c[i, 1]), math.atan2(t[1], t[0])


def hairpin_oval(straight: float = 40.0, end_radius: float = 5.0, **kw) -> Circuit:
    """A stadium whose two ends are 180° hairpins of centre-line radius ``end_radius``."""
    pts = []
    for x in np.arange(-straight / 2, straight / 2, 0.25):
        pts.append((x, -end_radius))
    for a in np.arange(-np.pi / 2, np.pi / 2, 0.25 / end_radius):
        pts.append((straight / 2 + end_radius * np.cos(a), end_radius * np.sin(a)))
    for x in np.arange(straight / 2, -straight / 2, -0.25):
        pts.append((x, end_radius))
    for a in np.arange(np.pi / 2, 3 * np.pi / 2, 0.25 / end_radius):
        pts.append((-straight / 2 + end_radius * np.cos(a), end_radius * np.sin(a)))
    return make_circuit(np.array(pts), **kw)


@dataclass(frozen=True)
class Layout:
    """A known cone layout in its own frame: cones (N,2), colours (N,), the car's start pose,
    and for skidpad the right and left circle centres."""

    xy: np.ndarray
    color: np.ndarray
    start_pose: tuple[float, float, float]
    right_center: np.ndarray | None = None
    left_center: np.ndarray | None = None


def skidpad_layout() -> Layout:
    """FS skidpad: circle centres 18.25 m apart, inner Ø15.25 m, 3 m track; the car enters along
    +y through the centre. Right circle inner cones yellow, left circle inner blue, outer cones of
    the other colour; orange entry/exit lanes, four big orange cones on the timing line."""
    rc, lc, r_in, r_out = np.array([9.125, 0.0]), np.array([-9.125, 0.0]), 7.625, 10.625
    xy, col = [], []

    def ring(c, r, n, color, skip_gap):
        for a in np.linspace(0, 2 * np.pi, n, endpoint=False):
            p = c + r * np.array([math.cos(a), math.sin(a)])
            if skip_gap and abs(p[0]) < 2.0:
                continue  # the outer rings open where the circles cross
            xy.append(p)
            col.append(color)

    ring(rc, r_in, 16, 1, False)
    ring(lc, r_in, 16, 0, False)
    ring(rc, r_out, 13, 0, True)
    ring(lc, r_out, 13, 1, True)
    for y in (-16.0, -13.0, -10.0, 10.0, 13.0, 16.0):
        for x in (-1.5, 1.5):
            xy.append((x, y))
            col.append(2)
    for x in (-2.2, 2.2):
        for y in (-0.8, 0.8):
            xy.append((x, y))
            col.append(3)
    return Layout(np.array(xy, float), np.array(col, np.int64), (0.0, -18.0, math.pi / 2),
                  rc, lc)


def acceleration_layout(length: float = 75.0, width: float = 4.0) -> Layout:
    """FS acceleration: a straight ``length`` m lane along +x, blue left and yellow right every
    5 m, big orange pairs at the start and finish lines, orange cones in the braking zone."""
    xy, col = [], []
    for x in np.arange(5.0, length, 5.0):
        xy += [(x, width / 2), (x, -width / 2)]
        col += [0, 1]
    for x in (0.0, length):
        xy += [(x, width / 2 + 0.3), (x, -width / 2 - 0.3)]
        col += [3, 3]
    for x in np.arange(length + 5.0, length + 80.0, 5.0):
        xy += [(x, width / 2), (x, -width / 2)]
        col += [2, 2]
    return Layout(np.array(xy, float), np.array(col, np.int64), (-0.5, 0.0, 0.0))


def observe_boundaries(circ: Circuit, seed: int, drop: float = 0.1, noise: float = 0.2,
                       orange: bool = True, sides: tuple[int, ...] = (0, 1)):
    """A shuffled map of the circuit's cones with ``drop`` of them removed (never the first) and
    Gaussian ``noise`` (m). Returns xy (N,2), colours (N,), and per cone its truth
    ``(side, index)`` (side 0 left/blue, 1 right/yellow, 3 big orange)."""
    rng = np.random.default_rng(seed)
    xy, col, tid = [], [], []
    for side, cones in ((0, circ.left), (1, circ.right)):
        if side not in sides:
            continue
        keep = rng.random(len(cones)) >= drop
        keep[0] = True
        for k in np.flatnonzero(keep):
            xy.append(cones[k] + rng.normal(0, noise, 2))
            col.append(side)
            tid.append((side, int(k)))
    if orange:
        for o in circ.orange:
            xy.append(o)
            col.append(3)
            tid.append((3, 0))
    perm = rng.permutation(len(xy))
    return np.array(xy)[perm], np.array(col, np.int64)[perm], [tid[i] for i in perm]


def ordering_score(ordering, tid) -> tuple[int, int]:
    """(correct, true) boundary segments: a segment is correct when it joins a cone to the next
    cone of the same side present in the map; a closed chain also scores last → first."""
    good = total = 0
    for side, chain, closed in ((0, ordering.left, ordering.left_closed),
                                (1, ordering.right, ordering.right_closed)):
        present = sorted(k for (c, k) in tid if c == side)
        if not present:
            continue
        truth = set(zip(present, present[1:] + [present[0]]))
        got = [tid[i][1] for i in chain]
        pairs = set(zip(got, got[1:] + ([got[0]] if closed and got else [])))
        good += len(pairs & truth)
        total += len(truth)
    return good, total


def cluttered_frame(cones_xy: np.ndarray, cones_color: np.ndarray,
                    pose: tuple[float, float, float], n: int, model, rng: np.random.Generator,
                    reach_m: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """One frame of ``n`` detections (base_link xy (n,2), colours (n,)) from ``pose``: the
    cones that ``model`` (a :class:`~fsactors.mapping.perception_model.PerceptionErrorModel`)
    sees, the rest false detections spread uniformly over its field of view between its
    ``min_range`` and ``reach_m``, of random colours (a detector in clutter)."""
    xy, color, _, _ = model.observe(cones_xy, cones_color, pose, rng)
    k = max(0, n - len(xy))
    r = rng.uniform(model.min_range, reach_m, k)
    b = rng.uniform(-model.fov_half, model.fov_half, k)
    false = np.column_stack([r * np.cos(b), r * np.sin(b)])
    colors = np.r_[color, rng.integers(0, len(ConeColor), k)].astype(np.int64)
    return np.vstack([xy, false])[:n], colors[:n]
