"""The HIL camera stream (issue 29): frames per second at each resolution, end to end. For each
camera config, ``fsactors.hil.camera_stream`` renders the skidpad from a car driving its entry
lane at 5 m/s and serves it; OpenCV reads the stream as the camera node does (side by side,
split) for ``--seconds``. Reported: the stream's rendered fps and render+encode time, the fps
OpenCV received, and the decode time per frame.

    .venv/bin/python bench/hil_camera.py [--seconds 15] [--fps 15] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import threading
import time

import numpy as np

from fsactors.hil.camera_stream import CameraStream, StreamConfig
from fsactors.hw.camera import OpenCvGrabber

CAMERAS = ("zed2i_360p", "zed2i")  # 640x360 and 1280x720 per eye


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
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"load_average": os.getloadavg(), "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
