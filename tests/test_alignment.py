"""Global map alignment of the skidpad and acceleration layouts from the first cones seen."""

import math
from pathlib import Path

import numpy as np
import pytest

from fsactors.mapping.alignment import (align_from_prior, align_layout, align_to_lines, kabsch,
                                        paper_transform, skidpad_lines)
from fsactors.mapping.synthetic import acceleration_layout, skidpad_layout
from fsactors.sim.track_formats import load_track

REPO = Path(__file__).resolve().parents[1]
PACSIM_SKIDPAD = REPO / "tests" / "data" / "tracks" / "pacsim_skidpad.yaml"
OWN_SKIDPAD = REPO / "fsactors" / "configs" / "tracks" / "skidpad.csv"


def first_view(layout, seed, reach=12.0, noise=0.1):
    """Place the layout in the map frame (random rigid motion; map origin at the car) and return
    the mapped cones within ``reach`` m ahead of the car (noise, pulled towards its path), the truth
    in the map frame, and the mask of layout cones within ``reach`` + 10 m."""
    rng = np.random.default_rng(seed)
    x0, y0, yaw0 = layout.start_pose
    rel = layout.xy - (x0, y0)
    c, s = math.cos(-yaw0), math.sin(-yaw0)
    in_car = rel @ np.array([[c, -s], [s, c]]).T  # layout → car frame
    a = rng.uniform(-np.pi, np.pi)  # car heading in the map frame
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    offset = rng.normal(0, 0.3, 2)
    truth_map = in_car @ R.T + offset
    d = np.hypot(*in_car.T)
    seen = (d < reach) & (in_car[:, 0] > -1.0)
    # the mapper's residual bias: cones pulled ~7 cm towards the car's path
    inward = np.column_stack([np.zeros(seen.sum()), -0.07 * np.sign(in_car[seen, 1])]) @ R.T
    obs = truth_map[seen] + inward + rng.normal(0, noise, (seen.sum(), 2))
    return obs, layout.color[seen], truth_map, d < reach + 10.0


@pytest.mark.parametrize("make,reach", [(skidpad_layout, 14.0), (acceleration_layout, 40.0)])
def test_alignment_recovers_layout_within_10cm(make, reach):
    """Skidpad: the whole layout from the first 14 m seen. Acceleration: the lane up to the
    finish line (75 m) from the first 40 m seen (from 30 m the heading error, ~2 mrad
    with 0.1 m cone noise, already costs 0.15 m at the finish)."""
    layout = make()
    scored = np.ones(len(layout.xy), bool) if make is skidpad_layout else layout.xy[:, 0] <= 75.0
    errs = {"kabsch": [], "paper": []}
    for seed in range(6):
        obs, col, truth, _ = first_view(layout, seed, reach=reach)
        for method in errs:
            al = align_layout(obs, col, layout.xy, layout.color, method=method, seed=seed,
                              iters=600)
            err = al.to_map(layout.xy[scored]) - truth[scored]
            errs[method].append(np.sqrt(np.mean(np.sum(err**2, 1))))
    kab = float(np.sqrt(np.mean(np.square(errs["kabsch"]))))
    assert kab <= 0.1, errs
    assert max(errs["kabsch"]) <= 0.15
    assert kab <= float(np.sqrt(np.mean(np.square(errs["paper"]))))  # the default is the better


def test_paper_transform_maps_the_two_cones_exactly():
    c = np.array([[3.0, 1.0], [2.0, -2.0]])
    a = 0.7
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    t = c @ R.T
    T = paper_transform(c, t)
    np.testing.assert_allclose(T @ c[0], t[0], atol=1e-12)
    np.testing.assert_allclose(T @ c[1], t[1], atol=1e-12)
    np.testing.assert_allclose(T, R, atol=1e-12)  # a pure rotation is recovered as such
    with pytest.raises(ValueError):
        paper_transform(np.array([[1.0, 1.0], [2.0, 2.0]]), t)


