"""Image preprocessing for the detectors: resize a camera frame to the network's input and map
boxes back. Pixels: (u right, v down); boxes (N,4: x1, y1, x2, y2 px)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

PAD_VALUE = 114  # grey of the padding rows/columns (the YOLO convention)


@dataclass(frozen=True)
class Letterbox:
    """Uniform scale ``scale`` then padding at the right/bottom to (``width``, ``height``)."""

    width: int
    height: int
    scale: float

    @classmethod
    def fit(cls, src_wh: tuple[int, int], dst_wh: tuple[int, int]) -> "Letterbox":
        scale = min(dst_wh[0] / src_wh[0], dst_wh[1] / src_wh[1])
        return cls(int(dst_wh[0]), int(dst_wh[1]), float(scale))

    def apply(self, image: np.ndarray) -> np.ndarray:
        """``image`` (HxWx3 uint8) resized and padded to (height, width, 3)."""
        h, w = image.shape[:2]
        nw, nh = min(round(w * self.scale), self.width), min(round(h * self.scale), self.height)
        out = np.full((self.height, self.width, 3), PAD_VALUE, np.uint8)
        if (nw, nh) == (w, h):
            out[:h, :w] = image
        else:
            out[:nh, :nw] = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA)
        return out

    def boxes_to_source(self, boxes: np.ndarray) -> np.ndarray:
        """Boxes in network-input pixels → source-image pixels."""
        return np.asarray(boxes, float).reshape(-1, 4) / self.scale


def to_nchw(image_bgr: np.ndarray) -> np.ndarray:
    """HxWx3 uint8 → 1x3xHxW float32 (0..255, BGR): the input layout of our ONNX models."""
    return np.ascontiguousarray(image_bgr.transpose(2, 0, 1)[None], dtype=np.float32)
