"""Detector evaluation with pycocotools: mAP50, mAP50:95, recall, per-class AP.

Inputs per image: ground-truth boxes (N,4: x1, y1, x2, y2 px) and classes, detections with
scores. Classes without ground truth in the split get NaN and are left out of the means.
``recall`` is COCO's recall at IoU 0.5 (up to 100 detections per image), averaged over classes.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Sequence

import numpy as np
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from fsactors.perception import CLASS_NAMES


def fitness(metrics: dict) -> float:
    """The paper's hyper-parameter fitness F = 0.1·Recall + 0.1·mAP50 + 0.8·mAP50:95."""
    return 0.1 * metrics["recall"] + 0.1 * metrics["map50"] + 0.8 * metrics["map50_95"]


def _xywh(b: np.ndarray) -> np.ndarray:
    b = np.asarray(b, float).reshape(-1, 4)
    return np.column_stack([b[:, 0], b[:, 1], b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]])


def coco_metrics(gt_boxes: Sequence[np.ndarray], gt_classes: Sequence[np.ndarray],
                 det_boxes: Sequence[np.ndarray], det_scores: Sequence[np.ndarray],
                 det_classes: Sequence[np.ndarray],
                 class_names: Sequence[str] = CLASS_NAMES) -> dict:
    """COCO metrics of detections against ground truth, image by image (equal-length lists)."""
    if not (len(gt_boxes) == len(gt_classes) == len(det_boxes) == len(det_scores)
            == len(det_classes)):
        raise ValueError("ground truth and detections must list the same images")
    images, anns, dets = [], [], []
    for i, (gb, gc, db, ds, dc) in enumerate(zip(gt_boxes, gt_classes, det_boxes, det_scores,
                                                 det_classes)):
        images.append({"id": i})
        for b, c in zip(_xywh(gb), np.asarray(gc).reshape(-1)):
            anns.append({"id": len(anns) + 1, "image_id": i, "category_id": int(c),
                         "bbox": b.tolist(), "area": float(b[2] * b[3]), "iscrowd": 0})
        for b, s, c in zip(_xywh(db), np.asarray(ds).reshape(-1), np.asarray(dc).reshape(-1)):
            dets.append({"image_id": i, "category_id": int(c), "bbox": b.tolist(),
                         "score": float(s)})
    nan_all = {"map50": 0.0, "map50_95": 0.0, "recall": 0.0,
               "per_class_ap50": {n: float("nan") for n in class_names},
               "per_class_ap50_95": {n: float("nan") for n in class_names},
               "n_images": len(images), "n_objects": len(anns)}
    if not anns:
        raise ValueError("no ground-truth objects to evaluate against")
    if not dets:
        return nan_all
    gt = COCO()
    gt.dataset = {"images": images, "annotations": anns,
                  "categories": [{"id": k, "name": n} for k, n in enumerate(class_names)]}
    with contextlib.redirect_stdout(io.StringIO()):
        gt.createIndex()
        dt = gt.loadRes(dets)
        ev = COCOeval(gt, dt, "bbox")
        ev.params.maxDets = [1, 10, 100]
        ev.evaluate()
        ev.accumulate()
    prec = ev.eval["precision"][:, :, :, 0, 2]  # T x R x K (area all, 100 dets)
    rec = ev.eval["recall"][:, :, 0, 2]  # T x K
    seen = np.concatenate([np.asarray(c).reshape(-1) for c in gt_classes])
    present = np.isin(np.arange(len(class_names)), seen)

    def ap(p: np.ndarray) -> float:
        p = p[p > -1]
        return float(p.mean()) if p.size else 0.0

    ap50 = np.array([ap(prec[0, :, k]) if present[k] else np.nan for k in range(len(class_names))])
    ap5095 = np.array([np.mean([ap(prec[t, :, k]) for t in range(prec.shape[0])])
                       if present[k] else np.nan for k in range(len(class_names))])
    r50 = np.array([max(rec[0, k], 0.0) if present[k] else np.nan
                    for k in range(len(class_names))])
    return {"map50": float(np.nanmean(ap50)), "map50_95": float(np.nanmean(ap5095)),
            "recall": float(np.nanmean(r50)),
            "per_class_ap50": dict(zip(class_names, ap50.tolist())),
            "per_class_ap50_95": dict(zip(class_names, ap5095.tolist())),
            "n_images": len(images), "n_objects": len(anns)}
