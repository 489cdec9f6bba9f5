"""Small planar-geometry helpers for planning (map frame, metres, numpy only)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

BRUTE_FORCE_PAIRS = 12_000  # up to this many point pairs a distance table beats building a tree


def as_points(xy: object, name: str = "points") -> np.ndarray:
    """``xy`` as a float (N,2) array; ValueError if the shape is wrong or a value is not finite."""
    arr = np.asarray(xy, dtype=float)
    if arr.size == 0:
        return np.zeros((0, 2))
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name}: expected an (N,2) array, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or inf")
    return arr


def drop_duplicates(xy: np.ndarray, tol: float = 1e-3) -> np.ndarray:
    """Remove consecutive points closer than ``tol`` (m) to the previously kept one."""
    if len(xy) < 2:
        return xy
    step = xy[1:] - xy[:-1]
    if (np.hypot(step[:, 0], step[:, 1]) >= tol).all():
        return xy  # no step is short: the loop below would keep every point
    keep = [0]
    for i in range(1, len(xy)):
        if np.hypot(*(xy[i] - xy[keep[-1]])) >= tol:
            keep.append(i)
    return xy[keep]


def arc_length(xy: np.ndarray) -> np.ndarray:
    """Cumulative arc length (N,) of a polyline, starting at 0 (m); a closed polyline's closing
    segment is not included (``polyline_length`` gives the full loop)."""
    if len(xy) == 0:
        return np.zeros(0)
    step = xy[1:] - xy[:-1]
    seg = np.hypot(step[:, 0], step[:, 1])
    return np.concatenate(([0.0], np.cumsum(seg)))


def grid(length: float, n: int) -> np.ndarray:
    """``np.linspace(0.0, length, n + 1)`` (``length`` ≥ 0, ``n`` ≥ 1): the same numbers (its
    steps ``k · length / n``, the last exactly ``length``) without its generic set-up, which
    costs more than the samples of a local line."""
    step = length / n
    out = np.arange(n + 1, dtype=float)
    out = out * step if step != 0.0 else out / n * length  # (a step that underflows)
    out[-1] = length
    return out


def median(x: np.ndarray) -> float:
    """``np.median`` of a non-empty 1-D array (the middle value, or the mean of the middle two),
    without its generic reduction set-up."""
    s = np.sort(x)
    m = len(s) // 2
    return float(s[m]) if len(s) % 2 else float((s[m - 1] + s[m]) / 2)


def polyline_length(xy: np.ndarray, closed: bool = False) -> float:
    """Length of a polyline (m), including the closing segment when ``closed``."""
    if len(xy) < 2:
        return 0.0
    step = xy[1:] - xy[:-1]
    total = float(np.hypot(step[:, 0], step[:, 1]).sum())
    if closed:
        total += float(np.hypot(*(xy[0] - xy[-1])))
    return total


def curvature(xy: np.ndarray, closed: bool = False) -> np.ndarray:
    """Signed curvature (N,) 1/m (+ = turning left) of a polyline by central differences in arc
    length. Open ends take one-sided differences."""
    n = len(xy)
    if n < 3:
        return np.zeros(n)
    if closed:
        p_prev, p_next = np.roll(xy, 1, axis=0), np.roll(xy, -1, axis=0)
    else:
        p_prev = np.vstack([xy[:1], xy[:-1]])
        p_next = np.vstack([xy[1:], xy[-1:]])
    # Curvature of the circle through (prev, p, next): 2·cross(a, b) / (|a||b||a+b|).
    a = xy - p_prev
    b = p_next - xy
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    la, lb, lc = np.hypot(*a.T), np.hypot(*b.T), np.hypot(*(p_next - p_prev).T)
    denom = la * lb * lc
    kappa = np.where(denom > 1e-12, 2.0 * cross / np.maximum(denom, 1e-12), 0.0)
    if not closed:
        kappa[0], kappa[-1] = kappa[1], kappa[-2]
    return kappa


def resample(xy: np.ndarray, spacing: float, closed: bool = False) -> np.ndarray:
    """Resample a polyline at (nearly) uniform arc-length ``spacing`` (m), keeping both ends of
    an open polyline; a closed one is returned without repeating its first point."""
    if len(xy) < 2:
        return xy.copy()
    pts = np.vstack([xy, xy[:1]]) if closed else xy
    s = arc_length(pts)
    n = max(int(np.ceil(s[-1] / spacing)), 1)
    su = grid(float(s[-1]), n)
    out = np.column_stack([np.interp(su, s, pts[:, 0]), np.interp(su, s, pts[:, 1])])
    return out[:-1] if closed else out


def segments(xy: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points (M,2) each of the segments of a polyline."""
    if len(xy) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    if closed and len(xy) > 2:
        return xy, np.roll(xy, -1, axis=0)
    return xy[:-1], xy[1:]


