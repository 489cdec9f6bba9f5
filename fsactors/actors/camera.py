"""Camera node: stereo frames from the simulator's renderer or from a real camera.

``source="sim"``: the node holds the track's cones (map frame; from the ``track`` file, or a
:class:`ParamUpdate` with ``cones_xy``/``cones_color``) and on each timer tick renders the scene
seen from the latest ``truth`` pose; ``gt`` carries the ground-truth boxes. Frames are stamped
with the truth's stamp. Otherwise ``source`` is a device index, a video file/URL (``layout``
side_by_side for a ZED over UVC) or ``"zed"`` (the ZED SDK, :mod:`fsactors.hw.zed`); a capture
thread keeps the latest frame and the timer emits it, stamped with its capture time on the run
clock (the ZED: the SDK's image timestamp). ``depth="sgbm"`` adds an SGBM depth image
(``depth_m``); ``"sdk"`` takes the ZED SDK's (otherwise the SDK computes none).
Every frame starts the trace ``((node name, stamp),)``.

The ZED is opened at configure with the car file's serial, resolution and fps; its factory
calibration is the stereo geometry of its rectified frames (SGBM, the frame checks) and is
written to the run folder (``zed_<serial>.yaml``, a camera config). The camera config the
positioning node reads (``camera``) must agree with it within 1 %, or configure fails naming
both: point the car file's ``camera.calibration`` at that file.
"""

from __future__ import annotations

import math
import time
from typing import Any, Literal

import numpy as np
from pydantic import Field

from fsactors.actors.base import Input, Node, Params
import yaml

from fsactors.hw.camera import CameraDriver, CameraError, OpenCvGrabber
from fsactors.hw.stereo import StereoCalibration, StereoDepth, load_camera_config
from fsactors.hw.zed import ZedGrabber, calibration_mismatch
from fsactors.messages import GroundTruthBoxes, StereoFrame, VehicleTruth
from fsactors.sim.camera import RenderParams, StereoRenderer


class CameraParams(Params):
    source: str = "sim"  # "sim" | "zed" | device index ("0") | video file or URL
    layout: Literal["side_by_side", "mono"] = "side_by_side"  # OpenCV sources
    camera: str = "zed2i"  # camera config: name under cameras/ on the config search path, or a YAML path
    depth: Literal["sgbm", "sdk", "none"] = "sgbm"
    sgbm_downscale: int | None = Field(None, ge=1, le=8)  # override the camera config's
    track: str | None = None  # sim: track file (any format fsactors.sim.track_formats reads)
    rate_hz: float = Field(30.0, gt=0.0, le=120.0)
    loop: bool = False  # video files: restart at the end
    reconnect_s: float = Field(0.5, gt=0.0, le=30.0)
    # source "zed": the SDK's camera (None: the first found), resolution, fps and depth mode
    zed_serial: int | None = Field(None, ge=0)
    zed_resolution: Literal["HD2K", "HD1080", "HD1200", "HD720", "SVGA", "VGA"] = "HD720"
    zed_fps: int = Field(30, ge=1, le=120)
    zed_depth_mode: Literal["NONE", "PERFORMANCE", "QUALITY", "ULTRA", "NEURAL"] = "NEURAL"
    render: RenderParams = RenderParams()


