"""Detector node: cone boxes in each camera frame (left image).

``backend="conenet"`` runs our ConeNet ONNX (onnxruntime, torch fallback from the ``.pt`` beside
it); ``"yolo"`` a team's YOLOv8/YOLO11 ONNX export, whose classes ``class_names`` lists. Boxes
are in pixels of the frame's left image.
"""

from __future__ import annotations

import time
from typing import Any, Literal

import numpy as np
from pydantic import Field

from fsactors.actors.base import Input, Node, Params
from fsactors.messages import Detections, StereoFrame, merge_traces
from fsactors.perception import CLASS_NAMES
from fsactors.perception.backends import DEFAULT_MODEL, ConeNetDetector, YoloDetector


class DetectorParams(Params):
    backend: Literal["conenet", "yolo"] = "conenet"
    model: str = str(DEFAULT_MODEL)  # ONNX path
    runtime: Literal["auto", "onnxruntime", "torch"] = "auto"  # conenet only
    input_w: int = Field(640, ge=32, le=4096, multiple_of=32)
    input_h: int = Field(384, ge=32, le=4096, multiple_of=32)
    score_threshold: float = Field(0.3, ge=0.0, le=1.0)
    # NMS overlap: None is the backend's own (conenet 0.3, its near-cone doubles; yolo 0.5)
    iou_threshold: float | None = Field(None, gt=0.0, le=1.0)
    threads: int = Field(2, ge=1, le=64)
    class_names: tuple[str, ...] = CLASS_NAMES  # yolo: the model's classes in index order


class DetectorNode(Node):
    kind = "detector"
    Params = DetectorParams
    inputs = {"frame": Input(StereoFrame)}
    outputs = {"detections": Detections}

    def on_configure(self) -> None:
        p = self.params
        wh = (p.input_w, p.input_h)
        nms = p.iou_threshold is not None  # else each backend's own default
        if p.backend == "yolo":
            self.detector = YoloDetector(p.model, class_names=p.class_names, input_wh=wh,
                                         score_threshold=p.score_threshold, threads=p.threads,
                                         **({"iou_threshold": p.iou_threshold} if nms else {}))
        else:
            self.detector = ConeNetDetector(p.model, input_wh=wh, score_threshold=p.score_threshold,
                                            threads=p.threads, runtime=p.runtime,
                                            **({"nms_iou": p.iou_threshold} if nms else {}))
        self.counts = {"frames": 0, "rejected": 0, "detections": 0}
        self.last_ms = 0.0

    def on_input(self, port: str, msg: StereoFrame, now: float) -> None:
        img = msg.left
        if not (isinstance(img, np.ndarray) and img.ndim == 3 and img.shape[2] == 3
                and img.dtype == np.uint8 and min(img.shape[:2]) >= 8):
            self.counts["rejected"] += 1
            return
        t0 = time.perf_counter()
        boxes, scores, classes = self.detector.detect(img)
        self.last_ms = 1e3 * (time.perf_counter() - t0)
        self.counts["frames"] += 1
        self.counts["detections"] += len(boxes)
        self.emit("detections", Detections(stamp=msg.stamp, trace=merge_traces(msg), boxes=boxes,
                                           classes=classes, scores=scores,
                                           image_size=(img.shape[1], img.shape[0])))

    def health(self) -> dict[str, Any]:
        return {**self.counts, "detect_ms": round(self.last_ms, 1),
                "runtime": getattr(self.detector, "runtime", "onnxruntime")}
