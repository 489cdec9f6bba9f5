"""Decoding of ConeNet outputs (numpy): peaks of the class heatmaps → boxes."""

from __future__ import annotations

import numpy as np

from fsactors.perception.yolo import batched_nms, nms


def decode(heat: np.ndarray, peak: np.ndarray, reg: np.ndarray, *, stride: int = 4,
           score_threshold: float = 0.3, max_detections: int = 100, class_agnostic: bool = True,
           nms_iou: float = 0.3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One image's heads (heat, peak: C x h x w; reg: 4 x h x w) → boxes (N,4: x1, y1, x2, y2 px
    of the network input), scores (N,) and classes (N,), best score first. A detection is a cell
    whose heat equals its 3x3 max (``peak``) and exceeds ``score_threshold``.

    ``class_agnostic`` (the pipeline's: one cone per place, one class): peaks of the max over
    classes, the class its argmax, the best ``max_detections``, then NMS across classes at
    ``nms_iou``. A near cone, large in the image, can give two or three peaks whose boxes overlap
    at IoU 0.3–0.7; 0.3 removes nearly all of them at a cost of < 0.005 mAP50 on the test renders.
    Otherwise multi-label, as YOLO's validation counts a detector: peaks of every class map (a
    cone unsure between orange and large orange is reported as both, each with its own score),
    NMS within each class, then the best ``max_detections``."""
    heat, peak, reg = heat.reshape(heat.shape[-3:]), peak.reshape(peak.shape[-3:]), \
        reg.reshape(reg.shape[-3:])
    if class_agnostic:
        top = heat.max(axis=0)
        ys, xs = np.nonzero((top >= peak.max(axis=0)) & (top > score_threshold))
        cls = heat[:, ys, xs].argmax(axis=0)
    else:
        cls, ys, xs = np.nonzero((heat >= peak) & (heat > score_threshold))
    scores = heat[cls, ys, xs]
    order = np.argsort(-scores, kind="stable")
    if class_agnostic:
        order = order[:max_detections]
    cls, ys, xs, scores = cls[order], ys[order], xs[order], scores[order]
    dx, dy, lw, lh = reg[:, ys, xs]
    cx, cy = (xs + dx) * stride, (ys + dy) * stride
    w, h = np.exp(np.clip(lw, -5, 8)) * stride, np.exp(np.clip(lh, -5, 8)) * stride
    boxes = np.column_stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]).astype(np.float64)
    if class_agnostic:
        keep = nms(boxes, scores, nms_iou)
    else:
        keep = batched_nms(boxes, scores, cls, nms_iou, max_detections)
    return boxes[keep], scores[keep].astype(np.float64), cls[keep].astype(np.int64)
