"""Tracks: FS rule layouts, the seeded circuit generator and rigid transforms."""

import math

import numpy as np
import pytest

from fsactors.messages import ConeColor
from fsactors.sim.tracks import (
    acceleration, arc_length, gate_forward, generate, point_in_polygon, point_polyline_distance,
    polyline_self_intersects, skidpad, tangents, transform,
)

SEEDS = range(20)


@pytest.fixture(scope="module")
def circuits():
    return {s: generate(s, "trackdrive" if s % 2 else "autocross") for s in SEEDS}


def side_sequence(track, color):
    """Cones of one side (that colour plus the big orange cones on that side), in lap order."""
    c = track.centerline
    tan = tangents(c, closed=True)
    big = track.cones_of(ConeColor.LARGE_ORANGE)
    i = np.array([np.argmin(np.linalg.norm(c - b, axis=1)) for b in big])
    lat = ((big - c[i]) * np.c_[-tan[i, 1], tan[i, 0]]).sum(1)
    mine = big[lat > 0] if color == ConeColor.BLUE else big[lat < 0]
    pts = np.vstack([track.cones_of(color), mine])
    key = [np.argmin(np.linalg.norm(c - p, axis=1)) for p in pts]
    return pts[np.argsort(key)]


def test_generator_is_seeded():
    a, b, c = generate(11), generate(11), generate(12)
    assert np.array_equal(a.cones_xy, b.cones_xy) and np.array_equal(a.cones_color, b.cones_color)
    assert a.start_pose == b.start_pose
    assert len(a.cones_xy) != len(c.cones_xy) or not np.allclose(a.cones_xy, c.cones_xy)


def test_generated_circuits_are_valid(circuits):
    for seed, tr in circuits.items():
        assert tr.closed and tr.kind in ("trackdrive", "autocross")
        lap = arc_length(tr.centerline, closed=True)[-1]
        lo, hi = (200, 400) if tr.kind == "trackdrive" else (300, 600)
        assert lo - 1 <= lap <= hi + 1, seed
        # the centre line closes on itself smoothly and never crosses itself
        assert np.linalg.norm(tr.centerline[0] - tr.centerline[-1]) < 1.0
        assert not polyline_self_intersects(tr.centerline[::4], closed=True), seed
        # width >= 3 m everywhere: every cone is >= 3 m from the other side's polyline
        left, right = side_sequence(tr, ConeColor.BLUE), side_sequence(tr, ConeColor.YELLOW)
        assert point_polyline_distance(left, right, closed=True).min() >= 3.0, seed
        assert point_polyline_distance(right, left, closed=True).min() >= 3.0, seed
        for side in (left, right):
            gaps = np.linalg.norm(np.diff(np.vstack([side, side[:1]]), axis=0), axis=1)
            assert gaps.max() <= 5.0 + 1e-6, seed
            assert not polyline_self_intersects(side, closed=True), seed
        # centre-line radius >= 4.5 m (discrete curvature of the 0.5 m samples)
        tan = tangents(tr.centerline, closed=True)
        turn = np.abs(np.arctan2(np.cross(np.c_[tan, np.zeros(len(tan))],
                                          np.c_[np.roll(tan, -1, 0), np.zeros(len(tan))])[:, 2],
                                 (tan * np.roll(tan, -1, 0)).sum(1)))
        assert (0.5 / np.maximum(turn, 1e-12)).min() >= 4.4, seed
        # four big orange cones and the gate at the start of the centre line, car just behind it
        assert np.count_nonzero(tr.cones_color == ConeColor.LARGE_ORANGE) == 4
        g = tr.gates[0]
        assert np.linalg.norm((g[0] + g[1]) / 2 - tr.centerline[0]) < 1e-6
        sx, sy, syaw = tr.start_pose
        rel = (g[0] + g[1]) / 2 - [sx, sy]
        assert rel @ gate_forward(g) == pytest.approx(6.0, abs=0.2)
        assert math.cos(syaw) * gate_forward(g)[0] + math.sin(syaw) * gate_forward(g)[1] > 0.95
        assert point_in_polygon(tr.centerline[10], tr.stop_zone)


