"""Pinhole positioning: box + depth → cone position in base_link, covariance by distance."""

from __future__ import annotations

import numpy as np
import pytest

from fsactors.actors.base import NodeContext
from fsactors.actors.positioning import PositioningNode
from fsactors.hw.stereo import StereoDepth, boxes_depth, load_camera_config
from fsactors.messages import ConeColor, TrackedDetections
from fsactors.perception.positioning import CONE_HEIGHT_M, ConePositioner, PinholeCamera
from fsactors.sim.camera import StereoRenderer

CFG = load_camera_config("zed2i")
CAM = PinholeCamera.from_config(CFG.calibration, CFG.mount)


def test_projection_matches_renderer_and_roundtrips():
    renderer = StereoRenderer(CFG.calibration, np.random.default_rng(0), CFG.mount)
    pts = np.array([[5.0, 1.0, 0.1], [12.0, -3.0, 0.3], [3.0, 0.0, 0.0]])
    uv, z = CAM.project(pts)
    uv_r, z_r = renderer.project(pts)
    np.testing.assert_allclose(uv, uv_r, atol=1e-9)
    np.testing.assert_allclose(z, z_r, atol=1e-9)
    np.testing.assert_allclose(CAM.backproject(uv, z), pts, atol=1e-9)
    # straight ahead on the optical axis: the principal point
    ahead = CAM.position + 10.0 * CAM.rotation[2]
    np.testing.assert_allclose(CAM.project(ahead[None])[0][0], [CFG.calibration.cx,
                                                                 CFG.calibration.cy])


def _box_of(xy, cls=ConeColor.BLUE):
    """Exact image box of a cone standing at base_link ``xy`` (its axis) and the axis depth."""
    h = CONE_HEIGHT_M[cls]
    r = 0.1
    ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    ring = np.column_stack([np.cos(ang) * r, np.sin(ang) * r])
    pts = np.vstack([np.column_stack([xy + ring, np.full(16, z)]) for z in (0.0, h)])
    uv, _ = CAM.project(pts)
    _, z_axis = CAM.project(np.array([[*xy, 0.25 * h]]))
    return np.array([*uv.min(axis=0), *uv.max(axis=0)]), float(z_axis[0])


@pytest.mark.parametrize("source", ["stereo", "fused"])
def test_locate_exact_depth(source):
    pos = ConePositioner(CAM, CFG.calibration.baseline_m, depth_source=source,
                         surface_offset_m=0.0)
    truth = np.array([[4.0, 1.5], [8.0, -2.0], [15.0, 3.0]])
    boxes, depths = zip(*(_box_of(t) for t in truth))
    out = pos.locate(np.array(boxes), np.array(depths), np.zeros(3, np.int64))
    assert out.valid.all()
    err = np.linalg.norm(out.xy - truth, axis=1)
    assert err.max() < (0.05 if source == "stereo" else 0.25), err
    # covariance: symmetric positive definite, growing with distance, elongated along the ray
    sig = np.sqrt(np.linalg.eigvalsh(out.cov))
    assert np.all(sig > 0) and np.all(np.diff(sig[:, 1]) > 0)
    r3 = out.xy[2] - CAM.position[:2]
    along = r3 @ out.cov[2] @ r3 / (r3 @ r3)
    assert along > 3 * (np.linalg.det(out.cov[2]) / along)  # ray variance ≫ lateral variance


def test_size_depth_and_invalid_inputs():
    pos = ConePositioner(CAM, depth_source="size", surface_offset_m=0.0)
    box, z = _box_of(np.array([10.0, 0.0]), ConeColor.LARGE_ORANGE)
    z_sz = pos.size_depth(box[None], np.array([ConeColor.LARGE_ORANGE]))[0]
    assert abs(z_sz - z) / z < 0.05
    # the same box read as a small cone is 0.325/0.505 as far
    z_small = pos.size_depth(box[None], np.array([ConeColor.BLUE]))[0]
    assert z_small == pytest.approx(z_sz * 0.325 / 0.505)
    st = ConePositioner(CAM, depth_source="stereo")
    out = st.locate(np.array([box, box, [np.nan, 0, 1, 1]]), np.array([np.nan, 0.1, 5.0]),
                    np.zeros(3, np.int64))
    assert out.valid.tolist() == [False, False, False] and np.isnan(out.xy).all()
    with pytest.raises(ValueError, match="depths"):
        st.locate(np.array([box]), np.array([1.0, 2.0]), np.zeros(1))


def test_rendered_stereo_scene_positions():
    """Render a stereo pair, SGBM depth per ground-truth box, position against the truth."""
    renderer = StereoRenderer(CFG.calibration, np.random.default_rng(3), CFG.mount)
    truth_xy = np.array([[4.0, 1.8], [6.0, -1.8], [7.0, 1.6], [5.0, -3.5]])
    left, right, gt = renderer.render(truth_xy, np.array([0, 1, 0, 2]))
    depth = StereoDepth(CFG.calibration, CFG.sgbm).depth(left, right)
    d = boxes_depth(depth, gt.boxes)
    out = ConePositioner(CAM, CFG.calibration.baseline_m, "stereo").locate(gt.boxes, d, gt.classes)
    assert out.valid.all()
    err = np.linalg.norm(out.xy - gt.xy_base, axis=1)
    assert np.median(err) < 0.2 and err.max() < 0.4, err


def test_positioning_node():
    node = PositioningNode("positioning", {"depth_source": "stereo"})
    node.configure(NodeContext())
    node.activate()
    box, z = _box_of(np.array([6.0, 1.0]))
    half = CFG.calibration.scaled(640, 360)
    msg = TrackedDetections(stamp=2.0, trace=(("cam", 2.0),), boxes=np.array([box, box / 2]),
                            classes=np.array([0, 0]), scores=np.array([0.9, 0.9]),
                            image_size=(1280, 720), track_ids=np.array([1, 2]),
                            depth_m=np.array([z, np.nan]))
    node.on_input("tracked", msg, now=2.01)
    (port, cones), = node.drain()
    assert port == "cones" and cones.trace == (("cam", 2.0),) and cones.stamp == 2.0
    assert len(cones.xy) == 1 and node.health()["no_depth"] == 1
    assert np.linalg.norm(cones.xy[0] - [6.0, 1.0]) < 0.1
    # half-resolution detections: the calibration is scaled to the image size
    node.on_input("tracked", TrackedDetections(
        stamp=2.1, boxes=(box / 2)[None] - 0.25, classes=np.array([0]),
        scores=np.array([0.9]), image_size=(half.width, half.height),
        track_ids=np.array([1]), depth_m=np.array([z])), now=2.1)
    (_, cones2), = node.drain()
    assert np.linalg.norm(cones2.xy[0] - cones.xy[0]) < 0.05
