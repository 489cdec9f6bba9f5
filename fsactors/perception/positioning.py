"""Cone positions in base_link from image boxes and depth: the pinhole model.

A point P_c in the camera frame (OpenCV: x right, y down, z forward) projects to pixel p = (u, v)
by s·[u, v, 1]ᵀ = A·[R|t]·P with [R|t] = [I|0] (the camera frame is the reference) and the
intrinsics A = K of the rectified left camera; for a known depth s = z, P_c = z·K⁻¹·[u, v, 1]ᵀ.
P_c is then taken to base_link (x forward, y left, z up; rear-axle centre) through the camera
mount (position, pitch + down; :class:`fsactors.hw.stereo.CameraMount`).

Per box, the depth is the stereo depth of its lower half (see :func:`fsactors.hw.stereo.
boxes_depth`), the depth implied by the box height and the known cone height, or their
inverse-variance fusion; the point is the box centre column at the middle of its lower half,
pushed ``surface_offset_m`` along the ray (depth sees the cone's near surface, the map wants its
axis). Uncertainty: stereo σ_z = z²·σ_d/(fx·B), size σ_z = z·σ_h/h, lateral σ = z·σ_px/fx, so
the covariance grows with distance (quadratically in range for stereo).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

# FS cone heights (m) by ConeColor: small 325 mm, large orange 505 mm
CONE_HEIGHT_M = np.array([0.325, 0.325, 0.325, 0.505, 0.325])


@dataclass(frozen=True)
class PinholeCamera:
    """Left rectified camera: intrinsics K (3x3 px) and mount in base_link (m, pitch rad)."""

    K: np.ndarray
    x: float = 0.6
    y: float = 0.06
    z: float = 1.0
    pitch: float = math.radians(5.0)

    @classmethod
    def from_config(cls, calib, mount) -> "PinholeCamera":
        """From a :class:`StereoCalibration` and a :class:`CameraMount`."""
        return cls(np.asarray(calib.K, float), mount.x, mount.y, mount.z, mount.pitch)

    @property
    def rotation(self) -> np.ndarray:
        """Rows: the camera's x (right), y (down), z (forward) axes in base_link."""
        c, s = math.cos(self.pitch), math.sin(self.pitch)
        return np.array([[0.0, -1.0, 0.0], [-s, 0.0, -c], [c, 0.0, -s]])

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z])

    def project(self, points_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N,2) and depths (N,) of base_link points (N,3)."""
        cam = (np.asarray(points_base, float).reshape(-1, 3) - self.position) @ self.rotation.T
        uvw = cam @ self.K.T
        with np.errstate(divide="ignore", invalid="ignore"):
            return uvw[:, :2] / uvw[:, 2:3], cam[:, 2]

    def backproject(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """base_link points (N,3) of pixels (N,2) at optical-axis depths (N,) m."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        rays = np.column_stack([uv, np.ones(len(uv))]) @ np.linalg.inv(self.K).T  # z = 1
        return (rays * np.asarray(depth, float).reshape(-1, 1)) @ self.rotation + self.position


@dataclass(frozen=True)
class Positions:
    """xy (N,2) m and cov (N,2,2) m² in base_link, depth used (N,) m, and which are valid (N,)."""

    xy: np.ndarray
    cov: np.ndarray
    depth_m: np.ndarray
    valid: np.ndarray