def test_generator_has_tight_corners_and_direction_changes(circuits):
    tight = changes = 0
    for tr in circuits.values():
        tan = tangents(tr.centerline, closed=True)
        k = np.cross(np.c_[tan, np.zeros(len(tan))], np.c_[np.roll(tan, -1, 0), np.zeros(len(tan))])[:, 2] / 0.5
        tight += (np.abs(k) > 1 / 8.0).any()  # a hairpin-grade corner (R < 8 m)
        sign = np.sign(k[np.abs(k) > 1 / 30.0])
        changes += np.count_nonzero(np.diff(sign))
    assert tight >= 8  # of 20
    assert changes >= 20 * 2  # left-right sequences (chicanes) on average at least twice per lap


def test_skidpad_geometry():
    tr = skidpad()
    blue, yellow = tr.cones_of(ConeColor.BLUE), tr.cones_of(ConeColor.YELLOW)
    for c in ([0.0, -9.125], [0.0, 9.125]):
        r = np.linalg.norm(np.vstack([blue, yellow]) - c, axis=1)
        assert np.count_nonzero(np.isclose(r, 7.625)) == 16  # inner circle Ø15.25 m
        assert np.count_nonzero(np.isclose(r, 10.625)) == 13  # outer: 3 m lane
    assert np.count_nonzero(tr.cones_color == ConeColor.LARGE_ORANGE) == 4
    assert np.count_nonzero(tr.cones_color == ConeColor.ORANGE) > 10
    # yellow (the car's right) is the right circle's inner ring and the left circle's outer ring
    assert np.allclose(np.linalg.norm(yellow[:16] - [0, -9.125], axis=1), 7.625)
    # the centre line: entry, 4 circles of radius 9.125 m, exit
    L = arc_length(tr.centerline)[-1]
    assert L == pytest.approx(15 + 4 * 2 * math.pi * 9.125 + 25, rel=0.01)
    assert tr.start_pose == (-15.0, 0.0, 0.0)
    assert gate_forward(tr.gates[0]) == pytest.approx([1.0, 0.0])
    # every cone is at least 1.5 m - 0.01 from the driving line (3 m lane)
    assert point_polyline_distance(tr.cones_xy, tr.centerline).min() >= 1.49


def test_acceleration_geometry():
    tr = acceleration(lane_width=4.0)
    start, finish = tr.gates
    assert np.linalg.norm(finish[0] - start[0]) == pytest.approx(75.0)
    assert np.linalg.norm(start[0] - start[1]) == pytest.approx(4.0)
    assert tr.centerline[-1][0] - 75.0 == pytest.approx(100.0)
    assert point_in_polygon([150.0, 0.0], tr.stop_zone) and not point_in_polygon([60.0, 0.0], tr.stop_zone)
    front_wing = tr.start_pose[0] + 1.53 + 0.5
    assert front_wing == pytest.approx(-0.3)
    for side in (tr.cones_xy[:, 1] > 0, tr.cones_xy[:, 1] < 0):  # all cones of each side
        assert np.diff(np.sort(tr.cones_xy[side, 0])).max() <= 5.0
    assert np.all(tr.left[:, 1] > 0) and np.all(np.diff(tr.left[:, 0]) > 0)
    with pytest.raises(ValueError):
        acceleration(lane_width=2.0)


def test_transform_moves_everything_rigidly():
    tr = generate(4)
    moved = transform(tr, 100.0, -20.0, 2.0)
    c, s = math.cos(2.0), math.sin(2.0)
    R = np.array([[c, -s], [s, c]])
    assert np.allclose(moved.cones_xy, tr.cones_xy @ R.T + [100, -20])
    assert np.allclose(moved.centerline, tr.centerline @ R.T + [100, -20])
    assert moved.start_pose[2] == pytest.approx(math.remainder(tr.start_pose[2] + 2.0, 2 * math.pi))
    assert np.allclose(gate_forward(moved.gates[0]), R @ gate_forward(tr.gates[0]))
    back = transform(transform(moved, -100.0, 20.0, 0.0), 0.0, 0.0, -2.0)
    assert np.allclose(back.cones_xy, tr.cones_xy) and np.allclose(back.stop_zone, tr.stop_zone)


def test_track_rejects_bad_data():
    tr = skidpad()
    from dataclasses import replace
    with pytest.raises(ValueError, match="non-finite"):
        replace(tr, cones_xy=np.where(np.arange(len(tr.cones_xy))[:, None] == 3, np.nan, tr.cones_xy))
    with pytest.raises(ValueError, match="colours"):
        replace(tr, cones_color=tr.cones_color[:-1])
    with pytest.raises(ValueError, match="kind"):
        replace(tr, kind="rally")
    with pytest.raises(ValueError):
        generate(1, kind="skidpad")
