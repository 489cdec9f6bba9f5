"""Robust driving on real layouts (issue 24): the finish without orange cones, colour-unknown
cones, colourless clutter beside the track.

Layouts: the development set in ``../shared/tracks`` (real PacSim layouts) when present beside
the repository, else generated layouts; the driving cases run bench/driving.py's closed loop
(planner, controller, mapper and awareness nodes on a kinematic bicycle, modelled perception,
the simulator's referee)."""

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fsactors.mapping.ordering import order_cones
from fsactors.mapping.sides import assign_sides
from fsactors.messages import ConeColor
from fsactors.sim.track_formats import load_track
from fsactors.sim.tracks import Track, generate
from tests.helpers.ahead import Runs, takes, wanted

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "tracks"
DEV_SET = sorted(SHARED.glob("*.yaml")) if SHARED.is_dir() else []
sys.path.insert(0, str(ROOT / "bench"))

LANE = (ConeColor.BLUE, ConeColor.YELLOW)


def _layouts() -> list[Track]:
    """The development set, or three generated autocross layouts without it."""
    if DEV_SET:
        return [load_track(p) for p in DEV_SET]
    return [generate(seed, "autocross") for seed in (3, 7, 11)]


def colourless(track: Track) -> Track:
    """The layout with every blue and yellow cone's colour unknown."""
    col = np.where(np.isin(track.cones_color, LANE), ConeColor.UNKNOWN, track.cones_color)
    return dataclasses.replace(track, cones_color=col.astype(np.int64))


def without_orange(track: Track) -> Track:
    keep = ~np.isin(track.cones_color, (ConeColor.ORANGE, ConeColor.LARGE_ORANGE))
    return dataclasses.replace(track, cones_xy=track.cones_xy[keep],
                               cones_color=track.cones_color[keep])


def cluttered(track: Track, n: int = 150, near: float = 3.0, far: float = 15.0,
              seed: int = 0) -> Track:
    """The layout with ``n`` colourless cones scattered ``near``..``far`` m outside the lane
    (from every boundary cone and the centre line, a test site's other cones)."""
    rng = np.random.default_rng(seed)
    lane = cKDTree(np.vstack([track.left, track.right]))
    centre = cKDTree(track.centerline)
    lo, hi = track.cones_xy.min(axis=0) - far, track.cones_xy.max(axis=0) + far
    out: list[np.ndarray] = []
    while len(out) < n:
        p = rng.uniform(lo, hi)
        d, dc = lane.query(p)[0], centre.query(p)[0]
        if near <= d <= far and dc >= near + 1.5:
            out.append(p)
    return dataclasses.replace(
        track, cones_xy=np.vstack([track.cones_xy, out]),
        cones_color=np.r_[track.cones_color, np.full(n, ConeColor.UNKNOWN)].astype(np.int64))


def _true_side(track: Track, xy: np.ndarray) -> np.ndarray:
    """+1 for the layout's left cones, -1 its right ones, 0 the rest (clutter, orange)."""
    on_left = cKDTree(track.left).query(xy)[0] < 1e-6
    on_right = cKDTree(track.right).query(xy)[0] < 1e-6
    return np.where(on_left, 1, np.where(on_right, -1, 0))


@pytest.mark.parametrize("track", _layouts(), ids=lambda t: t.name)
def test_colourless_cones_in_clutter_take_their_side_from_the_lane(track):
    """Every colour removed and 150 colourless cones scattered beside the track: each lane
    cone the walk reaches gets its own side, no clutter cone gets one, and the ordering of the
    whole map closes the loop with every lane cone."""
    t = cluttered(colourless(track))
    side = _true_side(track, t.cones_xy)
    got = assign_sides(t.cones_xy, t.cones_color, t.start_pose)
    assert not np.isin(got[side == 0], LANE).any()  # clutter and orange stay unknown
    assert not ((side > 0) & (got == ConeColor.YELLOW)).any()
    assert not ((side < 0) & (got == ConeColor.BLUE)).any()
    assert np.isin(got[side != 0], LANE).mean() >= 0.97
    order = order_cones(t.cones_xy, t.cones_color, t.start_pose)
    assert order.loop_closed
    assert (side[order.left] > 0).all() and (side[order.right] < 0).all()
    assert len(order.left) + len(order.right) >= 0.97 * (side != 0).sum()


def test_coloured_maps_are_ordered_as_before_and_unreached_unknowns_ignored():
    """With every lane colour known, side assignment changes nothing; an unknown cone far from
    the lane (no lane triangle reaches it) stays out of the ordering."""
    track = generate(5, "autocross")
    xy, col = track.cones_xy, track.cones_color
    assert np.array_equal(assign_sides(xy, col, track.start_pose), col)
    stray = np.vstack([xy, xy.max(axis=0) + 40.0])
    col2 = np.r_[col, ConeColor.UNKNOWN]
    order = order_cones(stray, col2, track.start_pose)
    assert len(xy) not in order.left and len(xy) not in order.right
    plain = order_cones(xy, col, track.start_pose)
    assert np.array_equal(order.left, plain.left) and np.array_equal(order.right, plain.right)


def _drive(track: Track, mission: str = "autocross") -> dict:
    import driving  # bench/driving.py

    args = argparse.Namespace(no_ff=False, lookahead=None, range=15.0)
    return driving.drive(track, mission, "model", 1, args, awareness=True)


def _issue_layout() -> Track:
    """The issue's failing layout (a recent FSG, no orange cones: the AS had no finish) from the
    development set, or a generated autocross with its orange cones removed."""
    path = SHARED / "pacsim_FSG21.yaml"
    if path.is_file():
        return load_track(path)
    return without_orange(generate(7, "autocross"))


VARIANTS = {"as_is": lambda t: t, "cluttered": cluttered, "colourless": colourless}


@pytest.fixture(scope="module")
def drives(request):
    """The closed-loop drives of the issue's layout (as is and each variant), side by side."""
    track = _issue_layout()
    runs = Runs({k: (_drive, (v(track),)) for k, v in VARIANTS.items()}, wanted(request))
    yield runs
    runs.close()


@takes(lambda: ["as_is"])
def test_autocross_without_orange_cones_finishes_on_the_cars_own_lap_count(drives):
    """The issue's failure: a layout with no orange cones, the AS never saw its finish and drove
    on for 300 s. Now the lap closes on the car's own track: one lap timed by the referee,
    counted by the AS, the car stopped (finished), no penalty."""
    track = _issue_layout()
    assert not np.isin(track.cones_color, (ConeColor.ORANGE, ConeColor.LARGE_ORANGE)).any()
    row = drives.result("as_is")
    assert row["as_laps"] == 1 and row["as_finish"]
    assert row["finished"] and len(row["laps"]) == 1, row["dnf_reason"]
    assert row["cones_hit"] == 0 and row["off_course"] == 0


@takes(lambda variant: [variant.__name__])
@pytest.mark.parametrize("variant", [cluttered, colourless])
def test_autocross_among_clutter_or_without_colours_hits_no_cone(drives, variant):
    """The same layout with 150 colourless cones 3-15 m outside the lane (the issue's cluttered
    layout carried ~190), and with every cone's colour unknown (the AS did not move: no
    boundaries): driven and finished with no cone hit and never off course."""
    row = drives.result(variant.__name__)
    assert row["finished"] and row["as_finish"], row["dnf_reason"]
    assert row["cones_hit"] == 0 and row["off_course"] == 0
