"""Global map alignment of the skidpad and acceleration layouts from the first cones seen."""

import math

import numpy as np
import pytest

from fsactors.mapping.alignment import align_layout, kabsch, paper_transform
from fsactors.mapping.synthetic import acceleration_layout, skidpad_layout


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


def test_mapper_node_uses_the_aligned_layout():
    import math as m

    from fsactors.actors.base import NodeContext
    from fsactors.actors.mapper import MapperNode
    from fsactors.messages import ConeObservations, VehicleState

    lay = acceleration_layout()
    node = MapperNode("mapper", {"mission": "acceleration", "min_obs": 1, "realign_every": 1})
    node.configure(NodeContext(seed=0))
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
