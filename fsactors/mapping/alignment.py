"""Global map alignment for known layouts (the paper's "Global Map Alignment"): place a stored
layout (skidpad, acceleration) in the map frame from the first cones seen.

Two estimators of the map → layout transform ``layout = A·map + t``:

* ``"paper"``: the paper's 2x2 matrix ``T`` from two orange-cone correspondences (exact for
  those two; it may scale and shear), taken between the map and the layout shifted by the
  orange pair's translation (a T through both raw origins would have to absorb the offset of
  the layout's origin as shear), refined by random search that
  MAXIMISES ``Σ 1/(d_i − d_min + 1)`` (the score grows as the fit improves; the paper's
  "minimise" is a slip), ``d_i`` = distance of each observed cone to its nearest layout cone of
  the same colour after the transform. Here the search also perturbs a translation.
* ``"kabsch"``: a rigid fit (rotation + translation, Kabsch/Umeyama without scale), RANSAC over
  nearest-neighbour correspondences of the same colour, then refitted on the inliers (ICP).

Both start from the best orange pair: every pair of observed orange cones against every layout
pair of about the same separation, scored by how many observed cones land on a layout cone.
Measured (``bench/estimation.py``, 10 random placements each, cones seen with 0.1 m noise and
pulled 7 cm towards the car's path; RMS error of the layout in the map frame): skidpad from the
first 14 m seen, kabsch 0.079 m, paper 0.61 m; acceleration lane to the finish from the first
40 m, kabsch 0.086 m, paper 2.0 m (the random search over a non-rigid T trades the far cones for
the near ones). ``"kabsch"`` is the default.

A rule layout (the skidpad) is better aligned by its *lines* than by one file's cones: where
the cones stand along the circles and lane edges differs between files (another simulator's
skidpad spaces its rings and lanes otherwise, and colours them otherwise), so a cone-to-cone
fit of the project's own file onto such cones locks on the wrong neighbours.
:func:`skidpad_lines` places the rule's circles and lane edges on a layout file's own cones, and
:func:`align_to_lines` fits the mapped cones onto them, colours aside (trimmed point-to-line
ICP from guesses around the start-pose prior). The cones it fits are best placed again from
single looks corrected for the camera's range bias (:func:`cones_from_looks`): a map's cones are
all seen short along the entry, which the fit reads as a shift of the circles.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from fsactors.mapping.rule_layouts import (SKIDPAD_R_CENTER, SKIDPAD_START_DIST, nearest_on_lines,
                                           rule_geometry)
from fsactors.messages import ConeColor

ORANGES = (ConeColor.ORANGE, ConeColor.LARGE_ORANGE)
# line alignment: initial guesses around the prior (m along the entry); a few steps from each,
# the best few to convergence; the trimming (pairs farther than max(LINE_INLIER_M, 3 m * 0.8^step)
# are outliers at that step); distances capped in the cost (m)
LINE_SHIFTS_M = np.arange(-6.0, 6.01, 1.0)
LINE_COARSE_ITERS = 5
LINE_KEEP = 3
LINE_ITERS = 60
LINE_INLIER_M = 0.5
LINE_COST_CAP_M = 1.0
LINE_MIN_CONES = 6
# m: only cones seen from within this range are fitted (the far looks are range-biased, seen
# short and scattered by a metre and more, and a few of them snap the fit onto the wrong ring)
LINE_SEEN_WITHIN_M = 4.5
# m: a look belongs to its nearest mapped cone within this (the map's gate at the fitted range)
LOOK_GATE_M = 0.75
LAYOUT_LINES_MEDIAN_M = 0.3  # a layout's median cone offset from the rule lines it is fitted to


@dataclass(frozen=True)
class Alignment:
    """``layout = A @ map + t`` (A 2x2, t (2,), metres) and how it was found."""

    A: np.ndarray
    t: np.ndarray
    method: str
    inliers: int = 0
    score: float = 0.0

    def to_layout(self, xy_map: np.ndarray) -> np.ndarray:
        return np.asarray(xy_map, float) @ self.A.T + self.t

    def to_map(self, xy_layout: np.ndarray) -> np.ndarray:
        if abs(np.linalg.det(self.A)) < 1e-9:
            raise ValueError("alignment matrix is singular")
        return np.linalg.solve(self.A, (np.asarray(xy_layout, float) - self.t).T).T


def paper_transform(c: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The paper's T (2x2) with ``T @ c[k] = t[k]`` for two observed cones ``c`` (2,2) and their
    layout cones ``t`` (2,2). ValueError if the two cones are collinear with the origin."""
    (xc, yc), (xc2, yc2) = c
    (xt, yt), (xt2, yt2) = t
    g = xc * yc2 - xc2 * yc
    if abs(g) < 1e-9:
        raise ValueError("observed cones are collinear with the map origin")
    return np.array([[(xt * yc2 - xt2 * yc) / g, (xc * xt2 - xc2 * xt) / g],
                     [-(yc * yt2 - yc2 * yt) / g, (xc * yt2 - xc2 * yt) / g]])


def kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t minimising Σ|R·src + t − dst|² (no scale, no reflection)."""
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    U, _, Vt = np.linalg.svd((src - ms).T @ (dst - md))
    D = np.diag([1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, md - R @ ms


class _Layout:
    def __init__(self, xy: np.ndarray, color: np.ndarray):
        self.xy, self.color = xy, color
        self.trees = {c: (cKDTree(xy[color == c]), np.flatnonzero(color == c))
                      for c in np.unique(color)}

    def nearest(self, pts: np.ndarray, color: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance to and index of the nearest layout cone of the same colour (inf if none)."""
        d, idx = np.full(len(pts), np.inf), np.full(len(pts), -1)
        for c in np.unique(color):
            m = color == c
            if c in self.trees:
                tree, ids = self.trees[c]
                d[m], j = tree.query(pts[m])
                idx[m] = ids[j]
        return d, idx


def _rigid_from_pair(o: np.ndarray, l: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = math.atan2(*(l[1] - l[0])[::-1]) - math.atan2(*(o[1] - o[0])[::-1])
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return R, l.mean(axis=0) - R @ o.mean(axis=0)


def _inliers(lay: _Layout, obs, col, A, t, tol) -> int:
    d, _ = lay.nearest(obs @ A.T + t, col)
    return int((d < tol).sum())


def score(lay: _Layout, obs, col, A, t) -> float:
    """The paper's Σ 1/(d_i − d_min + 1) (larger is better)."""
    d, _ = lay.nearest(obs @ A.T + t, col)
    d = d[np.isfinite(d)]
    return float(np.sum(1.0 / (d - d.min() + 1.0))) if len(d) else 0.0


def _orange_pairs(obs, col, lay: _Layout, tol: float):
    """(observed pair, layout pair) of orange cones with matching separation."""
    o_idx = np.flatnonzero(np.isin(col, ORANGES))
    l_idx = np.flatnonzero(np.isin(lay.color, ORANGES))
    for i, j in itertools.combinations(o_idx, 2):
        dij = np.hypot(*(obs[i] - obs[j]))
        if dij < 1.0:
            continue
        for k, m in itertools.permutations(l_idx, 2):
            if col[i] == lay.color[k] and col[j] == lay.color[m] \
                    and abs(np.hypot(*(lay.xy[k] - lay.xy[m])) - dij) < tol:
                yield (i, j), (k, m)


def align_layout(obs_xy: np.ndarray, obs_color: np.ndarray, layout_xy: np.ndarray,
                 layout_color: np.ndarray, method: str = "kabsch", seed: int = 0,
                 inlier_m: float = 0.35, iters: int = 1500) -> Alignment:
    """Align a layout (layout frame cones and colours) to observed map-frame cones, at least two
    of them orange. Returns the map → layout transform; ValueError when no orange pair fits."""
    if method not in ("paper", "kabsch"):
        raise ValueError(f"unknown alignment method {method!r} (paper | kabsch)")
    obs = np.asarray(obs_xy, float).reshape(-1, 2)
    col = np.asarray(obs_color, np.int64).reshape(-1)
    ok = np.isfinite(obs).all(axis=1)
    obs, col = obs[ok], col[ok]
    lay = _Layout(np.asarray(layout_xy, float).reshape(-1, 2),
                  np.asarray(layout_color, np.int64).reshape(-1))
    best = None
    for (i, j), (k, m) in _orange_pairs(obs, col, lay, tol=2 * inlier_m + 0.3):
        R, t = _rigid_from_pair(obs[[i, j]], lay.xy[[k, m]])
        n = _inliers(lay, obs, col, R, t, 2 * inlier_m)
        if best is None or n > best[0]:
            best = (n, R, t, (i, j), (k, m))
    if best is None:
        raise ValueError("no pair of observed orange cones matches the layout's orange cones")
    _, R, t, oij, lkm = best
    rng = np.random.default_rng(seed & 0xFFFF_FFFF_FFFF_FFFF)  # any int: negative run seeds too
    if method == "paper":  # T between the map and the layout shifted by the pair's translation
        T = paper_transform(obs[list(oij)], lay.xy[list(lkm)] - t)
        return _refine_random(lay, obs, col, T, t, rng, iters, inlier_m)
    return _kabsch_ransac(lay, obs, col, R, t, rng, iters // 10, inlier_m)


def _refine_random(lay, obs, col, A, t, rng, iters, inlier_m) -> Alignment:
    """Random search on (A, t) keeping any step that raises the paper's score; steps shrink
    when few are accepted."""
    best = score(lay, obs, col, A, t)
    sa, st = 0.02, 0.1
    for k in range(iters):
        A2, t2 = A + rng.normal(0, sa, (2, 2)), t + rng.normal(0, st, 2)
        if not 0.8 < np.linalg.det(A2) < 1.25:
            continue
        s = score(lay, obs, col, A2, t2)
        if s > best:
            A, t, best = A2, t2, s
        elif k % 50 == 49:
            sa, st = sa * 0.8, st * 0.8
    return Alignment(A, t, "paper", _inliers(lay, obs, col, A, t, inlier_m), best)


def _kabsch_ransac(lay, obs, col, R, t, rng, iters, inlier_m) -> Alignment:
    """RANSAC on nearest-neighbour correspondences under the initial guess, then ICP refits."""
    d, idx = lay.nearest(obs @ R.T + t, col)
    cand = np.flatnonzero(d < 3 * inlier_m)
    best = (_inliers(lay, obs, col, R, t, inlier_m), R, t)
    for _ in range(iters if len(cand) >= 2 else 0):
        a, b = rng.choice(cand, 2, replace=False)
        if np.hypot(*(obs[a] - obs[b])) < 1.0:
            continue
        R2, t2 = kabsch(obs[[a, b]], lay.xy[idx[[a, b]]])
        n = _inliers(lay, obs, col, R2, t2, inlier_m)
        if n > best[0]:
            best = (n, R2, t2)
    _, R, t = best
    for _ in range(5):
        d, idx = lay.nearest(obs @ R.T + t, col)
        m = d < inlier_m
        if m.sum() < 2:
            break
        R, t = kabsch(obs[m], lay.xy[idx[m]])
    n = _inliers(lay, obs, col, R, t, inlier_m)
    return Alignment(R, t, "kabsch", n, score(lay, obs, col, R, t))


def align_from_prior(obs_xy: np.ndarray, obs_color: np.ndarray, layout_xy: np.ndarray,
                     layout_color: np.ndarray, A0: np.ndarray, t0: np.ndarray,
                     gate_m: float = 1.5, iters: int = 10) -> Alignment:
    """Refine a prior ``layout = A0 @ map + t0`` by iterated nearest-neighbour Kabsch (ICP) on
    same-coloured cones within ``gate_m``.

    The prior comes from where the car stands at the start (the layout file's start pose against
    the first vehicle state). It settles the ambiguity of symmetric layouts: the skidpad's orange
    entry and exit lanes mirror each other, so a fit on the first orange cones alone can come out
    rotated by 180°. Raises ValueError with fewer than 3 matched cones."""
    obs = np.asarray(obs_xy, float)
    col = np.asarray(obs_color)
    lay = _Layout(np.asarray(layout_xy, float), np.asarray(layout_color))
    A, t = np.asarray(A0, float), np.asarray(t0, float)
    n = 0
    for _ in range(iters):
        d, j = lay.nearest(obs @ A.T + t, col)
        m = d < gate_m
        n = int(m.sum())
        if n < 3:
            raise ValueError(f"only {n} cones match the layout near the prior")
        A_new, t_new = kabsch(obs[m], lay.xy[j[m]])
        done = np.abs(A_new - A).max() < 1e-6 and np.abs(t_new - t).max() < 1e-5
        A, t = A_new, t_new
        if done:
            break
    return Alignment(A, t, "prior+icp", inliers=n, score=score(lay, obs, col, A, t))


@dataclass(frozen=True)
class LayoutLines:
    """A rule layout's lines in a layout file's frame (m): circles (K,3) ``[cx, cy, r]``,
    segments (M,4) ``[ax, ay, bx, by]`` (see :func:`~fsactors.mapping.rule_layouts.rule_geometry`),
    the unit vector (2,) of the entry direction and, on the skidpad, the circle centres (2,2),
    right then left."""

    circles: np.ndarray
    segs: np.ndarray
    entry: np.ndarray
    centres: np.ndarray


def _kabsch_batch(P: np.ndarray, Q: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per guess g: the rotation R (G,2,2) and shift t (G,2) minimising Σ_i w[g,i]·|R p + t − q|²
    for the point pairs P, Q (G,N,2) (weighted Kabsch, no mirror)."""
    w = w / np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
    mp, mq = np.einsum("gn,gnj->gj", w, P), np.einsum("gn,gnj->gj", w, Q)
    H = np.einsum("gn,gni,gnj->gij", w, P - mp[:, None], Q - mq[:, None])
    U, _, Vt = np.linalg.svd(H)
    V, Ut = np.swapaxes(Vt, 1, 2), np.swapaxes(U, 1, 2)
    D = np.tile(np.eye(2), (len(H), 1, 1))
    D[:, 1, 1] = np.where(np.linalg.det(V @ Ut) < 0, -1.0, 1.0)
    R = V @ D @ Ut
    return R, mq - np.einsum("gij,gj->gi", R, mp)


def _line_fit(pts, circles, segs, A, t, iters, it0=0):
    """Trimmed ICP of the points (N,2) onto the lines from each guess ``lines = A[g] @ pts +
    t[g]`` (A (G,2,2), t (G,2)): each step pairs every point with its nearest point on the
    lines, keeps the pairs within the shrinking gate and refits by Kabsch (a guess with fewer than
    3 pairs stays). Returns (the mean squared capped distance (G,), A, t, distances (G,N))."""
    G = len(A)

    def nearest(A, t):
        placed = np.einsum("gij,nj->gni", A, pts) + t[:, None]
        q, d = nearest_on_lines(placed.reshape(-1, 2), circles, segs)
        return q.reshape(G, -1, 2), d.reshape(G, -1)

    P = np.broadcast_to(pts, (G, *pts.shape))
    for it in range(it0, it0 + iters):
        q, d = nearest(A, t)
        m = d < max(LINE_INLIER_M, 3.0 * 0.8**it)
        ok, w = m.sum(axis=1) >= 3, m.astype(float)
        A_new, t_new = _kabsch_batch(P, q, w)
        A_new, t_new = np.where(ok[:, None, None], A_new, A), np.where(ok[:, None], t_new, t)
        done = np.abs(A_new - A).max() < 1e-9 and np.abs(t_new - t).max() < 1e-7
        A, t = A_new, t_new
        if done:
            break
    d = nearest(A, t)[1]
    return np.mean(np.minimum(d, LINE_COST_CAP_M) ** 2, axis=1), A, t, d


def _fit_lines(pts, circles, segs, A0, t0, along) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rigid ``lines = R @ pts + t`` that best puts the points on the lines, from guesses
    around the prior ``(A0, t0)``, shifted by LINE_SHIFTS_M along ``along`` (a unit vector in
    the lines' frame). The prior itself first: where the points leave the fit free (lane cones
    alone say nothing about the position along the lane) the tie keeps it. Returns (R, t,
    distances of the points to the lines)."""
    shifts = LINE_SHIFTS_M[np.argsort(np.abs(LINE_SHIFTS_M), kind="stable")]
    A = np.tile(np.asarray(A0, float), (len(shifts), 1, 1))
    t = np.asarray(t0, float) + np.outer(shifts, along)
    cost, A, t, _ = _line_fit(pts, circles, segs, A, t, LINE_COARSE_ITERS)
    keep = np.array(sorted(range(len(cost)), key=lambda i: (round(float(cost[i]), 9), i))[:LINE_KEEP])
    cost, A, t, d = _line_fit(pts, circles, segs, A[keep], t[keep], LINE_ITERS, LINE_COARSE_ITERS)
    best = min(range(len(cost)), key=lambda i: (round(float(cost[i]), 9), i))
    return A[best], t[best], d[best]


def skidpad_lines(layout_xy: np.ndarray, layout_start: tuple[float, float, float]) -> LayoutLines:
    """The FS skidpad's circles and lane edges placed on a skidpad layout's own cones (its
    frame), colours aside, from its start pose against the rule's. ValueError when the layout is
    not the rule skidpad (median cone offset from the lines over LAYOUT_LINES_MEDIAN_M)."""
    xy = np.asarray(layout_xy, float).reshape(-1, 2)
    xy = xy[np.isfinite(xy).all(axis=1)]
    if len(xy) < LINE_MIN_CONES:
        raise ValueError(f"a skidpad layout needs at least {LINE_MIN_CONES} cones, got {len(xy)}")
    circles, segs, _ = rule_geometry("skidpad")
    lx, ly, lyaw = layout_start
    a = -lyaw  # the rule's entry runs along +x
    A0 = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    t0 = np.array([-SKIDPAD_START_DIST, 0.0]) - A0 @ [lx, ly]
    R, t, d = _fit_lines(xy, circles, segs, A0, t0, np.array([1.0, 0.0]))
    median = float(np.median(d))
    if median > LAYOUT_LINES_MEDIAN_M:
        raise ValueError(f"the layout's cones lie {median:.2f} m (median) from the FS skidpad's "
                         f"lines: not the rule skidpad")

    def back(p):  # rule frame -> layout frame
        return (np.asarray(p, float) - t) @ R

    ends = np.hstack([back(segs[:, :2]), back(segs[:, 2:])])
    centres = back(np.array([[0.0, -SKIDPAD_R_CENTER], [0.0, SKIDPAD_R_CENTER]]))
    return LayoutLines(np.c_[back(circles[:, :2]), circles[:, 2]], ends, R.T @ [1.0, 0.0], centres)


def cones_from_looks(cones_xy: np.ndarray, looks_xy: np.ndarray, looks_from: np.ndarray,
                     looks_color: np.ndarray, variance, within_m: float = LINE_SEEN_WITHIN_M,
                     gate_m: float = LOOK_GATE_M) -> tuple[np.ndarray, np.ndarray]:
    """Each mapped cone (M,2, map frame) placed again from single looks (N,2, map frame, each
    corrected for the camera's range bias, seen from the camera positions ``looks_from`` (N,2)
    as colours ``looks_color`` (N,)): the weighted mean of the looks whose nearest cone it is
    within ``gate_m`` and that were taken from within ``within_m`` of it, weights the inverse of
    ``variance(range (K,), colour (K,))`` (m²) at that range. Ranges are the cone's from the
    camera, not the looks' own: a look's seen range carries its error, and weighting or cutting
    by it favours the looks that came out short (as a map's near window does, which a rigid fit
    reads as a shift). Returns the positions (M,2) and which cones had a look (M,)."""
    cones = np.asarray(cones_xy, float).reshape(-1, 2)
    looks = np.asarray(looks_xy, float).reshape(-1, 2)
    out, has = cones.copy(), np.zeros(len(cones), bool)
    if not len(cones) or not len(looks):
        return out, has
    d, j = cKDTree(cones).query(looks, distance_upper_bound=gate_m)
    ok = np.flatnonzero(np.isfinite(d))
    r = np.hypot(*(cones[j[ok]] - np.asarray(looks_from, float).reshape(-1, 2)[ok]).T)
    near = r <= within_m
    ok, r = ok[near], r[near]
    w = 1.0 / variance(r, np.asarray(looks_color).reshape(-1)[ok])
    wsum = np.bincount(j[ok], w, len(cones))
    has = wsum > 0
    for k in range(2):
        out[has, k] = np.bincount(j[ok], w * looks[ok, k], len(cones))[has] / wsum[has]
    return out, has


def align_to_lines(obs_xy: np.ndarray, lines: LayoutLines, A0: np.ndarray, t0: np.ndarray,
                   seen_from_m: np.ndarray | None = None) -> Alignment:
    """Align a rule layout's lines to observed map-frame cones, colours aside, from the prior
    ``layout = A0 @ map + t0`` (the start poses, see :func:`align_from_prior`; it also settles
    the skidpad's 180° symmetry). Trimmed ICP onto the lines, so cones missed, false cones and
    another file's spacing along the lines do not pull the fit. Returns the map → layout
    transform (``inliers``: cones within LINE_INLIER_M of a line; ``score``: the mean squared
    distance, capped at LINE_COST_CAP_M). ``seen_from_m`` (N,): the nearest range each cone was
    seen from; cones seen only from beyond LINE_SEEN_WITHIN_M are left out. ValueError with
    fewer than LINE_MIN_CONES cones."""
    obs = np.asarray(obs_xy, float).reshape(-1, 2)
    ok = np.isfinite(obs).all(axis=1)
    if seen_from_m is not None:
        ok &= np.asarray(seen_from_m, float).reshape(-1) <= LINE_SEEN_WITHIN_M
    obs = obs[ok]
    if len(obs) < LINE_MIN_CONES:
        raise ValueError(f"only {len(obs)} cones mapped, the line alignment needs {LINE_MIN_CONES}")
    R, t, d = _fit_lines(obs, lines.circles, lines.segs, A0, t0, lines.entry)
    return Alignment(R, t, "lines", inliers=int((d < LINE_INLIER_M).sum()),
                     score=float(np.mean(np.minimum(d, LINE_COST_CAP_M) ** 2)))
