"""python-can bus adapter for :class:`~fsactors.hw.can_gateway.GatewayCore`.

Opens a bus (any interface python-can has: ``virtual``, ``udp_multicast``, ``socketcan``,
``pcan``, ``kvaser``, ``vector``, ``gs_usb``, ``ixxat``, ...), feeds every
received frame to ``core.on_frame`` from a :class:`can.Notifier` thread, and runs its own TX
thread that calls ``core.tick`` every ``period_s`` (10 ms, on absolute deadlines) and sends the
frames, never waiting on the dataflow. :meth:`CanBusAdapter.kick` (a new command) sends the
period at once instead, so the period's phase follows the commands
(:class:`~fsactors.phaselock.PhaseLock`: at most one period per 3/4 of ``period_s``, the deadline
5/4 of it after a kicked one) and a command reaches the bus without waiting for a phase of the
thread's own. Send errors are counted and reported to the core; after
``down_after`` consecutive failed periods the bus is reported down (``core.bus_error(down=True)``)
until a send succeeds again. A period that fails otherwise (the core raised) is counted in
``tx_errors`` and sends the core's E-stop frames instead: the TX thread never dies, since without
it only the VCU's comms-loss timeout would stop the car. All times given to the core come from
``clock`` (seconds).

``realtime`` (e.g. :class:`fsactors.runtime.realtime.RealtimeThreads`, anything with ``enter``
and ``adopt``): the TX thread asks for its real-time settings from inside itself and reports
its CPU time per period; the Notifier's reader threads are adopted by their native ids.

``udp_multicast`` with ``loopback=True`` (:class:`LoopbackMulticastBus`) keeps a simulated bus
on this host: bound to the group address, a member on the loopback interface only, sent with
TTL 0. Every member receives every frame, its own included: filter by arbitration ID.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import socket
import threading
import time
from collections import deque
from typing import Any, Callable

import can
from can.interfaces.udp_multicast.bus import (
    SO_TIMESTAMPNS,
    GeneralPurposeUdpMulticastBus,
    UdpMulticastBus,
)
from can.interfaces.udp_multicast.utils import is_msgpack_installed

from fsactors.hw.adsdv_codec import is_reserved
from fsactors.hw.can_gateway import GatewayCore
from fsactors.messages import CanFrame
from fsactors.phaselock import PhaseLock

# interfaces whose bitrate is not an argument (socketcan: `ip link`; the simulated buses: none)
NO_BITRATE = ("virtual", "udp_multicast", "socketcan")
LOOPBACK_IP = "127.0.0.1"
_IP_MULTICAST_ALL = 49  # linux/in.h (not in the socket module): 0 = only groups this socket joined
log = logging.getLogger(__name__)


def open_bus(interface: str, channel: str, bitrate: int = 500_000, *, loopback: bool = False,
             **kwargs: Any) -> can.BusABC:
    """Open a python-can bus of any interface in ``can.VALID_INTERFACES`` (classic CAN, 11-bit
    IDs). ``loopback`` (``udp_multicast`` only): a :class:`LoopbackMulticastBus`."""
    if interface not in can.VALID_INTERFACES:
        raise ValueError(f"unknown CAN interface {interface!r} (python-can has: "
                         f"{', '.join(sorted(can.VALID_INTERFACES))})")
    if interface not in NO_BITRATE:
        kwargs["bitrate"] = bitrate
    if loopback and interface == "udp_multicast":
        return LoopbackMulticastBus(channel, **kwargs)
    return can.Bus(interface=interface, channel=channel, **kwargs)


def run_port(key: str, base: int = 40000, span: int = 20000) -> int:
    """A UDP port in ``[base, base + span)`` derived from ``key`` (e.g. the run directory), so
    concurrent runs on one host get separate buses."""
    digest = hashlib.blake2b(key.encode(), digest_size=4).digest()
    return base + int.from_bytes(digest, "little") % span


class _LoopbackSocket(GeneralPurposeUdpMulticastBus):
    """python-can's multicast socket confined to this host (IPv4 groups only)."""

    def _create_socket(self, address_family: socket.AddressFamily) -> socket.socket:
        if address_family != socket.AF_INET:
            raise OSError("a loopback multicast bus needs an IPv4 group")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        lo = socket.inet_aton(LOOPBACK_IP)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)  # never leaves the host
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, lo)
            sock.setsockopt(socket.IPPROTO_IP, _IP_MULTICAST_ALL, 0)
            sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self.timestamp_nanosecond = True
            sock.bind((self.group, self.port))  # the group address: no unicast datagrams
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                            socket.inet_aton(self.group) + lo)
        except OSError:
            sock.close()
            raise
        return sock


