"""Stereo calibration loading, rectification, SGBM depth and per-box depth."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from fsactors.hw.stereo import (
    BoxStereo,
    CalibrationError,
    Rectifier,
    SgbmParams,
    StereoCalibration,
    StereoDepth,
    box_depth,
    boxes_depth,
    load_calibration,
    load_camera_config,
    sanitize_depth,
)

GOOD = """
calibration: {width: 640, height: 360, fx: 224.0, fy: 224.0, cx: 319.5, cy: 179.5, baseline_m: 0.12}
sgbm: {num_disparities: 32, downscale: 1}
mount: {x: 0.5, y: 0.06, z: 1.1, pitch: 0.1}
"""


def write(tmp_path, text, name="cam.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_zed2i_config_is_coherent():
    cfg = load_camera_config("zed2i")
    c = cfg.calibration
    assert (c.width, c.height, c.baseline_m) == (1280, 720, 0.12)
    assert math.degrees(c.hfov_rad) == pytest.approx(110.0, abs=1.0)
    assert not c.needs_rectification
    assert c.disparity_px(5.0) == pytest.approx(10.752)
    # the SGBM range reaches the nearest visible ground (~1 m) and out to 40 m
    assert c.fx * c.baseline_m / (cfg.sgbm.num_disparities * cfg.sgbm.downscale) < 1.0
    assert cfg.sgbm.max_depth_m >= 30.0


def test_good_file_loads(tmp_path):
    cfg = load_camera_config(write(tmp_path, GOOD))
    assert cfg.calibration.fx == 224.0 and cfg.sgbm.num_disparities == 32
    assert cfg.mount.z == 1.1
    assert load_calibration(write(tmp_path, GOOD)).K[0, 2] == 319.5


@pytest.mark.parametrize(
    "text, key",
    [
        (GOOD.replace("fx: 224.0", "fx: -3"), "calibration.fx"),
        (GOOD.replace(", baseline_m: 0.12", ""), "calibration.baseline_m"),
        (GOOD.replace("cx: 319.5", "cx: 900"), "calibration"),
        (GOOD.replace("num_disparities: 32", "num_disparities: 50"), "sgbm.num_disparities"),
        (GOOD.replace("downscale: 1", "downscale: 1, block_sz: 3"), "sgbm.block_sz"),
        (GOOD.replace("pitch: 0.1", "pitch: abc"), "mount.pitch"),
        (GOOD.replace("baseline_m: 0.12", "baseline_m: 0.12, distortion_left: [0.1, 0.2]"),
         "calibration.distortion_left"),
    ],
)
def test_bad_values_name_file_and_key(tmp_path, text, key):
    p = write(tmp_path, text)
    with pytest.raises(CalibrationError) as e:
        load_camera_config(p)
    assert str(p) in str(e.value) and f"key '{key}" in str(e.value)


def test_malformed_and_missing_files(tmp_path):
    for text in ("calibration: [1, 2", "- just\n- a list\n"):
        p = write(tmp_path, text)
        with pytest.raises(CalibrationError, match=str(p)):
            load_camera_config(p)
    with pytest.raises(CalibrationError, match="not found"):
        load_camera_config(tmp_path / "nope.yaml")


def textured_pair(calib: StereoCalibration, depth_m: float, seed: int = 0):
    """A fronto-parallel textured plane at ``depth_m``: right(x) = left(x + fx·B/Z)."""
    rng = np.random.default_rng(seed)
    tex = rng.integers(0, 256, (calib.height, calib.width + 64), dtype=np.uint8)
    tex = cv2.GaussianBlur(tex, (0, 0), 1.2)
    left = np.ascontiguousarray(tex[:, : calib.width])
    d = calib.disparity_px(depth_m)
    m = np.array([[1.0, 0.0, d], [0.0, 1.0, 0.0]])
    right = cv2.warpAffine(tex, m, (calib.width, calib.height),
                           flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP)
    return cv2.cvtColor(left, cv2.COLOR_GRAY2BGR), cv2.cvtColor(right, cv2.COLOR_GRAY2BGR), d


@pytest.mark.parametrize("size, depth_m", [((1280, 720), 5.0), ((640, 360), 3.0)])
def test_sgbm_textured_plane_depth_within_5_percent(size, depth_m):
    cfg = load_camera_config("zed2i")
    calib = cfg.calibration.scaled(*size)
    left, right, d = textured_pair(calib, depth_m)
    assert d == pytest.approx(calib.fx * 0.12 / depth_m)
    sd = StereoDepth(calib, cfg.sgbm)
    depth = sd.depth(left, right)
    assert depth.dtype == np.float32 and depth.shape == (size[1], size[0])
    ndisp = cfg.sgbm.num_disparities
    roi = depth[40:-40, ndisp + 10: -20]
    valid = np.isfinite(roi)
    assert valid.mean() > 0.9
    assert abs(np.median(roi[valid]) - depth_m) < 0.05 * depth_m
    assert np.percentile(np.abs(roi[valid] - depth_m), 90) < 0.08 * depth_m
    # columns with no possible match (left border) are NaN, not a made-up depth
    assert np.isnan(depth[:, :8]).all()


def test_sgbm_half_resolution_matching():
    calib = load_calibration("zed2i").scaled(640, 360)
    left, right, _ = textured_pair(calib, 2.0)  # 13.4 px at full, 6.7 px at matching resolution
    depth = StereoDepth(calib, SgbmParams(num_disparities=32, downscale=2)).depth(left, right)
    assert depth.shape == (360, 640)
    roi = depth[40:-40, 80:-20]
    assert abs(np.nanmedian(roi) - 2.0) < 0.08 * 2.0 and np.isfinite(roi).mean() > 0.9


@pytest.mark.parametrize("depth_m", [3.0, 7.0, 12.0])
def test_box_stereo_matches_each_box_to_sub_pixel(depth_m):
    calib = load_calibration("zed2i")
    left, right, d = textured_pair(calib, depth_m, seed=2)
    left[300:360, 900:960] = right[300:360, 900:960] = 90  # a flat patch: nothing to match
    boxes = np.array([[400.0, 300, 412, 324], [640, 500, 700, 620], [70, 100, 90, 140],
                      [900, 300, 960, 360], [500, 10, 500, 40], [np.nan, 0, 10, 10]])
    bs = BoxStereo(calib)
    depth = bs.depth(left, right, boxes)
    np.testing.assert_allclose(depth[:3], depth_m, rtol=0.02)  # 4.5 px at 12 m: ±0.09 px
    assert np.isnan(depth[3:]).all()
    assert bs.counts == {"matched": 3, "low_score": 0, "at_limit": 0, "flat": 1, "outside": 2}


def test_box_stereo_rejects_what_it_cannot_match():
    calib = load_calibration("zed2i").scaled(640, 360)
    left, right, _ = textured_pair(calib, 0.3)  # nearer than min_depth_m: beyond the search
    other = np.random.default_rng(9).integers(0, 256, left.shape, dtype=np.uint8)
    bs = BoxStereo(calib, min_depth_m=0.8)
    box = np.array([[300.0, 150, 330, 200]])
    assert np.isnan(bs.depth(left, right, box)).all()
    assert np.isnan(bs.depth(left, other, box)).all()  # no correlation: low score
    assert bs.counts["at_limit"] + bs.counts["low_score"] == 2 and bs.counts["matched"] == 0
    with pytest.raises(ValueError, match="640x360"):
        bs.depth(np.zeros((720, 1280, 3), np.uint8), np.zeros((720, 1280, 3), np.uint8), box)
    with pytest.raises(ValueError, match="one shape"):
        bs.depth(left, right[:, :100], box)
    with pytest.raises(ValueError, match="min_depth_m"):
        BoxStereo(calib, min_depth_m=5.0, max_depth_m=2.0)


def test_stereo_depth_rejects_wrong_images():
    calib = load_calibration("zed2i").scaled(320, 180)
    sd = StereoDepth(calib, SgbmParams(num_disparities=16, downscale=1))
    ok = np.zeros((180, 320, 3), np.uint8)
    with pytest.raises(ValueError, match="640x180"):
        sd.depth(np.zeros((180, 640, 3), np.uint8), ok)
    with pytest.raises(ValueError, match="uint8"):
        sd.depth(ok.astype(np.float32), ok)


def test_box_depth_lower_part_median():
    depth = np.full((100, 100), 20.0, np.float32)  # background
    depth[60:80, 40:60] = 5.0  # lower half of the cone box
    depth[70, 45:50] = np.nan
    depth[75, 50] = 0.0  # invalid value from an SDK
    box = (40, 40, 60, 80)  # x1, y1, x2, y2; upper half shows background at 20 m
    assert box_depth(depth, box) == pytest.approx(5.0)
    # the whole box is mostly background: the lower part matters
    assert box_depth(depth, box, lower_fraction=1.0, width_fraction=1.0) == pytest.approx(20.0)
    # from a disparity image: median disparity 10 px -> fx·B/10
    calib = load_calibration("zed2i")
    disp = np.where(np.isfinite(depth), 10.0, np.nan).astype(np.float32)
    assert box_depth(disp, box, disparity_calib=calib) == pytest.approx(448.0 * 0.12 / 10.0)


def test_boxes_depth_bad_boxes_are_nan():
    depth = np.full((50, 50), 3.0, np.float32)
    depth[:, 30:] = np.nan
    boxes = np.array([[0, 0, 20, 20], [35, 0, 45, 20], [10, 10, 5, 20], [np.nan, 0, 5, 5],
                      [60, 60, 80, 80], [-10, -10, 5, 5]], float)
    out = boxes_depth(depth, boxes)
    assert out[0] == pytest.approx(3.0)
    assert np.isnan(out[1:5]).all()  # no valid pixels, inverted, NaN box, outside
    assert out[5] == pytest.approx(3.0)  # partly outside: clipped
    with pytest.raises(ValueError):
        boxes_depth(np.zeros((5, 5, 3)), boxes)


def test_sanitize_sdk_depth():
    raw = np.array([[1.5, np.inf, -np.inf], [0.0, np.nan, 50.0]], np.float64)
    d = sanitize_depth(raw, 0.3, 40.0)
    assert d.dtype == np.float32
    assert d[0, 0] == pytest.approx(1.5) and np.isnan(d.ravel()[1:]).all()
    with pytest.raises(ValueError):
        sanitize_depth(np.zeros(4))


def test_rectifier_undoes_lens_distortion():
    base = dict(width=320, height=240, fx=200.0, fy=200.0, cx=159.5, cy=119.5, baseline_m=0.1)
    dist = (-0.25, 0.07, 0.0, 0.0, 0.0)
    calib = StereoCalibration(**base, distortion_left=dist, distortion_right=dist)
    assert calib.needs_rectification
    ideal = np.array([[60.0, 40.0], [250.0, 200.0]])  # rectified pixels
    rays = np.column_stack([(ideal - [159.5, 119.5]) / 200.0, np.ones(2)])
    raw_px, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), calib.K, np.array(dist))
    raw = np.zeros((240, 320, 3), np.uint8)
    for u, v in raw_px.reshape(-1, 2):
        cv2.circle(raw, (int(round(u)), int(round(v))), 2, (255, 255, 255), -1)
    left, right = Rectifier(calib).rectify(raw, raw)
    for u, v in ideal:
        patch = left[int(v) - 6: int(v) + 7, int(u) - 6: int(u) + 7, 0].astype(float)
        ys, xs = np.nonzero(patch > 60)
        assert xs.size > 3
        cu, cv_ = np.average(xs, weights=patch[ys, xs]), np.average(ys, weights=patch[ys, xs])
        assert abs(int(u) - 6 + cu - u) < 1.0 and abs(int(v) - 6 + cv_ - v) < 1.0
    assert np.array_equal(left, right)
    # identity rectification, no distortion: the image is unchanged
    plain = StereoCalibration(**base, rect_left=((1, 0, 0), (0, 1, 0), (0, 0, 1)))
    img = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    out, none = Rectifier(plain).rectify(img, None)
    assert none is None and np.abs(out.astype(int) - img).max() <= 1
    with pytest.raises(ValueError):
        StereoCalibration(**base, rect_left=((1, 0, 0), (0, 2, 0), (0, 0, 1)))