class CameraNode(Node):
    kind = "camera"
    Params = CameraParams
    inputs = {"truth": Input(VehicleTruth, required=False, doc="sim: pose to render from")}
    outputs = {"frame": StereoFrame, "gt": GroundTruthBoxes}

    def on_configure(self) -> None:
        p = self.params
        cfg = load_camera_config(p.camera)
        self.calib, self.mount = cfg.calibration, cfg.mount
        self.sim = p.source == "sim"
        zed = None
        if p.source == "zed":
            zed = ZedGrabber(p.zed_resolution, p.zed_fps,
                             p.zed_depth_mode if p.depth == "sdk" else "NONE", p.zed_serial)
            self.calib = self._factory_calibration(zed, cfg)
        if p.depth == "sdk" and p.source != "zed":
            raise ValueError(f"camera {self.name!r}: depth 'sdk' needs source 'zed', "
                             f"not {p.source!r}")
        sgbm = cfg.sgbm if p.sgbm_downscale is None else cfg.sgbm.model_copy(
            update={"downscale": p.sgbm_downscale})
        self.stereo = StereoDepth(self.calib, sgbm) if p.depth == "sgbm" else None
        self.counts = {"frames": 0, "rejected_truth": 0, "depth_ms": 0.0}
        self.driver: CameraDriver | None = None
        self.renderer: StereoRenderer | None = None
        self.cones_xy = np.zeros((0, 2))
        self.cones_color = np.zeros(0, np.int64)
        self.truth: VehicleTruth | None = None
        self._rendered_stamp: float | None = None
        if self.sim:
            if p.track:
                from fsactors.sim.track_formats import load_track

                track = load_track(p.track)
                self.set_cones(track.cones_xy, track.cones_color)
            else:
                self._make_renderer()
        else:
            grabber = zed or OpenCvGrabber(p.source, p.layout)
            self.driver = CameraDriver(grabber, self.calib, loop=p.loop,
                                       reconnect_delay_s=p.reconnect_s)

    def _factory_calibration(self, zed: ZedGrabber, cfg) -> StereoCalibration:
        """Open the ZED, keep its factory calibration (and write it to the run folder as a
        camera config); CameraError if the configured camera config disagrees with it."""
        try:
            factory = zed.calibration()
            serial = zed.camera.serial_number()
        except CameraError:
            zed.release()
            raise
        where = ""
        if self.ctx.run_dir is not None:
            path = self.ctx.run_dir / f"zed_{serial}.yaml"
            path.write_text(yaml.safe_dump({
                "calibration": factory.model_dump(exclude_none=True),
                "sgbm": cfg.sgbm.model_dump(), "mount": cfg.mount.model_dump()}, sort_keys=False))
            where = f" (written to {path})"
        if diff := calibration_mismatch(cfg.calibration, factory):
            zed.release()
            raise CameraError(f"camera {self.name!r}: camera config {self.params.camera!r} differs "
                              f"from the ZED {serial}'s factory calibration{where}: "
                              f"{', '.join(diff)}")
        return factory

    def set_cones(self, xy: np.ndarray, color: np.ndarray) -> None:
        """The track's cones in the map frame (N,2 m) and their ConeColor (N,)."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        color = np.asarray(color, np.int64).reshape(-1)
        if len(xy) != len(color) or not np.isfinite(xy).all():
            raise ValueError(f"camera {self.name!r}: cones need N finite (x, y) and N colours")
        self.cones_xy, self.cones_color = xy, color
        self._make_renderer()

    def _make_renderer(self) -> None:
        if len(self.cones_xy):
            lo, hi = self.cones_xy.min(axis=0), self.cones_xy.max(axis=0)
            centre, radius = (lo + hi) / 2, float(np.linalg.norm(hi - lo)) / 2 + 30.0
        else:
            centre, radius = np.zeros(2), 60.0
        self.renderer = StereoRenderer(self.calib, self.ctx.rng(self.name), self.mount,
                                       self.params.render, tuple(centre), radius)

    def on_params(self, values: dict[str, Any]) -> None:
        if self.sim and "cones_xy" in values:
            self.set_cones(values["cones_xy"], values.get("cones_color", ()))

    def on_activate(self) -> None:
        if self.driver is not None:
            self.driver.start()

    def on_shutdown(self) -> None:
        if self.driver is not None:
            self.driver.stop()

    def on_input(self, port: str, msg: VehicleTruth, now: float) -> None:
        if not all(math.isfinite(v) for v in (msg.x, msg.y, msg.yaw)):
            self.counts["rejected_truth"] += 1
            return
        self.truth = msg

    def on_timer(self, now: float) -> None:
        if not self.active:
            return
        if self.sim:
            self._render()
        else:
            self._capture(now)

    def _render(self) -> None:
        t = self.truth
        if t is None or t.stamp == self._rendered_stamp:
            return
        self._rendered_stamp = t.stamp
        c, s = math.cos(t.yaw), math.sin(t.yaw)
        d = self.cones_xy - [t.x, t.y]
        xy_base = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])
        left, right, gt = self.renderer.render(xy_base, self.cones_color,
                                               car_pose_map=(t.x, t.y, t.yaw))
        trace = ((self.name, t.stamp),)
        self._emit_frame(t.stamp, trace, left, right, None)
        self.emit("gt", GroundTruthBoxes(stamp=t.stamp, trace=trace, boxes=gt.boxes,
                                         classes=gt.classes, xy_base=gt.xy_base))

    def _capture(self, now: float) -> None:
        f = self.driver.latest()
        if f is None:
            return
        # lockstep (replaying a file): the tick's time; wall: the capture time on the run clock
        stamp = now if self.ctx.clock == "lockstep" else now - (self.driver.clock() - f.t_capture)
        self._emit_frame(stamp, ((self.name, stamp),), f.left, f.right, f.depth_m)

    def _emit_frame(self, stamp, trace, left, right, depth) -> None:
        if self.stereo is not None and right is not None:
            t0 = time.perf_counter()
            depth = self.stereo.depth(left, right)
            self.counts["depth_ms"] = 1e3 * (time.perf_counter() - t0)
        self.counts["frames"] += 1
        self.emit("frame", StereoFrame(stamp=stamp, trace=trace, left=left, right=right,
                                       depth_m=depth, frame_id="camera_left"))

    def health(self) -> dict[str, Any]:
        out = {"source": self.params.source, "frames": self.counts["frames"],
               "rejected_truth": self.counts["rejected_truth"],
               "depth_ms": round(self.counts["depth_ms"], 1)}
        if self.driver is not None:
            out.update(self.driver.stats())
        return out
