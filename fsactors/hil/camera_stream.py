"""The stereo camera of the HIL car: its own process renders the track's cones from the car's
pose (the synthetic renderer of :mod:`fsactors.sim.camera`) and serves the pairs side by side
(left | right, as a ZED over UVC sends them) as an MJPEG stream on 127.0.0.1, which the camera
node opens like any OpenCV source.

A process of its own, so that rendering never holds the GIL of the VCU's loop. Each frame shows
the scene where the car is when the frame leaves: the pose is extrapolated (constant speed and
yaw rate) by the time rendering and encoding took for the previous frames, as a real camera's
image is exposed just before it is sent.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

POSE_FIELDS = 6  # t, x, y, yaw, v, yaw_rate
CULL_MARGIN_M = 1.0  # the view cull keeps cones this far outside the frustum (cone, baseline)
LATENCY_EMA = 0.2  # weight of the latest frame in the latency estimate


@dataclass(frozen=True)
class StreamConfig:
    """What the camera process renders: the track (as :func:`resolve_track` takes it), the
    camera config (``cameras/<name>.yaml``: resolution, intrinsics, mount), frames per second,
    JPEG quality, the HTTP port (0: any free one) and the seed of the scene."""

    track: str
    mission: str
    seed: int
    camera: str
    fps: float
    port: int = 0
    jpeg_quality: int = 85


class CameraStream:
    """The camera process: :meth:`start` it, give it the car's pose with :meth:`pose` at any
    rate, :meth:`stop` it (its statistics come back)."""

    def __init__(self, cfg: StreamConfig):
        self.cfg = cfg
        ctx = mp.get_context("spawn")  # no copy of the parent's threads or real-time state
        self._pose = ctx.Array("d", POSE_FIELDS + 1)  # ... and a sequence number
        self._stop = ctx.Event()
        self._parent, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(cfg, self._pose, self._stop, child),
                                 name="hil-camera", daemon=True)
        self.url = ""
        self.pid: int | None = None

    def start(self, timeout_s: float = 60.0) -> str:
        """Start the process; the stream's URL once it serves (RuntimeError: why it did not)."""
        self._proc.start()
        self.pid = self._proc.pid
        if not self._parent.poll(timeout_s):
            self.stop()
            raise RuntimeError(f"the camera process did not start in {timeout_s:.0f} s")
        kind, value = self._parent.recv()
        if kind != "url":
            self.stop()
            raise RuntimeError(f"the camera process failed: {value}")
        self.url = value
        return value

    def pose(self, t: float, x: float, y: float, yaw: float, v: float, yaw_rate: float) -> None:
        """The car's pose (map frame, m, rad) at time ``t`` (s, this machine's monotonic clock)."""
        with self._pose.get_lock():
            self._pose[:POSE_FIELDS] = (t, x, y, yaw, v, yaw_rate)
            self._pose[POSE_FIELDS] += 1

    def stop(self, timeout_s: float = 10.0) -> dict[str, Any]:
        """End the process (by its PID if it does not end itself); its statistics."""
        stats: dict[str, Any] = {}
        self._stop.set()
        if self._proc.pid is not None:
            self._proc.join(timeout_s)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(5.0)
        try:
            while self._parent.poll(0):
                kind, value = self._parent.recv()
                if kind == "stats":
                    stats = value
        except (EOFError, OSError):  # the process ended without (all of) them
            pass
        self._parent.close()
        return stats


def renderer_for(cfg: StreamConfig):
    """(renderer, cones_xy, cones_color) as the camera node's simulated source builds them."""
    from fsactors.hw.stereo import load_camera_config
    from fsactors.sim.camera import StereoRenderer
    from fsactors.sim.scenario import resolve_track

    cam = load_camera_config(cfg.camera)
    track = resolve_track(cfg.track, cfg.mission, cfg.seed)
    xy, color = np.asarray(track.cones_xy, float), np.asarray(track.cones_color, np.int64)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    rng = np.random.default_rng(cfg.seed)
    r = StereoRenderer(cam.calibration, rng, cam.mount, scene_centre=tuple((lo + hi) / 2),
                       scene_radius_m=float(np.linalg.norm(hi - lo)) / 2 + 30.0)
    return r, xy, color


