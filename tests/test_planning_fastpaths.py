"""The planner's fast paths give the numbers of the generic calls they replace, bit for bit: the
natural boundary spline (scipy's CubicSpline), the nearest-point table (cKDTree.query), the
sample grid (np.linspace), the median, the duplicate filter, the crossing test (the previous
broadcast form) and the speed profile's passes (the previous loop on numpy scalars)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from fsactors.planning import speed_profile as sp
from fsactors.planning.geometry import (
    BRUTE_FORCE_PAIRS,
    arc_length,
    crossings,
    drop_duplicates,
    grid,
    median,
    nearest,
)
from fsactors.planning.racing_line import natural_spline

SEEDS = st.integers(0, 2**32 - 1)


def _walk(rng, n, step=2.0):
    """A random polyline of ``n`` points (N,2), m."""
    return np.cumsum(rng.normal(0.0, step, (n, 2)), axis=0)


@settings(max_examples=60, deadline=None)
@given(seed=SEEDS, n=st.integers(3, 40), step=st.sampled_from([0.25, 0.5, 1.0]))
def test_natural_spline_is_cubicspline(seed, n, step):
    pts = _walk(np.random.default_rng(seed), n)
    u = arc_length(pts)
    if np.any(np.diff(u) <= 0.0):
        return
    uu = grid(float(u[-1]), max(int(np.ceil(u[-1] / step)), 2))
    want = CubicSpline(u, pts, bc_type="natural")(uu)
    assert np.array_equal(natural_spline(u, pts)(uu), want)


@settings(max_examples=60, deadline=None)
@given(seed=SEEDS, n_points=st.integers(1, 200), n_queries=st.integers(1, 80))
def test_nearest_is_the_kd_tree_query(seed, n_points, n_queries):
    """Both the pair table (small sets) and the tree (over BRUTE_FORCE_PAIRS pairs)."""
    rng = np.random.default_rng(seed)
    points, queries = rng.normal(0, 10, (n_points, 2)), rng.normal(0, 10, (n_queries, 2))
    dist, idx = nearest(points, queries)
    want_dist, want_idx = cKDTree(points).query(queries)
    assert np.array_equal(dist, want_dist) and np.array_equal(idx, want_idx)


def test_nearest_switches_to_the_tree_for_large_sets():
    rng = np.random.default_rng(0)
    points = rng.normal(0, 10, (BRUTE_FORCE_PAIRS // 10 + 1, 2))
    queries = rng.normal(0, 10, (10, 2))
    assert np.array_equal(nearest(points, queries)[1], cKDTree(points).query(queries)[1])


@settings(max_examples=80, deadline=None)
@given(length=st.floats(0.0, 500.0), n=st.integers(1, 2000))
def test_grid_is_linspace(length, n):
    assert np.array_equal(grid(length, n), np.linspace(0.0, length, n + 1))


@settings(max_examples=80, deadline=None)
@given(x=st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=60))
def test_median_is_numpy_median(x):
    assert median(np.array(x)) == np.median(x)


def _drop_duplicates_loop(xy, tol):
    keep = [0]
    for i in range(1, len(xy)):
        if np.hypot(*(xy[i] - xy[keep[-1]])) >= tol:
            keep.append(i)
    return xy[keep]


@settings(max_examples=100, deadline=None)
@given(seed=SEEDS, n=st.integers(2, 60), tol=st.sampled_from([1e-3, 0.125, 0.5]))
def test_drop_duplicates_fast_path_keeps_what_the_loop_keeps(seed, n, tol):
    rng = np.random.default_rng(seed)
    xy = _walk(rng, n, step=0.3)
    xy[rng.random(n) < 0.2] = xy[0]  # some repeated points
    assert np.array_equal(drop_duplicates(xy, tol), _drop_duplicates_loop(xy, tol))


def _crossings_broadcast(a, b, c, d, margin=0.0):
    """The crossing test as it was: (N,M,2) broadcasts."""
    r = (b - a)[:, None, :]
    s = (d - c)[None, :, :]
    q = c[None, :, :] - a[:, None, :]
    denom = r[..., 0] * s[..., 1] - r[..., 1] * s[..., 0]
    ok = np.abs(denom) > 1e-12
    safe = np.where(ok, denom, 1.0)
    t = (q[..., 0] * s[..., 1] - q[..., 1] * s[..., 0]) / safe
    u = (q[..., 0] * r[..., 1] - q[..., 1] * r[..., 0]) / safe
    length = np.hypot(*(b - a).T)[:, None]
    tm = np.where(length > 1e-12, margin / np.maximum(length, 1e-12), 1.0)
    return (ok & (t > tm) & (t < 1.0 - tm) & (u >= 0.0) & (u <= 1.0)).any(axis=1)


@settings(max_examples=100, deadline=None)
@given(seed=SEEDS, n=st.integers(1, 90), m=st.integers(1, 30),
       margin=st.sampled_from([0.0, 0.3]))
def test_crossings_as_the_broadcast_form(seed, n, m, margin):
    rng = np.random.default_rng(seed)
    path, wall = _walk(rng, n + 1, 0.5), _walk(rng, m + 1, 3.0) + rng.normal(0, 3, 2)
    args = (path[:-1], path[1:], wall[:-1], wall[1:], margin)
    got = crossings(*args)
    assert np.array_equal(got, _crossings_broadcast(*args))


def _forward_numpy(v, ds, a):
    """The speed profile's pass as it was: a loop on numpy scalars."""
    for i in range(1, len(v)):
        cap = np.sqrt(v[i - 1] ** 2 + 2.0 * a * ds[i - 1])
        if v[i] > cap:
            v[i] = cap


@settings(max_examples=100, deadline=None)
@given(seed=SEEDS, n=st.integers(1, 300), a=st.floats(0.5, 12.0))
def test_speed_passes_as_the_numpy_scalar_loop(seed, n, a):
    rng = np.random.default_rng(seed)
    v = rng.uniform(0.0, 20.0, n)
    ds = rng.uniform(0.0, 1.0, max(n - 1, 0))
    want = v.copy()
    _forward_numpy(want, ds, a)
    got = v.copy()
    sp._forward(got, ds, a)
    assert np.array_equal(got, want)
