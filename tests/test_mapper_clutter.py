"""The cone map in clutter: the same maps as the old algorithm (tests/helpers/cone_map_reference.py)
on normal inputs and, with its caps lifted, on a cluttered frame; with its caps, a bounded map and
frame cost for thousands of detections."""

import copy
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fsactors.actors.base import NodeContext
from fsactors.actors.mapper import MapperNode
from fsactors.mapping.cone_map import ConeMapper
from fsactors.mapping.perception_model import PerceptionErrorModel
from fsactors.mapping.synthetic import (circuit_cones, cluttered_frame, lap_poses, random_circuit,
                                        skidpad_layout)
from fsactors.messages import ConeObservations, VehicleState

sys.path.insert(0, str(Path(__file__).parent / "helpers"))
from cone_map_reference import ReferenceConeMapper  # noqa: E402

NO_CAPS = dict(max_obs=10**6, max_new=10**6, max_candidates=10**6, max_cones=10**6)


def skidpad_poses():
    """Into the skidpad along +y, a lap of the right circle (clockwise), one of the left."""
    poses = [(0.0, y, math.pi / 2) for y in np.arange(-18.0, 0.0, 0.5)]
    for a in np.arange(0.0, 2 * np.pi, 0.5 / 9.125):
        poses.append((9.125 + 9.125 * math.cos(np.pi - a), 9.125 * math.sin(np.pi - a),
                      np.pi / 2 - a))
    for a in np.arange(0.0, 2 * np.pi, 0.5 / 9.125):
        poses.append((-9.125 + 9.125 * math.cos(a), 9.125 * math.sin(a), np.pi / 2 + a))
    return poses