def test_kabsch_is_rigid_and_exact_on_clean_points():
    rng = np.random.default_rng(0)
    src = rng.normal(0, 5, (10, 2))
    a, tr = -2.0, np.array([4.0, -1.0])
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    R2, t2 = kabsch(src, src @ R.T + tr)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, tr, atol=1e-12)


def test_no_orange_pair_is_an_error():
    layout = acceleration_layout()
    with pytest.raises(ValueError, match="orange"):
        align_layout(np.array([[1.0, 2.0], [5.0, 2.0]]), np.array([0, 0]), layout.xy,
                     layout.color)
    with pytest.raises(ValueError, match="method"):
        obs, col, _, _ = first_view(layout, 0)
        align_layout(obs, col, layout.xy, layout.color, method="icp")


@pytest.mark.parametrize("seed", [0, -3])  # any run seed: a negative one failed every alignment
def test_mapper_node_uses_the_aligned_layout(seed):
    import math as m

    from fsactors.actors.base import NodeContext
    from fsactors.actors.mapper import MapperNode
    from fsactors.messages import ConeObservations, VehicleState

    lay = acceleration_layout()
    node = MapperNode("mapper", {"path_mode": "acceleration", "min_obs": 1, "realign_every": 1})
    node.configure(NodeContext(seed=seed))
    left = lay.xy[(lay.color == 0)]
    right = lay.xy[(lay.color == 1)]
    node.set_layout(lay.xy, lay.color, left, right)
    yaw = 0.4  # the map frame is rotated against the layout; the car starts at (2, 3)
    x0, y0 = 2.0, 3.0
    R = np.array([[m.cos(yaw), -m.sin(yaw)], [m.sin(yaw), m.cos(yaw)]])
    to_map = lambda p: (p - lay.start_pose[:2]) @ R.T + (x0, y0)  # noqa: E731
    rng = np.random.default_rng(1)
    for k in range(30):
        s = k * 0.5 - 2.5  # from 3 m behind the start line
        pose = (x0 + s * m.cos(yaw), y0 + s * m.sin(yaw), yaw)
        node.on_input("state", VehicleState(stamp=k * 0.05, x=pose[0], y=pose[1], yaw=yaw), 0)
        rel = to_map(lay.xy) - pose[:2]
        base = rel @ R  # map → base_link (rotation by -yaw)
        vis = (base[:, 0] > 0.5) & (np.hypot(*base.T) < 8.0)
        node.on_input("cones", ConeObservations(
            stamp=k * 0.05, xy=base[vis] + rng.normal(0, 0.05, (vis.sum(), 2)),
            color=lay.color[vis], cov=np.zeros((0, 2, 2))), 0)
    bnd = node.drain()[-1][1]
    assert node.health()["aligned"] and bnd.loop_closed
    assert len(bnd.left) == len(left)
    err = np.hypot(*(bnd.left - to_map(left)).T)
    assert np.sqrt(np.mean(err[left[:, 0] <= 75.0] ** 2)) < 0.1


