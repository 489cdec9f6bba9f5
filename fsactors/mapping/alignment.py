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
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from fsactors.messages import ConeColor

ORANGES = (ConeColor.ORANGE, ConeColor.LARGE_ORANGE)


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
    rng = np.random.default_rng(seed)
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
