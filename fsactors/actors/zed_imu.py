"""ZED IMU node: the ZED 2i's IMU and magnetometer through its SDK -> body-frame
:class:`ImuBatch` and map-frame :class:`MagHeading`, the same messages as the ``pcan_gps`` node
(core: :class:`~fsactors.hw.pcan_gps.ImuProcessor`: mounting, gyro bias and tilt at the first
standstill, hard and soft iron, declination).

It reads the ZED the camera node opened (:func:`fsactors.hw.zed.shared_camera`): place it in
the camera's group, one process. A reader thread polls the SDK's sensors; the timer hands the
new samples on, each stamped with the SDK's sample time converted to the run clock. ``wheels``
(optional) says when the car stands still, as for ``pcan_gps``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import Field
from scipy.spatial.transform import Rotation

from fsactors.actors.base import Input, Node
from fsactors.actors.pcan_gps import PcanGpsParams, emit_ready, note_standstill
from fsactors.hw.pcan_gps import ImuProcessor, MagCalibration
from fsactors.hw.zed import ZedImuReader
from fsactors.messages import ImuBatch, MagHeading, WheelSpeeds


class ZedImuParams(PcanGpsParams):
    zed_serial: int | None = Field(None, ge=0, description=(
        "the ZED the camera node opened (None: the one opened without a serial)"))
    rate_hz: float = Field(100.0, gt=0.0, le=400.0, description="batches per second")
    poll_hz: float = Field(400.0, gt=0.0, le=1000.0, description=(
        "reads of the SDK's sensors per second (its IMU runs at 400 Hz)"))
    course_heading: bool = Field(False, description="the ZED has no GPS course")


class ZedImuNode(Node):
    kind = "zed_imu"
    Params = ZedImuParams
    inputs = {"wheels": Input(WheelSpeeds, required=False, doc="standstill for the calibration")}
    outputs = {"imu": ImuBatch, "heading": MagHeading}

    def on_configure(self) -> None:
        p = self.params
        mounting = Rotation.from_euler("xyz", p.mounting_rpy_deg, degrees=True).as_matrix()
        self.core = ImuProcessor(
            mounting, MagCalibration(np.array(p.mag_hard_iron_ut, float),
                                     np.array(p.mag_soft_iron, float),
                                     math.radians(p.declination_deg)),
            calib_s=p.calib_s, mag_sigma_rad=math.radians(p.mag_sigma_deg),
            mag_heading=p.mag_heading, course_heading=False, source=self.name)
        self.reader = ZedImuReader(p.zed_serial, p.poll_hz)

    def on_activate(self) -> None:
        self.reader.start()

    def on_shutdown(self) -> None:
        self.reader.stop()

    def on_input(self, port: str, msg: WheelSpeeds, now: float) -> None:
        note_standstill(self, msg)

    def on_timer(self, now: float) -> None:
        imu, mag = self.reader.take()
        shift = now - self.reader.clock()  # the SDK's clock -> the run clock
        for t, gyro, accel in imu:
            self.core.add_sample(t + shift, gyro, accel)
        for t, b in mag:
            self.core.add_field(t + shift, b)
        emit_ready(self)

    def health(self) -> dict[str, Any]:
        return {**self.core.health(), **self.reader.counters,
                "reader_error": self.reader.last_error}
