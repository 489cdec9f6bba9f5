"""Cone map over one lap with the paper's perception error model."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fsactors.actors.base import NodeContext
from fsactors.actors.mapper import MapperNode
from fsactors.mapping.cone_map import ConeMapper
from fsactors.mapping.perception_model import PerceptionErrorModel
from fsactors.mapping.synthetic import circuit_cones, lap_poses, random_circuit
from fsactors.messages import ConeColor, ConeMap, ConeObservations, TrackBoundaries, VehicleState


def test_error_model_matches_the_paper():
    m = PerceptionErrorModel()
    blue, yellow = np.array([ConeColor.BLUE]), np.array([ConeColor.YELLOW])
    assert m.bias(np.array([7.0]), yellow)[0] == pytest.approx(-0.5)  # median 0.5 m at 7 m, short
    assert abs(m.bias(np.array([2.0]), yellow)[0]) < 0.1
    assert m.bias(np.array([3.0]), blue)[0] < m.bias(np.array([3.0]), yellow)[0]  # blue closer
    d = np.array([2.0, 4.0, 6.0, 8.0])
    assert np.all(np.diff(np.abs(m.bias(d, yellow))) > 0)  # grows with distance


@pytest.mark.parametrize("seed", [0, 1])
def test_one_lap_map_accuracy_duplicates_colours(seed):
    circ = random_circuit(seed)
    cones, col = circuit_cones(circ)
    model, rng, mapper = PerceptionErrorModel(), np.random.default_rng(seed), ConeMapper()
    seen = np.zeros(len(cones), int)
    for pose in lap_poses(circ):  # 0.25 m per frame: 30 fps at 7.5 m/s
        xy, c, cov, idx = model.observe(cones, col, pose, rng)
        mapper.insert(xy, c, pose, cov)
        seen[idx] += 1
    snap = mapper.snapshot()
    d, nearest_map = cKDTree(snap.xy).query(cones[seen >= 3])
    assert math.sqrt(np.mean(d**2)) <= 0.15
    assert d.max() < 0.4
    _, nearest_true = cKDTree(cones).query(snap.xy)
    assert len(set(nearest_true)) == len(snap.xy)  # no two mapped cones for one true cone
    assert len(snap.xy) <= int((seen > 0).sum())
    assert np.array_equal(snap.color[nearest_map], col[seen >= 3])
    assert snap.visible.sum() <= len(snap.xy) and snap.n_obs.min() >= 2


def test_oval_gate_is_elongated_along_the_ray():
    m = ConeMapper(merge_m=0.0, cone_per_m=0.0)
    m.insert(np.array([[6.0, 0.0]]), [ConeColor.BLUE], (0.0, 0.0, 0.0))
    m.insert(np.array([[6.0 + 0.9, 0.0]]), [ConeColor.BLUE], (0.0, 0.0, 0.0))  # along: same cone
    assert len(m) == 1
    m.insert(np.array([[6.0, 0.9]]), [ConeColor.BLUE], (0.0, 0.0, 0.0))  # across: a new cone
    assert len(m) == 2
    near = ConeMapper(merge_m=0.0, cone_per_m=0.0)
    near.insert(np.array([[1.5, 0.0]]), [ConeColor.BLUE], (0.0, 0.0, 0.0))
    near.insert(np.array([[1.5 + 0.9, 0.0]]), [ConeColor.BLUE], (0.0, 0.0, 0.0))
    assert len(near) == 2  # the gate is smaller near the car


def test_weighted_mean_favours_near_looks_and_map_frame_transform():
    m = ConeMapper(near_window_m=None, min_obs=1)
    # car at (10, 5) facing north: base_link (x fwd, y left) (2, 0) is map (10, 7)
    m.insert(np.array([[2.0, 0.0]]), [ConeColor.YELLOW], (10.0, 5.0, math.pi / 2))
    m.insert(np.array([[4.3, 0.0]]), [ConeColor.YELLOW], (10.0, 3.0, math.pi / 2))  # 0.3 m off
    xy = m.snapshot().xy[0]
    # weights 1/2 and 1/4.3: (7·0.5 + 7.3·0.2326)/(0.7326) = 7.095
    assert xy == pytest.approx([10.0, 7.0 + 0.3 * (1 / 4.3) / (1 / 2 + 1 / 4.3)], abs=1e-9)
    assert m.reference == (10.0, 5.0, math.pi / 2)


def test_bad_observations_rejected_and_counted():
    m = ConeMapper(min_obs=1)
    out = m.insert(np.array([[np.nan, 1.0], [3.0, 1.0], [30.0, 0.0]]), [0, 1, 0], (0, 0, 0))
    assert list(out) == [-1, 0, -1] and m.rejected == 2 and len(m) == 1
    with pytest.raises(ValueError):
        m.insert(np.zeros((2, 2)), [0], (0, 0, 0))
    with pytest.raises(ValueError):
        m.insert(np.zeros((1, 2)), [0], (0, float("nan"), 0))


def test_map_of_hundreds_of_cones_stays_local():
    """In a 400-cone map (5 m apart) a look at one of them is matched to it and starts no cone."""
    m = ConeMapper(min_obs=1)
    grid = np.array([(x, y) for x in range(0, 100, 5) for y in range(0, 100, 5)], float)
    for p in grid:
        m.insert(np.array([[3.0, 0.0]]), [0], (p[0] - 3.0, p[1], 0.0))
    assert len(m) == 400
    x, y = grid[57]
    assert list(m.insert(np.array([[3.05, 0.02]]), [0], (x - 3.0, y, 0.0))) == [57]
    assert len(m) == 400


def test_mapper_node_publishes_map_and_boundaries():
    circ = random_circuit(2)
    cones, col = circuit_cones(circ)
    model, rng = PerceptionErrorModel(p_detect=1.0, p_color_swap=0.0), np.random.default_rng(2)
    node = MapperNode("mapper", {"path_mode": "trackdrive"})
    node.configure(NodeContext(seed=2))
    node.activate()
    x0, y0, yaw0 = circ.start_pose
    poses = [(x0 + k * 0.25 * math.cos(yaw0), y0 + k * 0.25 * math.sin(yaw0), yaw0)
             for k in range(0, 24, 2)] + list(lap_poses(circ, 2)) + list(lap_poses(circ, 2))[:20]
    for k, pose in enumerate(poses):
        t = k / 30.0
        node.on_input("state", VehicleState(stamp=t, trace=(("gnss", t),), x=pose[0], y=pose[1],
                                            yaw=pose[2]), t)
        xy, c, cov, _ = model.observe(cones, col, pose, rng)
        node.on_input("cones", ConeObservations(stamp=t, trace=(("camera", t),), xy=xy, color=c,
                                                cov=cov), t)
    out = dict(node.drain()[-2:])
    cmap, bnd = out["map"], out["boundaries"]
    assert isinstance(cmap, ConeMap) and isinstance(bnd, TrackBoundaries)
    assert dict(bnd.trace).keys() == {"camera", "gnss"}
    assert bnd.loop_closed
    assert len(bnd.left) >= len(circ.left) - 1 and len(bnd.right) >= len(circ.right) - 1
    # each side starts at its big orange cone on the start line, then its first cone
    assert np.hypot(*(bnd.left[0] - circ.orange[0])) < 0.4
    assert np.hypot(*(bnd.left[1] - circ.left[0])) < 0.4
    assert np.hypot(*(bnd.right[0] - circ.orange[1])) < 0.4
    assert node.health()["cones"] == len(cmap.xy)


def test_mapper_places_a_late_frame_where_it_was_seen():
    """A frame stamped 0.1 s before the latest state (perception latency) is placed with the
    pose at its stamp: at 15 m/s the latest pose would put the cone 1.5 m too far ahead."""
    node = MapperNode("mapper", {"path_mode": "trackdrive", "min_obs": 1})
    node.configure(NodeContext(seed=0))
    node.activate()
    for k in range(30):  # 15 m/s along +x, states at 100 Hz
        t = k * 0.01
        node.on_input("state", VehicleState(stamp=t, x=15.0 * t, v=15.0), t)
    seen_at = 0.185  # between two states: interpolated
    node.on_input("cones", ConeObservations(stamp=seen_at, xy=np.array([[5.0, 2.0]]),
                                            color=np.array([ConeColor.BLUE])), 0.29)
    cmap = dict(node.drain())["map"]
    assert cmap.xy[0] == pytest.approx([15.0 * seen_at + 5.0, 2.0])


def test_a_ghost_seen_only_from_far_is_pruned_when_the_car_gets_near():
    """A cone mapped from 8 m with a 1.5 m short range, then the real cone seen from near: the
    far-only ghost is never matched in the near view and is removed; the real cone stays, also
    when one of its near looks is missed."""
    m = ConeMapper(min_obs=1, prune_misses=3)
    m.insert(np.array([[6.5, 0.0]]), [0], (0.0, 0.0, 0.0))  # true cone at 8 m, seen at 6.5 m
    m.insert(np.array([[6.5, 0.0]]), [0], (0.0, 0.0, 0.0))
    assert len(m.snapshot().xy) == 1
    for k in range(6):  # near looks: the cone where it is, 4.5 ... 3.25 m ahead
        x = 3.5 + 0.25 * k
        seen = np.array([[8.0 - x, 0.0]]) if k != 2 else np.zeros((0, 2))
        m.insert(seen, [0] * len(seen), (x, 0.0, 0.0))
    snap = m.snapshot()
    assert m.pruned == 1 and len(snap.xy) == 1
    assert snap.xy[0] == pytest.approx([8.0, 0.0])


def test_two_cones_seen_in_one_frame_stay_two_cones():
    """The big orange pairs at the timing line stand 1 m apart: seen along the ray from 6 m they
    fall inside each other's gates, but two observations in one frame are two cones (they used
    to be folded into one midway, 0.5 m from either)."""
    m = ConeMapper(min_obs=1)
    pair = np.array([[6.0, 0.1], [7.0, -0.1]])
    for _ in range(10):
        m.insert(pair, [ConeColor.LARGE_ORANGE] * 2, (0.0, 0.0, 0.0))
    snap = m.snapshot()
    assert m.merged == 0 and len(snap.xy) == 2
    assert np.allclose(np.sort(snap.xy[:, 0]), [6.0, 7.0])


def test_two_cones_seen_together_stay_two_when_a_frame_sees_one():
    """The same pair, then frames that see only the nearer cone (the other missed, or out of
    the field of view): the pair is not folded into one (it was, 0.4 m from the cone behind,
    and the global line of a short trackdrive then clipped that cone). A duplicate never seen
    together with its cone is still folded."""
    m = ConeMapper(min_obs=1)
    pair = np.array([[6.0, 0.1], [7.0, -0.1]])
    for _ in range(3):
        m.insert(pair, [ConeColor.LARGE_ORANGE] * 2, (0.0, 0.0, 0.0))
    for _ in range(5):
        m.insert(pair[:1], [ConeColor.LARGE_ORANGE], (0.0, 0.0, 0.0))
    snap = m.snapshot()
    assert m.merged == 0 and np.allclose(np.sort(snap.xy[:, 0]), [6.0, 7.0])

    dup = ConeMapper(min_obs=1)
    dup.insert(np.array([[6.0, 0.0]]), [ConeColor.BLUE], (0.0, 0.0, 0.0))  # far: 0.9 m off
    dup.insert(np.array([[2.0, 0.9]]), [ConeColor.BLUE], (4.0, 0.0, 0.0))  # near: outside its gate
    assert dup.merged == 1 and np.allclose(dup.snapshot().xy, [[6.0, 0.9]])


def _drive_lap(node, circ, model, rng, poses, extra=None):
    """Feed ``poses`` at 30 Hz (state, then that pose's observations plus ``extra(k, pose)``
    base_link xy/colours); returns every output (port, message)."""
    cones, col = circuit_cones(circ)
    out = []
    for k, pose in enumerate(poses):
        t = k / 30.0
        node.on_input("state", VehicleState(stamp=t, x=pose[0], y=pose[1], yaw=pose[2]), t)
        xy, c, cov, _ = model.observe(cones, col, pose, rng)
        if extra is not None and (more := extra(k, pose)) is not None:
            xy, c, cov = np.vstack([xy, more[0]]), np.r_[c, more[1]], None
        node.on_input("cones", ConeObservations(stamp=t, xy=xy, color=c,
                                                cov=cov if cov is not None else np.zeros((0, 2, 2))), t)
        out += node.drain()
    return out


def test_after_loop_closure_the_boundaries_leave_out_cones_seen_only_from_far():
    """A blue ghost (seen twice, only from 7 m) just inside the left boundary after the loop has
    closed: it is in the map and in an ordering of all cones, but not in the boundaries, which
    are ordered from the cones seen from within ``confirm_range_m``."""
    circ = random_circuit(2)
    model = PerceptionErrorModel(p_detect=1.0, p_color_swap=0.0)
    laps = list(lap_poses(circ, 2))
    poses = laps + laps[:10]
    i = len(laps) + 6  # the ghost is seen from this pose and the next
    x, y, yaw = poses[i]
    d = np.hypot(*(circ.left - (x, y)).T)
    ahead = [j for j in np.argsort(np.abs(d - 7.0)) if np.cos(
        math.atan2(*(circ.left[j] - (x, y))[::-1]) - yaw) > 0.7][0]
    a, b = circ.left[ahead], circ.left[(ahead + 1) % len(circ.left)]
    u = (b - a) / np.hypot(*(b - a))
    ghost = 0.5 * (a + b) + 0.6 * np.array([u[1], -u[0]])  # 0.6 m inside, between two cones

    def extra(k, pose):
        if k not in (i, i + 1):
            return None
        px, py, pyaw = pose
        rel = ghost - (px, py)
        c, s = math.cos(pyaw), math.sin(pyaw)
        return np.array([[c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]]]), [ConeColor.BLUE]

    results = {}
    for confirm in (4.0, None):
        node = MapperNode("mapper", {"path_mode": "trackdrive", "confirm_range_m": confirm})
        node.configure(NodeContext(seed=2))
        node.activate()
        out = _drive_lap(node, circ, model, np.random.default_rng(2), poses[: i + 3], extra)
        cmap = [m for p, m in out if p == "map"][-1]
        bnd = [m for p, m in out if p == "boundaries"][-1]
        assert bnd.loop_closed
        assert np.hypot(*(cmap.xy - ghost).T).min() < 0.3  # the ghost is mapped
        results[confirm] = np.hypot(*(bnd.left - ghost).T).min()
    assert results[None] < 0.3 < results[4.0]


def test_far_looks_map_apart_until_the_loop_closes():
    """With ``far_range_m`` the far looks (8-14 m) go into a second map only: ``map`` and
    ``boundaries`` are those of a mapper without it, ``far_boundaries`` reaches farther ahead, and it
    stops once the loop is closed (the global line needs no horizon)."""
    circ = random_circuit(2)
    model = PerceptionErrorModel(max_range=15.0)
    poses = list(lap_poses(circ, 2)) + list(lap_poses(circ, 2))[:20]
    runs = {}
    for la in (None, 14.0):
        node = MapperNode("mapper", {"path_mode": "trackdrive", "far_range_m": la})
        node.configure(NodeContext(seed=2))
        node.activate()
        runs[la] = _drive_lap(node, circ, model, np.random.default_rng(2), poses)
    plain = [(p, m) for p, m in runs[14.0] if p != "far_boundaries"]
    assert len(plain) == len(runs[None]) and not any(p == "far_boundaries" for p, _ in runs[None])
    for (p0, m0), (p1, m1) in zip(runs[None], plain):
        assert p0 == p1 and np.array_equal(m0.left if p0 == "boundaries" else m0.xy,
                                           m1.left if p1 == "boundaries" else m1.xy)
    reach = {"boundaries": [], "far_boundaries": []}
    closed = False
    for port, msg in runs[14.0]:
        if port == "boundaries":
            closed = msg.loop_closed
        if port in reach and not closed and len(msg.left) and len(msg.right):
            k = int(round(msg.stamp * 30.0))
            x, y, yaw = poses[k]
            rel = np.vstack([msg.left, msg.right]) - (x, y)
            rel = rel[np.hypot(*rel.T) < 16.0]  # this stretch, not the far side of the circuit
            reach[port].append(float((rel @ (math.cos(yaw), math.sin(yaw))).max(initial=0.0)))
        if port == "far_boundaries":
            assert not closed  # none after loop closure
    assert closed
    assert np.median(reach["far_boundaries"]) > np.median(reach["boundaries"]) + 2.0
