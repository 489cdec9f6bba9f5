"""Synthetic training and test data for the cone detector: varied renders from
:mod:`fsactors.sim.camera` and CenterNet targets (class heatmaps, box offset and log size).

Variation per image: renderer (noise, blur, motion blur, number of background objects), scene
(lighting, sky, ground material, backgrounds), camera mount (height, pitch, position), layout
(curvature, width, spacing, gates, stray cones), a few cones re-labelled ``unknown`` (grey), and
extra cones scattered out to 30 m. Images are rendered at the detector's working size and padded at
the bottom to the network input (see :class:`~fsactors.perception.letterbox.Letterbox`).
"""

from __future__ import annotations

import math

import numpy as np

from fsactors.hw.stereo import CameraMount, StereoCalibration, load_calibration
from fsactors.messages import ConeColor
from fsactors.perception.letterbox import PAD_VALUE
from fsactors.sim.camera import RenderParams, StereoRenderer, random_cone_layout

NUM_CLASSES = 5
STRIDE = 4  # output stride of the CenterNet heads (px of network input per cell)

# renderer variants: (noise sigma, blur sigma px, motion blur px, background objects)
_VARIANTS = ((0.5, 0.3, 0, 6), (2.0, 0.6, 0, 12), (4.0, 0.9, 0, 20), (6.0, 1.3, 5, 12),
             (3.0, 0.5, 3, 30), (1.5, 1.0, 0, 4))