class LoopbackMulticastBus(UdpMulticastBus):
    """python-can's ``udp_multicast`` bus (same wire format) that never leaves this host."""

    def __init__(self, channel: str = UdpMulticastBus.DEFAULT_GROUP_IPv4, port: int = 43113,
                 fd: bool = False, **kwargs: Any) -> None:
        is_msgpack_installed()
        can.BusABC.__init__(self, channel, **kwargs)
        self._multicast = _LoopbackSocket(channel, port, hop_limit=0)
        self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20


def to_can_message(frame: CanFrame) -> can.Message:
    return can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                       is_extended_id=False, timestamp=frame.timestamp)


def from_can_message(msg: can.Message, now: float) -> CanFrame:
    return CanFrame(arbitration_id=msg.arbitration_id, data=bytes(msg.data), timestamp=now,
                    is_error_frame=bool(msg.is_error_frame))


class _CoreListener(can.Listener):
    def __init__(self, adapter: "CanBusAdapter"):
        self._adapter = adapter

    def on_message_received(self, msg: can.Message) -> None:
        a = self._adapter
        if msg.is_extended_id:  # the ADS-DV bus uses 11-bit IDs only
            a._count("foreign_rx")
            return
        now = a.clock()
        a.core.on_frame(from_can_message(msg, now), now)

    def on_error(self, exc: Exception) -> None:
        self._adapter._record_error(f"receive failed: {exc!r}", down=True)
        time.sleep(self._adapter.period_s)  # a dead bus raises at once: do not spin


