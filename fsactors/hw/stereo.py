"""Stereo calibration, rectification and depth (OpenCV SGBM), and robust per-box depth.

Image frame: pixels (u right, v down), origin at the top-left pixel centre. Camera frame (OpenCV):
x right, y down, z along the optical axis (metres). Depth images hold z (not the Euclidean
range), float32 metres, NaN where unknown. A rectified pair has the right eye displaced by
``baseline_m`` along +x of the left camera, so a point at depth z appears ``fx·B/z`` pixels further
left in the right image (disparity d = u_left - u_right > 0).

Camera config files (``cameras/<name>.yaml`` on the config search path) have three sections: ``calibration``
(:class:`StereoCalibration`), ``sgbm`` (:class:`SgbmParams`) and ``mount`` (:class:`CameraMount`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from fsactors.configs import named_config



class CalibrationError(ValueError):
    """A camera config file is missing, unreadable or has a bad value (names file and key)."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class StereoCalibration(_Model):
    """Pinhole intrinsics shared by both rectified eyes (px), baseline (m), image size (px).

    ``distortion_*`` (OpenCV k1,k2,p1,p2[,k3...]) and ``rect_*`` (3x3 rotation from the raw to the
    rectified camera) describe raw, unrectified input such as a ZED over UVC; leave them unset
    (identity, no distortion) when the images are already rectified. The raw eyes are assumed to
    share the rectified intrinsics (fx, fy, cx, cy).
    """

    width: int = Field(gt=0, le=8192)
    height: int = Field(gt=0, le=8192)
    fx: float = Field(gt=0.0)
    fy: float = Field(gt=0.0)
    cx: float
    cy: float
    baseline_m: float = Field(gt=0.0, le=2.0)
    distortion_left: tuple[float, ...] | None = None
    distortion_right: tuple[float, ...] | None = None
    rect_left: tuple[tuple[float, float, float], ...] | None = None
    rect_right: tuple[tuple[float, float, float], ...] | None = None

    @field_validator("distortion_left", "distortion_right")
    @classmethod
    def _dist_len(cls, v: tuple[float, ...] | None) -> tuple[float, ...] | None:
        if v is not None and len(v) not in (4, 5, 8, 12, 14):
            raise ValueError(f"needs 4, 5, 8, 12 or 14 coefficients, got {len(v)}")
        if v is not None and not all(math.isfinite(c) for c in v):
            raise ValueError("coefficients must be finite")
        return v

    @field_validator("rect_left", "rect_right")
    @classmethod
    def _rotation(cls, v):
        if v is None:
            return v
        r = np.asarray(v, float)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-4):
            raise ValueError("must be a 3x3 rotation matrix")
        return v

    @model_validator(mode="after")
    def _centre_inside(self) -> "StereoCalibration":
        for name, c, size in (("cx", self.cx, self.width), ("cy", self.cy, self.height)):
            if not (0.0 <= c <= size):
                raise ValueError(f"{name}={c} lies outside the image (0..{size})")
        return self

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def hfov_rad(self) -> float:
        return 2.0 * math.atan(self.width / (2.0 * self.fx))

    @property
    def needs_rectification(self) -> bool:
        return any(v is not None for v in (self.distortion_left, self.distortion_right,
                                           self.rect_left, self.rect_right))

    def disparity_px(self, depth_m: float | np.ndarray) -> float | np.ndarray:
        """Disparity (px) of a point at depth ``depth_m`` (m)."""
        return self.fx * self.baseline_m / depth_m

    def scaled(self, width: int, height: int) -> "StereoCalibration":
        """The calibration of these images resized to ``width`` x ``height`` (rectified only)."""
        sx, sy = width / self.width, height / self.height
        return StereoCalibration(width=width, height=height, fx=self.fx * sx, fy=self.fy * sy,
                                 cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5,
                                 baseline_m=self.baseline_m)


class SgbmParams(_Model):
    """OpenCV StereoSGBM settings. ``downscale`` > 1 matches at 1/downscale resolution (faster,
    coarser); ``num_disparities`` is counted at the matching resolution (multiple of 16)."""

    min_disparity: int = Field(0, ge=0, le=256)
    num_disparities: int = Field(64, ge=16, le=512)
    block_size: int = Field(5, ge=1, le=21)
    p1_per_px: int = Field(8, ge=0)  # P1 = p1_per_px * channels * block_size²
    p2_per_px: int = Field(32, ge=0)
    disp12_max_diff: int = Field(1, ge=-1)
    uniqueness_ratio: int = Field(10, ge=0, le=100)
    speckle_window: int = Field(100, ge=0)
    speckle_range: int = Field(2, ge=0)
    mode: Literal["sgbm", "3way", "hh", "hh4"] = "3way"
    downscale: int = Field(2, ge=1, le=8)
    min_depth_m: float = Field(0.3, gt=0.0)
    max_depth_m: float = Field(40.0, gt=0.0)

    @field_validator("num_disparities")
    @classmethod
    def _multiple_of_16(cls, v: int) -> int:
        if v % 16:
            raise ValueError(f"must be a multiple of 16, got {v}")
        return v

    @field_validator("block_size")
    @classmethod
    def _odd(cls, v: int) -> int:
        if v % 2 == 0:
            raise ValueError(f"must be odd, got {v}")
        return v


