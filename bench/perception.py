"""Vision pipeline benchmark: detector accuracy and latency, tracker identity switches, cone
position error against distance, camera-to-cones latency.

* Detector: mAP50, mAP50:95, per-class AP (pycocotools) on a held-out split of renders at the
  detector's working size (640x360, the ZED 2i's 1280x720 halved; seed never used in training or
  validation), scored as YOLO's validation scores a detector (multi-label: a cone may be reported
  once per class; the protocol of the paper's figure) and, ``*_pipeline``, as the pipeline
  decodes (one class per cone); latency (median, onnxruntime, 2 threads) on 1280x720 frames,
  letterbox included.
* A rendered drive at 30 fps (camera node: 1280x720 stereo, SGBM depth) along a curved stretch of
  blue/yellow cones with orange and large-orange ones: detector → tracker → positioning nodes.
  Identity switches (CLEAR-MOT: a ground-truth cone matched, IoU ≥ 0.5, to a different track id
  than at its previous match) per 100 frames; position error of each matched cone against its
  true base_link position, binned by range (7 m: 6-8 m, 10 m: 9-11 m); pipeline latency =
  detector + tracker (with its per-box stereo matching) + positioning per frame (rendering
  excluded: a camera delivers the image). The drive is run again with a dense half-resolution
  SGBM depth image from the camera (``*_dense_sgbm``; its latency includes the SGBM).

    .venv/bin/python bench/perception.py [--json PATH] [--png PATH] [--test-images N] [--frames N]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from pathlib import Path

import cv2
import numpy as np

from fsactors.actors.base import NodeContext
from fsactors.actors.camera import CameraNode
from fsactors.actors.detector import DetectorNode
from fsactors.actors.positioning import PositioningNode
from fsactors.actors.tracker import TrackerNode
from fsactors.messages import ConeColor, GroundTruthBoxes, StereoFrame, VehicleTruth
from fsactors.perception import CLASS_NAMES
from fsactors.perception.backends import DEFAULT_MODEL, ConeNetDetector
from fsactors.perception.evaluate import coco_metrics
from fsactors.perception.iou_tracker import IouTracker
from fsactors.perception.synthetic import SceneSampler
from fsactors.perception.yolo import box_iou

TEST_SEED = 9_100_003  # the held-out test split (training uses 0.., validation 7_000_001)
SOURCES = ("stereo", "size", "fused")
COLOURS = {0: "tab:blue", 1: "gold", 2: "tab:orange", 3: "darkred", 4: "grey"}


# How a detector is scored: as YOLO's validation does (Ultralytics DetectionValidator: every
# class above conf 0.001 for each candidate, NMS within each class at IoU 0.7, at most 300), the
# protocol of the paper's 0.93 mAP50; and as the pipeline decodes (one class per cone, its
# NMS across classes at 0.3, at most 100), with a low threshold for the precision-recall curve.
PROTOCOLS = {
    "yolo_val": dict(class_agnostic=False, score_threshold=0.001, nms_iou=0.7,
                     max_detections=300),
    "pipeline": dict(class_agnostic=True, score_threshold=0.05),
}


def detector_metrics(n: int, det: ConeNetDetector) -> dict[str, dict]:
    """COCO metrics of ``det`` on ``n`` held-out renders, per protocol of :data:`PROTOCOLS`."""
    sampler = SceneSampler(np.random.default_rng(TEST_SEED), size=(640, 360), pad_to=(640, 360))
    gt_b, gt_c = [], []
    dets: dict[str, tuple[list, list, list]] = {k: ([], [], []) for k in PROTOCOLS}
    for _ in range(n):
        img, boxes, classes = sampler.sample()
        gt_b.append(boxes), gt_c.append(classes)
        lb, heads = det.heads(img)
        for name, settings in PROTOCOLS.items():
            for acc, v in zip(dets[name], det.decode(lb, heads, **settings)):
                acc.append(v)
    return {name: coco_metrics(gt_b, gt_c, *d) for name, d in dets.items()}


def drive_track(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cones (map frame) along an arc of radius 45 m, 3.5 m apart, 3.2 m wide, with a
    large-orange gate and a few orange cones; and the centre line (K,3: x, y, heading)."""
    s = np.arange(0.0, 90.0, 0.05)
    R = 45.0
    head = s / R
    centre = np.column_stack([R * np.sin(head), R * (1 - np.cos(head)), head])
    idx = np.arange(40, len(s), 70)
    c = centre[idx]
    n = np.column_stack([-np.sin(c[:, 2]), np.cos(c[:, 2])])
    xy = [c[:, :2] + 1.6 * n, c[:, :2] - 1.6 * n]
    col = [np.full(len(c), ConeColor.BLUE), np.full(len(c), ConeColor.YELLOW)]
    g = centre[400]
    gn = np.array([-math.sin(g[2]), math.cos(g[2])])
    xy.append(np.array([g[:2] + 2.0 * gn, g[:2] - 2.0 * gn]))
    col.append(np.full(2, ConeColor.LARGE_ORANGE))
    k = centre[rng.choice(np.arange(200, len(s), 10), 4, replace=False)]
    kn = np.column_stack([-np.sin(k[:, 2]), np.cos(k[:, 2])])
    xy.append(k[:, :2] + kn * rng.choice([-2.6, 2.6], (4, 1)))
    col.append(np.full(4, ConeColor.ORANGE))
    return np.vstack(xy), np.concatenate(col).astype(np.int64), centre