def crossings(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, margin: float = 0.0
) -> np.ndarray:
    """Which segments ``a[i]→b[i]`` properly cross any segment ``c[j]→d[j]`` (bool (N,)).

    Intersections within ``margin`` metres of either end of ``a→b`` are ignored (so a segment
    that starts on a boundary does not count as crossing it)."""
    if len(a) == 0 or len(c) == 0:
        return np.zeros(len(a), bool)
    # (N,1) against (M,): one 2-D array per coordinate, no strided (N,M,2) temporaries
    rx, ry = (b[:, 0] - a[:, 0])[:, None], (b[:, 1] - a[:, 1])[:, None]
    sx, sy = d[:, 0] - c[:, 0], d[:, 1] - c[:, 1]
    qx, qy = c[:, 0] - a[:, 0, None], c[:, 1] - a[:, 1, None]
    denom = rx * sy - ry * sx
    ok = np.abs(denom) > 1e-12
    safe = np.where(ok, denom, 1.0)
    t = (qx * sy - qy * sx) / safe
    u = (qx * ry - qy * rx) / safe
    length = np.hypot(rx, ry)
    tm = np.where(length > 1e-12, margin / np.maximum(length, 1e-12), 1.0)
    hit = ok & (t > tm) & (t < 1.0 - tm) & (u >= 0.0) & (u <= 1.0)
    return hit.any(axis=1)


def project(xy: np.ndarray, s: np.ndarray, p: np.ndarray, lo: int, hi: int, closed: bool):
    """Closest point to ``p`` on the segments ``lo .. hi-1`` of a polyline (indices wrap when
    ``closed``). Returns (arc length s of the foot, distance, segment index)."""
    n = len(xy)
    idx = np.arange(lo, hi)
    if closed:
        idx = idx % n
        j = (idx + 1) % n
    else:
        idx = idx[(idx >= 0) & (idx < n - 1)]
        j = idx + 1
    if len(idx) == 0:
        k = min(max(lo, 0), n - 1)
        return float(s[k]), float(np.hypot(*(xy[k] - p))), k
    a, b = xy[idx], xy[j]
    ab = b - a
    L2 = np.maximum((ab * ab).sum(axis=1), 1e-12)
    t = np.clip(((p - a) * ab).sum(axis=1) / L2, 0.0, 1.0)
    foot = a + t[:, None] * ab
    dist = np.hypot(*(foot - p).T)
    m = int(np.argmin(dist))
    seg_len = np.sqrt(L2[m])
    return float(s[idx[m]] + t[m] * seg_len), float(dist[m]), int(idx[m])


def nearest(points: np.ndarray, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each of ``queries`` (Q,2), the distance to the nearest of ``points`` (P,2, P ≥ 1) and
    its index, as ``cKDTree(points).query(queries)`` gives them (the same squared sums and
    square roots). A local line's sets are a few dozen points, where building a tree costs
    more than a table of all pairs; larger sets use the tree."""
    if len(points) * len(queries) > BRUTE_FORCE_PAIRS:
        return cKDTree(points).query(queries)
    dx = queries[:, None, 0] - points[None, :, 0]
    dy = queries[:, None, 1] - points[None, :, 1]
    d2 = dx * dx + dy * dy
    j = np.argmin(d2, axis=1)
    return np.sqrt(d2[np.arange(len(queries)), j]), j
