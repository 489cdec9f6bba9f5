"""Cone detector: CenterNet targets/decoding, COCO evaluation, genetic search, ConeNet ONNX export
and onnxruntime/torch backends, the shipped model on held-out renders, and the detector node."""

from __future__ import annotations

import numpy as np
import pytest

from fsactors.perception.centernet import decode
from fsactors.perception.evaluate import coco_metrics, fitness
from fsactors.perception.hpsearch import GeneticSearch, Gene
from fsactors.perception.letterbox import Letterbox
from fsactors.perception.synthetic import SceneSampler, centernet_targets, random_crop
from fsactors.perception.yolo import box_iou

BOXES = np.array([[100.0, 50.0, 112.0, 67.0], [300.5, 120.0, 340.0, 180.0], [20, 10, 25, 17]])
CLASSES = np.array([0, 3, 1])


def _heads_from_targets(boxes, classes, hw=(96, 160)):
    heat, ind, reg, mask = centernet_targets(boxes, classes, hw)
    r = np.zeros((4, hw[0] * hw[1]), np.float32)
    r[:, ind[mask > 0]] = reg[mask > 0].T
    import cv2

    peak = np.stack([cv2.dilate(h, np.ones((3, 3), np.uint8)) for h in heat])
    return heat, peak, r.reshape(4, *hw)


def test_targets_decode_roundtrip():
    heat, peak, reg = _heads_from_targets(BOXES, CLASSES)
    assert heat.max() == 1.0 and np.count_nonzero(heat == 1.0) == 3
    boxes, scores, classes = decode(heat, peak, reg, score_threshold=0.99)
    order = np.argsort(boxes[:, 0])
    np.testing.assert_allclose(boxes[order], BOXES[np.argsort(BOXES[:, 0])], atol=1e-4)
    assert sorted(classes.tolist()) == [0, 1, 3] and np.all(scores == 1.0)


def test_decode_keeps_one_box_of_a_near_cones_double_peak():
    """A near cone's heatmap can peak twice, with boxes overlapping at IoU 0.3–0.7: one box is
    kept. Two cones side by side (IoU 0.1) stay two."""
    near = np.array([[100.0, 40.0, 160.0, 110.0], [112.0, 48.0, 164.0, 112.0]])  # IoU ~0.6
    pair = np.array([[300.0, 40.0, 340.0, 90.0], [333.0, 40.0, 373.0, 90.0]])  # IoU ~0.1
    assert 0.5 < box_iou(near[:1], near[1:])[0, 0] < 0.7
    assert box_iou(pair[:1], pair[1:])[0, 0] < 0.15
    heat, _, reg = _heads_from_targets(np.vstack([near, pair]), np.zeros(4, int), hw=(48, 128))
    heat = np.where(heat == 1.0, heat, 0.0).astype(np.float32)  # the four peaks alone
    heat[0][heat[0] == 1.0] = [0.9, 0.8, 0.9, 0.8]  # scores, cells in row-major order
    peak = heat.copy()  # isolated cells: each is its own 3x3 maximum
    boxes, scores, _ = decode(heat, peak, reg, score_threshold=0.5)
    assert len(boxes) == 3
    assert np.isclose(box_iou(boxes, near).max(axis=0), 1.0).sum() == 1
    assert np.all(np.isclose(box_iou(boxes, pair).max(axis=0), 1.0))
    # the old overlap threshold kept both peaks of the near cone
    assert len(decode(heat, peak, reg, score_threshold=0.5, nms_iou=0.7)[0]) == 4