def in_view(renderer, xy_base: np.ndarray) -> np.ndarray:
    """Which cones (base_link, m) the renderer may draw: within its range of the left camera,
    ahead of it and inside its horizontal field of view, each widened by ``CULL_MARGIN_M`` (a
    cone's size, the right eye's offset). The renderer projects every cone it is given (the
    most of its time on a track's hundreds); those it would cull anyway are dropped here."""
    m, c = renderer.mount, renderer.calib
    d = xy_base - (m.x, m.y)
    tan_half = max(c.cx, c.width - c.cx) / c.fx
    return ((np.hypot(d[:, 0], d[:, 1]) <= renderer.params.max_range_m)
            & (d[:, 0] > -CULL_MARGIN_M)
            & (np.abs(d[:, 1]) <= np.maximum(d[:, 0], 0.0) * tan_half + CULL_MARGIN_M))


def _serve(cfg: StreamConfig, shared, stop, conn) -> None:
    import cv2

    from fsactors.hil.mjpeg import MjpegServer

    try:
        renderer, cones_xy, cones_color = renderer_for(cfg)
        server = MjpegServer(cfg.port).start()
    except Exception as e:  # noqa: BLE001 - reported to the parent as one line
        conn.send(("error", f"{type(e).__name__}: {e}"))
        return
    conn.send(("url", server.url))
    period = 1.0 / cfg.fps
    latency = 0.0  # s from the pose's time to the frame's publication
    seen = -1.0
    work_ms: list[float] = []
    t_first = t_last = None
    frames = 0
    next_t = time.monotonic()
    try:
        while not stop.is_set():
            now = time.monotonic()
            if now < next_t:
                time.sleep(min(next_t - now, 0.05))
                continue
            next_t = max(next_t + period, now)  # a late frame does not make the next ones early
            with shared.get_lock():
                t, x, y, yaw, v, wz, seq = shared[:]
            if seq == seen or seq == 0:
                continue
            seen = seq
            t0 = time.monotonic()
            dt = t0 - t + latency  # where the car is when this frame leaves
            yaw_mid = yaw + 0.5 * wz * dt
            x, y, yaw = x + v * dt * math.cos(yaw_mid), y + v * dt * math.sin(yaw_mid), yaw + wz * dt
            c, s = math.cos(yaw), math.sin(yaw)
            d = cones_xy - [x, y]
            xy_base = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])
            seen_now = in_view(renderer, xy_base)
            left, right, _ = renderer.render(xy_base[seen_now], cones_color[seen_now],
                                             car_pose_map=(x, y, yaw))
            ok, jpeg = cv2.imencode(".jpg", np.hstack([left, right]),
                                    [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality])
            if not ok:
                continue
            server.publish(jpeg.tobytes())
            t1 = time.monotonic()
            latency += LATENCY_EMA * ((t1 - t0) - latency)
            work_ms.append((t1 - t0) * 1e3)
            frames += 1
            t_first = t1 if t_first is None else t_first
            t_last = t1
    finally:
        span = (t_last - t_first) if t_first is not None and t_last is not None else 0.0
        w = np.asarray(work_ms) if work_ms else np.zeros(1)
        conn.send(("stats", {
            "frames": frames, "fps_asked": cfg.fps,
            "fps": round((frames - 1) / span, 2) if span > 0 else None,
            "render_encode_ms_p50": round(float(np.percentile(w, 50)), 1),
            "render_encode_ms_p99": round(float(np.percentile(w, 99)), 1),
            "clients_at_end": server.clients, "frames_sent": server.frames_sent,
            "width": renderer.calib.width * 2, "height": renderer.calib.height,
            "url": server.url}))
        server.close()
