"""Synthetic stereo camera: projection, ground-truth boxes, stereo consistency, datasets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsactors.hw.stereo import CameraMount, StereoDepth, box_depth, load_camera_config
from fsactors.messages import ConeColor
from fsactors.sim.camera import CONE_MODELS, RenderParams, StereoRenderer, render_dataset

CFG = load_camera_config("zed2i")
CAL = CFG.calibration
CLEAN = RenderParams(noise_sigma=0.0, blur_sigma_px=0.0, antialias=False, backgrounds=0,
                     lighting_jitter=0.0)


def renderer(mount=None, params=CLEAN, seed=0, calib=CAL):
    return StereoRenderer(calib, np.random.default_rng(seed), mount or CFG.mount, params)


def test_cone_projects_where_the_pinhole_model_says():
    m = CameraMount(x=0.5, y=0.0, z=1.0, pitch=0.0)
    r = renderer(m)
    x, y = 6.5, 1.0
    _, _, gt = r.render([[x, y]], [ConeColor.BLUE])
    (x1, y1, x2, y2), = gt.boxes
    cone = CONE_MODELS[ConeColor.BLUE]
    d = x - m.x
    assert 0.5 * (x1 + x2) == pytest.approx(CAL.cx - CAL.fx * (y - m.y) / d, abs=1.0)
    # bottom: front edge of the base plate on the ground; top: the cone's tip
    assert y2 == pytest.approx(CAL.cy + CAL.fy * m.z / (d - cone.plate / 2), abs=1.0)
    assert y1 == pytest.approx(CAL.cy + CAL.fy * (m.z - cone.height) / (d - cone.r_top), abs=1.0)
    # sides: the outermost corners of the square base plate
    h = cone.plate / 2
    u_corners = [CAL.cx - CAL.fx * (y + sy - m.y) / (d + sx) for sx in (-h, h) for sy in (-h, h)]
    assert x1 == pytest.approx(min(u_corners), abs=0.5)
    assert x2 == pytest.approx(max(u_corners), abs=0.5)
    assert gt.classes.tolist() == [ConeColor.BLUE]
    assert gt.xy_base.tolist() == [[x, y]]
    assert gt.range_m[0] == pytest.approx(math.hypot(d, y - m.y))


def test_pitched_camera_projection():
    pitch = math.radians(8.0)
    m = CameraMount(x=0.3, y=0.1, z=1.2, pitch=pitch)
    r = renderer(m)
    for dist in (2.0, 5.0, 12.0):
        uv, z = r.project(np.array([[m.x + dist, m.y, 0.0]]))
        below = math.atan2(m.z, dist) - pitch  # angle below the optical axis
        assert uv[0, 1] == pytest.approx(CAL.cy + CAL.fy * math.tan(below), abs=1e-6)
        assert uv[0, 0] == pytest.approx(CAL.cx, abs=1e-6)
        assert z[0] == pytest.approx(math.hypot(dist, m.z) * math.cos(below), rel=1e-9)
    # the right eye sees the same point fx·B/z pixels further left, same row
    p = np.array([[7.0, -1.3, 0.2]])
    (ul, vl), = r.project(p, eye=0)[0]
    (ur, vr), = r.project(p, eye=1)[0]
    zl = r.project(p, eye=0)[1][0]
    assert ul - ur == pytest.approx(CAL.fx * CAL.baseline_m / zl, rel=1e-9)
    assert vl == pytest.approx(vr, abs=1e-9)


def test_gt_boxes_enclose_drawn_cone_pixels():
    r = renderer()
    xy = np.array([[4.0, 1.5], [7.0, -2.0], [11.0, 2.2], [5.5, -0.4], [9.0, 0.5]])
    col = np.array([ConeColor.BLUE, ConeColor.YELLOW, ConeColor.ORANGE, ConeColor.LARGE_ORANGE,
                    ConeColor.UNKNOWN])
    empty, _, _ = r.render(np.zeros((0, 2)), [])
    left, right, gt = r.render(xy, col)
    assert len(gt.boxes) == 5
    assert sorted(gt.classes.tolist()) == sorted(col.tolist())
    assert np.all(np.diff(gt.depth_m) > 0)  # nearest first
    drawn = np.any(left != empty, axis=2)
    inside = np.zeros_like(drawn)
    for x1, y1, x2, y2 in gt.boxes:
        # the box plus one pixel of rasterisation rounding
        u0, v0, u1, v1 = int(x1) - 1, int(y1) - 1, int(np.ceil(x2)) + 2, int(np.ceil(y2)) + 2
        inside[v0:v1, u0:u1] = True
        # tight: the drawn cone touches all four sides of its box (within a pixel)
        ys, xs = np.nonzero(drawn[v0:v1, u0:u1])
        assert xs.min() <= 2 and ys.min() <= 2
        assert xs.max() >= (u1 - u0) - 4 and ys.max() >= (v1 - v0) - 4
    assert drawn.sum() > 2000 and not np.any(drawn & ~inside)
    # colours: the lower half of the blue cone's box is blue (B > R), the yellow one's yellow
    for cls, check in ((ConeColor.BLUE, lambda px: px[0] > px[2] + 60),
                       (ConeColor.YELLOW, lambda px: px[2] > px[0] + 60)):
        x1, y1, x2, y2 = gt.boxes[gt.classes.tolist().index(cls)].astype(int)
        cx = (x1 + x2) // 2
        assert check(left[int(y1 + 0.75 * (y2 - y1)) - 2, cx].astype(int))


def test_culling_and_occlusion():
    r = renderer(CameraMount(x=0.5, y=0.0, z=0.3, pitch=0.0))  # eye level with the cones
    xy = np.array([[-3.0, 0.0],  # behind the car
                   [60.0, 0.0],  # beyond max_range_m
                   [3.0, 20.0],  # outside the field of view
                   [3.0, 0.0],  # in front ...
                   [9.5, 0.0],  # ... hides most of this one
                   [9.0, 1.5],  # visible beside it
                   [np.nan, 1.0]])  # malformed: dropped
    _, _, gt = r.render(xy, [ConeColor.BLUE] * 7)
    assert gt.xy_base.tolist() == [[3.0, 0.0], [9.0, 1.5]]
    assert gt.visible.min() > 0.9
    r.params = r.params.model_copy(update={"min_visible_frac": 0.0})
    _, _, gt = r.render(xy, [ConeColor.BLUE] * 7)
    assert gt.xy_base.tolist() == [[3.0, 0.0], [9.0, 1.5], [9.5, 0.0]]
    assert gt.visible[2] < 0.3
    with pytest.raises(ValueError, match="colours"):
        r.render(xy, [ConeColor.BLUE])


def test_rendered_cone_stereo_depth_near_true_depth():
    r = renderer(params=RenderParams(backgrounds=0), seed=3)
    xy = np.array([[4.0, 1.2], [6.0, -1.5], [9.0, 1.8]])
    left, right, gt = r.render(xy, [ConeColor.BLUE, ConeColor.YELLOW, ConeColor.ORANGE])
    depth = StereoDepth(CAL, CFG.sgbm).depth(left, right)
    assert len(gt.boxes) == 3
    for box, z in zip(gt.boxes, gt.depth_m):
        est = box_depth(depth, box)
        assert est == pytest.approx(z, rel=0.08)


def test_ground_is_consistent_between_eyes():
    """A textured ground plane: SGBM on the ground in front recovers the ground's depth."""
    m = CFG.mount
    r = renderer(params=RenderParams(backgrounds=0), seed=5)
    left, right, _ = r.render(np.zeros((0, 2)), [])
    depth = StereoDepth(CAL, CFG.sgbm).depth(left, right)
    for v in (560, 650):
        below = math.atan2(v - CAL.cy, CAL.fy) + m.pitch  # ray angle below horizontal
        z_true = m.z / math.sin(below) * math.cos(below - m.pitch)
        row = depth[v - 3:v + 4, 400:880]
        assert np.isfinite(row).mean() > 0.8
        assert np.nanmedian(row) == pytest.approx(z_true, rel=0.05)