class CameraMount(_Model):
    """Pose of the *left* camera's optical centre in base_link (x fwd, y left, z up; m) and its
    pitch (rad, + looks down). Yaw and roll are zero; the right eye sits ``baseline_m`` to its
    right (-y)."""

    x: float = Field(0.6, ge=-5.0, le=5.0)
    y: float = Field(0.06, ge=-2.0, le=2.0)
    z: float = Field(1.0, gt=0.05, le=3.0)
    pitch: float = Field(math.radians(5.0), ge=-0.5, le=1.2)


class CameraConfig(_Model):
    """One camera config file: calibration, SGBM settings and the mount on the car."""

    calibration: StereoCalibration
    sgbm: SgbmParams = SgbmParams()
    mount: CameraMount = CameraMount()


def load_camera_config(name_or_path: str | Path = "zed2i") -> CameraConfig:
    """Load a camera config from a YAML path or a name under ``cameras/`` on the config search
    path (:mod:`fsactors.configs`).

    Raises :class:`CalibrationError` naming the file and the offending key.
    """
    p = named_config("cameras", name_or_path)
    if not p.is_file():
        raise CalibrationError(f"camera config not found: {p}")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as e:
        raise CalibrationError(f"{p}: not valid YAML: {e}") from e
    if not isinstance(data, dict):
        raise CalibrationError(f"{p}: top level must be a mapping with a 'calibration' key")
    try:
        return CameraConfig(**data)
    except ValidationError as e:
        problems = "; ".join(
            f"key '{'.'.join(str(x) for x in err['loc'])}': {err['msg']}" for err in e.errors()
        )
        raise CalibrationError(f"{p}: {problems}") from None


def load_calibration(name_or_path: str | Path = "zed2i") -> StereoCalibration:
    """The ``calibration`` section of a camera config file."""
    return load_camera_config(name_or_path).calibration


class Rectifier:
    """Undistorts and rectifies raw stereo pairs with precomputed remap tables."""

    def __init__(self, calib: StereoCalibration):
        self.calib = calib
        size = (calib.width, calib.height)
        k = calib.K
        self._maps = []
        for dist, rect in ((calib.distortion_left, calib.rect_left),
                           (calib.distortion_right, calib.rect_right)):
            d = np.zeros(5) if dist is None else np.asarray(dist, float)
            r = np.eye(3) if rect is None else np.asarray(rect, float)
            self._maps.append(cv2.initUndistortRectifyMap(k, d, r, k, size, cv2.CV_16SC2))

    def rectify(self, left: np.ndarray,
                right: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """Rectified (left, right); ``right`` may be None for a mono stream."""
        out = []
        for img, (m1, m2) in zip((left, right), self._maps):
            out.append(None if img is None else cv2.remap(img, m1, m2, cv2.INTER_LINEAR))
        return out[0], out[1]


_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "hh4": cv2.STEREO_SGBM_MODE_HH4,
}