@dataclass(frozen=True)
class ConePositioner:
    """Boxes + depth → cone positions. ``baseline_m`` of the stereo pair; σ's in pixels."""

    camera: PinholeCamera
    baseline_m: float = 0.12
    depth_source: Literal["stereo", "size", "fused"] = "fused"
    disparity_sigma_px: float = 0.1
    box_sigma_px: float = 1.5
    pixel_sigma_px: float = 1.0
    min_sigma_m: float = 0.03
    surface_offset_m: float = 0.08
    min_depth_m: float = 0.5
    max_depth_m: float = 40.0
    # fused: a box whose height is not the one its stereo depth implies, by more than this many
    # σ of the height (box and disparity errors) and this fraction of it, is not one whole cone
    # (a false detection, a cone cut off, a wrong match): dropped. None: no check
    consistency_sigma: float | None = 4.0
    consistency_fraction: float = 0.5
    # (W, H) px of the image: the size depth of a box touching its border (a cone cut off by
    # it looks smaller, so farther) is not used. None: not checked
    image_wh: tuple[int, int] | None = None

    def size_depth(self, boxes: np.ndarray, classes: np.ndarray) -> np.ndarray:
        """Depth (N,) m implied by the box heights and the cone heights of their classes."""
        h = boxes[:, 3] - boxes[:, 1]
        cls = np.clip(np.asarray(classes, np.int64), 0, len(CONE_HEIGHT_M) - 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(h > 0, self.camera.K[1, 1] * CONE_HEIGHT_M[cls]
                            * math.cos(self.camera.pitch) / h, np.nan)

    def _consistent(self, h, z_st, var_st, z_sz) -> np.ndarray:
        """Whether each box height h (px) is the one its stereo depth z_st (m, variance var_st)
        implies, within ``consistency_sigma`` σ and ``consistency_fraction`` of it."""
        with np.errstate(divide="ignore", invalid="ignore"):
            h_st = h * z_sz / z_st  # the height of that cone at the stereo depth
            sigma = np.sqrt(self.box_sigma_px ** 2 + var_st * (h_st / z_st) ** 2)
            return np.abs(h - h_st) <= np.maximum(self.consistency_sigma * sigma,
                                                  self.consistency_fraction * h_st)

    def locate(self, boxes: np.ndarray, depth_m: np.ndarray | None,
               classes: np.ndarray) -> Positions:
        """Positions of N boxes (N,4 px of the calibrated image) with stereo depths (N,) m (NaN
        where unknown; None: no stereo) and ConeColor classes (N,)."""
        boxes = np.asarray(boxes, float).reshape(-1, 4)
        n = len(boxes)
        fx, fy = self.camera.K[0, 0], self.camera.K[1, 1]
        z_st = np.full(n, np.nan) if depth_m is None else np.asarray(depth_m, float).reshape(-1)
        if len(z_st) != n:
            raise ValueError(f"{n} boxes but {len(z_st)} depths")
        z_sz = self.size_depth(boxes, classes)
        if self.image_wh is not None:
            w, hh = self.image_wh
            cut = (boxes[:, 0] <= 0) | (boxes[:, 1] <= 0) | (boxes[:, 2] >= w - 1) \
                | (boxes[:, 3] >= hh - 1)
            z_sz = np.where(cut, np.nan, z_sz)
        var_st = (z_st ** 2 * self.disparity_sigma_px / (fx * self.baseline_m)) ** 2
        h = boxes[:, 3] - boxes[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            var_sz = (z_sz * self.box_sigma_px / h) ** 2
        if self.depth_source == "stereo":
            z, var = z_st, var_st
        elif self.depth_source == "size":
            z, var = z_sz, var_sz
        else:
            ok_st, ok_sz = np.isfinite(z_st), np.isfinite(z_sz)
            w_st = np.where(ok_st, 1.0 / np.where(ok_st, var_st, 1.0), 0.0)
            w_sz = np.where(ok_sz, 1.0 / np.where(ok_sz, var_sz, 1.0), 0.0)
            wsum = w_st + w_sz
            with np.errstate(divide="ignore", invalid="ignore"):
                z = (np.nan_to_num(z_st) * w_st + np.nan_to_num(z_sz) * w_sz) / wsum
                var = 1.0 / wsum
            if self.consistency_sigma is not None:
                z[ok_st & ok_sz & ~self._consistent(h, z_st, var_st, z_sz)] = np.nan
        valid = np.isfinite(boxes).all(axis=1) & np.isfinite(z) & (z >= self.min_depth_m) \
            & (z <= self.max_depth_m)
        z_safe = np.where(valid, z, 1.0)
        uv = np.column_stack([(boxes[:, 0] + boxes[:, 2]) / 2, boxes[:, 3] - 0.25 * h])
        uv = np.where(valid[:, None], uv, self.camera.K[:2, 2])
        p = self.camera.backproject(uv, z_safe)[:, :2]
        ray = p - self.camera.position[:2]
        rng = np.linalg.norm(ray, axis=1)
        bearing = ray / np.maximum(rng, 1e-9)[:, None]
        xy = p + self.surface_offset_m * bearing
        sig_r = np.sqrt(np.where(valid, var, 1.0) + self.min_sigma_m ** 2)
        sig_t = np.sqrt((z_safe * self.pixel_sigma_px / fx) ** 2 + self.min_sigma_m ** 2)
        c, s = bearing[:, 0], bearing[:, 1]
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # N x 2 x 2
        cov = rot @ (np.eye(2) * np.stack([sig_r ** 2, sig_t ** 2], -1)[:, None, :]) \
            @ rot.transpose(0, 2, 1)
        xy[~valid] = np.nan
        cov[~valid] = np.nan
        return Positions(xy, cov, np.where(valid, z, np.nan), valid)