def test_multi_label_decode_reports_a_cone_once_per_class_and_suppresses_within_a_class():
    """Multi-label (YOLO validation's way of scoring): a cone whose orange and large-orange maps
    both peak is reported in both classes; a double peak within one class is still one box.
    The pipeline's decoding (class-agnostic) keeps only the better class."""
    cone = np.array([[100.0, 40.0, 160.0, 110.0]])
    heat, _, reg = _heads_from_targets(cone, np.array([2]), hw=(48, 128))
    heat = np.where(heat == 1.0, heat, 0.0).astype(np.float32)
    (y,), (x,) = np.nonzero(heat[2])
    heat[2, y, x], heat[3, y, x] = 0.8, 0.6  # orange, or large orange?
    twin = _heads_from_targets(np.array([[112.0, 48.0, 164.0, 112.0]]), np.array([2]), hw=(48, 128))
    (y2,), (x2,) = np.nonzero(twin[0][2] == 1.0)
    heat[2, y2, x2] = 0.7  # a second orange peak of the same cone (IoU ~0.6)
    reg[:, y2, x2] = twin[2][:, y2, x2]
    peak = heat.copy()
    boxes, scores, classes = decode(heat, peak, reg, score_threshold=0.5, class_agnostic=False,
                                    nms_iou=0.5)
    assert classes.tolist() == [2, 3] and np.allclose(scores, [0.8, 0.6])
    assert np.allclose(boxes, np.repeat(cone, 2, axis=0), atol=1e-4)
    boxes, scores, classes = decode(heat, peak, reg, score_threshold=0.5, class_agnostic=True)
    assert classes.tolist() == [2] and np.allclose(scores, [0.8])
    boxes, _, classes = decode(heat, peak, reg, score_threshold=0.5, class_agnostic=False,
                               nms_iou=0.5, max_detections=1)
    assert classes.tolist() == [2]


def test_random_crop_keeps_boxes_consistent():
    rng = np.random.default_rng(1)
    img = np.zeros((384, 640, 3), np.uint8)
    for b in BOXES.astype(int):
        img[b[1]:b[3], b[0]:b[2]] = 255
    for _ in range(20):
        crop, boxes, classes = random_crop(img, BOXES, CLASSES, (320, 192), rng)
        assert crop.shape == (192, 320, 3) and len(boxes) == len(classes)
        for b in boxes.astype(int):  # each kept box still covers white pixels
            assert crop[b[1]:b[3], b[0]:b[2]].mean() > 200


def test_coco_metrics_numbers():
    gt_b, gt_c = [BOXES, BOXES[:2]], [CLASSES, CLASSES[:2]]
    perfect = coco_metrics(gt_b, gt_c, gt_b, [np.ones(3), np.ones(2)], gt_c)
    assert perfect["map50"] == pytest.approx(1.0) and perfect["map50_95"] == pytest.approx(1.0)
    assert np.isnan(perfect["per_class_ap50"]["orange"])  # no ground truth of that class
    assert fitness(perfect) == pytest.approx(1.0)
    # boxes shifted by 1/4 of their width: IoU 0.6, counted at 0.5 and 0.55 only
    w = BOXES[:, 2] - BOXES[:, 0]
    shifted = BOXES + np.column_stack([w / 4, 0 * w, w / 4, 0 * w])
    iou = np.diag(box_iou(shifted, BOXES))
    np.testing.assert_allclose(iou, 0.6)
    m = coco_metrics([BOXES], [CLASSES], [shifted], [np.ones(3)], [CLASSES])
    assert m["map50"] == pytest.approx(1.0)
    assert m["map50_95"] == pytest.approx(0.3, abs=0.01)  # 3 of 10 IoU thresholds ≤ 0.6
    wrong_class = coco_metrics([BOXES], [CLASSES], [BOXES], [np.ones(3)], [[1, 0, 0]])
    assert wrong_class["map50"] == pytest.approx(0.0)
    with pytest.raises(ValueError):
        coco_metrics([BOXES], [CLASSES], [], [], [])


def test_genetic_search_on_cheap_fitness():
    target = {"a": 0.8, "b": 30.0}
    space = {"a": Gene(0.1, 1.0), "b": Gene(1, 100, integer=True)}

    def f(hp):
        return -((hp["a"] - target["a"]) / 0.9) ** 2 - ((hp["b"] - target["b"]) / 99) ** 2

    init = {"a": 0.4, "b": 60, "fixed": "kept"}
    s = GeneticSearch(space, init, population=6, generations=25, seed=3)
    best, fbest = s.run(f)
    assert len(s.history) == 150 and s.history[0][0]["a"] == 0.4
    assert fbest > f(init) + 0.15 and fbest > -0.02
    assert best["fixed"] == "kept" and isinstance(best["b"], int)
    assert all(0.1 <= h["a"] <= 1.0 and 1 <= h["b"] <= 100 for h, _ in s.history)
    # mutation: small relative steps (variation 0.04)
    steps = [abs(s.mutate(init)["a"] / 0.4 - 1) for _ in range(200)]
    assert 0.01 < np.median(steps) < 0.06 and max(steps) < 0.25
    again = GeneticSearch(space, init, population=6, generations=25, seed=3).run(f)
    assert again == (best, fbest)  # deterministic for a seed


