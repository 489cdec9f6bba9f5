"""CAN gateway node: the AS's commands to the ADS-DV VCU and the VCU's state back.

``interface="dataplane"`` (lockstep simulation): frames travel as :class:`CanFrames` messages;
``can_rx`` feeds the core and every timer tick emits the five AI2VCU frames on ``can_tx``.
Any python-can interface name: the node opens a :class:`CanBusAdapter` (its own 10 ms TX thread)
in ``on_configure`` and only publishes the decoded state. ``vcu`` and ``wheels`` are published on
every tick; ``pcan_gps`` on a tick that received PCAN-GPS frames (for the ``pcan_gps`` node, their
timestamps on the run clock). See :mod:`fsactors.hw.can_gateway` for the rules.

``udp_multicast`` (a simulated bus): ``channel`` is the IPv4 group, ``udp_port`` the port (0:
derived from the run directory, one bus per run), ``udp_loopback`` keeps the frames on this host.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from pydantic import Field, field_validator

from fsactors.actors import base
from fsactors.actors.base import Input, Node
from fsactors.hw.can_gateway import GatewayCore
from fsactors.messages import (
    AsStatus,
    CanFrames,
    ControlCommand,
    EmergencyRequest,
    Message,
    MissionStatus,
    VcuStatus,
    WheelSpeeds,
    merge_traces,
)


class CanGatewayNode(Node):
    """ADS-DV CAN gateway (runs on the in-car PC)."""

    kind = "can_gateway"

    class Params(base.Params):
        # "dataplane" or any python-can interface (can.VALID_INTERFACES)
        interface: str = "dataplane"
        channel: str = "can0"
        bitrate: int = Field(500_000, gt=0, le=1_000_000)
        cmd_timeout_s: float = Field(0.05, gt=0.0, le=1.0)
        master_timeout_s: float = Field(0.05, gt=0.0, le=1.0)
        vcu_timeout_s: float = Field(0.1, gt=0.0, le=1.0)
        r2d_hold_s: float = Field(3.0, ge=3.0, le=10.0)
        udp_port: int = Field(0, ge=0, le=65535)
        udp_loopback: bool = True

        @field_validator("interface")
        @classmethod
        def _known_interface(cls, v: str) -> str:
            import can  # python-can only when a bus is named

            if v != "dataplane" and v not in can.VALID_INTERFACES:
                raise ValueError(f"unknown CAN interface {v!r}: 'dataplane' or one python-can "
                                 f"has ({', '.join(sorted(can.VALID_INTERFACES))})")
            return v

    inputs = {
        "command": Input(ControlCommand, doc="steer/accel/target speed from the controller"),
        "mission": Input(MissionStatus, doc="mission progress (lap, complete)"),
        "emergency": Input(EmergencyRequest, required=False, doc="E-stop request"),
        "as_status": Input(AsStatus, doc="the master's heartbeat"),
        "can_rx": Input(CanFrames, required=False, doc="VCU2AI frames (dataplane mode)"),
    }
    outputs = {"can_tx": CanFrames, "vcu": VcuStatus, "wheels": WheelSpeeds,
               "pcan_gps": CanFrames}
    timer_hz = 100.0

    def on_configure(self) -> None:
        p = self.params
        self.core = GatewayCore(
            self.ctx.vehicle,
            cmd_timeout_s=p.cmd_timeout_s, master_timeout_s=p.master_timeout_s,
            vcu_timeout_s=p.vcu_timeout_s, r2d_hold_s=p.r2d_hold_s, source=self.name,
        )
        self.adapter = None
        self._cmd: ControlCommand | None = None
        self._ignored_rx = 0
        if p.interface != "dataplane":
            from fsactors.hw.canbus import CanBusAdapter  # python-can only when a bus is used

            self.adapter = CanBusAdapter(self.core, p.interface, p.channel, p.bitrate,
                                         realtime=self.ctx.realtime, **self._bus_kwargs())
            self.adapter.start()

    def _bus_kwargs(self) -> dict[str, Any]:
        """Extra arguments of the python-can bus (``udp_multicast``: port and loopback)."""
        if self.params.interface != "udp_multicast":
            return {}
        from fsactors.hw.canbus import run_port

        port = self.params.udp_port or run_port(str(self.ctx.run_dir or ""))
        return {"port": port, "loopback": self.params.udp_loopback}

    def on_shutdown(self) -> None:
        if getattr(self, "adapter", None) is not None:
            self.adapter.close()
            self.adapter = None

    def _core_time(self, now: float) -> float:
        """The core's clock: the run clock in dataplane mode, the adapter's clock otherwise."""
        return now if self.adapter is None else self.adapter.clock()

    def on_input(self, port: str, msg: Message, now: float) -> None:
        t = self._core_time(now)
        if port == "command":
            if self.core.set_command(msg, t):
                self._cmd = msg
                if self.adapter is not None:  # on the bus now, not at the TX thread's phase
                    self.adapter.kick()
        elif port == "mission":
            self.core.set_mission(msg, t)
        elif port == "emergency":
            self.core.request_estop(": ".join(filter(None, (msg.source, msg.reason))), t)
        elif port == "as_status":
            self.core.master_alive(t)
        elif port == "can_rx":
            if self.adapter is not None:
                self._ignored_rx += len(msg.frames)  # a real bus is attached
                return
            for frame in msg.frames:
                self.core.on_frame(frame, now)

    def on_timer(self, now: float) -> None:
        if self.adapter is None:
            frames = self.core.tick(now)
            self.emit("can_tx", CanFrames(stamp=now, trace=merge_traces(self._cmd),
                                          frames=tuple(frames)))
        t = self._core_time(now)
        offset = now - t  # core clock -> run clock
        vcu = self.core.vcu_status(t)
        wheels = self.core.wheel_speeds(t)
        estop_t = vcu.estop_request_t + offset if vcu.estop_request_t is not None else None
        self.emit("vcu", dataclasses.replace(vcu, stamp=now, trace=_shift(vcu.trace, offset),
                                             estop_request_t=estop_t))
        self.emit("wheels", dataclasses.replace(wheels, stamp=wheels.stamp + offset,
                                                trace=_shift(wheels.trace, offset)))
        pcan = self.core.take_pcan_gps()
        if pcan:
            self.emit("pcan_gps", CanFrames(stamp=now, trace=((self.name, now),), frames=tuple(
                dataclasses.replace(f, timestamp=f.timestamp + offset) for f in pcan)))

    def health(self) -> dict[str, Any]:
        h = self.core.health()
        h["ignored_can_rx"] = self._ignored_rx
        if self.adapter is not None:
            h.update({f"bus_{k}": v for k, v in self.adapter.health().items()})
        return h


def _shift(trace: tuple[tuple[str, float], ...], offset: float) -> tuple[tuple[str, float], ...]:
    return tuple((name, stamp + offset) for name, stamp in trace) if offset else trace
