"""Cone ordering on synthetic circuits with missing cones, noise, hairpins, one-sided views; the
same chains as the reference implementation (tests/helpers/ordering_reference.py) on random
maps, the development set and the rule layouts."""

import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fsactors.mapping.ordering import SEARCH_AREAS, _crossings, order_cones
from fsactors.mapping.synthetic import hairpin_oval, random_circuit
from fsactors.sim.track_formats import load_track
from fsactors.sim.tracks import acceleration, generate, skidpad
from fsactors.mapping.synthetic import observe_boundaries as observed
from fsactors.mapping.synthetic import ordering_score as score
from fsactors.messages import ConeColor

sys.path.insert(0, str(Path(__file__).parent / "helpers"))
from ordering_reference import order_cones as reference_order  # noqa: E402

DEV_SET = sorted((Path(__file__).resolve().parents[2] / "shared" / "tracks").glob("*.yaml"))


@pytest.mark.parametrize("kind", ["random", "hairpin"])
def test_ordering_with_missing_cones_and_noise(kind):
    good = total = closed = 0
    for s in range(10):
        circ = random_circuit(s) if kind == "random" else hairpin_oval(30 + 2 * s, 5.0 + s % 3)
        xy, col, tid = observed(circ, s)
        res = order_cones(xy, col, circ.start_pose)
        g, t = score(res, tid)
        good, total, closed = good + g, total + t, closed + res.loop_closed
    assert good / total >= 0.99, good / total
    assert closed >= 8  # loop closure detected on (nearly) every circuit


def test_clean_circuit_is_ordered_exactly_and_closes():
    circ = random_circuit(3)
    xy, col, tid = observed(circ, 3, drop=0.0, noise=0.0)
    res = order_cones(xy, col, circ.start_pose)
    assert [tid[i][1] for i in res.left] == list(range(len(circ.left)))
    assert [tid[i][1] for i in res.right] == list(range(len(circ.right)))
    assert res.left_closed and res.right_closed and res.loop_closed


def test_partial_map_does_not_close_and_ignores_far_cones():
    circ = random_circuit(4)
    xy, col, tid = observed(circ, 4, drop=0.0, noise=0.05)
    seen = np.hypot(*(xy - circ.start_pose[:2]).T) < 30.0  # what the car has mapped so far
    stray = np.array([[circ.start_pose[0] + 30.0, circ.start_pose[1] + 30.0]])  # far off track
    xy2 = np.vstack([xy[seen], stray])
    col2 = np.r_[col[seen], ConeColor.BLUE]
    res = order_cones(xy2, col2, circ.start_pose)
    assert not res.loop_closed
    assert len(xy2) - 1 not in res.left  # a cone in no search area is ignored
    tid2 = [t for t, k in zip(tid, seen) if k]
    got = [tid2[i][1] for i in res.left]
    assert got == sorted(got) and len(got) >= 5  # in driving order from the start line


def test_one_sided_visibility_and_no_orange_start():
    circ = random_circuit(5)
    xy, col, tid = observed(circ, 5, orange=False, sides=(1,))
    res = order_cones(xy, col, circ.start_pose)
    assert len(res.left) == 0
    got = [tid[i][1] for i in res.right]
    present = sorted(k for (c, k) in tid if c == 1)
    assert len(got) >= 0.95 * len(present)
    assert sum(b == present[(present.index(a) + 1) % len(present)]
               for a, b in zip(got, got[1:])) >= 0.97 * (len(got) - 1)


