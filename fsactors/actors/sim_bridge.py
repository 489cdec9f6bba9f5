"""Wire nodes: the simulator on the real transports in wall-clock runs (the simulator stays pure).

Placed in the simulator's actor, one on each side of it (``fsactors/configs/overlays/wall.yaml``):

* ``sim_bridge_rx`` polls the CAN bus on its timer and publishes the AI's frames as ``can_tx``,
  which the simulator takes before its step: the VCU sees every frame that reached the bus up to
  that step, even after a stall of its own process.
* ``sim_bridge_tx`` sends the simulator's ``can_rx`` (VCU2AI frames) onto the bus and writes its
  ``gnss_serial`` bytes into a pty as soon as the step produced them.

The bus is python-can ``udp_multicast`` kept on this host (``loopback``), group ``channel``,
port ``udp_port`` (0: derived from the run directory, as the CAN gateway derives it). The pty's
slave is linked at ``gnss_link`` (relative: under the run directory), the GNSS node's ``port``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import Field

from fsactors.actors import base
from fsactors.actors.base import Input, Node
from fsactors.messages import CanFrames, SerialChunk


class BusParams(base.Params):
    channel: str = "239.74.163.20"  # IPv4 multicast group
    udp_port: int = Field(0, ge=0, le=65535)
    loopback: bool = True


def _open_port(node: Node, p: BusParams):
    """The node's :class:`~fsactors.sim.bridge.BusPort` on the run's bus."""
    from fsactors.hw.canbus import open_bus, run_port  # python-can only when the node runs
    from fsactors.sim.bridge import BusPort

    port = p.udp_port or run_port(str(node.ctx.run_dir or ""))
    return BusPort(open_bus("udp_multicast", p.channel, port=port, loopback=p.loopback))


class SimBridgeRxNode(Node):
    """The AI's CAN frames from the bus to the simulator."""

    kind = "sim_bridge_rx"

    class Params(BusParams):
        rate_hz: float = Field(100.0, gt=0.0, le=1000.0)  # bus polls per second

    outputs = {"can_tx": CanFrames}

    def on_configure(self) -> None:
        self.bus = _open_port(self, self.params)

    def on_shutdown(self) -> None:
        self.bus.close()

    def on_timer(self, now: float) -> None:
        frames = self.bus.receive(now)
        if frames:
            self.emit("can_tx", CanFrames(stamp=now, frames=tuple(frames)))

    def health(self) -> dict[str, Any]:
        h = self.bus.health()
        return {k: h[k] for k in ("rx_frames", "own_frames", "max_poll_gap_s", "max_bus_gap_s",
                                  "last_error")}


class SimBridgeTxNode(Node):
    """The simulator's VCU frames onto the bus, its GNSS receiver bytes into a pty."""

    kind = "sim_bridge_tx"

    class Params(BusParams):
        gnss_link: str = "gnss.pty"

    inputs = {
        "can_rx": Input(CanFrames, doc="VCU2AI frames of the simulator's step"),
        "serial": Input(SerialChunk, required=False, doc="GNSS receiver bytes"),
    }

    def on_configure(self) -> None:
        from fsactors.sim.bridge import SerialPort

        self.bus = _open_port(self, self.params)
        self.serial = SerialPort(Path(self.ctx.run_dir or "") / self.params.gnss_link)

    def on_shutdown(self) -> None:
        self.bus.close()
        self.serial.close()

    def on_input(self, port: str, msg: CanFrames | SerialChunk, now: float) -> None:
        if port == "can_rx":
            self.bus.send(msg.frames)
        else:
            self.serial.write(msg.data)

    def health(self) -> dict[str, Any]:
        h = self.bus.health()
        return {k: h[k] for k in ("tx_frames", "send_errors", "last_error")} | dict(
            self.serial.counts, gnss_port=self.serial.path)
