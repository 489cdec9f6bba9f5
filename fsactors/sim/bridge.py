"""The simulator's wires for wall-clock runs: the VCU's CAN frames on a real python-can bus and
the GNSS receiver's bytes on a pseudo-terminal, so the AS reads the simulation through its real
drivers (the CAN gateway's bus adapter, the GNSS node's serial reader).

:class:`BusPort` sends the simulated VCU's frames and receives everything else on the bus (a
multicast bus delivers a member's own frames back: those are dropped by arbitration ID).
:class:`SerialPort` writes receiver bytes into a :class:`~fsactors.sim.gnss_writer.PtyPort`
without ever blocking: bytes nobody reads are dropped (counted) once the pty's buffer is full.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import can

from fsactors.hw.adsdv_codec import AdsDvCodec
from fsactors.hw.canbus import from_can_message, to_can_message
from fsactors.messages import CanFrame
from fsactors.sim.gnss_writer import PtyPort

VCU_TX_IDS = frozenset(m.frame_id for m in AdsDvCodec("VCU").db.messages if "VCU" in m.senders)


class BusPort:
    """The simulated VCU's side of a CAN bus; ``own_ids``: the IDs it transmits (not received)."""

    def __init__(self, bus: can.BusABC, own_ids: frozenset[int] = VCU_TX_IDS,
                 max_rx: int = 1000):
        self.bus = bus
        self.own_ids = own_ids
        self.max_rx = max_rx  # frames taken per receive() call (a flood cannot stall the sim)
        self.counts = dict(tx_frames=0, send_errors=0, rx_frames=0, own_frames=0)
        self.last_error = ""
        self.max_poll_gap_s = 0.0  # longest time between receive() calls (the caller's stalls)
        self.max_bus_gap_s = 0.0  # longest silence between received frames (the senders' stalls)
        self._last_poll: float | None = None
        self._last_rx: float | None = None

    def send(self, frames: Iterable[CanFrame]) -> None:
        """Send frames; a failed send is counted (the AI then sees a silent VCU)."""
        for f in frames:
            try:
                self.bus.send(to_can_message(f), timeout=0.005)
                self.counts["tx_frames"] += 1
            except (can.CanError, OSError) as e:
                self.counts["send_errors"] += 1
                self.last_error = f"send failed: {e!r}"

    def receive(self, now: float) -> list[CanFrame]:
        """The frames waiting on the bus (without blocking), stamped ``now`` (run clock, s)."""
        first = self._last_poll is None  # what queued up before the first call is not timed
        if not first:
            self.max_poll_gap_s = max(self.max_poll_gap_s, now - self._last_poll)
        self._last_poll = now
        out: list[CanFrame] = []
        while len(out) < self.max_rx:
            try:
                msg = self.bus.recv(0)
            except (can.CanError, OSError) as e:
                self.last_error = f"receive failed: {e!r}"
                break
            if msg is None:
                break
            if msg.arbitration_id in self.own_ids and not msg.is_extended_id:
                self.counts["own_frames"] += 1
                continue
            if self._last_rx is not None and not first:  # the kernel's arrival timestamps
                self.max_bus_gap_s = max(self.max_bus_gap_s, msg.timestamp - self._last_rx)
            self._last_rx = msg.timestamp
            out.append(from_can_message(msg, now))
        self.counts["rx_frames"] += len(out)
        return out

    def health(self) -> dict[str, float | int | str]:
        return dict(self.counts, max_poll_gap_s=round(self.max_poll_gap_s, 4),
                    max_bus_gap_s=round(self.max_bus_gap_s, 4), last_error=self.last_error)

    def close(self) -> None:
        self.bus.shutdown()


class SerialPort:
    """Receiver bytes into a pty whose slave (or the symlink ``link`` to it) a driver opens."""

    def __init__(self, link: str | Path | None = None):
        self.pty = PtyPort(link)
        self.link = Path(link) if link is not None else None
        os.set_blocking(self.pty.master, False)
        self.counts = dict(bytes_written=0, bytes_dropped=0)

    @property
    def path(self) -> str:
        """What the reader opens."""
        return self.pty.path

    def write(self, data: bytes) -> int:
        """Write what fits now; returns the bytes written (the rest is dropped and counted)."""
        view = memoryview(data)
        while view:
            try:
                n = os.write(self.pty.master, view)
            except BlockingIOError:
                break
            view = view[n:]
        self.counts["bytes_written"] += len(data) - len(view)
        self.counts["bytes_dropped"] += len(view)
        return len(data) - len(view)

    def close(self) -> None:
        """Close the pty (its reader sees the device go) and remove the link if it is ours."""
        if self.link is not None and self.link.is_symlink() and \
                os.readlink(self.link) == self.pty.slave_name:
            self.link.unlink()
        self.pty.close()