def test_a_retry_step_does_not_cross_the_other_boundary():
    """A straight lane seen to 20 m on its left and 25 m on its right, and beyond the right edge
    the blue edge of a neighbouring stretch: the left chain's hairpin sector finds that stretch's
    cone across the lane (nearer than any true next cone), a step across the right boundary; it
    stops at its last seen cone instead of chaining the neighbour backwards."""
    blue = np.column_stack([np.arange(0.0, 20.1, 5.0), np.full(5, 1.5)])
    yellow = np.column_stack([np.arange(0.0, 25.1, 5.0), np.full(6, -1.5)])
    beyond = np.column_stack([np.arange(2.5, 25.1, 5.0), np.full(5, -5.0)])
    xy = np.vstack([blue, yellow, beyond])
    col = np.r_[np.full(5, ConeColor.BLUE), np.full(6, ConeColor.YELLOW),
                np.full(5, ConeColor.BLUE)]
    res = order_cones(xy, col, (-2.0, 0.0, 0.0))
    np.testing.assert_array_equal(res.left, np.arange(5))
    np.testing.assert_array_equal(res.right, np.arange(5, 11))
    _same_as_reference(xy, col, (-2.0, 0.0, 0.0))


def test_a_retry_step_does_not_leave_the_lane_for_a_stretch_beside_it():
    """The lane's left edge seen to 20 m, its right edge to 40 m, and 4 m beyond the left edge
    the blue edge of a neighbouring stretch (back to back with it, as on compact layouts): the
    long area finds that stretch's cone 7 m beside the right edge (wider than any lane); the
    left chain stops at its last seen cone instead."""
    blue = np.column_stack([np.arange(0.0, 20.1, 5.0), np.full(5, 1.5)])
    yellow = np.column_stack([np.arange(0.0, 40.1, 5.0), np.full(9, -1.5)])
    beside = np.column_stack([np.arange(22.5, 40.1, 5.0), np.full(4, 5.5)])
    xy = np.vstack([blue, yellow, beside])
    col = np.r_[np.full(5, ConeColor.BLUE), np.full(9, ConeColor.YELLOW),
                np.full(4, ConeColor.BLUE)]
    res = order_cones(xy, col, (-2.0, 0.0, 0.0))
    np.testing.assert_array_equal(res.left, np.arange(5))
    np.testing.assert_array_equal(res.right, np.arange(5, 14))
    _same_as_reference(xy, col, (-2.0, 0.0, 0.0))


# pacsim_FSE24, noise seed 1, the discovery lap's map at 16 s (rounded to 0.1 m): the lane turns
# right by about 50 degrees within four cones; (29.4, -6.9) is a stray mapped from far looks
FSE24_BLUE = [[4.0, 1.8], [5.6, 2.1], [6.3, 2.0], [8.4, 2.3], [12.6, 2.6], [16.6, 2.4], [19.1, 1.8],
              [21.5, 1.1], [24.1, -0.2], [24.7, -2.0], [24.9, -3.9], [25.3, -5.6], [26.2, -7.5],
              [29.4, -6.9], [26.5, -7.7], [29.1, -8.8]]
FSE24_YELLOW = [[4.6, -2.1], [6.2, -2.0], [7.0, -2.0], [9.4, -2.0], [11.4, -2.1], [13.3, -1.9],
                [16.1, -1.8], [18.7, -1.9], [20.0, -2.9], [19.9, -4.6], [21.2, -7.4],
                [22.6, -10.0], [24.0, -11.1]]
FSE24_ORANGE = [[5.3, 2.0], [5.7, -1.8], [7.0, 2.0], [7.8, -2.0], [7.2, 2.2]]


def test_a_tight_corners_near_cone_comes_before_a_long_step_past_it():
    """Issue 24 (pacsim_FSE24, noise seed 1: 11 cones hit, emergency): at (24.1, -0.2) the next
    cone lies 1.9 m away but 45 degrees off the chain's heading, just outside the plain area;
    the long area then reached a stray 8.5 m on and the chain came back through the corner's
    cones in reverse, so the discovery line ran along the yellow edge. The near sector takes
    the corner's cones in order."""
    xy = np.array(FSE24_BLUE + FSE24_YELLOW + FSE24_ORANGE)
    col = np.r_[np.full(len(FSE24_BLUE), ConeColor.BLUE), np.full(len(FSE24_YELLOW), ConeColor.YELLOW),
                np.full(len(FSE24_ORANGE), ConeColor.ORANGE)]
    res = order_cones(xy, col, (0.0, 0.0, 0.0), include_start=True)
    left = xy[res.left].tolist()
    at = left.index([24.1, -0.2])
    assert left[at + 1: at + 5] == [[24.7, -2.0], [24.9, -3.9], [25.3, -5.6], [26.2, -7.5]], left
    # every step of either chain goes on along the lane: none returns towards the start
    for chain in (res.left, res.right):
        x = np.hypot(*(xy[chain] - xy[chain][0]).T)
        assert (np.diff(x) > -1.0).all(), xy[chain].tolist()
    _same_as_reference(xy, col, (0.0, 0.0, 0.0))


