"""YOLOv8/YOLO11 ONNX decoding and numpy NMS, with an ONNX model whose output has that layout."""

from __future__ import annotations

import numpy as np
import pytest

from fsactors.messages import ConeColor
from fsactors.perception.yolo import batched_nms, box_iou, decode_yolo, nms

NC = 5


def _candidates() -> np.ndarray:
    """[1, 4+nc, N]: cx, cy, w, h (px of a 640x640 input) then class scores."""
    rows = [  # cx, cy, w, h, scores...
        (100, 200, 20, 40, [0.9, 0.0, 0.0, 0.0, 0.0]),  # blue, kept
        (102, 201, 20, 40, [0.8, 0.1, 0.0, 0.0, 0.0]),  # blue, IoU ~0.85 with #0: suppressed
        (101, 200, 20, 40, [0.0, 0.7, 0.0, 0.0, 0.0]),  # yellow on top of #0: other class, kept
        (400, 300, 30, 50, [0.0, 0.0, 0.1, 0.6, 0.0]),  # large orange, kept
        (500, 100, 10, 10, [0.1, 0.1, 0.1, 0.1, 0.2]),  # below threshold
        (300, 300, 10, 10, [np.nan, 0.9, 0.0, 0.0, 0.0]),  # NaN: dropped
    ]
    out = np.array([[*r[:4], *r[4]] for r in rows], np.float32).T
    return out[None]


def test_box_iou_and_nms_numbers():
    a = np.array([[0, 0, 10, 10]])
    b = np.array([[5, 0, 15, 10], [20, 20, 30, 30], [0, 0, 10, 10]])
    np.testing.assert_allclose(box_iou(a, b), [[50 / 150, 0.0, 1.0]])
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [50, 50, 60, 60], [2, 0, 12, 10]], float)
    scores = np.array([0.5, 0.9, 0.8, 0.7])
    assert nms(boxes, scores, 0.5).tolist() == [1, 2]
    assert nms(boxes, scores, 0.95).tolist() == [1, 2, 3, 0]
    # same boxes, different classes: nothing suppressed across classes
    assert sorted(batched_nms(boxes[:2], scores[:2], np.array([0, 1]), 0.5).tolist()) == [0, 1]
    assert nms(np.zeros((0, 4)), np.zeros(0)).size == 0


def test_decode_yolo_layout():
    boxes, scores, classes = decode_yolo(_candidates(), score_threshold=0.25, iou_threshold=0.5)
    assert classes.tolist() == [0, 1, 3]
    np.testing.assert_allclose(scores, [0.9, 0.7, 0.6], rtol=1e-6)
    np.testing.assert_allclose(boxes[0], [90, 180, 110, 220])
    np.testing.assert_allclose(boxes[2], [385, 275, 415, 325])
    boxes, _, classes = decode_yolo(_candidates(), score_threshold=0.25, class_agnostic=True)
    assert classes.tolist() == [0, 3]  # the yellow one is now suppressed by the blue
    with pytest.raises(ValueError, match="4\\+nc"):
        decode_yolo(np.zeros((1, 3, 10)))


@pytest.fixture(scope="module")
def yolo_onnx(tmp_path_factory):
    """A torch module exported to ONNX that outputs the known [1, 9, 6] tensor (plus 0·input, so
    the graph depends on its input like a real detector)."""
    torch = pytest.importorskip("torch")

    class Fake(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.register_buffer("out", torch.from_numpy(_candidates()))

        def forward(self, x):
            return self.out + 0.0 * x.mean()

    path = tmp_path_factory.mktemp("yolo") / "fake_yolo.onnx"
    torch.onnx.export(Fake(), (torch.zeros(1, 3, 640, 640),), str(path), opset_version=17,
                      dynamo=False, input_names=["images"], output_names=["output0"])
    return path


def test_yolo_backend_with_onnx_model(yolo_onnx):
    from fsactors.perception.backends import YoloDetector

    # a team's model trained with FSOCO classes in alphabetical order
    names = ("blue", "large_orange", "orange", "unknown", "yellow")
    det = YoloDetector(yolo_onnx, class_names=names, score_threshold=0.25)
    assert det.input_wh == (640, 640)
    img = np.zeros((720, 1280, 3), np.uint8)  # letterboxed by 0.5 into 640x640
    boxes, scores, classes = det.detect(img)
    # model classes 0, 1, 3 → blue, large_orange, unknown
    assert classes.tolist() == [ConeColor.BLUE, ConeColor.LARGE_ORANGE, ConeColor.UNKNOWN]
    np.testing.assert_allclose(boxes[0], [180, 360, 220, 440], rtol=1e-6)  # x2 back to 1280x720
    np.testing.assert_allclose(scores, [0.9, 0.7, 0.6], rtol=1e-6)
    with pytest.raises(ValueError, match="classes"):
        YoloDetector(yolo_onnx, class_names=("blue", "yellow")).detect(img)
    with pytest.raises(ValueError, match="uint8"):
        det.detect(np.zeros((720, 1280), np.float32))


def test_detector_node_yolo_backend(yolo_onnx):
    from fsactors.actors.base import NodeContext
    from fsactors.actors.detector import DetectorNode
    from fsactors.messages import StereoFrame

    node = DetectorNode("det", {"backend": "yolo", "model": str(yolo_onnx)})
    node.configure(NodeContext())
    node.activate()
    img = np.zeros((640, 640, 3), np.uint8)
    node.on_input("frame", StereoFrame(stamp=1.5, trace=(("cam", 1.5),), left=img), now=1.6)
    node.on_input("frame", StereoFrame(stamp=1.6, left=np.zeros((4, 4), np.uint8)), now=1.7)
    out = node.drain()
    assert len(out) == 1 and node.health()["rejected"] == 1
    port, det = out[0]
    assert port == "detections" and det.stamp == 1.5 and det.trace == (("cam", 1.5),)
    assert det.image_size == (640, 640)
    assert det.classes.tolist() == [0, 1, 3]
    np.testing.assert_allclose(det.boxes[1], [91, 180, 111, 220])


def test_nms_cut_short_keeps_the_same_first_boxes():
    """``max_keep`` stops the greedy loop early: the same boxes as cutting the full result."""
    rng = np.random.default_rng(4)
    xy = rng.uniform(0, 600, (3000, 2))
    wh = rng.uniform(5, 80, (3000, 2))
    boxes = np.column_stack([xy, xy + wh])
    scores = rng.random(3000)
    classes = rng.integers(0, 5, 3000)
    for k in (1, 50, 300):
        assert np.array_equal(nms(boxes, scores, 0.5, max_keep=k), nms(boxes, scores, 0.5)[:k])
        assert np.array_equal(batched_nms(boxes, scores, classes, 0.7, max_keep=k),
                              batched_nms(boxes, scores, classes, 0.7)[:k])
    assert len(nms(boxes[:0], scores[:0], 0.5, max_keep=3)) == 0
