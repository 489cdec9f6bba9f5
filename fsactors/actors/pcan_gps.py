"""PCAN-GPS node: the module's CAN frames -> body-frame :class:`ImuBatch` and map-frame
:class:`MagHeading` (core: :class:`~fsactors.hw.pcan_gps.PcanGpsDecoder`).

``can_rx`` carries the bus's frames (the simulator's ``can_rx`` in lockstep, or the CAN
gateway's ``pcan_gps`` passthrough on the car); frames of other nodes are counted and skipped.
Each frame is stamped with its own ``timestamp`` where it has one (the run clock), else the
message's. ``wheels`` (optional) says when the car stands still: all four wheels under
``standstill_rpm``; the first ``calib_s`` seconds of it calibrate gyro bias and mounting tilt.
Mounting and magnetometer calibration come from the car file.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import Field, field_validator
from scipy.spatial.transform import Rotation

from fsactors.actors.base import Input, Node, Params
from fsactors.hw.pcan_gps import ImuProcessor, MagCalibration, PcanGpsDecoder
from fsactors.messages import CanFrames, ImuBatch, MagHeading, WheelSpeeds

Vec3 = tuple[float, float, float]


class PcanGpsParams(Params):
    mounting_rpy_deg: Vec3 = Field((0.0, 0.0, 0.0), description=(
        "sensor -> body rotation: roll, pitch, yaw about body x, y, z (deg, extrinsic xyz)"))
    mag_hard_iron_ut: Vec3 = Field((0.0, 0.0, 0.0), description=(
        "hard iron (µT, sensor frame), subtracted first"))
    mag_soft_iron: tuple[Vec3, Vec3, Vec3] = Field(
        ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
        description="soft iron (3x3), applied after the hard iron")
    declination_deg: float = Field(0.0, ge=-180.0, le=180.0, description=(
        "magnetic north east of true north (deg)"))
    mag_heading: bool = Field(True, description="publish the magnetometer's heading")
    course_heading: bool = Field(True, description="publish the GPS course as heading when moving")
    mag_sigma_deg: float = Field(3.0, gt=0.0, le=180.0, description="magnetometer heading 1-sigma")
    course_sigma_deg: float = Field(3.0, gt=0.0, le=180.0, description="GPS course 1-sigma")
    course_min_speed_mps: float = Field(3.0, ge=0.0, le=50.0, description=(
        "GPS course used from this ground speed on (m/s)"))
    calib_s: float = Field(2.0, gt=0.0, le=60.0, description=(
        "standstill that estimates gyro bias and tilt (s)"))
    standstill_rpm: float = Field(10.0, gt=0.0, le=100.0, description=(
        "every wheel below this: standstill (rpm)"))

    @field_validator("mag_soft_iron")
    @classmethod
    def _invertible(cls, v: tuple[Vec3, Vec3, Vec3]) -> tuple[Vec3, Vec3, Vec3]:
        if abs(np.linalg.det(np.array(v, float))) < 1e-6:
            raise ValueError("mag_soft_iron is singular")
        return v


class PcanGpsNode(Node):
    kind = "pcan_gps"
    Params = PcanGpsParams
    inputs = {
        "can_rx": Input(CanFrames, doc="frames of the AI CAN bus (PCAN-GPS ones decoded)"),
        "wheels": Input(WheelSpeeds, required=False, doc="standstill for the calibration"),
    }
    outputs = {"imu": ImuBatch, "heading": MagHeading}

    def on_configure(self) -> None:
        self.core = imu_processor(PcanGpsDecoder, self.params, self.name)

    def on_input(self, port: str, msg: Any, now: float) -> None:
        if port == "wheels":
            note_standstill(self, msg)
            return
        for frame in msg.frames:
            self.core.on_frame(frame, frame.timestamp if frame.timestamp else msg.stamp)
        emit_ready(self)

    def health(self) -> dict[str, Any]:
        return self.core.health()


def imu_processor(cls: type[ImuProcessor], p: PcanGpsParams, source: str,
                  **overrides: Any) -> ImuProcessor:
    """``cls`` set up from an IMU node's parameters: mounting, magnetometer calibration and
    heading sources (``overrides`` replace keyword arguments)."""
    mounting = Rotation.from_euler("xyz", p.mounting_rpy_deg, degrees=True).as_matrix()
    mag = MagCalibration(np.array(p.mag_hard_iron_ut, float), np.array(p.mag_soft_iron, float),
                         math.radians(p.declination_deg))
    kwargs: dict[str, Any] = dict(
        calib_s=p.calib_s, mag_sigma_rad=math.radians(p.mag_sigma_deg),
        course_min_speed_mps=p.course_min_speed_mps,
        course_sigma_rad=math.radians(p.course_sigma_deg), mag_heading=p.mag_heading,
        course_heading=p.course_heading, source=source)
    return cls(mounting, mag, **{**kwargs, **overrides})


def note_standstill(node: Node, msg: WheelSpeeds) -> None:
    """Tell ``node.core`` (an IMU processor) whether all four wheels are under the node's
    ``standstill_rpm``."""
    still = max(msg.fl_rpm, msg.fr_rpm, msg.rl_rpm, msg.rr_rpm) < node.params.standstill_rpm
    node.core.set_standstill(still, msg.stamp)


def emit_ready(node: Node) -> None:
    """Publish what ``node.core`` has ready: its ImuBatch (``imu``) and headings (``heading``)."""
    batch = node.core.take_imu()
    if batch is not None:
        node.emit("imu", batch)
    for h in node.core.take_headings():
        node.emit("heading", h)