def match(gt_boxes, boxes, ids, cone_ids, last: dict, k: int):
    """Match ground-truth boxes to tracked boxes (IoU ≥ 0.5, greedy); update ``last`` (cone →
    (track id, frame)). Returns [(gt index, box index)] and the gt indices that switched id."""
    if not len(boxes) or not len(gt_boxes):
        return [], []
    iou = box_iou(gt_boxes, boxes)
    pairs, switched, used = [], [], set()
    for g in np.argsort(-iou.max(axis=1)):
        j = int(np.argmax(iou[g]))
        if iou[g, j] < 0.5 or j in used:
            continue
        used.add(j)
        cid, tid = int(cone_ids[g]), int(ids[j])
        if cid in last and last[cid][0] != tid:
            switched.append(g)
        last[cid] = (tid, k)
        pairs.append((g, j))
    return pairs, switched


def drive(frames: int, model: str, speed: float = 8.0, fps: float = 30.0, seed: int = 11,
          camera: dict | None = None) -> dict:
    """The rendered drive through the nodes; ``camera``: the camera node's params (default: no
    dense depth, the tracker matches the boxes, as ``--perception vision`` runs)."""
    rng = np.random.default_rng(seed)
    cones_xy, cones_col, centre = drive_track(rng)
    ctx = NodeContext(seed=seed)
    cam, det, trk, pos = (CameraNode("camera", camera or {"depth": "none"}),
                          DetectorNode("detector", {"model": model}),
                          TrackerNode("tracker", {}), PositioningNode("positioning", {}))
    for node in (cam, det, trk, pos):
        node.configure(ctx)
        node.activate()
    cam.set_cones(cones_xy, cones_col)
    ds = np.hypot(*np.diff(centre[:, :2], axis=0).T).mean()
    last_id: dict[int, tuple[int, int]] = {}  # cone → (track id, frame)
    original = IouTracker(predict=False, pad_px=0.0, max_missed=0)  # Bochinski et al. as published
    last_orig: dict[int, tuple[int, int]] = {}
    switches_orig = 0
    switches, det_ms, pipe_ms = 0, [], []
    errors = {src: [] for src in SOURCES}
    for k in range(frames):
        t = k / fps
        x, y, yaw = centre[min(int(speed * t / ds), len(centre) - 1)]
        cam.on_input("truth", VehicleTruth(stamp=t, x=x, y=y, yaw=yaw, v=speed), now=t)
        cam.on_timer(t)
        out = dict(cam.drain())
        frame: StereoFrame = out["frame"]
        gt: GroundTruthBoxes = out["gt"]
        t0 = time.perf_counter()
        det.on_input("frame", frame, now=t)
        (_, detections), = det.drain()
        det_ms.append(det.last_ms)
        trk.on_input("frame", frame, now=t)
        trk.on_input("detections", detections, now=t)
        (_, tracked), = trk.drain()
        pos.on_input("tracked", tracked, now=t)
        pos.drain()
        pipe_ms.append(cam.counts["depth_ms"] + 1e3 * (time.perf_counter() - t0))
        # ground-truth identity of each GT box: the nearest map cone
        c, s = math.cos(yaw), math.sin(yaw)
        gt_map = np.column_stack([x + c * gt.xy_base[:, 0] - s * gt.xy_base[:, 1],
                                  y + s * gt.xy_base[:, 0] + c * gt.xy_base[:, 1]])
        cone_ids = np.argmin(np.linalg.norm(gt_map[:, None] - cones_xy[None], axis=2), axis=1)
        o = original.update(detections.boxes, detections.scores, detections.classes)
        k_orig = o.ids >= 0
        _, sw = match(gt.boxes, detections.boxes[k_orig], o.ids[k_orig], cone_ids, last_orig, k)
        switches_orig += len(sw)
        pairs, sw = match(gt.boxes, tracked.boxes, tracked.track_ids, cone_ids, last_id, k)
        switches += len(sw)
        if not pairs:
            continue
        base = pos.positioner(tracked.image_size)
        positions = {src: dataclasses.replace(base, depth_source=src).locate(
            tracked.boxes, tracked.depth_m, tracked.classes) for src in SOURCES}
        for g, j in pairs:
            rng_m = float(np.hypot(*(gt.xy_base[g] - [cam.mount.x, cam.mount.y])))
            for src, p in positions.items():
                if p.valid[j]:
                    err = float(np.linalg.norm(p.xy[j] - gt.xy_base[g]))
                    errors[src].append((rng_m, err, int(gt.classes[g])))
    return {"switches": switches, "depth_source": pos.params.depth_source,
            "errors": {k: np.array(v).reshape(-1, 3) for k, v in errors.items()}, "det_ms": det_ms,
            "pipe_ms": pipe_ms, "frames": frames, "depth_ms": cam.counts["depth_ms"],
            "runtime": det.detector.runtime, "switches_original": switches_orig}


