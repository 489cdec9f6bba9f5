"""Tracker node: IOU tracking of detections, plus per-box depth from the matching frame.

The frame (same stamp as the detections) brings ``depth_m`` (SGBM from the camera node, or the
camera SDK's): the depth of a box is the median of the valid depths in its lower part. A frame
with a right image and no depth is matched here: box by box along the epipolar lines
(``stereo: boxes``, :class:`~fsactors.hw.stereo.BoxStereo`, the cheap default), or densely with
SGBM (``stereo: sgbm``). Metres, NaN where unknown.
"""

from __future__ import annotations

from collections import deque
from typing import Any, Literal

import numpy as np
from pydantic import Field

from fsactors.actors.base import Input, Node, Params
from fsactors.hw.stereo import BoxStereo, StereoDepth, boxes_depth, load_camera_config
from fsactors.messages import Detections, StereoFrame, TrackedDetections, merge_traces
from fsactors.perception.iou_tracker import IouTracker


class TrackerParams(Params):
    iou_min: float = Field(0.3, gt=0.0, le=1.0)  # σ_IOU
    score_min: float = Field(0.3, ge=0.0, le=1.0)  # σ_l
    score_confirm: float = Field(0.5, ge=0.0, le=1.0)  # σ_h
    min_hits: int = Field(2, ge=1, le=100)
    max_missed: int = Field(10, ge=0, le=100)  # frames a track coasts (cones are static)
    predict: bool = True  # constant-velocity box prediction before matching
    velocity_smoothing: float = Field(0.5, ge=0.0, lt=1.0)
    pad_px: float = Field(4.0, ge=0.0, le=100.0)  # box margin for the IoU (px)
    confirmed_only: bool = False  # emit only confirmed tracks
    lower_fraction: float = Field(0.5, gt=0.0, le=1.0)  # part of the box sampled for depth
    width_fraction: float = Field(0.6, gt=0.0, le=1.0)
    stereo: Literal["boxes", "sgbm", "none"] = "boxes"  # frames with a right image, no depth
    min_match_score: float = Field(0.6, ge=-1.0, le=1.0)  # boxes: least correlation kept
    camera: str = "zed2i"  # camera config (stereo matching)
    frame_buffer: int = Field(4, ge=1, le=64)


class TrackerNode(Node):
    kind = "tracker"
    Params = TrackerParams
    # frame first: in a step that brings a frame and its detections, the host delivers the
    # inputs in this order, so the frame is buffered when its detections arrive
    inputs = {"frame": Input(StereoFrame, required=False, doc="depth for the boxes"),
              "detections": Input(Detections)}
    outputs = {"tracked": TrackedDetections}

    def on_configure(self) -> None:
        p = self.params
        self.tracker = IouTracker(p.iou_min, p.score_min, p.score_confirm, p.min_hits,
                                  p.max_missed, p.predict, p.velocity_smoothing, p.pad_px)
        self.frames: deque[StereoFrame] = deque(maxlen=p.frame_buffer)
        self._stereo: BoxStereo | StereoDepth | None = None
        self.counts = {"frames": 0, "no_frame": 0, "rejected": 0, "tracks_started": 0}

    def on_input(self, port: str, msg, now: float) -> None:
        if port == "frame":
            self.frames.append(msg)
            return
        boxes = np.asarray(msg.boxes, float).reshape(-1, 4)
        if not (len(boxes) == len(msg.scores) == len(msg.classes)):
            self.counts["rejected"] += 1
            return
        first_new = self.tracker.next_id
        out = self.tracker.update(boxes, msg.scores, msg.classes)
        self.counts["tracks_started"] += self.tracker.next_id - first_new
        keep = out.ids >= 0
        if self.params.confirmed_only:
            keep &= out.confirmed
        frame = next((f for f in reversed(self.frames) if f.stamp == msg.stamp), None)
        depth = self._depth(frame, msg, boxes[keep])
        self.counts["frames"] += 1
        self.emit("tracked", TrackedDetections(
            stamp=msg.stamp, trace=merge_traces(msg, frame), boxes=boxes[keep],
            classes=out.classes[keep], scores=np.asarray(msg.scores, float)[keep],
            image_size=msg.image_size, track_ids=out.ids[keep], depth_m=depth))

    def _matcher(self, frame: StereoFrame) -> BoxStereo | StereoDepth:
        h, w = frame.left.shape[:2]
        if self._stereo is None or (self._stereo.calib.width, self._stereo.calib.height) != (w, h):
            cfg = load_camera_config(self.params.camera)
            calib = cfg.calibration.scaled(w, h)
            p = self.params
            self._stereo = BoxStereo(calib, min_depth_m=cfg.sgbm.min_depth_m,
                                     max_depth_m=cfg.sgbm.max_depth_m,
                                     min_score=p.min_match_score, lower_fraction=p.lower_fraction,
                                     width_fraction=p.width_fraction) \
                if p.stereo == "boxes" else StereoDepth(calib, cfg.sgbm)
        return self._stereo

    def _depth(self, frame: StereoFrame | None, det: Detections, boxes: np.ndarray):
        if frame is None:
            self.counts["no_frame"] += 1
            return np.full(len(boxes), np.nan)
        depth = frame.depth_m
        if depth is None and frame.right is not None and self.params.stereo != "none":
            matcher = self._matcher(frame)
            if isinstance(matcher, BoxStereo):
                return matcher.depth(frame.left, frame.right, boxes)
            depth = matcher.depth(frame.left, frame.right)
        if depth is None:
            return np.full(len(boxes), np.nan)
        return boxes_depth(depth, boxes, lower_fraction=self.params.lower_fraction,
                           width_fraction=self.params.width_fraction)

    def health(self) -> dict[str, Any]:
        stereo = self._stereo.counts if isinstance(self._stereo, BoxStereo) else {}
        return {**self.counts, "active_tracks": len(self.tracker.tracks),
                **{f"stereo_{k}": v for k, v in stereo.items()}}