def test_same_seed_same_images():
    xy = np.array([[5.0, 1.0], [8.0, -1.0]])
    a = renderer(params=RenderParams(), seed=11).render(xy, [0, 1], car_pose_map=(3.0, 4.0, 0.5))
    b = renderer(params=RenderParams(), seed=11).render(xy, [0, 1], car_pose_map=(3.0, 4.0, 0.5))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    c = renderer(params=RenderParams(), seed=12).render(xy, [0, 1], car_pose_map=(3.0, 4.0, 0.5))
    assert not np.array_equal(a[0], c[0])


def test_render_dataset():
    images, labels = render_dataset(6, np.random.default_rng(0), size=(320, 320))
    assert images.shape == (6, 320, 320, 3) and images.dtype == np.uint8
    assert len(labels) == 6
    n_boxes = sum(len(lb.boxes) for lb in labels)
    assert n_boxes >= 30
    for lb in labels:
        assert np.all(lb.boxes[:, 0] >= 0) and np.all(lb.boxes[:, 2] <= 320)
        assert np.all(lb.boxes[:, 1] >= 0) and np.all(lb.boxes[:, 3] <= 320)
        assert np.all(lb.boxes[:, 2] > lb.boxes[:, 0]) and np.all(lb.boxes[:, 3] > lb.boxes[:, 1])
        assert set(lb.classes.tolist()) <= {int(c) for c in ConeColor}
    classes = np.concatenate([lb.classes for lb in labels])
    assert {ConeColor.BLUE, ConeColor.YELLOW} <= set(classes.tolist())
    again, _ = render_dataset(6, np.random.default_rng(0), size=(320, 320))
    assert np.array_equal(images, again)


def test_renderer_refuses_raw_calibration():
    raw = CAL.model_copy(update={"distortion_left": (0.1, 0.0, 0.0, 0.0)})
    with pytest.raises(ValueError, match="rectified"):
        StereoRenderer(raw, np.random.default_rng(0))