def test_chains_do_not_cross_on_the_development_set_seen_from_the_driven_line():
    """Each development-set layout as the discovery lap maps it (every cone within 11 m and the
    camera's 55 degrees of a point of the driven centre line so far, 0.1 m noise): the two
    boundary chains cross each other in none but a few of the partial maps (chaining a
    neighbouring stretch's cone across the lane made them cross)."""
    rng = np.random.default_rng(0)
    maps = crossed = 0
    for path in DEV_SET:
        track = load_track(path)
        line = track.centerline
        heading = np.diff(line, axis=0)
        yaw = np.arctan2(heading[:, 1], heading[:, 0])
        rel = track.cones_xy[:, None, :] - line[None, :-1, :]
        bearing = (np.arctan2(rel[..., 1], rel[..., 0]) - yaw + np.pi) % (2 * np.pi) - np.pi
        seen = (np.hypot(rel[..., 0], rel[..., 1]) <= 11.0) & (np.abs(bearing) <= np.radians(55))
        for n in range(10, len(yaw), 25):
            keep = np.flatnonzero(seen[:, :n].any(axis=1))
            xy = track.cones_xy[keep] + rng.normal(0.0, 0.1, (len(keep), 2))
            res = order_cones(xy, track.cones_color[keep], track.start_pose)
            maps += 1
            crossed += bool(len(res.left) > 1 and len(res.right) > 1 and _crossings(
                *(np.hstack([xy[c[:-1]], xy[c[1:]]]) for c in (res.left, res.right))).any())
    assert crossed <= 0.01 * maps


def test_acceleration_straight_with_search_area_per_mission():
    x = np.arange(0.0, 80.0, 5.0)
    left, right = np.column_stack([x, np.full_like(x, 1.5)]), np.column_stack([x, -1.5 + 0 * x])
    xy = np.vstack([left, right])
    col = np.r_[np.zeros(len(x), int), np.ones(len(x), int)]
    res = order_cones(xy, col, (-1.0, 0.0, 0.0), SEARCH_AREAS["acceleration"])
    np.testing.assert_array_equal(res.left, np.arange(len(x)))
    np.testing.assert_array_equal(res.right, np.arange(len(x), 2 * len(x)))
    assert not res.loop_closed


def test_bad_input_and_nan_cones():
    with pytest.raises(ValueError):
        order_cones(np.zeros((3, 2)), np.zeros(2), (0, 0, 0))
    xy = np.array([[2.0, 1.5], [np.nan, 1.5], [6.0, 1.5]])
    res = order_cones(xy, np.zeros(3, int), (0.0, 0.0, 0.0))
    assert list(res.left) == [0, 2]


def test_ordering_time_grows_no_worse_than_n_log_n():
    times = {}
    for n_per_side in (100, 400):
        circ = random_circuit(1, radius=n_per_side * 4.0 / (2 * math.pi))
        xy, col, _ = observed(circ, 1, drop=0.0, noise=0.05)
        t0 = time.process_time()
        for _ in range(5):
            order_cones(xy, col, circ.start_pose)
        times[n_per_side] = (time.process_time() - t0) / 5
    # 4x the cones: O(n log n) is ~4.8x, O(n²) would be 16x
    assert times[400] / times[100] < 9.0, times