class StereoDepth:
    """Depth from a rectified pair with OpenCV semi-global block matching."""

    def __init__(self, calib: StereoCalibration, params: SgbmParams | None = None):
        self.calib = calib
        self.params = p = params or SgbmParams()
        bs2 = p.block_size * p.block_size
        self._sgbm = cv2.StereoSGBM_create(
            minDisparity=p.min_disparity, numDisparities=p.num_disparities,
            blockSize=p.block_size, P1=p.p1_per_px * bs2, P2=p.p2_per_px * bs2,
            disp12MaxDiff=p.disp12_max_diff, uniquenessRatio=p.uniqueness_ratio,
            speckleWindowSize=p.speckle_window, speckleRange=p.speckle_range, mode=_MODES[p.mode],
        )

    def _check(self, left: np.ndarray, right: np.ndarray) -> None:
        c = self.calib
        for name, img in (("left", left), ("right", right)):
            if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim not in (2, 3):
                raise ValueError(f"{name} image must be a uint8 HxW or HxWx3 array")
            if img.shape[:2] != (c.height, c.width):
                raise ValueError(f"{name} image is {img.shape[1]}x{img.shape[0]}, "
                                 f"calibration says {c.width}x{c.height}")

    def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """Disparity (px at full resolution, float32, NaN where invalid) of a rectified pair."""
        self._check(left, right)
        gl = cv2.cvtColor(left, cv2.COLOR_BGR2GRAY) if left.ndim == 3 else left
        gr = cv2.cvtColor(right, cv2.COLOR_BGR2GRAY) if right.ndim == 3 else right
        s = self.params.downscale
        if s > 1:
            size = (self.calib.width // s, self.calib.height // s)
            gl = cv2.resize(gl, size, interpolation=cv2.INTER_AREA)
            gr = cv2.resize(gr, size, interpolation=cv2.INTER_AREA)
        raw = self._sgbm.compute(gl, gr)
        disp = raw.astype(np.float32) * np.float32(s / 16.0)
        # SGBM marks "no match" with min_disparity - 1; under min_disparity + 1 px is also dropped
        # (beyond any useful range, or no match)
        disp[raw < (self.params.min_disparity + 1) * 16] = np.nan
        if s > 1:
            disp = cv2.resize(disp, (self.calib.width, self.calib.height),
                              interpolation=cv2.INTER_NEAREST)
        return disp

    def depth_from_disparity(self, disp: np.ndarray) -> np.ndarray:
        """Depth (m, float32, NaN outside [min_depth_m, max_depth_m]) from disparity (px)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.float32(self.calib.fx * self.calib.baseline_m) / disp
        return sanitize_depth(depth, self.params.min_depth_m, self.params.max_depth_m)

    def depth(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """Depth image (m, float32, NaN where invalid) of a rectified pair."""
        return self.depth_from_disparity(self.disparity(left, right))


def lower_box_part(box: np.ndarray, width: int, height: int, lower_fraction: float,
                   width_fraction: float) -> tuple[int, int, int, int] | None:
    """Pixel bounds (u0, u1, v0, v1; end exclusive, clipped to a ``width`` x ``height`` image)
    of the lower ``lower_fraction`` of box (x1, y1, x2, y2), central ``width_fraction`` of its
    width: where a cone fills its box. None for a non-finite or empty box; the bounds may be
    empty (a box outside the image)."""
    x1, y1, x2, y2 = box
    if not np.all(np.isfinite((x1, y1, x2, y2))) or x2 <= x1 or y2 <= y1:
        return None
    cx, half = 0.5 * (x1 + x2), 0.5 * width_fraction * (x2 - x1)
    u0, u1 = max(int(math.floor(cx - half)), 0), min(int(math.ceil(cx + half)), width)
    v0 = max(int(math.floor(y2 - lower_fraction * (y2 - y1))), 0)
    return u0, u1, v0, min(int(math.ceil(y2)), height)


class BoxStereo:
    """Depth of detected boxes from a rectified pair, box by box: the lower part of each box
    (``lower_fraction`` of its height, the central ``width_fraction`` of its width: mostly cone)
    in the left image is matched along the same rows of the right image by normalised
    cross-correlation (colour), over the disparities of ``min_depth_m``..``max_depth_m``; the
    peak is refined to sub-pixel by a parabola through it and its neighbours. A match is kept
    when its correlation is at least ``min_score``, the peak is not at the end of the search
    range, and the patch has texture (grey-level std ≥ ``min_texture``). Far cheaper than dense
    SGBM on a 1280x720 pair (bench/perception.py); but only boxes get a depth."""

    def __init__(self, calib: StereoCalibration, *, min_depth_m: float = 0.8,
                 max_depth_m: float = 40.0, min_score: float = 0.6, min_texture: float = 3.0,
                 lower_fraction: float = 0.5, width_fraction: float = 0.6):
        if not 0 < min_depth_m < max_depth_m:
            raise ValueError(f"need 0 < min_depth_m < max_depth_m, got {min_depth_m}, {max_depth_m}")
        self.calib = calib
        self.fb = calib.fx * calib.baseline_m  # px·m
        self.d_min = max(self.fb / max_depth_m, 0.5)
        self.d_max = self.fb / min_depth_m
        self.min_depth_m, self.max_depth_m = min_depth_m, max_depth_m
        self.min_score, self.min_texture = min_score, min_texture
        self.lower_fraction, self.width_fraction = lower_fraction, width_fraction
        self.counts = {"matched": 0, "low_score": 0, "at_limit": 0, "flat": 0, "outside": 0}

    def disparities(self, left: np.ndarray, right: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """Disparity (px, NaN where no reliable match) of each box (N,4: x1, y1, x2, y2 px)."""
        if left.shape != right.shape or left.dtype != np.uint8 or left.ndim not in (2, 3):
            raise ValueError(f"need two uint8 images of one shape, got {left.shape} "
                             f"{left.dtype} and {right.shape} {right.dtype}")
        h, w = left.shape[:2]
        if (w, h) != (self.calib.width, self.calib.height):
            raise ValueError(f"images are {w}x{h}, calibration says "
                             f"{self.calib.width}x{self.calib.height}")
        boxes = np.asarray(boxes, float).reshape(-1, 4)
        out = np.full(len(boxes), np.nan)
        for i, box in enumerate(boxes):
            roi = lower_box_part(box, w, h, self.lower_fraction, self.width_fraction)
            if roi is None or roi[1] - roi[0] < 3 or roi[3] - roi[2] < 3:
                self.counts["outside"] += 1
                continue
            u0, u1, v0, v1 = roi
            patch = left[v0:v1, u0:u1]
            if float(patch.std()) < self.min_texture:
                self.counts["flat"] += 1
                continue
            s0 = max(u0 - int(math.ceil(self.d_max)) - 1, 0)
            s1 = min(u1 - int(math.floor(self.d_min)) + 1, w)
            if s1 - s0 < (u1 - u0) + 2:
                self.counts["outside"] += 1
                continue
            r = cv2.matchTemplate(right[v0:v1, s0:s1], patch, cv2.TM_CCOEFF_NORMED)[0]
            j = int(np.argmax(r))
            if r[j] < self.min_score:
                self.counts["low_score"] += 1
                continue
            if j == 0 or j == len(r) - 1:
                self.counts["at_limit"] += 1
                continue
            c0, c1, c2 = float(r[j - 1]), float(r[j]), float(r[j + 1])
            den = c0 - 2.0 * c1 + c2
            off = 0.5 * (c0 - c2) / den if den < 0 else 0.0
            d = u0 - (s0 + j + off)
            if not self.d_min <= d <= self.d_max:
                self.counts["at_limit"] += 1
                continue
            out[i] = d
            self.counts["matched"] += 1
        return out

    def depth(self, left: np.ndarray, right: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """Depth (m, NaN where unknown) of each box: fx·B / disparity."""
        return self.fb / self.disparities(left, right, boxes)


def sanitize_depth(depth: np.ndarray, min_m: float = 0.0, max_m: float = math.inf) -> np.ndarray:
    """A depth image (e.g. from a camera SDK) as float32 metres with NaN for non-finite or
    out-of-range values (SDKs use inf, -inf, 0 or NaN for "unknown")."""
    d = np.asarray(depth)
    if d.ndim != 2:
        raise ValueError(f"depth image must be HxW, got shape {d.shape}")
    d = d.astype(np.float32, copy=True)
    with np.errstate(invalid="ignore"):
        d[~((d > min_m) & (d <= max_m))] = np.nan
    return d


def box_depth(
    image: np.ndarray,
    box: np.ndarray | tuple[float, float, float, float],
    *,
    lower_fraction: float = 0.5,
    width_fraction: float = 0.6,
    min_valid: int = 4,
    disparity_calib: StereoCalibration | None = None,
) -> float:
    """Robust depth (m) of one box (x1, y1, x2, y2 px): the median of the valid values in the
    lower ``lower_fraction`` of the box, central ``width_fraction`` of its width (the lower part of
    a cone fills its box; the upper part is mostly background). NaN if fewer than ``min_valid``
    valid values. With ``disparity_calib``, ``image`` is a disparity image (px) and the median
    disparity is converted to depth."""
    return float(boxes_depth(image, np.asarray(box, float).reshape(1, 4),
                             lower_fraction=lower_fraction, width_fraction=width_fraction,
                             min_valid=min_valid, disparity_calib=disparity_calib)[0])


def boxes_depth(
    image: np.ndarray,
    boxes: np.ndarray,
    *,
    lower_fraction: float = 0.5,
    width_fraction: float = 0.6,
    min_valid: int = 4,
    disparity_calib: StereoCalibration | None = None,
) -> np.ndarray:
    """:func:`box_depth` for N boxes (N,4) → (N,) metres, NaN where unknown or the box is
    malformed (non-finite, empty, outside the image)."""
    if image.ndim != 2:
        raise ValueError(f"depth/disparity image must be HxW, got shape {image.shape}")
    boxes = np.asarray(boxes, float).reshape(-1, 4)
    h, w = image.shape
    out = np.full(len(boxes), np.nan)
    for i, box in enumerate(boxes):
        roi = lower_box_part(box, w, h, lower_fraction, width_fraction)
        if roi is None or roi[1] <= roi[0] or roi[3] <= roi[2]:
            continue
        u0, u1, v0, v1 = roi
        patch = image[v0:v1, u0:u1]
        vals = patch[np.isfinite(patch) & (patch > 0)]
        if vals.size < min_valid:
            continue
        med = float(np.median(vals))
        out[i] = disparity_calib.fx * disparity_calib.baseline_m / med if disparity_calib else med
    return out