def test_letterbox_maps_boxes_back():
    lb = Letterbox.fit((1280, 720), (640, 384))
    assert lb.scale == 0.5
    out = lb.apply(np.full((720, 1280, 3), 7, np.uint8))
    assert out.shape == (384, 640, 3) and out[359, 0, 0] == 7 and out[360, 0, 0] == 114
    np.testing.assert_allclose(lb.boxes_to_source([[10, 20, 30, 40]]), [[20, 40, 60, 80]])


torch = pytest.importorskip("torch")


def test_conenet_onnx_matches_torch(tmp_path):
    from fsactors.perception.backends import ConeNetDetector
    from fsactors.perception.export import export_onnx
    from fsactors.perception.model import ConeNet, count_parameters

    torch.manual_seed(0)
    model = ConeNet(width=0.5).eval()
    assert 40_000 < count_parameters(model) < 150_000
    path = export_onnx(model, tmp_path / "m.onnx", (128, 96))
    torch.save({"width": 0.5, "state_dict": model.state_dict()}, tmp_path / "m.pt")
    x = torch.from_numpy(np.random.default_rng(0).uniform(0, 255, (1, 3, 96, 128))
                         .astype(np.float32))
    with torch.inference_mode():
        ref = [t.numpy() for t in model(x)]
    assert [r.shape for r in ref] == [(1, 5, 24, 32), (1, 5, 24, 32), (1, 4, 24, 32)]
    ort_det = ConeNetDetector(path, input_wh=(128, 96), runtime="onnxruntime")
    got = ort_det._heads(x.numpy())
    for a, b in zip(got, ref):
        np.testing.assert_allclose(a, b, atol=1e-4)
    torch_det = ConeNetDetector(path, input_wh=(128, 96), runtime="torch")
    assert torch_det.runtime == "torch"
    img = np.random.default_rng(1).integers(0, 255, (96, 128, 3), dtype=np.uint8)
    heat = torch_det._heads(img.transpose(2, 0, 1)[None].astype(np.float32))[0]
    for d in (ort_det, torch_det):  # keep the clearest ~1 % of cells (an untrained model)
        d.score_threshold = float(np.quantile(heat, 0.99))
    (b1, _, c1), (b2, _, c2) = ort_det.detect(img), torch_det.detect(img)
    assert len(b1) > 5 and abs(len(b1) - len(b2)) <= 1
    iou = box_iou(b1, b2)
    same = (iou.max(axis=1) > 0.999) & (c2[iou.argmax(axis=1)] == c1)
    assert same.mean() > 0.9
    with pytest.raises(RuntimeError, match="cannot load"):
        ConeNetDetector(tmp_path / "missing.onnx")


def test_int8_model_agrees_with_its_fp32_source_and_falls_back_to_its_checkpoint(tmp_path):
    from fsactors.perception.backends import ConeNetDetector, torch_checkpoint
    from fsactors.perception.export import export_onnx
    from fsactors.perception.model import ConeNet
    from fsactors.perception.quantize import calibration_images, quantize

    torch.manual_seed(1)
    model = ConeNet(width=0.5).eval()
    src = export_onnx(model, tmp_path / "m.onnx", (128, 96))
    torch.save({"width": 0.5, "state_dict": model.state_dict()}, tmp_path / "m.pt")
    dst = quantize(src, tmp_path / "m_int8.onnx", calibration_images(4, (128, 96), seed=3))
    assert torch_checkpoint(dst) == tmp_path / "m.pt" == torch_checkpoint(src)
    x = calibration_images(1, (128, 96), seed=4)[0]
    fp32 = ConeNetDetector(src, input_wh=(128, 96), runtime="onnxruntime")._heads(x)
    int8 = ConeNetDetector(dst, input_wh=(128, 96), runtime="onnxruntime")._heads(x)
    for a, b in zip(int8, fp32):  # heat in 0..1, reg in cells: a few quantisation steps
        assert np.abs(a - b).max() < 0.05 * max(1.0, float(np.abs(b).max()))
    assert ConeNetDetector(dst, input_wh=(128, 96), runtime="torch").runtime == "torch"
    with pytest.raises(ValueError, match="at least one"):
        quantize(src, tmp_path / "x.onnx", [])
    with pytest.raises(ValueError, match="quantised already"):
        quantize(dst, tmp_path / "x.onnx", calibration_images(1, (128, 96)))


