"""Decoding of a YOLOv8 / YOLO11 detection head exported to ONNX, with our own numpy NMS.

Ultralytics' ONNX export of a detect model outputs ``[1, 4 + nc, N]``: per candidate ``cx, cy,
w, h`` (px of the network input) then ``nc`` class scores (already sigmoid; no objectness).
"""

from __future__ import annotations

import numpy as np


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU matrix (N, M) of boxes a (N,4) and b (M,4), x1, y1, x2, y2."""
    a, b = np.asarray(a, float).reshape(-1, 4), np.asarray(b, float).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0.0, None), axis=2)
    area_a = np.prod(np.clip(a[:, 2:] - a[:, :2], 0.0, None), axis=1)
    area_b = np.prod(np.clip(b[:, 2:] - b[:, :2], 0.0, None), axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float = 0.5,
        max_keep: int | None = None) -> np.ndarray:
    """Greedy non-maximum suppression: indices of the kept boxes, best score first; with
    ``max_keep``, only the first that many (the same as cutting the full result, without the
    rest of the loop: a low score threshold leaves thousands of candidates)."""
    boxes, scores = np.asarray(boxes, float).reshape(-1, 4), np.asarray(scores, float).reshape(-1)
    order = np.argsort(-scores, kind="stable")
    keep = []
    while order.size and (max_keep is None or len(keep) < max_keep):
        i = order[0]
        keep.append(i)
        if order.size == 1:
            break
        iou = box_iou(boxes[i:i + 1], boxes[order[1:]])[0]
        order = order[1:][iou <= iou_threshold]
    return np.array(keep, np.int64)


def batched_nms(boxes: np.ndarray, scores: np.ndarray, classes: np.ndarray,
                iou_threshold: float = 0.5, max_keep: int | None = None) -> np.ndarray:
    """NMS within each class (boxes of different classes never suppress each other), best
    score first across classes; ``max_keep`` as in :func:`nms`."""
    boxes = np.asarray(boxes, float).reshape(-1, 4)
    if not len(boxes):
        return np.zeros(0, np.int64)
    shift = (np.asarray(classes, float) * (boxes.max() + 1.0))[:, None]
    return nms(boxes + shift, scores, iou_threshold, max_keep)


def decode_yolo(output: np.ndarray, *, score_threshold: float = 0.25, iou_threshold: float = 0.5,
                max_detections: int = 300, class_agnostic: bool = False
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``output`` ``[1, 4 + nc, N]`` (or ``[4 + nc, N]``) → boxes (K,4: x1, y1, x2, y2 px of the
    network input), scores (K,), model class indices (K,), best first. Candidates with
    non-finite values are dropped."""
    out = np.asarray(output, np.float32)
    if out.ndim == 3:
        if out.shape[0] != 1:
            raise ValueError(f"one image at a time, got batch {out.shape[0]}")
        out = out[0]
    if out.ndim != 2 or out.shape[0] < 5:
        raise ValueError(f"expected [1, 4+nc, N], got shape {np.shape(output)}")
    pred = out.T  # N x (4 + nc)
    pred = pred[np.isfinite(pred).all(axis=1)]
    cls_scores = pred[:, 4:]
    classes = cls_scores.argmax(axis=1)
    scores = cls_scores[np.arange(len(pred)), classes]
    keep = scores > score_threshold
    pred, scores, classes = pred[keep], scores[keep], classes[keep]
    cx, cy, w, h = pred[:, 0], pred[:, 1], pred[:, 2], pred[:, 3]
    boxes = np.column_stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]).astype(np.float64)
    idx = nms(boxes, scores, iou_threshold, max_detections) if class_agnostic else \
        batched_nms(boxes, scores, classes, iou_threshold, max_detections)
    return boxes[idx], scores[idx].astype(np.float64), classes[idx].astype(np.int64)
