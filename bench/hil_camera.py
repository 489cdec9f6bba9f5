"""The HIL camera stream (issue 29): frames per second at each resolution, end to end. For each
camera config, ``fsactors.hil.camera_stream`` renders the skidpad from a car driving its entry
lane at 5 m/s and serves it; OpenCV reads the stream as the camera node does (side by side,
split) for ``--seconds``. Reported: the stream's rendered fps and render+encode time, the fps
OpenCV received, and the decode time per frame.

Then, in-process, the two costs of a vision frame at 640x360 per eye over poses along the
skidpad (its entry lane and a right circle): rendering the pair with and without the stream's
view cull (CPU ms a frame, interleaved A/B), and the detector at each input size (CPU and wall
ms a frame, and the share of the rendered cones it finds within 10 and 20 m: a box of IoU
>= 0.4 with the renderer's ground truth).

    .venv/bin/python bench/hil_camera.py [--seconds 15] [--fps 15] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import threading
import time

import numpy as np

from fsactors.hil.camera_stream import CameraStream, StreamConfig, in_view, renderer_for
from fsactors.hw.camera import OpenCvGrabber
from fsactors.perception.backends import ConeNetDetector

CAMERAS = ("zed2i_360p", "zed2i")  # 640x360 and 1280x720 per eye
DETECTOR_INPUTS = ((640, 384), (512, 288), (416, 256), (320, 192))


def measure(camera: str, seconds: float, fps: float) -> dict:
    stream = CameraStream(StreamConfig("default", "skidpad", 0, camera, fps))
    url = stream.start()
    stop = threading.Event()

    def drive() -> None:  # the pose the HIL's loop would give, at 100 Hz
        t0 = time.monotonic()
        while not stop.is_set():
            t = time.monotonic()
            stream.pose(t, 5.0 * (t - t0) % 15.0, 0.0, 0.0, 5.0, 0.0)
            time.sleep(0.01)

    th = threading.Thread(target=drive, daemon=True)
    th.start()
    grab = OpenCvGrabber(url, "side_by_side")
    grab.open()
    got, decode_ms, size = 0, [], None
    t_end = time.monotonic() + seconds
    t_first = None
    while time.monotonic() < t_end:
        t0 = time.perf_counter()
        frame = grab.grab()
        if frame is None:
            break
        decode_ms.append((time.perf_counter() - t0) * 1e3)
        t_first = t_first or time.monotonic()
        got += 1
        size = frame[0].shape[1::-1]
    span = time.monotonic() - (t_first or time.monotonic())
    grab.release()
    stop.set()
    th.join()
    stats = stream.stop()
    return {"camera": camera, "eye": f"{size[0]}x{size[1]}" if size else None,
            "fps_asked": fps, "fps_rendered": stats.get("fps"),
            "render_encode_ms_p50": stats.get("render_encode_ms_p50"),
            "fps_received": round((got - 1) / span, 2) if span > 0 and got > 1 else None,
            "read_ms_p50": round(float(np.percentile(decode_ms, 50)), 1) if decode_ms else None,
            "frames_received": got}


def _poses() -> list[tuple[float, float, float]]:
    """The entry lane (1 m steps) and a right circle (16 poses), skidpad frame."""
    r = 9.125
    circle = [(r * math.sin(a), -r + r * math.cos(a), -a)
              for a in np.linspace(0.0, 2 * math.pi, 16, endpoint=False)]
    return [(-15.0 + i, 0.0, 0.0) for i in range(12)] + circle


def _base(xy: np.ndarray, pose) -> np.ndarray:
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    d = xy - (x, y)
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


def render_costs() -> dict:
    """CPU ms a stereo frame, the whole track given to the renderer vs the view cull."""
    renderer, xy, color = renderer_for(StreamConfig("skidpad", "skidpad", 0, "zed2i_360p", 15))
    cpu = {"all": [], "culled": []}
    for pose in _poses():
        base = _base(xy, pose)
        for kind in cpu:
            k = in_view(renderer, base) if kind == "culled" else slice(None)
            t0 = time.process_time()
            renderer.render(base[k], color[k], car_pose_map=pose)
            cpu[kind].append((time.process_time() - t0) * 1e3)
    return {f"render_{k}_cpu_ms": round(float(np.median(v)), 1) for k, v in cpu.items()}


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    lo, hi = np.maximum(a[:, None, :2], b[None, :, :2]), np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(hi - lo, 0.0, None), axis=2)
    area = lambda z: (z[:, 2] - z[:, 0]) * (z[:, 3] - z[:, 1])  # noqa: E731
    return inter / (area(a)[:, None] + area(b)[None] - inter)


def detector_costs() -> list[dict]:
    """Per detector input size: CPU and wall ms a left image, recall within 10 and 20 m."""
    renderer, xy, color = renderer_for(StreamConfig("skidpad", "skidpad", 0, "zed2i_360p", 15))
    frames = []
    for pose in _poses():
        left, _, truth = renderer.render(_base(xy, pose), color, car_pose_map=pose, stereo=False)
        frames.append((left, truth))
    rows = []
    for wh in DETECTOR_INPUTS:
        det = ConeNetDetector(input_wh=wh)
        det.detect(frames[0][0])  # warm-up
        cpu, wall, found = [], [], {10: [0, 0], 20: [0, 0]}
        for left, truth in frames:
            c0, w0 = time.process_time(), time.perf_counter()
            boxes, _, _ = det.detect(left)
            cpu.append((time.process_time() - c0) * 1e3)
            wall.append((time.perf_counter() - w0) * 1e3)
            hit = (_iou(truth.boxes, boxes).max(axis=1) >= 0.4 if len(boxes) and len(truth.boxes)
                   else np.zeros(len(truth.boxes), bool))
            for m, f in found.items():
                near = truth.range_m < m
                f[0] += int(hit[near].sum())
                f[1] += int(near.sum())
        rows.append({"input": f"{wh[0]}x{wh[1]}", "cpu_ms": round(float(np.median(cpu)), 1),
                     "wall_ms": round(float(np.median(wall)), 1),
                     **{f"recall_{m}m": round(f[0] / max(f[1], 1), 3) for m, f in found.items()}})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--fps", type=float, default=15.0)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    rows = [measure(c, a.seconds, a.fps) for c in CAMERAS]
    print(f"load average {os.getloadavg()[0]:.1f}")
    print("| camera | per eye | fps asked | fps rendered | render+encode p50 ms "
          "| fps received (OpenCV) | read p50 ms |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['camera']} | {r['eye']} | {r['fps_asked']:g} | {r['fps_rendered']} | "
              f"{r['render_encode_ms_p50']} | {r['fps_received']} | {r['read_ms_p50']} |")
    render = render_costs()
    print(f"\nrender 640x360 pair, CPU ms a frame (median): whole track "
          f"{render['render_all_cpu_ms']}, view cull {render['render_culled_cpu_ms']}")
    det = detector_costs()
    print("\n| detector input | CPU ms | wall ms | recall < 10 m | recall < 20 m |")
    print("|---|---|---|---|---|")
    for r in det:
        print(f"| {r['input']} | {r['cpu_ms']} | {r['wall_ms']} | {r['recall_10m']} | "
              f"{r['recall_20m']} |")
    print(f"load average {os.getloadavg()[0]:.1f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"load_average": os.getloadavg(), "rows": rows, "render": render,
                       "detector": det}, f, indent=1)


if __name__ == "__main__":
    main()
