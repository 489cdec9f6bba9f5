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

from typing import Any

from pydantic import Field

from fsactors.actors.base import Input, Node
from fsactors.actors.pcan_gps import PcanGpsParams, emit_ready, imu_processor, note_standstill
from fsactors.hw.pcan_gps import ImuProcessor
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
        self.core = imu_processor(ImuProcessor, p, self.name, course_heading=False)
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