def assert_same_map(new, ref):
    a, b = new.snapshot(), ref.snapshot()
    for field in ("xy", "color", "ids", "n_obs", "visible", "nearest"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert (new.merged, new.pruned, new.rejected) == (ref.merged, ref.pruned, ref.rejected)


def feed(mappers, frames):
    """Insert each frame (xy, colours, cov, pose) into every mapper; the frames' associations
    must agree."""
    for xy, color, cov, pose in frames:
        out = [m.insert(xy, color, pose, cov) for m in mappers]
        for o in out[1:]:
            assert np.array_equal(o, out[0])


@pytest.mark.parametrize("case", ["circuit", "circuit_cov_all_looks", "skidpad"])
def test_same_maps_as_the_old_algorithm_on_normal_laps(case):
    """Every frame's associations and the map after each lap are bit for bit the old code's:
    merges, pairs kept apart and ghosts pruned included."""
    kw = {"use_cov": True, "near_window_m": None} if case == "circuit_cov_all_looks" else {}
    if case == "skidpad":
        lay = skidpad_layout()
        cones, col, poses = lay.xy, lay.color, skidpad_poses()
    else:
        circ = random_circuit(3)
        (cones, col), poses = circuit_cones(circ), list(lap_poses(circ, 2))
    model, rng = PerceptionErrorModel(max_range=12.0), np.random.default_rng(4)
    frames = [(*model.observe(cones, col, p, rng)[:3], p) for p in poses]
    new, ref = ConeMapper(**kw), ReferenceConeMapper(**kw)
    feed([new, ref], frames)
    assert_same_map(new, ref)
    assert new.merged > 0 or case == "circuit_cov_all_looks"  # the test exercises merging
    assert new.capped == 0 and new.evicted == 0


@pytest.fixture(scope="module")
def circuit_map():
    """A ~200-cone circuit mapped over one lap (every other pose) by the old mapper and new
    ones: without caps, with the default caps, with room for 400 cones."""
    circ = random_circuit(0, radius=64.0)
    cones, col = circuit_cones(circ)
    poses = list(lap_poses(circ, 2))
    model, rng = PerceptionErrorModel(), np.random.default_rng(0)
    frames = [(*model.observe(cones, col, p, rng)[:3], p) for p in poses]
    maps = {"reference": ReferenceConeMapper(), "uncapped": ConeMapper(**NO_CAPS),
            "capped": ConeMapper(), "small": ConeMapper(max_cones=400)}
    feed(list(maps.values()), frames)
    assert 190 <= maps["capped"].count() <= 215
    return cones, col, poses, maps


def test_300_detections_into_a_200_cone_map_as_the_old_algorithm(circuit_map):
    """With its caps lifted, two frames of 300 detections (the cones in view, the rest false)
    give the old algorithm's associations and map: the index and the arrays change the cost,
    not the result. With its caps, the cones in view get the same associations, and the false
    detections start at most ``max_new`` cones, the nearest."""
    cones, col, poses, maps = circuit_map
    new, ref, capped, first = (copy.deepcopy(maps[k])
                               for k in ("uncapped", "reference", "capped", "reference"))
    rng = np.random.default_rng(11)
    pose = poses[len(poses) // 3]
    frames = [(*cluttered_frame(cones, col, pose, 300, PerceptionErrorModel(), rng), None, pose)
              for _ in range(2)]
    assert all(len(xy) == 300 for xy, *_ in frames)
    n0 = len(capped)
    xy, color, _, _ = frames[0]
    got_capped = capped.insert(xy, color, pose)
    feed([new, ref], frames)
    assert_same_map(new, ref)
    assert len(new) > n0 + 250  # the old algorithm starts a cone for every false detection
    want = first.insert(xy, color, pose)
    real = (want >= 0) & (want < n0)  # matched to a cone mapped before
    assert real.sum() >= 3 and np.array_equal(got_capped[real], want[real])
    started = got_capped >= n0
    assert started.sum() == capped.max_new == len(capped) - n0
    d = np.hypot(*xy.T)
    assert d[started].max() <= d[(got_capped < 0) & (d <= capped.max_range)].min()
    assert capped.capped == (~real & (d <= capped.max_range)).sum() - capped.max_new


def test_5000_detections_bounded_map_and_time(circuit_map):
    """A frame of 5000 detections, then the same frame twice more, then fresh clutter frame after
    frame: the map grows by at most ``max_new`` a frame and never past ``max_cones``, each frame
    finishes well within a generous bound, and the cones mapped before keep their places."""
    cones, col, poses, maps = circuit_map
    m = copy.deepcopy(maps["small"])
    before = m.snapshot()
    rng = np.random.default_rng(5)
    pose = poses[len(poses) // 2]
    xy, color = cluttered_frame(cones, col, pose, 5000, PerceptionErrorModel(), rng)
    frames = [(xy, color)] * 3 + [cluttered_frame(cones, col, pose, 300, PerceptionErrorModel(),
                                                  rng) for _ in range(40)]
    worst = 0.0
    for k, (xy, color) in enumerate(frames):
        n0 = len(m)
        t0 = time.perf_counter()
        m.insert(xy, color, pose)
        worst = max(worst, time.perf_counter() - t0)
        assert len(m) <= min(n0 + m.max_new, m.max_cones)
    assert worst < 2.0
    assert len(m) == m.max_cones and m.evicted > 0 and m.capped > 3 * 4900
    assert (m._wsum[: len(m)] > 0).sum() <= m.max_cones
    # every cone mapped before and out of the clutter's reach is where it was
    after = m.snapshot()
    far = np.hypot(*(before.xy - pose[:2]).T) > 12.0
    d, _ = cKDTree(after.xy).query(before.xy[far])
    assert d.max() < 1e-9


def test_mapper_node_reports_what_the_caps_dropped():
    node = MapperNode("mapper", {"path_mode": "trackdrive", "max_obs": 50, "max_new": 10})
    node.configure(NodeContext(seed=0))
    node.activate()
    node.on_input("state", VehicleState(stamp=0.0, x=0.0, y=0.0, yaw=0.0), 0.0)
    rng = np.random.default_rng(0)
    xy = np.column_stack([rng.uniform(1.0, 7.0, 80), rng.uniform(-2.0, 2.0, 80)])
    node.on_input("cones", ConeObservations(stamp=0.0, xy=xy, color=np.zeros(80, np.int64)), 0.0)
    health = node.health()
    assert health["capped_obs"] == 80 - 10 and health["evicted"] == 0
    assert len(node.mapper) == 10


def test_a_full_map_reuses_removed_slots_then_evicts_weak_cones():
    """At ``max_cones``: the last fresh slots, then a removed cone's, then the weakest
    unconfirmed cones' (fewest looks, oldest first); never one slot for two cones, never a
    confirmed cone or one matched in the frame."""
    m = ConeMapper(max_cones=12, max_new=32, min_obs=2, merge_m=0.0, cone_per_m=0.0,
                   prune_misses=0)
    row = np.column_stack([np.full(10, 3.0), np.arange(10) - 4.5])  # 1 m apart, 3 m ahead
    m.insert(row, np.zeros(10, np.int64), (0.0, 0.0, 0.0))
    m.insert(row[:4], np.zeros(4, np.int64), (0.0, 0.0, 0.0))  # cones 0-3 confirmed
    m._remove(5)  # as a merge or the ghost pruning does
    far = np.column_stack([np.full(5, 7.0), np.arange(5) - 2.0])
    out = m.insert(far, np.zeros(5, np.int64), (0.0, 0.0, 0.0))
    assert sorted(out.tolist()) == [4, 5, 6, 10, 11]  # fresh 10, 11; removed 5; evicted 4, 6
    assert len(m) == 12 and m.evicted == 2 and m.capped == 0
    assert m.count() == 4 and np.allclose(m.snapshot().xy[:, 0], 3.0)
    out = m.insert(np.vstack([row[:1], far + (-2.0, 0.5)]), np.zeros(6, np.int64),
                   (0.0, 0.0, 0.0))
    assert out[0] == 0 and sorted(out[1:].tolist()) == [4, 5, 6, 7, 8]  # the oldest weak ones
    assert len(m) == 12 and m.evicted == 7 and m.count() == 4