class SceneSampler:
    """Renders random labelled scenes; ``size`` = (W, H) of the rendered image (the detector's
    working size: the camera frame scaled by the letterbox), ``pad_to`` = (W, H) of the network
    input. Deterministic for a given ``rng``."""

    def __init__(self, rng: np.random.Generator, size: tuple[int, int] = (640, 360),
                 pad_to: tuple[int, int] = (640, 384), calib: StereoCalibration | None = None,
                 unknown_prob: float = 0.06):
        self.rng, self.size, self.pad_to, self.unknown_prob = rng, size, pad_to, unknown_prob
        cal = (calib or load_calibration("zed2i")).scaled(*size)
        self.renderers = [
            StereoRenderer(cal, rng, params=RenderParams(noise_sigma=n, blur_sigma_px=b,
                                                         motion_blur_px=m, backgrounds=bg))
            for n, b, m, bg in _VARIANTS]

    def layout(self) -> tuple[np.ndarray, np.ndarray]:
        """Cones in base_link (N,2 m) and their ConeColor (N,)."""
        rng = self.rng
        xy, col = random_cone_layout(rng)
        n_extra = rng.integers(0, 6)
        r, a = rng.uniform(2.0, 30.0, n_extra), rng.uniform(-0.9, 0.9, n_extra)
        xy = np.vstack([xy, np.column_stack([r * np.cos(a), r * np.sin(a)])])
        col = np.concatenate([col, rng.integers(0, NUM_CLASSES, n_extra)])
        col = np.where(rng.random(len(col)) < self.unknown_prob, int(ConeColor.UNKNOWN), col)
        return xy, col.astype(np.int64)

    def sample(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One padded image (H, W, 3 uint8), its boxes (N,4 px) and classes (N,)."""
        rng = self.rng
        renderer = self.renderers[rng.integers(len(self.renderers))]
        renderer.randomize_scene(radius_m=rng.uniform(25.0, 70.0))
        mount = CameraMount(x=rng.uniform(0.0, 1.5), y=rng.uniform(-0.2, 0.2),
                            z=rng.uniform(0.6, 1.4), pitch=rng.uniform(0.0, 0.2))
        xy, col = self.layout()
        img, _, truth = renderer.render(xy, col, mount=mount, stereo=False)
        out = np.full((self.pad_to[1], self.pad_to[0], 3), PAD_VALUE, np.uint8)
        out[:img.shape[0], :img.shape[1]] = img
        return out, truth.boxes.copy(), truth.classes.copy()

    def batch(self, n: int) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
        imgs, boxes, classes = [], [], []
        for _ in range(n):
            i, b, c = self.sample()
            imgs.append(i), boxes.append(b), classes.append(c)
        return np.stack(imgs), boxes, classes


def render_set(n: int, input_wh: tuple[int, int], seed: int):
    """``n`` renders (images N x H x W x 3, boxes, classes) of ``seed``'s own generator at the
    detector's working size (16:9 at the input's width), padded to ``input_wh``."""
    s = SceneSampler(np.random.default_rng(seed), size=(input_wh[0], round(input_wh[0] * 9 / 16)),
                     pad_to=input_wh)
    return s.batch(n)


def gaussian_radius(h: float, w: float, min_overlap: float = 0.7) -> float:
    """CenterNet's radius (cells) of a centre shift that keeps IoU ≥ ``min_overlap`` for an
    h x w box (cells)."""
    b1, c1 = h + w, w * h * (1 - min_overlap) / (1 + min_overlap)
    r1 = (b1 + math.sqrt(b1 ** 2 - 4 * c1)) / 2
    b2, c2 = 2 * (h + w), (1 - min_overlap) * w * h
    r2 = (b2 + math.sqrt(b2 ** 2 - 16 * c2)) / 2
    a3, b3, c3 = 4 * min_overlap, -2 * min_overlap * (h + w), (min_overlap - 1) * w * h
    r3 = (b3 + math.sqrt(b3 ** 2 - 4 * a3 * c3)) / 2
    return min(r1, r2, r3)


def centernet_targets(boxes: np.ndarray, classes: np.ndarray, out_hw: tuple[int, int],
                      stride: int = STRIDE, max_objs: int = 128):
    """Targets for one image: heatmap (C, h, w) float32, and per object (``max_objs`` rows) the
    flat cell index, regression target (dx, dy, log w, log h in cells) and a validity mask."""
    h, w = out_hw
    heat = np.zeros((NUM_CLASSES, h, w), np.float32)
    ind = np.zeros(max_objs, np.int64)
    reg = np.zeros((max_objs, 4), np.float32)
    mask = np.zeros(max_objs, np.float32)
    k = 0
    for (x1, y1, x2, y2), c in zip(np.asarray(boxes).reshape(-1, 4), classes):
        bw, bh = (x2 - x1) / stride, (y2 - y1) / stride
        if bw <= 0 or bh <= 0 or k >= max_objs:
            continue
        cx, cy = (x1 + x2) / 2 / stride, (y1 + y2) / 2 / stride
        ix, iy = int(cx), int(cy)
        if not (0 <= ix < w and 0 <= iy < h):
            continue
        sigma = max(gaussian_radius(bh, bw), 0.0) * 2 / 6 + 0.35
        r = int(3 * sigma) + 1
        ys, xs = np.arange(max(iy - r, 0), min(iy + r + 1, h)), np.arange(max(ix - r, 0),
                                                                          min(ix + r + 1, w))
        g = np.exp(-((ys[:, None] - iy) ** 2 + (xs[None] - ix) ** 2) / (2 * sigma ** 2))
        sub = heat[int(c), ys[0]:ys[-1] + 1, xs[0]:xs[-1] + 1]
        np.maximum(sub, g, out=sub)
        ind[k], reg[k], mask[k] = iy * w + ix, (cx - ix, cy - iy, math.log(bw), math.log(bh)), 1
        k += 1
    return heat, ind, reg, mask


def random_crop(img: np.ndarray, boxes: np.ndarray, classes: np.ndarray,
                crop_wh: tuple[int, int], rng: np.random.Generator, focus: float = 0.8):
    """A crop (multiple of 32 px) of ``img`` (centred on a random cone with probability
    ``focus``), with the boxes clipped to it; boxes with less than 60 % of their area inside are
    dropped. Horizontal flip with probability 0.5."""
    H, W = img.shape[:2]
    cw, ch = crop_wh
    if len(boxes) and rng.random() < focus:
        b = boxes[rng.integers(len(boxes))]
        cx, cy = (b[0] + b[2]) / 2 + rng.uniform(-cw / 3, cw / 3), (b[1] + b[3]) / 2 + \
            rng.uniform(-ch / 3, ch / 3)
        x0, y0 = int(np.clip(cx - cw / 2, 0, W - cw)), int(np.clip(cy - ch / 2, 0, H - ch))
    else:
        x0, y0 = int(rng.integers(0, W - cw + 1)), int(rng.integers(0, H - ch + 1))
    out = img[y0:y0 + ch, x0:x0 + cw]
    b = np.asarray(boxes, float).reshape(-1, 4) - [x0, y0, x0, y0]
    area = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    bc = np.clip(b, 0, [cw, ch, cw, ch])
    keep = (bc[:, 2] - bc[:, 0]) * (bc[:, 3] - bc[:, 1]) >= 0.6 * np.maximum(area, 1e-9)
    bc, cls = bc[keep], np.asarray(classes)[keep]
    if rng.random() < 0.5:
        out = out[:, ::-1]
        bc = np.column_stack([cw - bc[:, 2], bc[:, 1], cw - bc[:, 0], bc[:, 3]])
    return np.ascontiguousarray(out), bc, cls
