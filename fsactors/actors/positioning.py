"""Positioning node: tracked boxes with depth → cone observations in base_link.

Pinhole back-projection with the camera config's intrinsics (scaled to the detections' image
size) and mount; see :mod:`fsactors.perception.positioning`. Boxes without a usable depth are
dropped and counted.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import Field

from fsactors.actors.base import Input, Node, Params
from fsactors.hw.stereo import load_camera_config
from fsactors.messages import ConeObservations, TrackedDetections, merge_traces
from fsactors.perception.positioning import ConePositioner, PinholeCamera


class PositioningParams(Params):
    camera: str = "zed2i"  # camera config: name under cameras/ on the config search path, or a YAML path
    depth_source: Literal["stereo", "size", "fused"] = "fused"
    # px: the per-box matching's (the tracker's) disparity error on rendered cones, below dense
    # SGBM's (bench/perception.py compares the positions; bench/README.md)
    disparity_sigma_px: float = Field(0.1, gt=0.0, le=10.0)
    box_sigma_px: float = Field(1.5, gt=0.0, le=50.0)
    pixel_sigma_px: float = Field(1.0, gt=0.0, le=50.0)
    surface_offset_m: float = Field(0.08, ge=0.0, le=0.5)
    min_depth_m: float = Field(0.5, gt=0.0)
    max_depth_m: float = Field(30.0, gt=0.0, le=200.0)
    # fused: drop a box whose height disagrees with its stereo depth (ConePositioner); None: keep
    consistency_sigma: float | None = Field(4.0, gt=0.0)
    consistency_fraction: float = Field(0.5, gt=0.0, le=10.0)


class PositioningNode(Node):
    kind = "positioning"
    Params = PositioningParams
    inputs = {"tracked": Input(TrackedDetections)}
    outputs = {"cones": ConeObservations}

    def on_configure(self) -> None:
        cfg = load_camera_config(self.params.camera)
        self.calib, self.mount = cfg.calibration, cfg.mount
        self._by_size: dict[tuple[int, int], ConePositioner] = {}
        self.counts = {"frames": 0, "cones": 0, "no_depth": 0, "rejected": 0}

    def positioner(self, size: tuple[int, int]) -> ConePositioner:
        """The positioner for images of ``size`` (W, H) px."""
        if size not in self._by_size:
            p = self.params
            calib = self.calib if size == (self.calib.width, self.calib.height) or 0 in size \
                else self.calib.scaled(*size)
            self._by_size[size] = ConePositioner(
                PinholeCamera.from_config(calib, self.mount), calib.baseline_m, p.depth_source,
                p.disparity_sigma_px, p.box_sigma_px, p.pixel_sigma_px,
                surface_offset_m=p.surface_offset_m, min_depth_m=p.min_depth_m,
                max_depth_m=p.max_depth_m, consistency_sigma=p.consistency_sigma,
                consistency_fraction=p.consistency_fraction,
                image_wh=None if 0 in size else size)
        return self._by_size[size]

    def on_input(self, port: str, msg: TrackedDetections, now: float) -> None:
        boxes = np.asarray(msg.boxes, float).reshape(-1, 4)
        depth = msg.depth_m
        if len(msg.classes) != len(boxes) or (depth is not None and len(depth) != len(boxes)):
            self.counts["rejected"] += 1
            return
        pos = self.positioner(tuple(int(v) for v in msg.image_size)).locate(boxes, depth,
                                                                           msg.classes)
        self.counts["frames"] += 1
        self.counts["cones"] += int(pos.valid.sum())
        self.counts["no_depth"] += int((~pos.valid).sum())
        v = pos.valid
        self.emit("cones", ConeObservations(stamp=msg.stamp, trace=merge_traces(msg),
                                            xy=pos.xy[v], color=np.asarray(msg.classes)[v],
                                            cov=pos.cov[v]))

    def health(self) -> dict[str, Any]:
        return dict(self.counts)