class CanBusAdapter:
    """Connects a :class:`GatewayCore` to a python-can bus with a real-time TX thread."""

    def __init__(
        self,
        core: GatewayCore,
        interface: str,
        channel: str,
        bitrate: int = 500_000,
        *,
        period_s: float = 0.01,
        clock: Callable[[], float] = time.monotonic,
        down_after: int = 3,
        bus: can.BusABC | None = None,
        realtime: Any = None,
        **bus_kwargs: Any,
    ):
        self.core = core
        self.clock = clock
        self.period_s = period_s
        self.down_after = down_after
        self.realtime = realtime
        self.bus = bus if bus is not None else open_bus(interface, channel, bitrate, **bus_kwargs)
        self._stop = threading.Event()
        self._wake = threading.Event()  # set by kick() and close(): the TX thread's wait ends
        self._kicked = False
        self._tx_thread: threading.Thread | None = None
        self._notifier: can.Notifier | None = None
        self._lock = threading.Lock()
        self.tx_times: deque[float] = deque(maxlen=20_000)  # clock() at each period's send
        # s each period began after its deadline (periods the deadline started, not a kick)
        self.tx_late: deque[float] = deque(maxlen=20_000)
        self._n = dict(tx_frames=0, send_errors=0, overruns=0, refused=0, foreign_rx=0,
                       tx_errors=0, kicked_periods=0)
        # sent when a period fails: made now, so they need nothing of the core then
        self._estop_frames = core.safe_frames(self.clock())
        self._fail_streak = 0
        self._down = False
        self._last_error = ""

    def start(self) -> None:
        """Start RX (Notifier) and TX threads."""
        if self._tx_thread is not None:
            return
        self._notifier = can.Notifier(self.bus, [_CoreListener(self)], timeout=0.05)
        self._tx_thread = threading.Thread(target=self._tx_loop, name="can-gateway-tx",
                                           daemon=True)
        self._tx_thread.start()
        if self.realtime is not None:
            for r in getattr(self._notifier, "_readers", []):
                if isinstance(r, threading.Thread) and r.native_id is not None:
                    self.realtime.adopt("can-rx", r.native_id)

    def kick(self) -> None:
        """A new command is in the core: send the period now (as soon as the phase lock lets)."""
        self._kicked = True
        self._wake.set()

    def close(self) -> None:
        """Stop both threads and shut the bus down."""
        self._stop.set()
        self._wake.set()
        if self._tx_thread is not None:
            self._tx_thread.join(timeout=1.0)
        if self._notifier is not None:
            self._notifier.stop(timeout=1.0)
        self.bus.shutdown()

    def thread_ids(self) -> dict[str, int]:
        """Native thread ids of the TX thread and the Notifier's reader threads."""
        ids = {}
        if self._tx_thread is not None and self._tx_thread.ident is not None:
            ids["tx"] = self._tx_thread.ident
        readers = getattr(self._notifier, "_readers", []) if self._notifier else []
        for i, r in enumerate(readers):
            if isinstance(r, threading.Thread) and r.ident is not None:
                ids[f"rx{i}"] = r.ident
        return ids

    def health(self) -> dict[str, Any]:
        with self._lock:
            return dict(self._n, bus_down=self._down, last_bus_error=self._last_error)

    # --- internals -------------------------------------------------------------------------------

    def _count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self._n[key] += n

    def _record_error(self, reason: str, *, down: bool = False) -> None:
        with self._lock:
            self._last_error = reason
            self._down = self._down or down
        self.core.bus_error(reason, self.clock(), down=down)

    def _tx_loop(self) -> None:
        guard = self.realtime.enter("can-tx") if self.realtime is not None else None
        lock = PhaseLock(self.period_s, self.clock())
        while not self._stop.is_set():
            now = self.clock()
            if self._kicked:  # (a kick after this read sets _wake again: the next wait sees it)
                self._kicked = False
                lock.trigger()
            if not lock.due(now):
                self._wake.wait(lock.next_wake() - now)
                self._wake.clear()
                continue
            busy0 = time.thread_time()
            deadline = lock.deadline
            kicked = lock.fired(now)
            if kicked:
                self._count("kicked_periods")
            if not kicked or now >= deadline:  # the deadline was due: how late the period began
                self.tx_late.append(max(0.0, now - deadline))
                if now - deadline > self.period_s:  # stalled: the lock skips the missed periods
                    self._count("overruns")
            try:
                self._send_period(now)
            except Exception as e:  # noqa: BLE001 - whatever it was, the bus gets the E-stop
                with self._lock:
                    self._n["tx_errors"] += 1
                    self._last_error = f"TX period failed: {e!r}"
                    first = self._n["tx_errors"] == 1
                if first:
                    log.exception("CAN TX period failed; sending the E-stop frames")
                sent, failed = self._send([dataclasses.replace(f, timestamp=now)
                                           for f in self._estop_frames])
                with self._lock:
                    self._n["tx_frames"] += sent
                    self._n["send_errors"] += failed
            if guard is not None:
                guard.period(time.thread_time() - busy0)

    def _send(self, frames: list[CanFrame]) -> tuple[int, int]:
        """Send ``frames`` (never a reserved ID); (sent, failed)."""
        sent = failed = 0
        for frame in frames:
            if is_reserved(frame.arbitration_id):
                self._count("refused")
                continue
            try:
                self.bus.send(to_can_message(frame), timeout=self.period_s / 2)
                sent += 1
            except Exception as e:  # noqa: BLE001 - can.CanError, OSError or an interface's own
                failed += 1
                with self._lock:
                    self._last_error = f"send failed: {e!r}"
        return sent, failed

    def _send_period(self, now: float) -> None:
        sent, failed = self._send(self.core.tick(now))
        with self._lock:
            self.tx_times.append(now)
            self._n["tx_frames"] += sent
            self._n["send_errors"] += failed
            self._fail_streak = self._fail_streak + 1 if failed else 0
            down = self._fail_streak >= self.down_after
            restored = self._down and not failed
            self._down = down or (self._down and bool(failed))
        if failed:
            self.core.bus_error(self._last_error, now, down=down)
        elif restored:
            self.core.bus_restored(now)