@pytest.fixture(scope="module")
def shipped():
    from fsactors.perception.backends import DEFAULT_MODEL, ConeNetDetector

    if not DEFAULT_MODEL.is_file():
        pytest.fail(f"shipped model missing: {DEFAULT_MODEL}")
    return ConeNetDetector(DEFAULT_MODEL, score_threshold=0.3)


def test_shipped_model_finds_cones_in_held_out_renders(shipped):
    """Renders the model never saw (seed outside training/validation): near cones (box height
    ≥ 12 px at 640x360) are found with IoU ≥ 0.5 and the right colour."""
    sampler = SceneSampler(np.random.default_rng(424242), size=(640, 360), pad_to=(640, 360))
    found = total = false_pos = n_det = 0
    for _ in range(12):
        img, boxes, classes = sampler.sample()
        db, ds, dc = shipped.detect(img)
        n_det += len(db)
        big = (boxes[:, 3] - boxes[:, 1]) >= 12
        iou = box_iou(boxes, db) if len(db) else np.zeros((len(boxes), 0))
        for k in np.flatnonzero(big):
            total += 1
            found += bool(np.any((iou[k] >= 0.5) & (dc == classes[k])))
        false_pos += int(np.sum(iou.max(axis=0, initial=0) < 0.3)) if len(db) else 0
    assert total > 40
    assert found / total > 0.85, (found, total)
    assert false_pos / max(n_det, 1) < 0.2


def test_detector_node_conenet(shipped):
    from fsactors.actors.base import NodeContext
    from fsactors.actors.detector import DetectorNode
    from fsactors.messages import StereoFrame

    node = DetectorNode("det", {})
    node.configure(NodeContext())
    node.activate()
    sampler = SceneSampler(np.random.default_rng(5), size=(1280, 720), pad_to=(1280, 720))
    img, boxes, _ = sampler.sample()
    node.on_input("frame", StereoFrame(stamp=3.0, trace=(("cam", 3.0),), left=img), now=3.0)
    node.on_input("frame", StereoFrame(stamp=3.1, left=np.zeros((720, 1280), np.uint8)), now=3.1)
    (port, det), = node.drain()
    assert det.image_size == (1280, 720) and det.trace == (("cam", 3.0),)
    assert node.health()["rejected"] == 1 and node.health()["runtime"] == "onnxruntime"
    big = boxes[(boxes[:, 3] - boxes[:, 1]) > 30]
    assert len(big) and len(det.boxes)
    assert np.all(box_iou(big, det.boxes).max(axis=1) > 0.5)  # full-resolution coordinates


def test_train_runs_and_changes_weights():
    from fsactors.perception.model import ConeNet
    from fsactors.perception.train import TrainConfig, train

    torch.set_num_threads(1)
    cfg = TrainConfig(pool=8, batch=2, crop_w=128, crop_h=96, input_w=128, input_h=96,
                      refresh_per_step=0, width=0.5)
    torch.manual_seed(0)
    ref = ConeNet(0.5).state_dict()
    model, metrics = train(cfg, budget_s=1.0, seed=0)
    assert metrics == {} and not model.training
    changed = [k for k, v in model.state_dict().items()
               if v.dtype.is_floating_point and not torch.equal(v, ref[k])]
    assert len(changed) > 10
