"""Small nodes for tests and benchmarks of the runtime and of nodes of one's own (not part of a
mission)."""

from __future__ import annotations

import time

import numpy as np
from pydantic import Field

from fsactors.actors.base import Input, Node, Params
from dataclasses import dataclass

from fsactors.messages import ControlCommand, Message, StereoFrame, VehicleState, merge_traces


@dataclass(frozen=True)
class Probe(ControlCommand):
    """A counter that also carries the wall-clock time it was made (``time.time()``, s), for
    measuring latency across processes. Not deterministic: benchmarks only."""

    wall_t: float = 0.0


class SourceParams(Params):
    rate_hz: float = Field(100.0, gt=0, le=10_000)
    frame_shape: tuple[int, int, int] | None = None  # emit a StereoFrame of this shape instead
    noise: bool = False  # add seeded noise (to check seeds change the trace)
    burst: int = Field(1, ge=1, le=1000)  # messages per timer tick
    wall_stamp: bool = False  # emit Probe messages carrying time.time() (benchmarks)


class SourceNode(Node):
    """Emits a counter (ControlCommand.steer = n, plus seeded noise) or a frame on its timer."""

    kind = "source"
    Params = SourceParams
    outputs = {"out": Message}

    def on_configure(self) -> None:
        self.n = 0
        self.rng = self.ctx.rng(self.name)
        if self.params.frame_shape:
            self.frame = np.zeros(self.params.frame_shape, np.uint8)

    def on_timer(self, now: float) -> None:
        trace = ((self.name, now),)
        for _ in range(self.params.burst):
            self.n += 1
            if self.params.frame_shape:
                self.frame[0, 0, 0] = self.n % 256
                self.emit("out", StereoFrame(stamp=now, trace=trace, left=self.frame))
                continue
            value = float(self.n) + (float(self.rng.normal()) if self.params.noise else 0.0)
            if self.params.wall_stamp:
                self.emit("out", Probe(stamp=now, trace=trace, steer=value, wall_t=time.time()))
            else:
                self.emit("out", ControlCommand(stamp=now, trace=trace, steer=value))


class FrameSourceParams(SourceParams):
    frame_shape: tuple[int, int, int] | None = (360, 640, 3)  # 691 kB: in shared memory


class FrameSourceNode(SourceNode):
    """A source whose output is declared a camera frame (as the camera's is)."""

    kind = "frame_source"
    Params = FrameSourceParams
    outputs = {"out": StereoFrame}


class PoseSourceParams(Params):
    x: float = 0.0  # m, map frame, at run time 0
    y: float = 0.0
    yaw: float = 0.0  # rad, CCW from +x
    v: float = Field(0.0, ge=0.0, le=50.0)  # m/s, straight along yaw
    rate_hz: float = Field(100.0, gt=0, le=1000)


class PoseSourceNode(Node):
    """Emits the :class:`VehicleState` of a car driving straight at constant speed (or standing)
    on its timer: a stand-in for the EKF when testing a planner or a controller."""

    kind = "pose_source"
    Params = PoseSourceParams
    outputs = {"state": VehicleState}

    def on_timer(self, now: float) -> None:
        p = self.params
        d = p.v * now
        self.emit("state", VehicleState(stamp=now, trace=(("imu", now),), x=p.x + d * np.cos(p.yaw),
                                        y=p.y + d * np.sin(p.yaw), yaw=p.yaw, v=p.v))


class RelayParams(Params):
    work_ms: float = Field(0.0, ge=0, le=1000)  # busy time per message (simulated processing)


class RelayNode(Node):
    """Forwards every message it gets (same object: frames keep their shared memory)."""

    kind = "relay"
    Params = RelayParams
    inputs = {"in": Input(Message)}
    outputs = {"out": Message}

    def on_input(self, port: str, msg: Message, now: float) -> None:
        if self.params.work_ms:
            end = time.perf_counter() + self.params.work_ms / 1e3
            while time.perf_counter() < end:
                pass
        self.emit("out", msg)


class MergeNode(Node):
    """Two inputs; emits the sum of the latest counters when ``a`` arrives (checks ordering)."""

    kind = "merge"
    inputs = {"a": Input(ControlCommand), "b": Input(ControlCommand, required=False)}
    outputs = {"out": ControlCommand}

    def on_configure(self) -> None:
        self.b = 0.0

    def on_input(self, port: str, msg: Message, now: float) -> None:
        if port == "b":
            self.b = msg.steer
            return
        self.emit("out", ControlCommand(stamp=now, trace=merge_traces(msg), steer=msg.steer + self.b))


class SinkNode(Node):
    """Counts what arrives and reports it in its health."""

    kind = "sink"
    inputs = {"in": Input(Message)}
    outputs = {"seen": ControlCommand}

    def on_configure(self) -> None:
        self.count = 0

    def on_input(self, port: str, msg: Message, now: float) -> None:
        self.count += 1
        self.emit("seen", ControlCommand(stamp=now, trace=merge_traces(msg), steer=float(self.count)))

    def health(self) -> dict:
        return {"count": self.count}


class PacedParams(Params):
    rate_hz: float = Field(100.0, gt=0, le=1000)


class PacedNode(Node):
    """A timer at ``rate_hz`` that on the wall clock follows its ``in`` input (a trigger input,
    as the EKF's IMU): each firing emits the latest input's counter, stamped at the firing and
    traced to the input's sensor (the latency from it is the trace's age)."""

    kind = "paced"
    Params = PacedParams
    inputs = {"in": Input(ControlCommand, trigger=True)}
    outputs = {"out": ControlCommand}

    def on_configure(self) -> None:
        self.last: ControlCommand | None = None

    def on_input(self, port: str, msg: Message, now: float) -> None:
        self.last = msg

    def on_timer(self, now: float) -> None:
        if self.last is not None:
            self.emit("out", ControlCommand(stamp=now, trace=merge_traces(self.last),
                                            steer=self.last.steer))


class PhasedNode(PacedNode):
    """:class:`PacedNode` without the trigger: its timer keeps a phase of its own (the
    comparison for the phase lock)."""

    kind = "phased"
    inputs = {"in": Input(ControlCommand)}