def plot(errors: np.ndarray, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for c in np.unique(errors[:, 2]).astype(int):
        e = errors[errors[:, 2] == c]
        ax.scatter(e[:, 0], e[:, 1], s=6, alpha=0.5, color=COLOURS[c], label=CLASS_NAMES[c])
    bins = np.arange(2.0, 22.0, 2.0)
    mids, meds = [], []
    for lo, hi in zip(bins, bins[1:]):
        e = errors[(errors[:, 0] >= lo) & (errors[:, 0] < hi), 1]
        if len(e) >= 3:
            mids.append((lo + hi) / 2), meds.append(np.median(e))
    ax.plot(mids, meds, "k-o", label="median (2 m bins)")
    ax.set_xlabel("distance from camera (m)")
    ax.set_ylabel("position error (m)")
    ax.set_ylim(0, max(1.0, float(np.percentile(errors[:, 1], 98))))
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def median_in(errors: np.ndarray, lo: float, hi: float) -> float:
    e = errors[(errors[:, 0] >= lo) & (errors[:, 0] < hi), 1]
    return float(np.median(e)) if len(e) else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the figures to this JSON file")
    ap.add_argument("--png", help="error-vs-distance plot (default: beside --json, else "
                    "perception_pos_error.png)")
    ap.add_argument("--test-images", type=int, default=300)
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--model", default=str(DEFAULT_MODEL), help="ConeNet ONNX file")
    args = ap.parse_args()
    png = Path(args.png) if args.png else (
        Path(args.json).with_name(Path(args.json).stem + "_pos_error.png") if args.json
        else Path("perception_pos_error.png"))
    cv2.setNumThreads(1)
    det = ConeNetDetector(args.model, threads=2)
    metrics = detector_metrics(args.test_images, det)
    m, mp = metrics["yolo_val"], metrics["pipeline"]
    d = drive(args.frames, args.model)
    # the same drive with a dense SGBM depth image from the camera (half resolution)
    dense = drive(args.frames, args.model, camera={"depth": "sgbm", "sgbm_downscale": 2})
    errs = d["errors"][d["depth_source"]]
    plot(errs, png)
    res = {
        "map50": round(m["map50"], 4), "map50_95": round(m["map50_95"], 4),
        "recall50": round(m["recall"], 4),
        "per_class_ap50": {k: (None if v != v else round(v, 4))
                           for k, v in m["per_class_ap50"].items()},
        "per_class_ap50_95": {k: (None if v != v else round(v, 4))
                              for k, v in m["per_class_ap50_95"].items()},
        "map_protocol": "YOLO validation: multi-label, conf 0.001, NMS within class at 0.7",
        "map50_pipeline": round(mp["map50"], 4), "map50_95_pipeline": round(mp["map50_95"], 4),
        "recall50_pipeline": round(mp["recall"], 4),
        "per_class_ap50_pipeline": {k: (None if v != v else round(v, 4))
                                    for k, v in mp["per_class_ap50"].items()},
        "pipeline_protocol": "one class per cone, NMS across classes at 0.3, conf 0.05",
        "test_images": m["n_images"], "test_objects": m["n_objects"],
        "detector_ms_p50": round(float(np.median(d["det_ms"])), 2),
        "detector_input": {"frame": [1280, 720], "network": list(det.input_wh),
                           "runtime": d["runtime"], "threads": 2},
        "pos_err_median_m_at_7m": round(median_in(errs, 6.0, 8.0), 3),
        "pos_err_median_m_at_10m": round(median_in(errs, 9.0, 11.0), 3),
        "pos_err_median_m_at_15m": round(median_in(errs, 14.0, 16.0), 3),
        "pos_samples_7m": int(np.sum((errs[:, 0] >= 6) & (errs[:, 0] < 8))),
        "pos_samples_10m": int(np.sum((errs[:, 0] >= 9) & (errs[:, 0] < 11))),
        "pos_depth_source": d["depth_source"],
        **{f"pos_err_median_m_at_{r}m_{src}":
           round(median_in(d["errors"][src], r - 1.0, r + 1.0), 3)
           for src in SOURCES for r in (7, 10, 15)},
        "id_switches_per_100": round(100.0 * d["switches"] / d["frames"], 2),
        "id_switches_per_100_original_iou_tracker": round(100.0 * d["switches_original"]
                                                          / d["frames"], 2),
        "drive_frames": d["frames"],
        "pipeline_ms_p50": round(float(np.median(d["pipe_ms"])), 1),
        "depth_method": "boxes (tracker: per-box epipolar matching)",
        **{f"pos_err_median_m_at_{r}m_dense_sgbm":
           round(median_in(dense["errors"][dense["depth_source"]], r - 1.0, r + 1.0), 3)
           for r in (7, 10, 15)},
        "pipeline_ms_p50_dense_sgbm": round(float(np.median(dense["pipe_ms"])), 1),
        "sgbm_depth_ms_last": round(dense["depth_ms"], 1),
        "png": str(png),
        "load_avg_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count(),
    }
    width = max(len(k) for k in res)
    for k, v in res.items():
        print(f"{k:<{width}}  {v}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
