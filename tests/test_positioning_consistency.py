"""Positioning drops a box that is not one whole cone (issue 29): its stereo depth and its
height disagree (a false detection on JPEG blocks, matched at the nearest depth), or it touches
the image border and has only its height to go by (a cone cut off looks farther)."""

from __future__ import annotations

import numpy as np

from fsactors.hw.stereo import load_camera_config
from fsactors.messages import ConeColor
from fsactors.perception.positioning import CONE_HEIGHT_M, ConePositioner, PinholeCamera

CFG = load_camera_config("zed2i_360p")
CAM = PinholeCamera.from_config(CFG.calibration, CFG.mount)
W, H = CFG.calibration.width, CFG.calibration.height
BLUE = int(ConeColor.BLUE)


def _box_at(depth_m: float, u: float = 320.0, v_bottom: float = 220.0) -> list[float]:
    """A blue cone's box seen whole at ``depth_m``: its height as the size model has it."""
    h = CAM.K[1, 1] * CONE_HEIGHT_M[BLUE] * np.cos(CAM.pitch) / depth_m
    return [u - 0.35 * h, v_bottom - h, u + 0.35 * h, v_bottom]


def _positioner(**kw) -> ConePositioner:
    return ConePositioner(CAM, CFG.calibration.baseline_m, image_wh=(W, H), **kw)


def test_a_box_whose_height_disagrees_with_its_stereo_depth_is_dropped():
    boxes = np.array([_box_at(6.0), _box_at(6.0), [428.0, 167.0, 431.0, 171.0], _box_at(12.0)])
    stereo = np.array([6.1, 3.0, 0.85, 13.0])  # right, half (a wrong match), tiny box at 0.85 m
    classes = np.full(4, BLUE)
    got = _positioner().locate(boxes, stereo, classes)
    assert got.valid.tolist() == [True, False, False, True]
    kept = ConePositioner(CAM, CFG.calibration.baseline_m, consistency_sigma=None).locate(
        boxes, stereo, classes)
    assert kept.valid.all()  # what it did before: the tiny box 1.6 m ahead of the car
    assert np.hypot(*kept.xy[2]) < 2.0


def test_a_box_on_the_image_border_is_not_ranged_by_its_height():
    cut = [-2.0, 333.0, 23.0, 360.0]  # a near cone cut by the left and bottom edges
    boxes = np.array([cut, cut, _box_at(5.0)])
    got = _positioner().locate(boxes, np.array([np.nan, 2.1, np.nan]), np.full(3, BLUE))
    assert got.valid.tolist() == [False, True, True]  # its stereo depth still places it
    assert abs(got.depth_m[1] - 2.1) < 1e-9
    assert abs(got.depth_m[2] - 5.0) < 1e-6