def test_include_start_leads_each_boundary_with_its_orange_start_cone():
    # the car at the origin heading +x; big orange cones beside the timing line 5 m ahead
    xy = np.array([[5.0, 1.5], [5.0, -1.5], [10.0, 1.5], [10.0, -1.5], [15.0, 1.5], [15.0, -1.5]])
    col = np.array([ConeColor.LARGE_ORANGE, ConeColor.LARGE_ORANGE, ConeColor.BLUE,
                    ConeColor.YELLOW, ConeColor.BLUE, ConeColor.YELLOW])
    plain = order_cones(xy, col, (0.0, 0.0, 0.0))
    assert list(plain.left) == [2, 4] and list(plain.right) == [3, 5]
    led = order_cones(xy, col, (0.0, 0.0, 0.0), include_start=True)
    assert list(led.left) == [0, 2, 4] and list(led.right) == [1, 3, 5]
    only_orange = order_cones(xy[:2], col[:2], (0.0, 0.0, 0.0), include_start=True)
    assert list(only_orange.left) == [0] and list(only_orange.right) == [1]


def _same_as_reference(xy, col, pose, area=None):
    for include_start in (False, True):
        got = order_cones(xy, col, pose, area, include_start=include_start)
        ref = reference_order(xy, col, pose, area, include_start=include_start)
        assert got.left.tolist() == ref.left.tolist()
        assert got.right.tolist() == ref.right.tolist()
        assert (got.left_closed, got.right_closed) == (ref.left_closed, ref.right_closed)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), hairpin=st.booleans(), drop=st.floats(0.0, 0.3),
       noise=st.floats(0.0, 0.4), unknown=st.floats(0.0, 1.0), clutter=st.integers(0, 80),
       seen_m=st.sampled_from([None, 15.0, 40.0]), mission=st.sampled_from(sorted(SEARCH_AREAS)))
def test_same_chains_as_the_reference_on_random_maps(seed, hairpin, drop, noise, unknown,
                                                      clutter, seen_m, mission):
    """Random circuits and hairpins with missing cones, noise, colour-unknown cones, colourless
    clutter, partial maps (the cones within ``seen_m`` of the start) and every mission's search
    area: the neighbour lists give exactly the reference's chains."""
    circ = (hairpin_oval(30 + seed % 20, 5.0 + seed % 3) if hairpin
            else random_circuit(seed % 50))
    xy, col, _ = observed(circ, seed, drop=drop, noise=noise)
    rng = np.random.default_rng(seed)
    col = np.where((rng.random(len(col)) < unknown) & (col < 2), ConeColor.UNKNOWN, col)
    lo, hi = xy.min(axis=0) - 10.0, xy.max(axis=0) + 10.0
    xy = np.vstack([xy, rng.uniform(lo, hi, (clutter, 2))])
    col = np.r_[col, np.full(clutter, ConeColor.UNKNOWN)].astype(np.int64)
    if seen_m is not None:
        keep = np.hypot(*(xy - circ.start_pose[:2]).T) < seen_m
        xy, col = xy[keep], col[keep]
    _same_as_reference(xy, col, circ.start_pose, SEARCH_AREAS[mission])


@pytest.mark.parametrize("path", DEV_SET, ids=lambda p: p.stem)
def test_same_chains_as_the_reference_on_the_development_set(path):
    track = load_track(path)
    colourless = np.where(track.cones_color < 2, ConeColor.UNKNOWN, track.cones_color)
    for col in (track.cones_color, colourless):
        _same_as_reference(track.cones_xy, col, track.start_pose, SEARCH_AREAS["autocross"])


def test_same_chains_as_the_reference_on_the_benchmark_layouts():
    """bench/driving.py's tracks (generated circuits 1 and 2, the rule skidpad and acceleration,
    exact cone positions: equal distances abound) and bench/estimation.py's 200-cone circuit."""
    for track, mission in ((generate(1, "trackdrive"), "trackdrive"),
                           (generate(2, "trackdrive"), "trackdrive"),
                           (skidpad(), "skidpad"), (acceleration(), "acceleration")):
        _same_as_reference(track.cones_xy, track.cones_color, track.start_pose,
                           SEARCH_AREAS[mission])
    circ = random_circuit(1, radius=100 * 4.0 / (2 * math.pi))
    xy, col, _ = observed(circ, 1, drop=0.0, noise=0.05)
    _same_as_reference(xy, col, circ.start_pose)
