"""Simulator node: the world the AS drives in, stepped by the run clock.

Input ``can_tx``: the AI's CAN frames (a feedback edge: frames sent during one step reach the
VCU at the next). Outputs: the VCU's frames (``can_rx``), the sensors (``imu``, one batch of
samples per step; ``gnss_serial`` as receiver bytes for the real GNSS driver, ``heading``,
modelled ``cones``), ``truth`` and the ``referee``'s view. ``imu_transport: can``: the IMU and
magnetometer go out as the PCAN-GPS module's frames on ``can_rx`` instead of ``imu`` and
``heading`` (for the ``pcan_gps`` node). Injected faults
(:meth:`SimulatorNode.on_fault`): ``gnss_dropout``, ``can_burst``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from fsactors.actors.base import Input, Node, Params
from fsactors.messages import (
    CanFrames,
    ParamUpdate,
    ConeObservations,
    ImuBatch,
    MagHeading,
    RefereeStatus,
    SerialChunk,
    VehicleTruth,
)
from fsactors.missions import MissionName
from fsactors.sim.pcan_gps import SimPcanGps
from fsactors.sim.scenario import resolve_track
from fsactors.sim.sensors import load_sensors_config
from fsactors.sim.world import FAULTS, OperatorScript, SimWorld

SENSOR_PORTS = {ImuBatch: "imu", SerialChunk: "gnss_serial", MagHeading: "heading",
                ConeObservations: "cones"}


class SimulatorParams(Params):
    mission: MissionName = MissionName.SKIDPAD
    track: str = "default"  # see fsactors.sim.scenario.resolve_track
    sensors: str = "default"  # sensors.yaml on the config search path, or a path
    perception: bool = True  # modelled cone perception (off when the vision pipeline runs)
    imu_transport: Literal["message", "can"] = "message"  # can: PCAN-GPS frames on can_rx
    physics_hz: float = Field(400.0, ge=200.0, le=5000.0)
    rate_hz: float = Field(100.0, gt=0.0, le=1000.0)
    operator: OperatorScript = OperatorScript()


class SimulatorNode(Node):
    kind = "simulator"
    Params = SimulatorParams
    fault_kinds = FAULTS
    inputs = {"can_tx": Input(CanFrames, required=False, doc="AI2VCU frames (feedback edge)")}
    outputs = {
        "can_rx": CanFrames, "imu": ImuBatch, "gnss_serial": SerialChunk, "heading": MagHeading,
        "cones": ConeObservations, "truth": VehicleTruth, "referee": RefereeStatus,
        "track": ParamUpdate,  # the track's cones, once, for the synthetic camera
    }

    def on_configure(self) -> None:
        p = self.params
        sensors = load_sensors_config() if p.sensors == "default" else load_sensors_config(p.sensors)
        if not p.perception:
            sensors = sensors.model_copy(update={
                "perception": sensors.perception.model_copy(update={"enabled": False})})
        self.track = resolve_track(p.track, p.mission, self.ctx.seed)
        self.track_sent = False
        self.world = SimWorld(self.track, p.mission, self.ctx.vehicle, sensors,
                              self.ctx.rng(self.name), p.operator, p.physics_hz)
        self.pcan = SimPcanGps() if p.imu_transport == "can" else None

    def on_input(self, port: str, msg: CanFrames, now: float) -> None:
        self.world.receive(msg.frames, now)

    def on_fault(self, kind: str, start_s: float, duration_s: float) -> None:
        """``gnss_dropout`` or ``can_burst`` for ``duration_s`` from ``start_s`` (s), see
        :meth:`SimWorld.inject`."""
        self.world.inject(kind, start_s, duration_s)

    def on_params(self, values: dict) -> None:
        if values.get("res_estop"):
            self.world.res_estop(self.world.t)

    def on_timer(self, now: float) -> None:
        if not self.track_sent:
            self.track_sent = True
            self.emit("track", ParamUpdate(stamp=now, values=(
                ("cones_xy", self.track.cones_xy), ("cones_color", self.track.cones_color))))
        out = self.world.step(now)
        messages, frames = out.messages, list(out.frames)
        if self.pcan is not None:
            pcan_frames, messages = self.pcan.encode(messages)
            frames += pcan_frames
        for m in messages:
            port = SENSOR_PORTS.get(type(m))
            if port is not None:
                self.emit(port, m)
        self.emit("can_rx", CanFrames(stamp=now, frames=tuple(frames)))
        self.emit("truth", out.truth)
        if out.referee is not None:
            self.emit("referee", out.referee)

    def health(self) -> dict:
        w = self.world
        return {"vcu_state": w.vcu.as_state.name, "vcu_faults": ",".join(sorted(w.vcu.faults)),
                "bad_frames": w.vcu.bad_frames, **w.fault_counters()}
