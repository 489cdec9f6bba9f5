"""The simulated PCAN-GPS module: the simulator's IMU and magnetometer samples as the module's CAN
frames (through the same cantools DB as the decoder), so a graph with the ``pcan_gps`` node
exercises the real decoder.

Every IMU sample (sensors.yaml ``imu.rate_hz``) becomes three frames and every heading sample one
magnetic-field frame, each stamped with its sample's time. At 400 Hz that is 1200 frames/s, about
a quarter of a 500 kbit/s bus: fine for the simulated buses; a real module sends at its own
configured rate.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from fsactors.hw.pcan_gps import PcanGpsEncoder
from fsactors.messages import CanFrame, ImuBatch, MagHeading, Message


class SimPcanGps:
    """Turns :class:`ImuBatch` and :class:`MagHeading` messages into PCAN-GPS frames."""

    def __init__(self, mounting: np.ndarray | None = None, declination_rad: float = 0.0):
        self.encoder = PcanGpsEncoder(mounting, declination_rad)

    def encode(self, messages: Iterable[Message]) -> tuple[list[CanFrame], list[Message]]:
        """(the frames of the IMU and heading messages, the other messages unchanged)."""
        frames: list[CanFrame] = []
        rest: list[Message] = []
        for m in messages:
            if isinstance(m, ImuBatch):
                for t, g, a in zip(m.stamps.tolist(), m.gyro, m.accel):
                    frames += self.encoder.imu_frames(t, g, a)
            elif isinstance(m, MagHeading):
                frames.append(self.encoder.mag_frame(m.stamp, m.yaw))
            else:
                rest.append(m)
        return frames, rest
