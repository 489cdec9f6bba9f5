"""Detector backends: ConeNet on onnxruntime (torch fallback) and a team's YOLOv8/YOLO11 ONNX.

Every backend has ``detect(image_bgr) -> (boxes, scores, classes)`` with boxes (N,4: x1, y1, x2,
y2) in pixels of the *given* image, scores (N,) and classes (N,) as ConeColor, and ``input_wh``,
the network input (W, H) the image is letterboxed to.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fsactors.perception import CLASS_NAMES
from fsactors.perception.centernet import decode
from fsactors.perception.letterbox import Letterbox, to_nchw
from fsactors.perception.yolo import decode_yolo

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
FP32_MODEL = MODELS_DIR / "conenet.onnx"  # as trained (fsactors.perception.train)
# its int8 version (fsactors.perception.quantize): faster on a CPU, the same mAP
# (fsactors/models/README.md)
DEFAULT_MODEL = MODELS_DIR / "conenet_int8.onnx"


def torch_checkpoint(model: str | Path) -> Path:
    """The torch checkpoint beside an ONNX model: ``x.pt`` for ``x.onnx`` and for its int8
    version ``x_int8.onnx`` (the checkpoint it was quantised from)."""
    path = Path(model)
    return path.with_name(path.name.removesuffix(".onnx").removesuffix("_int8") + ".pt")


def _check_image(image: np.ndarray) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 \
            or image.dtype != np.uint8 or image.shape[0] < 8 or image.shape[1] < 8:
        raise ValueError(f"detector needs an HxWx3 uint8 BGR image, got "
                         f"{getattr(image, 'shape', None)} {getattr(image, 'dtype', None)}")
    return image


def ort_session(path: str | Path, threads: int = 2):
    """An onnxruntime CPU session with ``threads`` intra-op threads (one inter-op). Threads do
    not spin while idle: on shared cores spinning workers triple the latency."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


class ConeNetDetector:
    """ConeNet on onnxruntime (``runtime="onnxruntime"``), on torch from the ``.pt`` checkpoint
    beside the ONNX file (``"torch"``, :func:`torch_checkpoint`), or whichever works,
    onnxruntime first (``"auto"``)."""

    def __init__(self, model: str | Path = DEFAULT_MODEL, *, input_wh: tuple[int, int] = (640, 384),
                 score_threshold: float = 0.3, nms_iou: float = 0.3, max_detections: int = 100,
                 threads: int = 2, runtime: str = "auto"):
        self.input_wh, self.score_threshold, self.nms_iou, self.max_detections = \
            input_wh, score_threshold, nms_iou, max_detections
        path = Path(model)
        self.session = self.torch_model = None
        errors = []
        if runtime in ("auto", "onnxruntime"):
            try:
                self.session = ort_session(path, threads)
            except Exception as e:  # missing package or unreadable model
                errors.append(f"onnxruntime: {e}")
        if self.session is None and runtime in ("auto", "torch"):
            try:
                import torch

                from fsactors.perception.export import load_checkpoint

                torch.set_num_threads(threads)
                self.torch_model = load_checkpoint(torch_checkpoint(path))
            except Exception as e:
                errors.append(f"torch: {e}")
        if self.session is None and self.torch_model is None:
            raise RuntimeError(f"cannot load detector {path} ({runtime}): " + "; ".join(errors))
        self.runtime = "onnxruntime" if self.session is not None else "torch"

    def _heads(self, x: np.ndarray):
        if self.session is not None:
            return self.session.run(None, {"images": x})
        import torch

        with torch.inference_mode():
            return [t.numpy() for t in self.torch_model(torch.from_numpy(x))]

    def detect(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Boxes (N,4: x1, y1, x2, y2 px of ``image``), scores (N,), classes (N,)."""
        return self.decode(*self.heads(image))

    def heads(self, image: np.ndarray) -> tuple[Letterbox, list[np.ndarray]]:
        """The network's outputs (heat, peak, reg) for ``image`` and its letterbox."""
        image = _check_image(image)
        lb = Letterbox.fit((image.shape[1], image.shape[0]), self.input_wh)
        return lb, self._heads(to_nchw(lb.apply(image)))

    def decode(self, lb: Letterbox, heads: list[np.ndarray], **settings: Any
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`heads` → detections in image pixels, with this detector's decode settings
        (``score_threshold``, ``nms_iou``, ``max_detections``; one class per cone) unless
        ``settings`` (any :func:`~fsactors.perception.centernet.decode` keyword) override them."""
        kw = dict(score_threshold=self.score_threshold, nms_iou=self.nms_iou,
                  max_detections=self.max_detections)
        heat, peak, reg = heads
        boxes, scores, classes = decode(heat[0], peak[0], reg[0], **{**kw, **settings})
        return lb.boxes_to_source(boxes), scores, classes


class YoloDetector:
    """A YOLOv8/YOLO11 detect model exported to ONNX (``[1, 4+nc, N]`` output). ``class_names``
    lists the model's classes in index order as ConeColor names (FSOCO: blue, yellow, orange,
    large_orange, unknown); other names map to ``unknown``. The input size is read from the
    model, or ``input_wh`` for a model with dynamic input."""

    def __init__(self, model: str | Path, *, class_names: Sequence[str] = CLASS_NAMES,
                 input_wh: tuple[int, int] = (640, 640), score_threshold: float = 0.25,
                 iou_threshold: float = 0.5, max_detections: int = 300, threads: int = 2):
        self.session = ort_session(model, threads)
        inp = self.session.get_inputs()[0]
        self.input_name = inp.name
        h, w = inp.shape[2:4]
        self.input_wh = (w, h) if isinstance(w, int) and isinstance(h, int) else tuple(input_wh)
        unknown = CLASS_NAMES.index("unknown")
        self.class_map = np.array([CLASS_NAMES.index(n) if n in CLASS_NAMES else unknown
                                   for n in class_names], np.int64)
        self.score_threshold, self.iou_threshold, self.max_detections = \
            score_threshold, iou_threshold, max_detections

    def detect(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        image = _check_image(image)
        lb = Letterbox.fit((image.shape[1], image.shape[0]), self.input_wh)
        x = to_nchw(lb.apply(image)[..., ::-1]) * np.float32(1.0 / 255.0)  # RGB, 0..1
        out = self.session.run(None, {self.input_name: x})[0]
        nc = out.shape[-2] - 4
        if nc != len(self.class_map):
            raise ValueError(f"model has {nc} classes but class_names lists {len(self.class_map)}")
        boxes, scores, cls = decode_yolo(out, score_threshold=self.score_threshold,
                                         iou_threshold=self.iou_threshold,
                                         max_detections=self.max_detections)
        return lb.boxes_to_source(boxes), scores, self.class_map[cls]