def _rot(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


# the skidpad's circle centres (right, left) in each file's frame: the rule frame for the
# project's own file; PacSim's turned by 0.6 rad and shifted by (35, -12) m (make_layouts.py)
CENTRES = {OWN_SKIDPAD: np.array([[0.0, -9.125], [0.0, 9.125]]),
           PACSIM_SKIDPAD: np.array([[0.0, -9.125], [0.0, 9.125]]) @ _rot(0.6).T + (35.0, -12.0)}


def mapped_skidpad(path: Path, seed: int, noise: float = 0.1, p_miss: float = 0.15,
                   n_false: int = 4):
    """A skidpad file's cones as a mapper could hold them, in a random map frame: noisy, some
    missed, a few false cones around the car; with the car's start pose (map frame, heading
    off by up to 2 deg) and the true circle centres (map frame)."""
    rng = np.random.default_rng(seed)
    tr = load_track(path)
    R, off = _rot(rng.uniform(-np.pi, np.pi)), rng.normal(0.0, 20.0, 2)
    kept = rng.random(len(tr.cones_xy)) > p_miss
    obs = tr.cones_xy[kept] @ R.T + off + rng.normal(0.0, noise, (kept.sum(), 2))
    sx, sy, syaw = tr.start_pose
    start = np.array([sx, sy]) @ R.T + off
    false = start + rng.uniform(-12.0, 12.0, (n_false, 2))
    yaw = syaw + math.atan2(R[1, 0], R[0, 0]) + math.radians(rng.uniform(-2.0, 2.0))
    return np.vstack([obs, false]), tr.cones_color[kept], (*start, yaw), CENTRES[path] @ R.T + off


def prior(car_start, layout_start):
    """``layout = A0 @ map + t0`` putting the car's start pose on the layout file's."""
    (mx, my, myaw), (lx, ly, lyaw) = car_start, layout_start
    A0 = _rot(lyaw - myaw)
    return A0, np.array([lx, ly]) - A0 @ [mx, my]


@pytest.mark.parametrize("path", [PACSIM_SKIDPAD, OWN_SKIDPAD], ids=["pacsim", "own"])
def test_skidpad_lines_place_the_circles_from_any_files_cones(path):
    """Issue 24: the project's skidpad file aligned onto PacSim's skidpad (its start 16.68 m
    before the centre, not 15 m; its rings 0.15 m outside the lane, spaced otherwise) left the
    circles ~1.2 m short along the entry, cone to cone. Fitted by the rule's lines, the circle
    centres land within 0.1 m, on PacSim's cones and on the project's own alike."""
    layout = load_track(OWN_SKIDPAD)
    lines = skidpad_lines(layout.cones_xy, layout.start_pose)
    np.testing.assert_allclose(lines.centres, CENTRES[OWN_SKIDPAD], atol=1e-6)
    for seed in range(5):
        obs, color, start, truth = mapped_skidpad(path, seed)
        A0, t0 = prior(start, layout.start_pose)
        al = align_to_lines(obs, lines, A0, t0)
        err = np.hypot(*(al.to_map(lines.centres) - truth).T)
        assert err.max() < 0.1, (seed, err)
        if path == PACSIM_SKIDPAD:  # the cone-to-cone fit this replaces
            old = align_from_prior(obs[:len(color)], color, layout.cones_xy, layout.cones_color, A0, t0)
            assert np.hypot(*(old.to_map(lines.centres) - truth).T).max() > 0.5


def test_line_alignment_leaves_out_cones_seen_only_from_afar():
    """Far looks are seen short: the cones more than 8 m ahead of the start, seen only from
    there and placed 5 % of their range short, pull the circles back by over 0.1 m; given the
    ranges they were seen from, the fit leaves them out and the centres stay within 0.1 m."""
    layout = load_track(OWN_SKIDPAD)
    lines = skidpad_lines(layout.cones_xy, layout.start_pose)
    obs, _, start, truth = mapped_skidpad(OWN_SKIDPAD, 0, n_false=0)
    rel = obs - start[:2]
    far = rel @ [math.cos(start[2]), math.sin(start[2])] > 8.0
    short = obs - 0.05 * rel * far[:, None]
    seen_from = np.where(far, np.hypot(*rel.T), 2.0)
    A0, t0 = prior(start, layout.start_pose)
    pulled = align_to_lines(short, lines, A0, t0)
    assert np.hypot(*(pulled.to_map(lines.centres) - truth).T).max() > 0.1
    kept = align_to_lines(short, lines, A0, t0, seen_from)
    assert np.hypot(*(kept.to_map(lines.centres) - truth).T).max() < 0.1
    with pytest.raises(ValueError, match="cones"):
        align_to_lines(short, lines, A0, t0, np.full(len(short), 8.0))


def test_a_layout_that_is_not_the_rule_skidpad_has_no_skidpad_lines():
    acc = load_track(REPO / "tests" / "data" / "tracks" / "pacsim_acceleration.yaml")
    with pytest.raises(ValueError, match="not the rule skidpad"):
        skidpad_lines(acc.cones_xy, acc.start_pose)
